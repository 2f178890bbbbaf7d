"""Fig 8: ten particles (L = 10, h = 1.3, v = 0.03): the (3/7) v locking state, clusters of 2–4
particles, collisions propagating in x, and the paper's stepped ramp as a second protocol."""
from __future__ import annotations

import math

import numpy as np

import taifric as tf

from .. import analysis as A
from ..claims import Claim, Q, Rule, fmt, registry
from .common import LOCK37, STATE_TOL, FigureData, broad_scenes, lifetimes_text, state_summary, steps, weight

NAME = "fig8"
QUICK = dict(h=1.3, v=0.03, replicas=4, t_end=700.0, rec=0.5, snap=700.0, ramp_stage=350.0)
FULL = dict(h=1.3, v=0.03, replicas=16, t_end=5000.0, rec=0.5, snap=2500.0, ramp_stage=2500.0)
SMOKE = dict(replicas=1, t_end=240.0, snap=240.0, ramp_stage=240.0)


def estimate(c) -> float:
    return weight(10) * c.replicas * (steps(c.t_end) + steps(3 * c.ramp_stage))


#: successive collisions count as one propagation step when this close in time and x
NEAR_DT, NEAR_DX = 20, 3
LOCKED_37 = Claim("locked_37", "8b", "N=10, L=10, h=1.3, v=0.03: all particles at V ≈ (3/7) v", "V/v = 3/7 ≈ 0.429",
                  Rule(Q("state", "state of the last {window:.0f}-t.u. window (mean V/v over particles)").isin(LOCK37),
                       partly=Q("ever", "runs with some window in 3/7 or 4/7") > 0,
                       note="a state is V/v within {tol} of a fraction; L and starts are ours"),
                  reasons={"partly": "3/7 only in some windows", "does not": "no run locks at 3/7"})
_N = {s: Q(f"n{s}", f"clusters of size {s} seen") for s in (2, 3, 4)}
CLUSTERS = Claim("clusters", "8c", "clusters of 2–4 particles form and vanish", "clusters of 2, 3, 4",
                 Rule((_N[2] > 0) & ((_N[3] > 0) | (_N[4] > 0)), partly=Q("total", "clusters seen") > 0),
                 reasons={"partly": "no multi-particle clusters", "does not": "no multi-particle clusters"})
PROPAGATION = Claim("propagation", "8c", "collisions propagate in x", "propagation",
                    Rule(abs(Q("fpos", "fraction of +x steps between successive collisions") - 0.5)
                         > 3 * Q("err", "σ"), note=f"successive: Δt < {NEAR_DT}, |Δx| < {NEAR_DX}"),
                    reasons={"does not": "no preferred direction"})
RAMP_37 = Claim("ramp_37", "8b", "3/7 locking under the alternative protocol: stepped ramp 0.01, 0.02, 0.03",
                "V/v = 3/7", Rule(Q("n37", "runs at 3/7 or 4/7 over the last 7/v of the v={v:g} stage") > 0),
                reasons={"does not": "no run at 3/7 (or its mirror 4/7) either"})
CLAIMS = registry(globals())


def run(run, c, context):
    base = tf.Scene(particles=10, height=c.h, velocity=c.v)
    scenes = [base] + broad_scenes(base, c.replicas - 1, seed=800)
    # X and contacts only for the snapshot's picture (the kernel's contact counts)
    res = run(scenes, tf.Protocol(t_end=c.t_end, average_from=c.t_end / 2),
              record=("position", "gap", "X", "contacts"), record_every=c.rec, collisions=True)
    t = res.times
    n = 10
    W = 7 / c.v
    labs, mean_rat = [], []
    for r in range(len(scenes)):
        xs = res.series["position"][r, :, 0::2]
        _, rat = A.window_ratios(t, xs, c.v, W)
        mr = rat.mean(axis=1) if len(rat) else np.zeros(0)
        mean_rat.append(mr)
        labs.append(A.identify_fraction(mr, tol=STATE_TOL) if len(mr) else [])
    final = [l[-1] if len(l) else "n/a" for l in labs]
    V = res.stage_V[:, -1, :] / c.v
    life = A.lifetimes(labs, W)
    # clusters and propagation (paper start)
    g = res.series["gap"][0]
    sizes = {2: 0, 3: 0, 4: 0, 5: 0}
    for row in g:
        for s in A.clusters(row, n):
            sizes[min(s, 5)] += 1
    ev = res.events[0]
    on = ev[ev[:, 2] > 0] if len(ev) else np.zeros((0, 3))
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    L = 10.0
    pos = res.series["position"][0]
    ex = []
    for tt, p, _ in on:
        i, j = pairs[int(p)]
        k = min(int(np.searchsorted(t, tt)), len(t) - 1)
        xi, xj = pos[k, 2 * i], pos[k, 2 * j]
        d = (xj - xi + L / 2) % L - L / 2
        ex.append((tt, (xi + d / 2 - 1) % L + 1, (xi - 1) % L + 1, (xj - 1) % L + 1))
    ex = np.array(ex).reshape(-1, 4)
    if len(ex) > 2:
        dt_ = np.diff(ex[:, 0])
        dx = (np.diff(ex[:, 1]) + L / 2) % L - L / 2
        near = (dt_ < NEAR_DT) & (np.abs(dx) > 1e-6) & (np.abs(dx) < NEAR_DX)
        fpos = float(np.mean(dx[near] > 0)) if near.any() else np.nan
        nn = int(near.sum())
    else:
        fpos, nn = np.nan, 0
    k = int(np.argmin(np.abs(t - c.snap)))
    data = dict(t=t, x=res.series["position"][0, :, 0::2], snap=res.series["position"][0, k], snap_t=np.array(t[k]),
                snap_X=np.array(res.series["X"][0, k, 0]), snap_contacts=res.series["contacts"][0, k], h=np.array(c.h),
                events=ex[:20000], V=V, final=np.array(final, dtype=str),
                window_ratio=np.array(mean_rat), cluster_counts=np.array([sizes[s] for s in (2, 3, 4, 5)]))
    claims = []
    f0 = final[0]
    allsame = float(np.std(V[0]))
    ever = sum(any(x in LOCK37 for x in l) for l in labs)
    claims.append(LOCKED_37.judge(
        f"default start (x_i = 1.05+i, our choice): window V/v "
        f"{' '.join(f'{x:.2f}' for x in mean_rat[0])}, last window {f0}; spread over particles "
        f"(second half) {allsame:.3f}; {len(final)} starts end in {state_summary(final)}; 3/7 "
        f"or 4/7 seen in {ever}; lifetimes: {lifetimes_text(life)}",
        float(mean_rat[0][-1]) if len(mean_rat[0]) else np.nan, allsame,
        params=dict(window=W, tol=STATE_TOL), state=f0, ever=ever))
    tot = sum(sizes.values())
    c234 = sizes[2] + sizes[3] + sizes[4]
    claims.append(CLUSTERS.judge(f"cluster sightings (every {c.rec} t.u.): size 2: {sizes[2]}, 3: {sizes[3]}, 4: {sizes[4]}, "
                                 f"≥5: {sizes[5]}; {len(on)} collisions", float(c234),
                                 n2=sizes[2], n3=sizes[3], n4=sizes[4], total=tot))
    err = math.sqrt(0.25 / nn) if nn else np.nan
    claims.append(PROPAGATION.judge(f"of {nn} successive nearby collisions, {fmt(fpos, err)} step in +x", fpos, err,
                                    fpos=fpos, err=err))
    # alternative protocol: the paper's stepped ramp 0.01, 0.02, 0.03 (v = 0.03 reached after two stages)
    ramp = tuple(round(0.01 * (k + 1), 4) for k in range(int(round(c.v / 0.01))))
    alt = [s_.replace(velocity=ramp) for s_ in scenes]
    ra = run(alt, tf.Protocol(stage_duration=c.ramp_stage, stage_discard=c.ramp_stage - 7 / c.v))
    ar = ra.stage_V[:, -1, :].mean(axis=1) / c.v
    al = A.identify_fraction(ar)
    data["ramp_ratio"] = ra.stage_V.mean(axis=2) / ra.stage_velocity
    claims.append(RAMP_37.judge(f"same {len(alt)} starts, stages of {c.ramp_stage:g} t.u.: V/v at v={c.v:g} "
                                + ", ".join(f"{x:.3f} ({l})" for x, l in zip(ar, al)), float(np.mean(ar)),
                                float(np.std(ar)), params=dict(v=c.v), n37=sum(x in LOCK37 for x in al)))
    params = dict(h=c.h, v=c.v, L=10, t_end=c.t_end, window=W, replicas=len(scenes), ramp_stage=c.ramp_stage,
                  initial="0: docs/MODEL.md default x_i=1.05+i, y=h/2, v=(-0.05,-0.05) (our choice, paper silent); "
                          "others broad random")
    return FigureData("fig8", data, params, claims)
