"""Fig 7: two particles at h = 1.46 on a stepped ramp: V = (2/3) v over the ramp, the other
states, F against the wall displacement vt at two v, ⟨F⟩ = 11.7 in the 2/3 state, and whether
the 2/3 state lasts at constant v."""
from __future__ import annotations

import math

import numpy as np

import taifric as tf

from .. import analysis as A
from ..claims import Claim, Q, Rule, fmt, registry
from .common import (LOCK23, FigureData, broad_scenes, lifetimes_text, mirror_label, paper_two, state_summary,
                     steps, window_labels)
from .fig06 import SEEDED, STAYS, seeded_claim  # noqa: F401  (SEEDED: judged here too, so registered)

NAME = "fig7"
QUICK = dict(h=1.46, replicas=8, ramp=[0.01, 0.02, 0.03, 0.04], stage=1200.0, window=600.0, rec=0.05, span=2.0,
             t_hold=3000.0)
FULL = dict(h=1.46, replicas=32, ramp=[0.01 * (n + 1) for n in range(10)], stage=2500.0, window=1200.0, rec=0.1,
            span=6.0, t_hold=10000.0)
SMOKE = dict(replicas=2, stage=400.0, window=200.0, span=1.0, ramp=[0.01, 0.02, 0.03], t_hold=600.0)


def estimate(c) -> float:
    s = steps
    return 2 * (c.replicas + 1) * (s(c.stage * len(c.ramp)) + s(c.t_hold)) + 2 * 6 * s(c.t_hold / 2)


#: the paper's ⟨F⟩ at v = 0.03 in the 2/3 state
PAPER_F = 11.7
#: the states the paper names at h = 1.46 besides 2/3
OTHER_STATES = ("0", "1", "1/2", "5/6")
RAMP_23 = Claim("ramp_23", "7a", "V = (2/3) v over the ramp (paper start)", "V/v = 2/3 for all v",
                Rule(Q("all0", "the paper start is in 2/3 or 1/3 at every stage").true(),
                     partly=Q("any", "some run is in 2/3 or 1/3 at some stage").true()),
                reasons={"partly": "the paper's start is not locked at 2/3 (or its mirror 1/3)",
                         "does not": "the paper's start is not locked at 2/3 (or its mirror 1/3)"})
_FOUND = Q("found", "fraction of the states " + ", ".join(OTHER_STATES) + " (or mirrors) seen in figs 6-7")
OTHERS = Claim("others", "7a", "other states V = 0, v, v/2, 5v/6 exist at h=1.46", "0, 1, 1/2, 5/6",
               Rule(_FOUND.eq(1), partly=_FOUND > 0), reasons={"partly": "missing {missing}", "does not": "missing {missing}"})
_MM = Q("mismatch", "relative RMS mismatch of F(vt)")
SCALING = Claim("scaling", "7b", "F(t) at v=0.03 coincides with F at v=0.01 against wall displacement vt",
                "curves coincide",
                Rule((_MM < 0.2) & Q("in23", "the paper start in 2/3 at v=0.01").true(), partly=_MM < 0.2,
                     note="sampled every {rec} t.u., best shift in X"),
                reasons={"partly": "scaling holds but not in the 2/3 state",
                         "does not": "F(vt) differs between v=0.01 and 0.03"})
FORCE_117 = Claim("force_117", "7b", "⟨F⟩ = 11.7 at v = 0.03 (2/3 state)", "11.7",
                  Rule((abs(Q("F", "⟨F⟩ of the paper start") - PAPER_F) <= 0.1 * PAPER_F)
                       & Q("in23", "it is in 2/3 or 1/3").true(),
                       partly=abs(Q("F23", "mean ⟨F⟩ of the runs in 2/3 or 1/3") - PAPER_F) <= 0.1 * PAPER_F),
                  reasons={"partly": "different state or force", "does not": "different state or force"})
_F23 = Q("F23", "mean ⟨F⟩ of the runs in 2/3 at the smallest v")
KINETIC_23 = Claim("kinetic_23", "7b", "kinetic friction in the 2/3 state: ⟨F⟩ stays finite at small v (v={v:g})",
                   "F_0 > 0 (⟨F⟩ = 11.7 at v=0.03)", Rule(_F23 > 0.5 * PAPER_F, partly=_F23 > 1),
                   reasons={"partly": "⟨F⟩ in the 2/3 state much smaller than the paper's",
                            "does not": "⟨F⟩ in the 2/3 state much smaller than the paper's"})
LASTING = Claim("lasting", "6/7", "the 2/3 state is a lasting locked state (constant v = {v:g}, {t_hold:g} t.u.)",
                "locked (lasting)",
                Rule((Q("censored", "2/3 residences lasting to the end") > 0)
                     & (Q("longest", "the longest 2/3 residence") >= 0.5 * Q("t_hold", "the run length")),
                     partly=Q("ever", "runs that visit 2/3 or 1/3") > 0, note="windows of 3/v = {window:g} t.u."),
                reasons={"partly": "2/3 is a transient: it decays", "does not": "2/3 not reached"})
INSIDE = Claim("inside", "6/7", "replicas started inside the 2/3 (or 1/3) state stay in it (v={v:g})",
               "stable (multistable states)", STAYS,
               reasons={"partly": "the state decays from inside it: a transient",
                        "does not": "the state decays from inside it: a transient"})
CLAIMS = registry(globals())


def run(run, c, context):
    base = paper_two(c.h, tuple(c.ramp))
    scenes = [base] + broad_scenes(base, c.replicas, seed=700)
    res = run(scenes, tf.Protocol(stage_duration=c.stage, stage_discard=c.stage - c.window), record=("F",),
              record_every=c.rec)
    v = res.stage_velocity[0]
    ratio = res.stage_V[:, :, 0] / v[None, :]
    labels = np.array([A.identify_fraction(r) for r in ratio], dtype=object)
    t = res.times
    claims = []
    is23 = np.isin(labels.astype(str), LOCK23)
    frac23 = np.mean(is23, axis=0)
    claims.append(RAMP_23.judge(f"paper start by stage: {' '.join(labels[0])}; fraction of {len(scenes)} starts at 2/3 "
                                f"per stage (or mirror 1/3): {', '.join(f'{x:.0%}' for x in frac23)}",
                                float(np.mean(labels[0] == '2/3')), all0=bool(np.all(is23[0])), any=bool(np.any(is23))))
    seen = set(labels.ravel()) | context.get("fig6", {}).get("states", set())
    want = list(OTHER_STATES)
    found = [w for w in want if w in seen or mirror_label(w) in seen]
    claims.append(OTHERS.judge(f"found {found} of {want} (a state or its mirror 1 − r); all states seen: {sorted(seen)}",
                               len(found) / len(want), found=len(found) / len(want),
                               missing=[w for w in want if w not in found]))
    # 7b
    i1 = int(np.argmin(np.abs(v - 0.01)))
    i3 = int(np.argmin(np.abs(v - 0.03)))
    st = res.stage_times

    def seg(r, i):
        m = (t >= st[i, 1]) & (t <= st[i, 2])
        return v[i] * t[m], res.series["F"][r, m, 0], t[m]

    mism = []
    for r in range(len(scenes)):
        X1, F1, _ = seg(r, i1)
        X3, F3, _ = seg(r, i3)
        X1 = X1 - X1[0]
        X3 = X3 - X3[0]
        # X = v t up to an additive constant: shifts cover one stage window
        mm, sh = A.scaling_mismatch(X1, F1, X3, F3, c.span)
        mism.append((mm, sh))
    mism = np.array(mism)
    X1, F1, T1 = seg(0, i1)
    X3, F3, T3 = seg(0, i3)
    m0, s0 = mism[0]
    Xa = X3 - X3[0]
    sel = Xa >= Xa[-1] - c.span
    X1r = X1 - X1[0]
    data = dict(v=v, ratio=ratio, labels=labels.astype(str), F=res.stage_F_mean, mismatch=mism,
                b_X3=Xa[sel][:: max(1, sel.sum() // 4000)], b_F3=F3[sel][:: max(1, sel.sum() // 4000)])
    sel1 = (X1r >= Xa[sel][0] + s0) & (X1r <= Xa[-1] + s0) if np.isfinite(s0) else np.zeros(len(X1r), bool)
    data.update(b_X1=X1r[sel1][:: max(1, sel1.sum() // 4000)] - (s0 if np.isfinite(s0) else 0),
                b_F1=F1[sel1][:: max(1, sel1.sum() // 4000)])
    same = labels[:, i1] == labels[:, i3]
    claims.append(SCALING.judge(f"paper start: relative RMS mismatch {fmt(m0)} over {c.span:g} wall "
                                f"periods (states {labels[0, i1]}, {labels[0, i3]}); runs in the same state at both v: "
                                f"median {fmt(np.nanmedian(mism[same, 0]) if same.any() else np.nan)}", m0,
                                params=dict(rec=c.rec), mismatch=m0, in23=bool(is23[0, i1])))
    F3m = res.stage_F_mean[:, i3]
    in23 = is23[:, i3]
    claims.append(FORCE_117.judge(f"paper start {F3m[0]:.3g} ({labels[0, i3]}); all starts {fmt(np.nanmean(F3m), np.nanstd(F3m))}"
                                  f"; in 2/3: {fmt(np.mean(F3m[in23]), np.std(F3m[in23])) if in23.any() else 'none'}",
                                  F3m[0], np.nanstd(F3m), F=F3m[0], in23=bool(is23[0, i3]),
                                  F23=float(np.mean(F3m[in23])) if in23.any() else np.nan))
    # force in the 2/3 state at the smallest v of the ramp
    i0 = int(np.argmin(v))
    in0 = is23[:, i0]
    if in0.any():
        F23 = res.stage_F_mean[in0, i0]
        others = res.stage_F_mean[~in0, i0]
        claims.append(KINETIC_23.judge(
            f"{in0.sum()} starts at 2/3 or 1/3 in the v={v[i0]:g} stage: ⟨F⟩ = {fmt(F23.mean(), F23.std())}; "
            f"other states there: {fmt(others.mean() if len(others) else np.nan, others.std() if len(others) > 1 else None)}",
            float(F23.mean()), float(F23.std()), params=dict(v=v[i0]), F23=float(F23.mean())))
    # lifetime of the states at constant v = min(ramp), same starts, longer
    vh = float(v[i0])
    hold = [s.replace(velocity=vh) for s in scenes]
    rh = run(hold, tf.Protocol(t_end=c.t_hold, average_from=c.t_hold / 2), record=("position", "velocity"),
             record_every=1.0)
    W = 3.0 / vh
    hl, _ = window_labels(rh, vh, W)
    life = A.lifetimes(hl, W)
    fin = [l[-1] if len(l) else "n/a" for l in hl]
    ever = sum(any(x in LOCK23 for x in l) for l in hl)
    l23 = life.get("2/3") or life.get("1/3")
    data["hold_labels"] = np.array([" ".join(l) for l in hl], dtype=str)
    claims.append(LASTING.judge(f"{ever}/{len(hl)} starts visit 2/3 or 1/3; final: {state_summary(fin)}; "
                                f"lifetimes: {lifetimes_text(life)}", float(l23["mean"]) if l23 else 0.0,
                                params=dict(v=vh, t_hold=c.t_hold, window=W),
                                censored=l23["censored"] if l23 else 0, longest=l23["max"] if l23 else np.nan,
                                t_hold=c.t_hold, ever=ever))
    seeds = [r for r, f in enumerate(fin) if f in LOCK23]
    if seeds:
        cl, sl = seeded_claim(run, rh, hold, seeds[0], vh, W, 4, c.t_hold / 2, 1.0)
        data["hold_seed_labels"] = sl
        claims.append(cl)
    else:
        # start replicas in the middle of a window where a run was in 2/3 (or 1/3): the recorded
        # positions and velocities are the whole state (no tangential history here)
        hit = [(r, k) for r, l in enumerate(hl) for k, x in enumerate(l) if x in LOCK23]
        if hit:
            r, k = hit[0]
            tt = rh.times
            i = int(np.argmin(np.abs(tt - (k + 0.5) * W)))
            p_ = rh.series["position"][r, i]
            u_ = rh.series["velocity"][r, i]
            X0 = hold[r].initial.wall_position if hold[r].initial is not None else 0.0
            ini = tf.InitialState.make([[p_[0], p_[1]], [p_[2], p_[3]]], [[u_[0], u_[1]], [u_[2], u_[3]]],
                                       wall_position=X0 + vh * tt[i])
            b0 = hold[r].replace(initial=ini)
            sc = tf.replicate(b0, 6, perturb=1e-4, seed=701)
            rs = run(sc, tf.Protocol(t_end=c.t_hold / 2, average_from=c.t_hold / 4), record=("position",),
                     record_every=1.0)
            sl, _ = window_labels(rs, vh, W)
            stay = sum(len(l) > 0 and all(x in LOCK23 for x in l) for l in sl)
            first = sum(len(l) > 0 and l[0] in LOCK23 for l in sl)
            p = stay / len(sl)
            data["hold_seed_labels"] = np.array([" ".join(l) for l in sl], dtype=str)
            claims.append(INSIDE.judge(
                f"6 runs started at t={tt[i]:g} of run {r} (in {hl[r][k]}), perturbation 1e-4: {first}/6 "
                f"still there in the first window, {stay}/6 in every window of {c.t_hold / 2:g} t.u.; "
                f"windows: {'; '.join(' '.join(l) for l in sl[:3])}", p, math.sqrt(max(p * (1 - p), 1 / 6) / 6),
                params=dict(v=vh), p=p))
    params = dict(h=c.h, ramp=list(c.ramp), stage=c.stage, window=c.window, replicas=len(scenes), rec=c.rec,
                  t_hold=c.t_hold, initial="0: paper start; others broad random")
    return FigureData("fig7", data, params, claims)

