"""Fig 6: two particles at h = 1.46, v = 0.02: the (2/3) v locking state, mutual collisions in
it, whether a run started in it stays, the mirror symmetry that makes broad starts not
independent, kicked runs, and model variants (clamped normal force, dt = 1e-3)."""
from __future__ import annotations

import math

import numpy as np

import taifric as tf

from .. import analysis as A
from ..claims import Claim, Q, Rule, registry
from .common import (LOCK23, STATE_TOL, FigureData, broad_scenes, frac_of, lifetimes_text, mirror_label, paper_two,
                     seeded_runs, state_summary, steps, sub, window_labels)

NAME = "fig6"
QUICK = dict(h=1.46, v=0.02, replicas=16, t_end=1800.0, rec=0.05, window=300.0,
             snaps=(1700.0, 1710.0), seed_replicas=6, t_seed=900.0,
             variants=dict(replicas=4, t_end=1200.0), kicks=dict(replicas=8, chunk=25.0, eps=1e-9))
FULL = dict(h=1.46, v=0.02, replicas=64, t_end=10000.0, rec=0.2, window=300.0,
            snaps=(2400.0, 2410.0), seed_replicas=16, t_seed=5000.0,
            variants=dict(replicas=16, t_end=5000.0), kicks=dict(replicas=32, chunk=25.0, eps=1e-9))
SMOKE = dict(replicas=2, t_end=600.0, snaps=(500.0, 510.0), seed_replicas=2, t_seed=300.0,
             variants=dict(replicas=2, t_end=300.0), kicks=dict(replicas=2, chunk=100.0, eps=1e-9))


def estimate(c) -> float:
    s = steps
    return 2 * ((c.replicas + 2) * s(c.t_end) + c.seed_replicas * s(c.t_seed) + 2 * s(min(c.t_end, 1200.0))
                + c.kicks["replicas"] * s(c.t_end) + 2 * c.variants["replicas"] * s(c.variants["t_end"]))


#: a run is (self-)mirror-symmetric, and two runs agree, to this distance
SYMMETRY_TOL = 1e-6
_TOL = f"{SYMMETRY_TOL:.0e}".replace("e-0", "e-")  # as the text writes it: 1e-6
_STATE = Q("state", "state of the last {window:g}-t.u. window of the paper start")
PAPER_START = Claim("paper_start", "6a", "paper start, h=1.46, v=0.02: V ≈ 0.0133 = (2/3) v", "V/v = 2/3",
                    Rule(_STATE.isin(LOCK23), note="a state is V/v within {tol} of a fraction"),
                    reasons={"does not": "the paper's start ends in state {state}"})
#: "the state exists": enough runs end in it, or (partly) some window is in it
EXISTS = Rule(Q("p23", "fraction of runs whose last window is in 2/3 or 1/3") >= 0.25,
              partly=Q("ever", "runs with some window in 2/3 or 1/3") > 0, note="windows of {window:g} t.u.")
EXISTS_23 = Claim("exists", "6/7", "the (2/3) v locking state exists (ensemble of broad starts)", "exists", EXISTS,
                  reasons={"partly": "2/3 appears only transiently or rarely", "does not": "no run locks at 2/3"})
_NC = Q("ncoll", "collision events of the paper start")
COLLISIONS = Claim("collisions", "6b", "mutual collisions (d < 0) recur in the locked state", "d < 0 at collisions",
                   Rule((_NC > 0) & Q("state", "its last window's state").isin(LOCK23), partly=_NC > 0),
                   reasons={"partly": "collisions occur, but not in the 2/3 state", "does not": "no collisions"})
_STAY = Q("p", "fraction of seeded runs in 2/3 or 1/3 in every window")
#: a seeded state "stays" (shared with Fig 7)
STAYS = Rule(_STAY >= 0.9, partly=_STAY > 0)
SEEDED = Claim("seeded", "6/7", "a run started in the 2/3 state stays in it (v={v:g})", "stable (multistable states)",
               STAYS, reasons={"partly": "the 2/3 state decays", "does not": "the 2/3 state decays"})
SEEDED_NONE = Claim("seeded_none", "6/7", "a run started in the 2/3 state stays in it", "stable",
                    Rule(fixed="does not", note="needs a run in the 2/3 state"),
                    reasons={"does not": "the 2/3 state was not found"})
MIRROR = Claim("mirror", "6/7", "(not in the paper) mirror symmetry: starts funnel into a self-symmetric state whose "
               "breaking is decided by rounding", "—",
               Rule(fixed="partly", note="diagnostic: asymmetry |y1 + y2 − h| + dist(x1 + x2 − s − vt, ℤ) < "
                                         f"{_TOL} at some record"),
               reasons={"partly": "not a claim of the paper: explains why broad starts do not sample the states "
                                  "independently (one symmetric saddle, its side chosen by floating-point rounding)"})
KICKED = Claim("kicked", "6/7", "the 2/3 state under noise (paper start, ±{eps:g} kicks every {chunk:g} t.u.)", "exists",
               EXISTS, reasons={"partly": "2/3 only transient under noise", "does not": "no noisy run reaches 2/3"})
VARIANTS = Claim("variants", "6/7", "model variants (clamped normal force, dt = 1e-3) reach the 2/3 state",
                 "(not in paper: robustness)", Rule(Q("n23", "variant runs ending in 2/3 or 1/3") > 0),
                 reasons={"does not": "no variant locks at 2/3 either"})
CLAIMS = registry(globals())


def kick(h, v, **kw):
    """The paper's positions with both particles kicked to v_x = 2v/3."""
    return tf.Scene(particles=2, height=h, velocity=v, initial=tf.InitialState.make(
        [[1.05, h / 2], [2.102, h / 2]], [[2 * v / 3, 0.0], [2 * v / 3, 0.0]]), **kw)


def seeded_claim(run, res, scenes, r, v, window, count, t_end, rec):
    """Start ``count`` replicas (perturbation 1e-3) from replica r's final state (in 2/3) and
    judge whether they stay in 2/3 in every window."""
    sl = seeded_runs(run, res, scenes, r, v, window, count, t_end, rec)
    stay = sum(len(l) > 0 and all(x in LOCK23 for x in l) for l in sl)
    p = stay / len(sl)
    cl = SEEDED.judge(f"{stay}/{len(sl)} runs seeded from a 2/3 state (perturbation 1e-3) stay for {t_end:g} t.u.; "
                      f"windows: {'; '.join(' '.join(l) for l in sl[:4])}", p,
                      math.sqrt(max(p * (1 - p), 1 / len(sl)) / len(sl)), params=dict(v=v), p=p)
    return cl, np.array([" ".join(l) for l in sl], dtype=str)


def kicked(run, scenes, t_total, chunk, eps, rec, seed=0):
    """Runs with tiny random kicks: the ensemble advances ``chunk`` time units at a time and
    every replica's positions and velocities get a uniform ±eps perturbation (its own seeded
    stream) between chunks. Breaks the mirror-symmetric saddles by noise instead of by
    floating-point rounding. Returns (times [T], positions [R, T, 2N])."""
    n = scenes[0].particles
    cur = list(scenes)
    times, pos = [], []
    t0 = 0.0
    k = 0
    while t0 < t_total - 1e-9:
        rr = run(cur, tf.Protocol(t_end=chunk, average_from=0.0), record=("position",), record_every=rec)
        times.append(rr.times + t0)
        pos.append(rr.series["position"])
        nxt = []
        for r, sc_ in enumerate(cur):
            y = rr.final_state[r]
            P = [[y[6 * i], y[6 * i + 1]] for i in range(n)]
            U = [[y[6 * i + 2], y[6 * i + 3]] for i in range(n)]
            nxt.append(sc_.replace(initial=tf.InitialState.make(P, U, wall_position=y[6 * n]), perturb=eps,
                                   seed=seed * 100003 + k, stream=r))
        cur = nxt
        t0 += chunk
        k += 1
    T = np.concatenate(times)
    X = np.concatenate(pos, axis=1)
    return T, X


def run(run, c, context):
    base = paper_two(c.h, c.v)
    scenes = [base, kick(c.h, c.v)] + broad_scenes(base, c.replicas, seed=600)
    # X and contacts only for the snapshots' pictures (the kernel's contact counts)
    res = run(scenes, tf.Protocol(t_end=c.t_end, average_from=c.t_end / 2),
              record=("position", "gap", "X", "contacts"), record_every=c.rec, collisions=True)
    t = res.times
    labs, rats = window_labels(res, c.v, c.window)
    final = [l[-1] if len(l) else "n/a" for l in labs]
    life = A.lifetimes(labs, c.window)
    ncoll = np.array([int(np.sum(e[:, 2] > 0)) if len(e) else 0 for e in res.events])
    data = dict(t=t[:: max(1, len(t) // 6000)], x1=res.series["position"][0, :: max(1, len(t) // 6000), 0],
                x2=res.series["position"][0, :: max(1, len(t) // 6000), 2],
                window_ratio=np.array([r for r in rats]), final=np.array(final, dtype=str), collisions=ncoll,
                V_over_v=res.V[:, 0] / c.v)
    gap0 = res.series["gap"][0, :, 0]
    tc = float(t[np.argmin(gap0)]) if gap0.min() < 0 else c.t_end - 150  # around the deepest collision
    tc = min(max(tc, 150.0), c.t_end - 150)
    tg, dg = sub(t, gap0, tc - 150, tc + 150, 6000)
    data.update(d_t=tg, d=dg)
    for k, ts in enumerate(c.snaps):
        i = int(np.argmin(np.abs(t - ts)))
        data[f"snap{k}"] = res.series["position"][0, i]
        data[f"snap{k}_t"] = np.array(t[i])
        data[f"snap{k}_X"] = np.array(res.series["X"][0, i, 0])
        data[f"snap{k}_contacts"] = res.series["contacts"][0, i]
    data["h"] = np.array(c.h)
    claims = []
    p0 = final[0]
    ratio0 = float(res.V[0, 0] / c.v)
    claims.append(PAPER_START.judge(f"paper start: V/v = {ratio0:.3f} over the second half ({p0} in the last window); "
                                    f"window states {' '.join(labs[0])}", ratio0,
                                    params=dict(window=c.window, tol=STATE_TOL), state=p0))
    p23 = frac_of(final, LOCK23)
    ever = sum(any(x in LOCK23 for x in l) for l in labs)
    claims.append(EXISTS_23.judge(f"final states over {len(final)} starts: {state_summary(final)}; 2/3 or 1/3 seen in "
                                  f"{ever} runs; lifetimes: {lifetimes_text(life)}", p23[0], p23[1],
                                  params=dict(window=c.window), p23=p23[0], ever=ever))
    nc = ncoll[0] / (c.v * c.t_end)
    claims.append(COLLISIONS.judge(f"paper start: {ncoll[0]} collisions ({nc:.2f} per wall period); all runs: median "
                                   f"{np.median(ncoll):.0f}", nc, ncoll=ncoll[0], state=p0))
    # seeded: start in 2/3 if found
    seeds = [r for r, f in enumerate(final) if f in LOCK23]
    notes = []
    if seeds:
        cl, sl = seeded_claim(run, res, scenes, seeds[0], c.v, c.window, c.seed_replicas, c.t_seed, c.rec * 4)
        data["seed_labels"] = sl
        claims.append(cl)
    else:
        claims.append(SEEDED_NONE.judge("no run of the ensemble ended in 2/3, so none could seed the test; a start kicked "
                                        f"to v_x = 2v/3 (replica 1) ended in {final[1]}", 0.0))
    # mirror symmetry (half-turn + Galilean boost, docs/MODEL.md): how close each run comes to a
    # self-mirror-symmetric state, and whether the paper start and its mirror image end in mirrored states
    pos = res.series["position"]
    offs = np.array([sc_.upper_offset for sc_ in scenes])[:, None]
    Xw = c.v * t[None, :]
    frac = pos[:, :, 0] + pos[:, :, 2] - offs - Xw
    asym = np.abs(pos[:, :, 1] + pos[:, :, 3] - c.h) + np.abs(frac - np.round(frac))
    amin = asym.min(axis=1)
    tmin = t[np.argmin(asym, axis=1)]
    data.update(sym_min=amin, sym_t=tmin)
    cshift = base.upper_offset + 3.0  # the half-turn about a point of the upper wall, three wall periods on
    P0 = np.array([[1.05, c.h / 2], [2.102, c.h / 2]])
    U0 = np.array([[-0.05, -0.05], [-0.05, -0.05]])
    mirror = base.replace(initial=tf.InitialState.make(np.stack([cshift - P0[:, 0], c.h - P0[:, 1]], 1),
                                                        np.stack([-U0[:, 0] + c.v, -U0[:, 1]], 1)))
    tm = min(c.t_end, 1200.0)
    rm = run([base, mirror], tf.Protocol(t_end=tm, average_from=tm / 2), record=("position",), record_every=0.05)
    pm = rm.series["position"]
    tt = rm.times
    pred = np.stack([cshift - pm[0, :, 0] + c.v * tt, c.h - pm[0, :, 1], cshift - pm[0, :, 2] + c.v * tt,
                     c.h - pm[0, :, 3]], 1)
    dev = np.minimum(np.abs(pred - pm[1]).max(1), np.abs(pred - pm[1][:, [2, 3, 0, 1]]).max(1))
    dev = np.minimum(dev, np.abs(((pred[:, [0, 2]] - pm[1][:, [0, 2]] + 1) % 2) - 1).max(1)
                     + np.abs(pred[:, [1, 3]] - pm[1][:, [1, 3]]).max(1))
    kdev = int(np.argmax(dev > SYMMETRY_TOL)) if np.any(dev > SYMMETRY_TOL) else -1
    Vo, Vm = rm.V[0, 0] / c.v, rm.V[1, 0] / c.v
    near = int(np.sum(amin < SYMMETRY_TOL))
    claims.append(MIRROR.judge(
        f"{near}/{len(scenes)} runs come within {_TOL} of a self-mirror-symmetric state (median time "
        f"{np.median(tmin[amin < SYMMETRY_TOL]) if near else np.nan:.0f}); the paper start and its exact mirror image "
        f"agree to {_TOL} until t = {tt[kdev] if kdev >= 0 else np.nan:.1f}, then end at V/v = {Vo:.3f} and "
        f"{Vm:.3f} (exact symmetry: {1 - Vo:.3f})", near / len(scenes)))
    # noise: the paper start with tiny random kicks (±eps every chunk): which states does noise select?
    kc = c.kicks
    ks = tf.replicate(base, kc["replicas"])
    kt_, kx = kicked(run, ks, c.t_end, kc["chunk"], kc["eps"], c.rec * 4, seed=6)
    kl = []
    for r in range(len(ks)):
        _, rat = A.window_ratios(kt_, kx[r, :, 0], c.v, c.window)
        kl.append(A.identify_fraction(rat) if len(rat) else [])
    kfin = [l[-1] if len(l) else "n/a" for l in kl]
    klife = A.lifetimes(kl, c.window)
    kever = sum(any(x in LOCK23 for x in l) for l in kl)
    data["kick_labels"] = np.array([" ".join(l) for l in kl], dtype=str)
    p23k = frac_of(kfin, LOCK23)
    claims.append(KICKED.judge(f"final states over {len(kfin)} noisy runs: {state_summary(kfin)}; 2/3 or 1/3 seen in "
                               f"{kever}; lifetimes: {lifetimes_text(klife)}", p23k[0], p23k[1],
                               params=dict(eps=kc["eps"], chunk=kc["chunk"], window=c.window), p23=p23k[0], ever=kever))
    # variants
    vc = c.variants
    var = {}
    sel = scenes[: vc["replicas"]]
    for name, kw, mk in (("clamp", dict(), lambda s: s.replace(clamp=True)),
                         ("dt=1e-3", dict(dt=1e-3), lambda s: s)):
        rv = run([mk(s) for s in sel], tf.Protocol(t_end=vc["t_end"], average_from=vc["t_end"] / 2),
                 record=("position",), record_every=c.rec * 4, **kw)
        lv, _ = window_labels(rv, c.v, c.window)
        var[name] = [l[-1] if len(l) else "n/a" for l in lv]
    data["variants"] = np.array([f"{k}: " + ",".join(v) for k, v in var.items()], dtype=str)
    base_final = final[: vc["replicas"]]
    vs = "; ".join(f"{k}: {state_summary(v)}" for k, v in var.items())
    n23 = float(sum(x in LOCK23 for v in var.values() for x in v))
    claims.append(VARIANTS.judge(f"same {vc['replicas']} starts, {vc['t_end']:g} t.u.: "
                                 f"default {state_summary(base_final)}; {vs}", n23, n23=n23))
    params = dict(h=c.h, v=c.v, t_end=c.t_end, window=c.window, replicas=len(scenes),
                  initial="0: paper start; 1: paper positions kicked to v_x=2v/3; others broad random",
                  variants=vc)
    context["fig6"] = dict(states=set(final) | {x for l in labs for x in l})
    notes.append(
        "Why broad starts do not give independent samples here: at h = 1.46 the discs are in contact with both walls "
        "almost all the time and the contacts are strongly damped (velocity relaxation rate η/m ≈ 116 per time unit), "
        "so every start forgets its initial condition within a few time units and follows the same quasi-static "
        f"branch. {near}/{len(scenes)} runs reach a state that is exactly (to rounding) self-symmetric under the model's "
        "half-turn + boost symmetry, and when that symmetric state loses stability the side it falls to is chosen by "
        "floating-point rounding: the paper start and its exact mirror image fall the same way (not mirrored). Which "
        "state a run reaches is therefore decided by rounding (it changes with dt and the integrator), and a state r "
        "and its mirror 1 − r (2/3 and 1/3, 5/6 and 1/6, 0 and 1) are the same physics. The paper start passes "
        f"through {' → '.join(labs[0])} (windows of {c.window:g} t.u.); mirror images: "
        f"{' → '.join(mirror_label(x) for x in labs[0])}.")
    return FigureData("fig6", data, params, claims, notes)
