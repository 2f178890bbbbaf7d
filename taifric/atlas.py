"""``taifric atlas``: which locking states live, where, and with what friction (issue 11).

    taifric atlas --quick                      # a few minutes on 2 cores (renders/atlas/quick)
    taifric atlas --full                       # the committed renders/atlas (see ATLAS.md for its wall time)
    taifric atlas --test --out /tmp/atlas      # the CI grid (< 1 min)
    taifric atlas --followup                   # only the full atlas's follow-up blocks (rule 7), merged in
    taifric atlas --quick --workers 2          # every ensemble through a Dask LocalCluster (--scheduler ADDR)

Over a grid of heights h, wall velocities v, white-noise levels σ (taifric.noise; σ = 0 and
decades), model variants (the paper's law; the normal force clamped at 0) and starts (the
paper's, slightly perturbed; physically settled: random positions relaxed at v = 0, at rest),
for N = 2 (L = 2) and the ten-disc chain (L = 10 and another length); the variants are
VARIANTS (the paper's law, the clamped normal force, and the paper's Fig 10 rotation variant
η_t = 0.1 η with rotation):

- one Simulation per (block, variant, v) holds every (h, σ, start) replica; its protocol is
  a chain of equal stages, one per window of ``WINDOW_PERIODS`` / v time units, so each
  window's V_i and ⟨F⟩ are the engine's exact window integrals;
- each window is classified by taifric.states (a state with its mirror 1 − r); occupation,
  residence times (Kaplan–Meier) and mean lifetimes with 95 % intervals per class;
- ⟨F⟩ per class and overall, F_0 = lim_{v→0} ⟨F⟩ from a line through the v points.

The verdict rules (RULES) are fixed here, before any result; ATLAS.md states them with the
answer in its first lines. Nothing is tuned toward the paper.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import time

import numpy as np

from .contact import NORMAL_DAMPING
from .errors import ParameterError

#: a window is this many wall periods long (V/v resolution: 1 / (periods × ...) )
WINDOW_PERIODS = 3.0
#: verdict thresholds (fixed before the results; see RULES)
LONG_LIFE = 1.0e4           # t.u.: a state "lives ≫ 10^4" when its 95 % lower bound τ_lo ≥ this
SMALL_NOISE = 1.0e-4        # "small noise": 0 < σ ≤ this (velocity spread σ/√(2η/m) ≤ 7e-6 ≪ v/6)
F0_SIGMAS = 3.0             # F_0 > 0 when F_0 − 3 err > 0.1 ⟨F⟩(smallest v) ...
F0_FRACTION = 0.1
TRANSIENT_FRACTION = 0.2    # the first 20 % of the windows are left out of ⟨F⟩ and occupations
PAPER_PERTURB = 1e-3        # the paper's start, each replica perturbed by ±1e-3 (seeded)
SETTLE_TIME = 20.0          # relaxation of the settled starts at v = 0 (η/m ≈ 116 /t.u.)
RARE_FRACTION = 0.01        # rule 7b: a lone, ended residence holding < 1 % of its point's record is "rare"

#: model variants: Scene settings of each (docs/MODEL.md). "rotation" is the paper's Fig 10
#: variant: tangential viscosity η_t = 0.1 η (K_t = 0) with rotation (MODEL.md, Tangential force)
VARIANTS = {
    "paper": dict(),
    "clamp": dict(clamp=True),
    "rotation": dict(eta_t=0.1 * NORMAL_DAMPING, rotation=True),
}

RULES = [
    f"A window of {WINDOW_PERIODS:g}/v t.u. has a locking state r when every disc's V/v is within 0.02 of the "
    "same simple fraction; r and its mirror 1 − r are one class (\"1/3|2/3\"); \"0|1\" (a disc held by one wall) "
    "is the trapped class, every other named class a collision-sustained state.",
    f"A class lives ≫ 10^4 t.u. at a point (variant, h, v, σ) when the 95 % lower bound of its mean lifetime "
    f"(exponential: exposure / exits, exact Poisson interval, all replicas of the point) is ≥ {LONG_LIFE:g} t.u.; "
    f"it is short-lived when the upper bound is < {LONG_LIFE:g} t.u.; undecided otherwise.",
    f"Small noise: 0 < σ ≤ {SMALL_NOISE:g} (the thermal velocity spread σ/√(2η/m) is ≤ 7e-6, far below the "
    "spacing v/6 of the fractions at the smallest v).",
    f"F_0 of a class (or of all windows) at (variant, h, σ): intercept of a line through ⟨F⟩ against v "
    f"(≥ 2 velocities, windows in the class after the first {TRANSIENT_FRACTION:.0%} of each run), with its error "
    f"(residuals, or the windows' standard errors with two points); F_0 > 0 when F_0 − {F0_SIGMAS:g} err > "
    f"{F0_FRACTION:g} ⟨F⟩(smallest v).",
    "The answer is YES when some collision-sustained class lives ≫ 10^4 t.u. at small noise at a point whose "
    "(variant, h, σ) has F_0 > 0 for that class; NO when every collision class seen at small noise is short-lived "
    "or has no F_0 > 0; UNDECIDED otherwise (the runs are too short).",
    "h_c2 (per variant and σ): midpoint between the largest h whose all-window F_0 > 0 and the next h of the grid, "
    "± half that spacing; n/a when no h has F_0 > 0.",
]

#: rule 7, declared (and committed) before the follow-up runs it judges; rules 1-6 stay as they were
FOLLOWUP_RULES = [
    "Follow-up (the blocks marked follow-up in grid(), run at the points where rules 1-6 left a class undecided; "
    "rule 2 with one exit after d t.u. gives an upper bound of 39.5 d, above 10^4 t.u. for every d > 253 t.u., "
    "so a class seen once can never be closed by run length alone): "
    "(a) a point is (family, variant, h, v, σ) and rule 2 uses the residences of all its replicas in every block "
    "of its family (map, long and follow-up runs); a replica whose window record repeats another's bitwise over "
    "their common length (the same start and noise stream in two blocks: N2 and N2-long2 share one, h = 1.40, paper "
    "start, seed 0, at each variant and v) counts once, with the longer record [amended after the first extension "
    "run: 'bitwise' read as 'the first two windows agree to 1e-6 relative', since a map replica continued by "
    "today's engine agrees with the map's record to 1e-14 to 4e-8, not bitwise, while independent replicas differ by "
    ">= 8e-4; this only merges a trajectory with itself]; F_0 (rule 4) and h_c2 (rule 6) come from the pooled points.",
    "(b) A collision class seen in exactly one residence at a pooled point, a residence that ended (an exit, not "
    f"censored) and holds < {RARE_FRACTION:.0%} of the point's pooled record (replicas × run length), is *rare*: "
    "entered once in a record over 100 times its stay, and left, it is not a state the system settles into; "
    "rare classes are listed, and count as neither long-lived nor undecided.",
    "(c) The follow-up answer is rule 5 on the pooled points with rare classes left out; the map answer "
    "(rules 1-6 on the points of each block, follow-up blocks left out) is reported beside it.",
]


#: how the follow-up went (ATLAS.md): each block was committed before it ran
FOLLOWUP_HISTORY = (
    "Follow-up runs, in order, each block committed before it ran: (1) N2-follow-* and N10-follow at exactly the "
    "(variant, h, v) where rules 1-6 left a class undecided on the map (N2-rot's included); (2) N2-ext and "
    "N10-L10-ext: the map replicas whose lone residence was still running at the map's end (censored) and that no "
    "new replica revisited, run on 5x longer; (3) N2-follow2-*: the three points where a lone ended residence of "
    "900-1200 t.u. still straddled 10^4 t.u. after (1)-(2), 4 more replicas each. The rounds are sequential "
    "(each chosen after the previous one's results); none changes rules 1-6 or rule 7's thresholds.")


@dataclasses.dataclass(frozen=True)
class Block:
    """One family of runs: N discs in a box of length L over a grid of (h, v, σ)."""

    name: str
    particles: int
    box_length: float
    heights: tuple
    velocities: tuple
    sigmas: tuple
    variants: tuple = ("paper", "clamp")
    starts: tuple = ("paper", "settled")
    seeds: int = 1                   # replicas per (h, σ, start)
    t_end: float = 4000.0
    family: str = ""                 # blocks of one family (same N, L) share their F_0 (default: name)
    stream_offset: int = 0           # noise / perturbation streams start here (distinct per block of a family)
    followup: bool = False           # a follow-up block (rule 7): run by --followup, left out of the map answer
    run_heights: tuple = ()          # simulate only these of ``heights`` (streams and settled draws still count all)

    def __post_init__(self):
        if not self.family:
            object.__setattr__(self, "family", self.name)

    def windows(self, v):
        w = WINDOW_PERIODS / v
        return w, max(4, int(round(self.t_end / w)))


def grid(mode: str):
    """The blocks of a mode: "test" (CI), "quick" (minutes), "full" (the committed atlas).
    Blocks with ``followup`` are rule 7's follow-up runs (``--followup`` runs only those)."""
    if mode == "test":
        return [Block("N2", 2, 2.0, (1.46,), (0.02, 0.04), (0.0, 1e-4), ("paper", "rotation"), ("paper", "settled"),
                      1, 450.0),
                Block("N10-L10", 10, 10.0, (1.30,), (0.03,), (0.0, 1e-4), ("paper",), ("paper",), 1, 100.0),
                Block("N2-follow", 2, 2.0, (1.46,), (0.02, 0.04), (1e-4,), ("paper",), ("paper",), 1, 600.0,
                      family="N2", stream_offset=1000, followup=True)]
    if mode == "quick":
        return [Block("N2", 2, 2.0, (1.46, 1.51, 1.56), (0.01, 0.03), (0.0, 1e-6, 1e-3), ("paper", "clamp", "rotation"),
                      ("paper", "settled"), 1, 1200.0),
                Block("N10-L10", 10, 10.0, (1.30,), (0.01, 0.03), (0.0, 1e-4), ("paper",), ("paper",), 1, 400.0),
                Block("N2-follow", 2, 2.0, (1.46, 1.51), (0.01,), (1e-6,), ("paper", "clamp"), ("paper", "settled"), 1,
                      1.0e4, family="N2", stream_offset=1000, followup=True)]
    if mode == "full":
        # the map (breadth, 2000 t.u.), then long runs where the lifetime question is decided:
        # small σ, h ≤ 1.51, 4 replicas × 10^4 t.u. per point (a 95 % lower bound up to 1.08e4 t.u.);
        # N2-long2 was added after the first full run, where the map's 1/3|2/3 lifetimes were undecided
        # (the rules unchanged; runs.json records which session ran which block)
        return [Block("N2", 2, 2.0, (1.40, 1.43, 1.46, 1.49, 1.51, 1.53, 1.56), (0.005, 0.01, 0.03),
                      (0.0, 1e-7, 1e-5, 1e-2), ("paper", "clamp"), ("paper", "settled"), 1, 2000.0),
                Block("N2-long", 2, 2.0, (1.46, 1.51), (0.01,), (1e-7, 1e-5), ("paper", "clamp"),
                      ("paper", "settled"), 2, 10000.0, family="N2"),
                Block("N2-long2", 2, 2.0, (1.40, 1.43, 1.49), (0.005, 0.01), (1e-5,), ("paper", "clamp"),
                      ("paper", "settled"), 2, 10000.0, family="N2"),
                Block("N10-L10", 10, 10.0, (1.25, 1.30, 1.35), (0.01, 0.03), (0.0, 1e-5), ("paper",),
                      ("paper", "settled"), 1, 1500.0),
                Block("N10-L12", 10, 12.0, (1.25, 1.30, 1.35), (0.01, 0.03), (0.0, 1e-5), ("paper",),
                      ("paper",), 1, 1500.0),
                # the rotation variant (Fig 10: η_t = 0.1 η, rotation), the map of N2 (σ 0, small, thermal)
                Block("N2-rot", 2, 2.0, (1.40, 1.43, 1.46, 1.49, 1.51, 1.53, 1.56), (0.005, 0.01, 0.03),
                      (0.0, 1e-5, 1e-2), ("rotation",), ("paper", "settled"), 1, 2000.0, family="N2",
                      stream_offset=500),
                # follow-up (rule 7), fixed before its runs: exactly the (variant, h, v) where rules 1-6 left a
                # collision class undecided at small σ (the map's ATLAS.md; N2-rot's after its map ran), each with
                # 4 new independent replicas (2 starts × 2 seeds) × 1.5e4 t.u. (with the map: >= 6.4e4 t.u. of record
                # per point, so a lone 600-t.u. window is < 1 % of it, rule 7b); both small σ of the map
                *[Block(f"N2-follow-{var[0]}{int(v * 1000)}", 2, 2.0, hs, (v,), (1e-7, 1e-5), (var,),
                        ("paper", "settled"), 2, 1.5e4, family="N2", stream_offset=1000 + 100 * k, followup=True)
                  for k, (var, v, hs) in enumerate((
                      ("paper", 0.005, (1.40, 1.43, 1.51, 1.53)), ("paper", 0.01, (1.40, 1.46, 1.49, 1.51, 1.53)),
                      ("paper", 0.03, (1.53,)), ("clamp", 0.005, (1.40, 1.43, 1.51, 1.53)),
                      ("clamp", 0.01, (1.40, 1.43, 1.46, 1.49, 1.51))))],
                *[Block(f"N2-follow-r{int(v * 1000)}", 2, 2.0, hs, (v,), (1e-5,), ("rotation",), ("paper", "settled"),
                        2, 1.5e4, family="N2", stream_offset=3000 + 100 * k, followup=True)
                  for k, (v, hs) in enumerate(((0.005, (1.40, 1.43, 1.46, 1.49, 1.53)), (0.01, (1.40, 1.46, 1.49, 1.53))))],
                # added after the follow-up below: at N10-L10 h = 1.35 v = 0.01 the map's only 1/3|2/3 residence
                # (settled start) was still running at the end (censored) and no new replica entered the class, so
                # that replica itself is run on, 5x longer (its first 1500 t.u. bitwise the map's: one replica, rule 7a)
                # a second round, after the first: the three (variant, h, v) where a class still straddled 10^4 t.u.
                # with one ended residence of 900-1200 t.u. (1.4-1.9 % of the record, above rule 7b's 1 %): 4 more
                # new replicas × 1.5e4 t.u. each (disclosed in ATLAS.md: a sequential follow-up)
                *[Block(f"N2-follow2-{var[0]}{int(v * 1000)}", 2, 2.0, hs, (v,), sig, (var,), ("paper", "settled"),
                        2, 1.5e4, family="N2", stream_offset=5000 + 100 * k, followup=True)
                  for k, (var, v, hs, sig) in enumerate((
                      ("clamp", 0.005, (1.51,), (1e-7, 1e-5)), ("rotation", 0.005, (1.40,), (1e-5,)),
                      ("rotation", 0.01, (1.46,), (1e-5,))))],
                # likewise at N2 h = 1.53 (v 0.005: 3/7|4/7, v 0.03: 1/4|3/4, each a lone residence in the map's last
                # window, never entered by a follow-up replica): the map's replicas at 1.53 run on to 1e4 t.u.
                Block("N2-ext", 2, 2.0, (1.40, 1.43, 1.46, 1.49, 1.51, 1.53, 1.56), (0.005, 0.03), (1e-7, 1e-5),
                      ("paper", "clamp"), ("paper", "settled"), 1, 1.0e4, family="N2", followup=True,
                      run_heights=(1.53,)),
                Block("N10-L10-ext", 10, 10.0, (1.25, 1.30, 1.35), (0.01,), (1e-5,), ("paper",), ("paper", "settled"),
                      1, 7500.0, family="N10-L10", followup=True, run_heights=(1.35,)),
                # the ten-disc chain: 45x the cost of N = 2 per t.u.; 2 new replicas × 2500 t.u. per h
                Block("N10-follow", 10, 10.0, (1.25, 1.30, 1.35), (0.01,), (1e-5,), ("paper",),
                      ("paper", "settled"), 1, 2500.0, family="N10-L10", stream_offset=1000, followup=True)]
    raise ParameterError("mode", f"unknown mode {mode!r}", "test, quick, full")


# ---------------------------------------------------------------------- starts
def settled_starts(block: Block, count: int, seed: int = 0, client=None):
    """Physically settled starts: per h, ``count`` random placements (taifric.paper.analysis.
    broad_initial: least overlap of 400 candidates, random wall phase) relaxed for
    SETTLE_TIME at v = 0 with the paper's law, then put at rest. Returns {h: [(InitialState,
    upper_offset)]}."""
    import taifric as tf
    from .paper.analysis import broad_initial

    # a block with a stream offset (follow-ups) draws its own placements; the others keep their key
    key = [seed, block.particles, int(block.box_length * 1000)] + ([block.stream_offset] if block.stream_offset else [])
    rng = np.random.default_rng(key)
    scenes, keys = [], []
    for h in block.heights:
        for k in range(count):
            p, _, s = broad_initial(block.particles, h, block.box_length, rng, speed=0.0, slack=0.01)
            ini = tf.InitialState.make(p, np.zeros_like(p))
            scenes.append(tf.Scene(particles=block.particles, box_length=block.box_length, height=h, velocity=0.0,
                                   initial=ini, upper_offset=s))
            keys.append(h)
    res = tf.Simulation(scenes, tf.Protocol(t_end=SETTLE_TIME)).run(client=client)
    out = {h: [] for h in block.heights}
    n = block.particles
    for r, h in enumerate(keys):
        y = res.final_state[r, :6 * n].reshape(n, 6)
        if res.status[r] != "ok":
            raise ParameterError("settled start", f"relaxation at h = {h} stopped: {res.status[r]}", "")
        out[h].append((tf.InitialState.make(y[:, :2], np.zeros((n, 2))), scenes[r].upper_offset))
    return out


def block_scenes(block: Block, variant: str, v: float, settled):
    """Scenes of one ensemble (block, variant, v) and their labels (h, σ, start, seed).

    Streams: replica k of the block (the same k at every v and variant) gets stream
    ``block.stream_offset + k``, so the noise of a (h, start, seed) is the same sequence at
    every σ (common random numbers). Variant settings from VARIANTS."""
    import taifric as tf

    scenes, labels = [], []
    k = 0
    for h in block.heights:
        for start in block.starts:
            for seed in range(block.seeds):
                for sigma in (block.sigmas if not block.run_heights or h in block.run_heights else ()):
                    base = dict(particles=block.particles, box_length=block.box_length, height=h, velocity=v,
                                noise=sigma, seed=seed, stream=block.stream_offset + k, **VARIANTS[variant])
                    if start == "paper":
                        scenes.append(tf.Scene(**base, perturb=PAPER_PERTURB))
                    else:
                        ini, s = settled[h][seed]
                        scenes.append(tf.Scene(**base, initial=ini, upper_offset=s))
                    labels.append(dict(h=h, sigma=sigma, start=start, seed=seed))
                k += 1
    return scenes, labels


# ---------------------------------------------------------------------- running
def run_block(block: Block, progress=False, client=None):
    """Every ensemble of a block. Returns a list of runs: dict(variant, v, window, labels, F, T, replicas).

    client: a ``dask.distributed.Client`` (taifric.cluster): every ensemble runs as tasks on
    its workers (``Simulation.run(client=)``, the same bits as one process); None: here."""
    import taifric as tf
    from . import states

    settled = settled_starts(block, block.seeds, client=client) if "settled" in block.starts else None
    runs = []
    for variant in block.variants:
        for v in block.velocities:
            w, n_w = block.windows(v)
            scenes, meta = block_scenes(block, variant, v, settled)
            sim = tf.Simulation(scenes, tf.Protocol(t_end=n_w * w, stage_duration=w, stage_discard=0.0))
            t0 = time.perf_counter()
            res = sim.run(progress=progress, client=client)
            classes = states.window_states(res.stage_V, v)
            runs.append(dict(block=block.name, family=block.family, variant=variant, v=v, window=w, classes=classes,
                             F=res.stage_F_mean, T=res.stage_temperature, replicas=meta,
                             status=list(res.status), seconds=time.perf_counter() - t0,
                             particle_steps=len(scenes) * sim.n_steps * block.particles))
    return runs


# ---------------------------------------------------------------------- analysis
def _point_summary(key: dict, window: float, labels, F_rows, T_rows, statuses):
    """The summary of one point from its replicas (rows may differ in length: pooled blocks).

    labels: [R][W_r] classes; F_rows, T_rows: [R] arrays [W_r] of window ⟨F⟩ and T_kin;
    statuses: [R] engine status. The first TRANSIENT_FRACTION of each row is left out of the
    occupations, ⟨F⟩ and T_kin; residences (lifetimes) use the whole record."""
    from . import states

    skips = [int(math.ceil(TRANSIENT_FRACTION * len(row))) for row in labels]
    flat = np.array([c for row, k in zip(labels, skips) for c in row[k:]], dtype=object)
    Fflat = np.concatenate([np.asarray(F, float)[k:] for F, k in zip(F_rows, skips)])
    Tlate = np.concatenate([np.asarray(T, float)[k:] for T, k in zip(T_rows, skips)])
    occ, Fcls = {}, {}
    for cls in sorted(set(flat) - {states.UNKNOWN}, key=states._order):
        m = flat == cls
        occ[cls] = float(m.mean())
        vals = Fflat[m]
        vals = vals[np.isfinite(vals)]
        Fcls[cls] = (float(vals.mean()), float(vals.std(ddof=1) / math.sqrt(len(vals))) if len(vals) > 1
                     else math.nan, int(len(vals)))
    final = {}
    for row in labels:
        final[row[-1]] = final.get(row[-1], 0) + 1 / len(labels)
    allF = Fflat[np.isfinite(Fflat)]
    return dict(key, window=window, replicas=len(labels), windows=max(len(row) for row in labels),
                record=float(sum(len(row) for row in labels) * window), occupation=occ, final=final, F_class=Fcls,
                F_all=(float(allF.mean()), float(allF.std(ddof=1) / math.sqrt(len(allF))) if len(allF) > 1
                       else math.nan),
                temperature=float(np.nanmean(Tlate)), lifetimes=states.lifetime_table(labels, window),
                labels=labels, stopped=sum(st != "ok" for st in statuses))


def summarise(runs):
    """Per point (block, variant, h, v, σ): occupations, lifetimes, ⟨F⟩ per class, T_kin."""
    points = []
    for run in runs:
        groups = {}
        for r, m in enumerate(run["replicas"]):
            groups.setdefault((m["h"], m["sigma"]), []).append(r)
        for (h, sigma), rows in sorted(groups.items()):
            key = dict(block=run["block"], family=run.get("family", run["block"]), variant=run["variant"], h=h,
                       v=run["v"], sigma=sigma)
            points.append(_point_summary(key, run["window"], [run["classes"][r] for r in rows],
                                         [run["F"][r] for r in rows], [run["T"][r] for r in rows],
                                         [run["status"][r] for r in rows]))
    return points


#: rule 7a: two replicas are one trajectory when their first TWIN_WINDOWS window ⟨F⟩ agree to this
TWIN_RTOL = 1e-6
TWIN_WINDOWS = 2


def _same_start(F_a, F_b) -> bool:
    """Two replicas are one trajectory twice (the same start and noise stream): their first
    TWIN_WINDOWS window ⟨F⟩ agree to TWIN_RTOL, bitwise or up to the rounding of an engine
    change. Measured (renders/atlas runs): the -ext blocks' continuations of map replicas
    agree with the map's first two windows to 1e-14 ... 4e-8; replicas of one start with
    another noise stream differ by >= 8e-4, and one stream at σ = 1e-7 against 1e-5 by >= 4e-3."""
    n = min(len(F_a), len(F_b), TWIN_WINDOWS)
    a, b = np.asarray(F_a[:n], float), np.asarray(F_b[:n], float)
    return bool(n > 0 and np.allclose(a, b, rtol=TWIN_RTOL, atol=0.0, equal_nan=True))


def pooled_points(runs, skip_blocks=()):
    """Rule 7a: per point (family, variant, h, v, σ), the replicas of every block of the family
    (blocks in ``skip_blocks`` left out); a replica that repeats another's record
    (:func:`_same_start`) counts once, the longer kept. The points' "block" is the family;
    "blocks" lists the blocks pooled and "duplicates" how many replicas were dropped."""
    groups = {}
    for run in runs:
        if run["block"] in skip_blocks:
            continue
        fam = run.get("family", run["block"])
        for r, m in enumerate(run["replicas"]):
            g = groups.setdefault((fam, run["variant"], m["h"], run["v"], m["sigma"]),
                                  dict(window=run["window"], rows=[], blocks=set(), duplicates=0))
            if abs(g["window"] - run["window"]) > 1e-12 * run["window"]:
                raise ValueError(f"pooled windows differ at {fam} {run['variant']} v={run['v']}")
            row = (run["classes"][r], run["F"][r], run["T"][r], run["status"][r])
            twin = next((k for k, o in enumerate(g["rows"]) if _same_start(o[1], row[1])), None)
            if twin is None:
                g["rows"].append(row)
            else:
                g["duplicates"] += 1
                if len(row[1]) > len(g["rows"][twin][1]):
                    g["rows"][twin] = row
            g["blocks"].add(run["block"])
    points = []
    for (fam, var, h, v, sigma), g in sorted(groups.items()):
        labels, F, T, st = zip(*g["rows"])
        p = _point_summary(dict(block=fam, family=fam, variant=var, h=h, v=v, sigma=sigma), g["window"],
                           list(labels), list(F), list(T), list(st))
        points.append(dict(p, blocks=sorted(g["blocks"]), duplicates=g["duplicates"]))
    return points


def is_rare(life: dict, record: float) -> bool:
    """Rule 7b: one residence, which ended, holding < RARE_FRACTION of the point's record."""
    return life["residences"] == 1 and life["exits"] == 1 and life["exposure"] < RARE_FRACTION * record


def f0_table(points):
    """F_0 per (block, variant, h, σ, class) and for all windows ("all")."""
    from .paper.analysis import extrapolate_zero

    by = {}
    for p in points:
        key = (p["block"], p["variant"], p["h"], p["sigma"])
        for cls, (F, err, n) in p["F_class"].items():
            if n >= 2:
                by.setdefault(key + (cls,), []).append((p["v"], F, err))
        by.setdefault(key + ("all",), []).append((p["v"], p["F_all"][0], p["F_all"][1]))
    out = {}
    for key, rows in by.items():
        rows.sort()
        if len(rows) < 2:
            continue
        v, F, err = (np.array(c, float) for c in zip(*rows))
        err = np.where(np.isfinite(err), err, np.nanmax(np.append(err[np.isfinite(err)], 0.0)))
        k = min(3, len(v))
        F0, e0, _ = extrapolate_zero(v, F, k=k, sigma=err)
        positive = bool(np.isfinite(F0) and np.isfinite(e0) and F0 - F0_SIGMAS * e0 > F0_FRACTION * abs(F[0]))
        out[key] = dict(F0=F0, err=e0, positive=positive, v=list(v), F=list(F))
    return out


def verdict(points, f0, rare_rule: bool = False):
    """The answer to the locking question under RULES: (answer, [long-lived finds], [undecided],
    [rare]). rare_rule: rule 7b (pooled points, FOLLOWUP_RULES) sets rare classes aside."""
    from . import states

    long_lived, undecided, rare = [], [], []
    families = {}
    for p in points:
        families.setdefault(p.get("family", p["block"]), set()).add(p["block"])
    for p in points:
        if not 0 < p["sigma"] <= SMALL_NOISE:
            continue
        for cls, life in p["lifetimes"].items():
            if not states.is_collision_state(cls):
                continue
            fk = f0.get((p["block"], p["variant"], p["h"], p["sigma"], cls))
            if fk is None:  # a block without its own v points: F_0 of its family's map
                fk = next((d for k, d in f0.items() if k[1:] == (p["variant"], p["h"], p["sigma"], cls)
                           and k[0] in families.get(p.get("family", p["block"]), ())), None)
            row = dict(block=p["block"], variant=p["variant"], h=p["h"], v=p["v"], sigma=p["sigma"], cls=cls,
                       tau=life["tau"], lo=life["lo"], hi=life["hi"], exposure=life["exposure"],
                       exits=life["exits"], residences=life["residences"],
                       F0=fk["F0"] if fk else math.nan, F0_err=fk["err"] if fk else math.nan,
                       F0_positive=bool(fk and fk["positive"]))
            if life["lo"] >= LONG_LIFE:
                long_lived.append(row)
            elif life["hi"] >= LONG_LIFE:
                if rare_rule and is_rare(life, p["record"]):
                    rare.append(row)
                else:
                    undecided.append(row)
    if any(r["F0_positive"] for r in long_lived):
        answer = "YES"
    elif any(r["F0_positive"] or not math.isfinite(r["F0"]) for r in long_lived + undecided):
        answer = "UNDECIDED"
    else:
        answer = "NO"
    return answer, long_lived, undecided, rare


def h_c2(points, f0):
    """Per (block, variant, σ): (h_c2, ±err) from the all-window F_0 (RULES)."""
    out = {}
    with_f0 = {(k[0], k[1], k[3]) for k in f0 if k[4] == "all"}
    keys = sorted({(p["block"], p["variant"], p["sigma"]) for p in points} & with_f0)
    for b, var, sig in keys:
        hs = sorted({p["h"] for p in points if (p["block"], p["variant"], p["sigma"]) == (b, var, sig)})
        pos = [h for h in hs if f0.get((b, var, h, sig, "all"), {}).get("positive")]
        if not pos:
            out[(b, var, sig)] = (math.nan, math.nan, pos)
            continue
        top = max(pos)
        above = [h for h in hs if h > top]
        if not above:
            out[(b, var, sig)] = (top, math.inf, pos)  # friction at every h of the grid: h_c2 ≥ top
        else:
            out[(b, var, sig)] = (0.5 * (top + above[0]), 0.5 * (above[0] - top), pos)
    return out


# ---------------------------------------------------------------------- command line
def add_parser(sub):
    p = sub.add_parser("atlas", help="locking states over (h, v, noise, variant): renders/atlas/ATLAS.md",
                       description=__doc__.split("\n\n")[0])
    g = p.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_const", dest="mode", const="quick", help="a few minutes (default)")
    g.add_argument("--full", action="store_const", dest="mode", const="full", help="the committed atlas")
    g.add_argument("--test", action="store_const", dest="mode", const="test", help="the CI grid (< 1 min)")
    p.add_argument("--followup", action="store_true",
                   help="run only the follow-up blocks of the mode (rule 7; --full when no mode is given), "
                        "merged into OUT/runs.json of an earlier run of the mode")
    p.add_argument("--out", default=None,
                   help="output folder (default renders/atlas for --full, renders/atlas/MODE otherwise)")
    p.add_argument("--threads", type=int, default=None, help="CPU threads (default: all; per worker with --workers)")
    p.add_argument("--progress", action="store_true", help="progress bars")
    p.add_argument("--only", default=None,
                   help="comma-separated blocks of the mode to (re)run, merged into OUT/runs.json")
    p.add_argument("--replot", action="store_true",
                   help="rewrite ATLAS.md and the figures from OUT/runs.json (no simulation)")
    c = p.add_argument_group("cluster (Dask; taifric.cluster)")
    c.add_argument("--workers", type=int, default=None,
                   help="run every ensemble on a LocalCluster of N worker processes (127.0.0.1 only)")
    c.add_argument("--scheduler", default=None,
                   help="run every ensemble on a running cluster: tcp://HOST:PORT, tls://HOST:PORT or a scheduler file")
    c.add_argument("--connect-timeout", type=float, default=None, help="seconds to reach the scheduler (default 30)")
    p.set_defaults(func=run_command, mode=None)
    return p


def _load_runs(path):
    with open(path) as fh:
        saved = json.load(fh)
    for run in saved["runs"]:
        run["F"], run["T"] = (np.array(run[k], float) for k in ("F", "T"))
    return saved


def _save_runs(path, mode, wall, sessions, runs, names):
    order = {n: i for i, n in enumerate(names)}
    runs = sorted(runs, key=lambda r: order.get(r["block"], 99))
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(dict(mode=mode, wall=wall, sessions=sessions,
                       runs=[dict(r, F=np.asarray(r["F"]).tolist(), T=np.asarray(r["T"]).tolist()) for r in runs]),
                  fh, default=lambda x: None if isinstance(x, float) and not math.isfinite(x) else x)
    os.replace(tmp, path)
    return runs


def _check_args(args, names):
    if args.threads is not None and args.threads < 1:
        raise ParameterError("--threads", f"got {args.threads}", "integers >= 1")
    if args.workers is not None and args.workers < 1:
        raise ParameterError("--workers", f"got {args.workers}", "integers >= 1")
    if args.workers is not None and args.scheduler:
        raise ParameterError("--scheduler", "given with --workers", "one of --workers N or --scheduler ADDR")
    if args.connect_timeout is not None and args.workers is None and not args.scheduler:
        raise ParameterError("--connect-timeout", "needs a cluster", "--workers N or --scheduler ADDRESS")
    if args.replot and (args.workers is not None or args.scheduler or args.only or args.followup):
        raise ParameterError("--replot", "runs nothing", "without --workers, --scheduler, --only, --followup")
    if args.followup and args.only is not None:
        raise ParameterError("--followup", "given with --only", "one of --followup or --only BLOCKS")


def run_command(args) -> int:
    from . import runtime
    from .atlas_report import write_report

    if args.mode is None:
        args.mode = "full" if args.followup else "quick"
    blocks = grid(args.mode)
    names = [b.name for b in blocks]
    _check_args(args, names)
    if args.out is None:  # a quick run never overwrites the committed full atlas
        args.out = "renders/atlas" if args.mode == "full" else os.path.join("renders", "atlas", args.mode)
    raw = os.path.join(args.out, "runs.json")
    if args.replot:
        if not os.path.exists(raw):
            raise ParameterError("--replot", f"no {raw}", "an --out folder written by taifric atlas")
        saved = _load_runs(raw)
        if saved["mode"] != args.mode:
            raise ParameterError("--replot", f"{raw} holds mode {saved['mode']!r}", f"--{saved['mode']}")
        runs, wall, sessions = saved["runs"], saved["wall"], saved.get("sessions")
    else:
        if args.followup:
            chosen = [b.name for b in blocks if b.followup]
        else:
            chosen = names if args.only is None else [n.strip() for n in args.only.split(",") if n.strip()]
        bad = [n for n in chosen if n not in names]
        if bad or not chosen:
            raise ParameterError("--only", f"unknown block(s) {bad}", ", ".join(names))
        kept, wall_before, sessions = [], 0.0, []
        if args.only is not None or args.followup:
            flag = "--followup" if args.followup else "--only"
            if not os.path.exists(raw):
                raise ParameterError(flag, f"no {raw} to merge into", f"a --{args.mode} run into {args.out} first")
            saved = _load_runs(raw)
            if saved["mode"] != args.mode:
                raise ParameterError(flag, f"{raw} holds mode {saved['mode']!r}", f"--{saved['mode']}")
            kept = [r for r in saved["runs"] if r["block"] not in chosen]
            wall_before, sessions = saved["wall"], saved.get("sessions", [dict(blocks=names, wall=saved["wall"])])
        os.makedirs(args.out, exist_ok=True)
        runtime.init("cpu", "f64", args.threads)  # here; with a cluster, its workers start the same backend
        with _client(args) as client:
            t0 = time.perf_counter()
            fresh = []
            for block in blocks:
                if block.name not in chosen:
                    continue
                tb = time.perf_counter()
                fresh += run_block(block, progress=args.progress, client=client)
                new_wall = time.perf_counter() - t0
                done = [n for n in chosen if any(r["block"] == n for r in fresh)]
                # saved after every block: an interrupted run keeps what it finished (rerun the rest with --only)
                runs = _save_runs(raw, args.mode, wall_before + new_wall,
                                  sessions + [dict(blocks=done, wall=new_wall)], kept + fresh, names)
                print(f"taifric atlas: {block.name} done in {time.perf_counter() - tb:.0f} s", flush=True)
        wall = wall_before + new_wall
        sessions = sessions + [dict(blocks=chosen, wall=new_wall)]
    points = summarise(runs)
    write_report(args.out, args.mode, blocks, runs, points, wall, sessions)
    print(f"taifric atlas: {args.out}/ATLAS.md ({wall:.0f} s)")
    return 0


def _client(args):
    """The Dask client of --workers / --scheduler (taifric.cluster.connect), or a no-op context giving None."""
    import contextlib
    if args.workers is None and not args.scheduler:
        return contextlib.nullcontext(None)
    from . import cluster
    return cluster.connect(args.workers, args.scheduler, args.threads, args.connect_timeout)
