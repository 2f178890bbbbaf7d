"""What the figure modules share: the paper's constants, FigureData, ensembles of broad starts,
window labels, the N = 2 ramp and its F_0 table (no claims here: each figure module owns its)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

import taifric as tf

from ... import states
from .. import analysis as A
from ..claims import fmt  # noqa: F401  (re-exported for the figure modules)

ETA = 83.9
K = 0.42e4
DT = 2e-3


@dataclasses.dataclass
class FigureData:
    """What one figure's experiment produced: arrays (saved to data/figN.npz), parameters,
    claims (rows made by :meth:`taifric.paper.claims.Claim.judge`) and notes for the report."""
    name: str
    data: dict
    params: dict
    claims: list
    notes: list = dataclasses.field(default_factory=list)


def weight(particles: int, rotation: bool = False, tangential: bool = False) -> float:
    """Relative cost of one replica-step (measured: N=2 ~2x, N=10 ~15x N=1)."""
    w = {1: 1.0, 2: 2.0}.get(particles, 1.5 * particles)
    return w * (1.3 if (rotation or tangential) else 1.0)


def steps(t: float) -> float:
    """Steps of length DT in ``t`` time units (cost estimates)."""
    return t / DT


#: The model is symmetric under a half-turn plus a Galilean boost (docs/MODEL.md: swaps the walls), which maps a
#: locking state V/v = r to 1 − r with the same ⟨F⟩ and ⟨N⟩. So the paper's 2/3 state and our 1/3 state are
#: the same state seen from the other wall (as V = 0 and V = v are for one particle); claims count both:
#: a state's members are those of its mirror class (taifric.states.mirror_class, shared with the atlas).
def members(label: str) -> tuple:
    """The labels of a state and its mirror: "2/3" → ("1/3", "2/3")."""
    return tuple(states.mirror_class(label).split("|"))


LOCK23 = members("2/3")
LOCK37 = members("3/7")
mirror_label = states.mirror_label


def frac_of(labels, targets):
    """Fraction of ``labels`` in ``targets``, its binomial σ (at least 1/n), and the count."""
    labels = list(labels)
    n = max(len(labels), 1)
    k = sum(l in targets for l in labels)
    p = k / n
    return p, math.sqrt(max(p * (1 - p), 1.0 / n) / n), k


def broad_scenes(base, count, seed, speed=0.2):
    """``count`` replicas of ``base`` with broadly random starts (wall phase, positions,
    velocities): :func:`analysis.broad_initial`."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        p, v, s = A.broad_initial(base.particles, base.height, base.length, rng, speed)
        out.append(base.replace(initial=tf.InitialState.make(p, v), upper_offset=s, stream=k))
    return out


def sub(times, series, t0, t1, max_points=4000):
    """The part of a series in [t0, t1], thinned to at most ``max_points``."""
    m = (times >= t0) & (times <= t1)
    idx = np.nonzero(m)[0]
    if len(idx) > max_points:
        idx = idx[:: int(math.ceil(len(idx) / max_points))]
    return times[idx], series[idx]


#: V/v within this of a simple fraction names the state (taifric.states.identify_fraction)
STATE_TOL = states.STATE_TOL


def labels_of(ratios, tol=STATE_TOL):
    return np.array(A.identify_fraction(ratios, tol), dtype=object)


def ok_status(res):
    return np.array([s == "ok" for s in res.status])


def state_summary(labels):
    fr = A.final_state_fractions(labels)
    return ", ".join(f"{k}: {p:.0%}" for k, (p, e, n) in fr.items())


def lifetimes_text(life):
    return ", ".join(f"{k}: mean {d['mean']:.0f} t.u. ({d['runs']} runs, {d['censored']} to the end)"
                     for k, d in life.items())


# ------------------------------------------------------------------ N=2 helpers
def paper_two(h, velocity, **kw):
    return tf.Scene(particles=2, height=h, velocity=velocity, **kw)


def ramp_ensemble(run, c, seed, **kw):
    """Per h: the paper start and broad starts, over the stepped ramp c.ramp."""
    scenes, hh, ic = [], [], []
    for i, h in enumerate(c.h):
        b = paper_two(h, tuple(c.ramp), **kw)
        sc = [b] + broad_scenes(b, c.replicas - 1, seed=seed + i)
        scenes += sc
        hh += [h] * len(sc)
        ic += list(range(len(sc)))
    res = run(scenes, tf.Protocol(stage_duration=c.stage, stage_discard=c.stage - c.window))
    return res, np.array(hh), np.array(ic)


def _fit_state(lab):
    named = [l for l in lab if l not in ("other", "n/a")]
    return max(named, key=lambda l: (named.count(l), -lab.index(l))) if named else None


def F0_table(res, hh, k0, labels):
    """F_0 and N_0 per replica: a line through the (up to) k0 smallest-v stages that are in one
    locking state: the most common named state over the ramp (ties: the one at smaller v). Stages
    in other states (transients, 'other') are left out. Returns [R, 5]: F_0, σ, N_0, σ_N, stages used."""
    v = res.stage_velocity
    out = []
    for r in range(len(hh)):
        lab = list(labels[r])
        best = _fit_state(lab)
        use = np.array([l == best for l in lab])
        if use.sum() < 2:
            out.append((np.nan, np.nan, np.nan, np.nan, int(use.sum())))
            continue
        vv, FF, NN = v[r][use][:k0], res.stage_F_mean[r][use][:k0], res.stage_N_mean[r][use][:k0]
        F0, e, _ = A.extrapolate_zero(vv, FF)
        N0, eN, _ = A.extrapolate_zero(vv, NN)
        out.append((F0, e, N0, eN, len(vv)))
    return np.array(out, float)


def state_of_fit(labels_r):
    return _fit_state(list(labels_r)) or "none"


def window_labels(res, v, window):
    """Per replica: the V/v label of each window of ``window`` t.u. (first particle), and the ratios."""
    out, rats = [], []
    for r in range(res.replicas):
        _, rat = A.window_ratios(res.times, res.series["position"][r, :, 0], v, window)
        rats.append(rat)
        out.append(A.identify_fraction(rat) if len(rat) else [])
    return out, rats


def seeded_runs(run, res, scenes, r, v, window, count, t_end, rec):
    """Start ``count`` replicas (perturbation 1e-3) from replica r's final state and label their
    windows. Returns the window labels of each run."""
    y = res.final_state[r]
    ini = tf.InitialState.make([[y[0], y[1]], [y[6], y[7]]], [[y[2], y[3]], [y[8], y[9]]], wall_position=y[12])
    b = scenes[r].replace(initial=ini, velocity=v)
    sc = tf.replicate(b, count, perturb=1e-3, seed=601)
    rs = run(sc, tf.Protocol(t_end=t_end, average_from=t_end / 2), record=("position",), record_every=rec)
    sl, _ = window_labels(rs, v, window)
    return sl
