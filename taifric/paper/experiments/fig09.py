"""Fig 9: one particle with rotation and tangential viscosity η_t = 0.1η: larger ⟨F⟩, F_0 = 0,
V = v/2; the ramp of e = η_t/η at v = 0.05: e_c, e_c2 and their hysteresis."""
from __future__ import annotations

import math

import numpy as np

import taifric as tf

from .. import analysis as A
from ..claims import Claim, Q, Rule, every, fmt, intercept_values, largest, registry, some, zero_rule
from .common import ETA, STATE_TOL, FigureData, broad_scenes, state_summary, steps

NAME = "fig9"
QUICK = dict(h=[1.68, 1.64, 1.60], v=[0.005, 0.01, 0.02, 0.04, 0.08], t_end=600.0, avg_from=200.0,
             k0=3, ramp_v=0.05, de=0.0005, e_max=0.1, hold=60.0, window=40.0, ramp_replicas=1)
FULL = dict(h=[1.68, 1.64, 1.60], v=[0.0025, 0.005, 0.01, 0.02, 0.04, 0.08, 0.16], t_end=2500.0,
            avg_from=500.0, k0=3, ramp_v=0.05, de=0.0005, e_max=0.1, hold=200.0, window=120.0, ramp_replicas=4)
SMOKE = dict(v=[0.01, 0.02, 0.04], e_max=0.01, de=0.005, hold=30.0, window=20.0)


def estimate(c) -> float:
    n_e = int(round(c.e_max / c.de)) + 1
    return 1.3 * (len(c.h) * len(c.v) * 2 * steps(c.t_end) + len(c.h) * 2 * c.ramp_replicas * steps(c.hold * n_e))


#: on the e-ramp a stage is trapped when V/v is within TRAP_TOL of 0 or 1, else flowing
TRAP_TOL = 0.05
#: a flowing stage is at v/2 when |V/v − 1/2| < HALF_TOL
HALF_TOL = 0.03
#: the paper's e_c (raising e) and e_c2 (lowering e) per h, read from Fig 9c
PAPER_EC_UP = {1.68: 0.056, 1.64: 0.0535, 1.60: 0.05}
PAPER_EC_DOWN = {1.68: 0.0555, 1.64: 0.053, 1.60: 0.035}
#: hysteresis counts where e_c − e_c2 exceeds this
BIG_HYSTERESIS = Q("hyst", "e_c − e_c2") > 0.005

_LARGER = Q("larger", "fraction of (h, v) points with ⟨F⟩(0.1η) > ⟨F⟩(0)")
LARGER = Claim("larger", "9a", "η_t = 0.1η, rotation: ⟨F⟩ larger than for η_t = 0", "larger",
               Rule(_LARGER.eq(1), partly=_LARGER > 0.5),
               reasons={"partly": "⟨F⟩ not larger everywhere", "does not": "⟨F⟩ not larger everywhere"})
F0_ZERO = Claim("F0_zero", "9a", "η_t = 0.1η, rotation: ⟨F⟩ → 0 as v → 0", "F_0 = 0",
                Rule(every(zero_rule("max⟨F⟩(0.02)"), "heights", "h")), reasons={"does not": "nonzero intercept"})
_HALF = Q("p", "fraction of runs with V/v within {tol} of 1/2")
HALF = Claim("half", "9b", "η_t = 0.1η, rotation: V = v/2", "V/v = 1/2", Rule(_HALF.eq(1), partly=_HALF > 0.5),
             reasons={"partly": "not every run at v/2", "does not": "not every run at v/2"})
_FLOW = Q("flow_half", f"fraction of flowing stages with |V/v − 1/2| < {HALF_TOL:g}")
FLOWING = Claim("flowing", "9c", "flowing state on the e-ramp (v = 0.05) moves at V = v/2", "V/v = 1/2",
                Rule(_FLOW > 0.9, partly=_FLOW > 0),
                reasons={"partly": "flowing stages mostly at other ratios (a symmetric pair V/v ≈ r, 1 − r)",
                         "does not": "flowing stages mostly at other ratios (a symmetric pair V/v ≈ r, 1 − r)"})
_NEAR = abs(Q("e", "e_c") - Q("paper", "the paper's")) <= largest(2 * Q("err", "σ"), 0.002)
TRANSITION = Claim("transition", "9c", "{name} at v=0.05", "{paper}",
                   Rule(every(_NEAR, "heights", "h"), partly=some(_NEAR, "heights", "h"),
                        note=f"trapped = V/v within {TRAP_TOL:g} of 0 or 1, else flowing; hold {{hold:g}} t.u. per step"),
                   reasons={"partly": "transition at other e", "does not": "transition at other e"})
HYSTERESIS = Claim("hysteresis", "9c", "hysteresis e_c − e_c2 only at h = 1.60", "0.015 at 1.60; ≤0.0005 at 1.64, 1.68",
                   Rule(Q("only", f"{BIG_HYSTERESIS.text()} at h = 1.60 only").true(),
                        partly=Q("at", f"{BIG_HYSTERESIS.text()} at h = 1.60").true()),
                   reasons={"partly": "hysteresis pattern differs", "does not": "hysteresis pattern differs"})
CLAIMS = registry(globals())


def run(run, c, context):
    eta_t = 0.1 * ETA
    base = tf.Scene(particles=1, rotation=True)
    pts = [(h, v, e) for h in c.h for v in c.v for e in (0.0, eta_t)]
    scenes = [base.replace(height=h, velocity=v, eta_t=e) for h, v, e in pts]
    res = run(scenes, tf.Protocol(t_end=c.t_end, average_from=c.avg_from))
    H = np.array([p[0] for p in pts])
    Vw = np.array([p[1] for p in pts])
    E = np.array([p[2] for p in pts])
    F = res.F_mean
    ratio = res.V[:, 0] / Vw
    labels = np.array(A.identify_fraction(ratio, tol=STATE_TOL), dtype=object)
    claims = []
    data = dict(h=H, v=Vw, eta_t=E, F=F, ratio=ratio)
    F0s, larger = [], []
    for h in c.h:
        m = (H == h) & (E > 0)
        F0, e, _ = A.extrapolate_zero(Vw[m], F[m], k=c.k0)
        F0s.append((F0, e))
        m0 = (H == h) & (E == 0)
        larger.append(np.mean(F[m] > F[m0]))
    F0s = np.array(F0s)
    data["F0"] = F0s
    scale = float(np.nanmax(F[(E > 0) & (Vw == 0.02)])) if 0.02 in c.v else float(np.nanmax(F))
    claims.append(LARGER.judge(f"fraction of (h, v) points with larger ⟨F⟩: {np.mean(larger):.0%}", float(np.mean(larger)),
                               larger=float(np.mean(larger))))
    claims.append(F0_ZERO.judge("F_0 = " + ", ".join(f"{fmt(a, b)} (h={h})" for (a, b), h in zip(F0s, c.h)),
                                float(np.nanmax(np.abs(F0s[:, 0]))), float(np.nanmax(F0s[:, 1])),
                                heights=[intercept_values(a, b, scale) for a, b in F0s]))
    m = E > 0
    lab = list(labels[m])
    p = lab.count("1/2") / len(lab)
    claims.append(HALF.judge(f"{lab.count('1/2')}/{len(lab)} runs at 1/2 (V/v = {fmt(np.mean(ratio[m]), np.std(ratio[m]))}); "
                             f"states {state_summary(lab)}; η_t = 0: {state_summary(list(labels[~m]))}", p,
                             math.sqrt(max(p * (1 - p), 1 / len(lab)) / len(lab)), params=dict(tol=STATE_TOL), p=p))
    # 9c ramp
    n_e = int(round(c.e_max / c.de)) + 1
    e_up = np.round(np.arange(n_e) * c.de, 6)
    e_dn = e_up[::-1]
    sc, who = [], []
    for h in c.h:
        for d, eg in (("up", e_up), ("down", e_dn)):
            b = tf.Scene(particles=1, rotation=True, height=h, velocity=c.ramp_v, eta_t=tuple(eg * ETA))
            reps = [b] + broad_scenes(b, c.ramp_replicas - 1, seed=900 + len(who))
            sc += reps
            who += [(h, d)] * len(reps)
    rr = run(sc, tf.Protocol(stage_duration=c.hold, stage_discard=c.hold - c.window))
    ratio_c = rr.stage_V[:, :, 0] / c.ramp_v
    flow = (np.abs(ratio_c) > TRAP_TOL) & (np.abs(ratio_c - 1) > TRAP_TOL)  # not trapped at either wall
    ecs = []
    for k, (h, d) in enumerate(who):
        eg = e_up if d == "up" else e_dn
        f = flow[k]
        if d == "up":
            idx = np.nonzero(~f)[0]
            j = idx[-1] + 1 if len(idx) else 0
            ecs.append(eg[j] if j < len(eg) else np.nan)
        else:
            idx = np.nonzero(f)[0]
            j = idx[-1] + 1 if len(idx) else 0
            ecs.append(eg[j] if j < len(eg) and len(idx) else np.nan)
    ecs = np.array(ecs)
    data.update(c_e_up=e_up, c_ratio=ratio_c, c_h=np.array([w[0] for w in who]),
                c_dir=np.array([w[1] for w in who]), c_ec=ecs)
    fv = ratio_c[flow]
    fl_states = A.final_state_fractions(A.identify_fraction(fv, tol=HALF_TOL)) if len(fv) else {}
    data["c_flow_states"] = np.array([f"{k}: {p:.0%}" for k, (p, e, n) in fl_states.items()], dtype=str)
    flow_half = float(np.mean(np.abs(fv - 0.5) < HALF_TOL)) if len(fv) else np.nan
    claims.append(FLOWING.judge(f"flowing stages: V/v = {fmt(np.mean(fv) if len(fv) else np.nan, np.std(fv) if len(fv) else np.nan)}; "
                                + ", ".join(f"{k}: {p:.0%}" for k, (p, e, n) in fl_states.items()),
                                flow_half, flow_half=flow_half))
    for d, pp, name in (("up", PAPER_EC_UP, "e_c (trapped → flowing, e raised from 0)"),
                        ("down", PAPER_EC_DOWN, "e_c2 (flowing → trapped, e lowered from 0.1)")):
        parts, rows, vals = [], [], []
        for h in c.h:
            m = np.array([w == (h, d) for w in who])
            x = ecs[m]
            mean = float(np.nanmean(x)) if np.isfinite(x).any() else np.nan
            err = max(float(np.nanstd(x)) if np.isfinite(x).sum() > 1 else 0.0, c.de / 2)
            vals.append(mean)
            parts.append(f"h={h}: {fmt(mean, err)} (paper {pp.get(h, 'n/a')})")
            rows.append(dict(e=mean, paper=pp.get(h, np.nan), err=err))
        claims.append(TRANSITION.judge("; ".join(parts), vals[0],
                                       params=dict(name=name, paper=", ".join(f"{pp[h]}" for h in c.h), hold=c.hold),
                                       heights=rows))
    hyst = []
    for h in c.h:
        up = np.nanmean(ecs[np.array([w == (h, "up") for w in who])])
        dn = np.nanmean(ecs[np.array([w == (h, "down") for w in who])])
        hyst.append(up - dn)
    hyst = np.array(hyst)
    big = [h for h, x in zip(c.h, hyst) if BIG_HYSTERESIS.holds(dict(hyst=x))]
    claims.append(HYSTERESIS.judge(", ".join(f"h={h}: {x:.4f}" for h, x in zip(c.h, hyst)), float(hyst[-1]), c.de,
                                   only=big == [1.60], at=1.60 in big))
    params = dict(t_end=c.t_end, average_from=c.avg_from, eta_t=eta_t, ramp_v=c.ramp_v, de=c.de, hold=c.hold,
                  ramp_replicas=c.ramp_replicas, rotation=True, kt=0.0)
    return FigureData("fig9", data, params, claims)
