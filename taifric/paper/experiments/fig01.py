"""Fig 1: one particle at constant wall velocity (h = 1.60–1.68): periodic F(t), ⟨F⟩ ∝ v with
F_0 ≈ 0 (trapped), μ → 0 and overlapping in h, ν = ⟨F⟩/v growing as h falls, the slip
trajectory's symmetry."""
from __future__ import annotations

import math

import numpy as np

import taifric as tf

from .. import analysis as A
from ..claims import Claim, Q, Rule, every, fmt, intercept_values, registry, zero_rule
from .common import STATE_TOL, FigureData, labels_of, state_summary, steps, sub

NAME = "fig1"
QUICK = dict(h=[1.68, 1.64, 1.60], v=[0.005, 0.01, 0.015, 0.02, 0.03, 0.05, 0.08],
             h_nu=[1.50, 1.53, 1.56, 1.59, 1.62, 1.65, 1.68], v_nu=[0.005, 0.01],
             v_slow=0.005, v_fast=4.0, t_end=300.0, avg_from=100.0, rec=0.005, k0=4)
FULL = dict(h=[1.68, 1.64, 1.60], v=[0.0025, 0.005, 0.01, 0.015, 0.02, 0.03, 0.05, 0.08, 0.12, 0.2],
            h_nu=list(np.round(np.arange(1.46, 1.701, 0.02), 3)), v_nu=[0.0025, 0.005],
            v_slow=0.005, v_fast=4.0, t_end=2500.0, avg_from=500.0, rec=0.01, k0=4)
SMOKE = dict(h_nu=[1.52, 1.60, 1.68], v=[0.005, 0.01, 0.02, 0.04], rec=0.02)


def estimate(c) -> float:
    return (len(c.h) * len(c.v) + len(c.h_nu) * len(c.v_nu) + 3) * steps(c.t_end)


_PV = Q("pv", "correlation of F over consecutive wall periods")
PERIODIC = Claim("periodic", "1b", "F(t) at h=1.56, v=0.02 is periodic in time", "periodic",
                 Rule(_PV > 0.99, partly=_PV > 0.9),
                 reasons={"partly": "F(t) not repeating each wall period",
                          "does not": "F(t) not repeating each wall period"})
F0_ZERO = Claim("F0_zero", "1c", "h={h}: ⟨F⟩ ∝ v, F_0 = lim ⟨F⟩ ≈ 0", "F_0 ≈ 0 (∝ v)",
                Rule(zero_rule(), note="F_0 from a line through the {k0} smallest v"),
                reasons={"does not": "intercept clearly nonzero"})
_TRAPPED = Q("p", "fraction of runs trapped")
TRAPPED = Claim("trapped", "1c", "particle trapped, V = 0 (h < h_c)", "V = 0",
                Rule(_TRAPPED.eq(1), partly=_TRAPPED > 0.5,
                     note="trapped: V/v within {tol} of 0 (lower trap) or 1 (upper trap, same ⟨F⟩ by symmetry)"),
                reasons={"partly": "some runs not trapped", "does not": "some runs not trapped"})
MU_ZERO = Claim("mu_zero", "1d", "μ = ⟨F⟩/⟨N⟩ → 0 as v → 0", "μ → 0",
                Rule(every(zero_rule("μ(v=0.02)", Q("F0", "μ_0")), "heights", "h"),
                     note="μ_0 from a line through the {k0} smallest v"),
                reasons={"does not": "μ intercept nonzero"})
_SPREAD = Q("spread", "std/mean of μ over h at v=0.01")
MU_OVERLAP = Claim("mu_overlap", "1d", "μ curves for the three h overlap at small v", "overlap",
                   Rule(_SPREAD < 0.2, partly=_SPREAD < 0.4),
                   reasons={"partly": "μ differs between heights by more than 20 %",
                            "does not": "μ differs between heights by more than 20 %"})
_NU = Q("frac", "fraction of steps in h where ν falls as h rises")
NU_GROWS = Claim("nu_grows", "1e", "ν = ⟨F⟩/v (small v) grows as h falls", "ν grows as h falls",
                 Rule(_NU.eq(1), partly=_NU >= 0.7,
                      note="ν at v={v_nu}"),
                 reasons={"partly": "ν not monotone in h", "does not": "ν not monotone in h"})
_S0, _S1 = Q("s0", "small-v shift"), Q("s1", "large-v shift")
TRAJECTORY = Claim("trajectory", "1f", "slip trajectory symmetric about x=1.5 at small v, shifted right at large v",
                   "symmetric at v≈0.005; shifted at v≈4",
                   Rule((abs(_S0) < 0.005) & (_S1 > 0.005 + 3 * abs(_S0)),
                        note="shift: midpoint of the x range over one period (lower-wall frame)"),
                   reasons={"does not": "asymmetry not as described"})
CLAIMS = registry(globals())


def run(run, c, context):
    base = tf.Scene(particles=1)
    pts = [(h, v, 0) for h in c.h for v in c.v] + [(h, v, 1) for h in c.h_nu for v in c.v_nu]
    pts += [(1.56, 0.02, 2), (1.56, c.v_slow, 3), (1.56, c.v_fast, 3)]
    scenes = [base.replace(height=h, velocity=v) for h, v, _ in pts]
    res = run(scenes, tf.Protocol(t_end=c.t_end, average_from=c.avg_from), record=("F", "position"),
              record_every=c.rec)
    H = np.array([p[0] for p in pts])
    Vw = np.array([p[1] for p in pts])
    role = np.array([p[2] for p in pts])
    F, N, mu = res.F_mean, res.N_mean, res.mu
    ratio = res.V[:, 0] / Vw
    labels = labels_of(ratio)
    t = res.times
    claims = []
    data = dict(h=H, v=Vw, role=role, F=F, N=N, mu=mu, ratio=ratio, F_max=res.stage_F_max[:, -1])
    # 1b: periodic F(t)
    rb = int(np.nonzero(role == 2)[0][0])
    Fser = res.series["F"][rb, :, 0]
    per = []
    P = 1 / 0.02
    for k in range(int((c.t_end - c.avg_from) / P) - 1):
        a = (t >= c.avg_from + k * P) & (t < c.avg_from + (k + 1) * P)
        b = (t >= c.avg_from + (k + 1) * P) & (t < c.avg_from + (k + 2) * P)
        n = min(a.sum(), b.sum())
        if n > 10:
            per.append(np.corrcoef(Fser[a][:n], Fser[b][:n])[0, 1])
    per = np.array(per)
    tb, Fb = sub(t, Fser, c.t_end - 3 * P, c.t_end)
    data.update(b_t=tb, b_F=Fb)
    pv = float(per.mean()) if len(per) else np.nan
    pe = per.std() if len(per) > 1 else np.nan
    claims.append(PERIODIC.judge(f"period-to-period correlation {fmt(pv, per.std() if len(per) > 1 else None, 6)}",
                                 pv, pe, pv=pv))
    # 1c: <F> ∝ v, F_0 ≈ 0; trapped
    F0s = {}
    for h in c.h:
        m = (role == 0) & (H == h)
        F0, e, slope = A.extrapolate_zero(Vw[m], F[m], k=c.k0)
        b, be, _ = A.power_law(Vw[m][np.argsort(Vw[m])][:c.k0 + 1], F[m][np.argsort(Vw[m])][:c.k0 + 1])
        scale = float(np.interp(0.02, np.sort(Vw[m]), F[m][np.argsort(Vw[m])]))
        F0s[h] = (F0, e, slope, scale, b, be)
        claims.append(F0_ZERO.judge(f"F_0 = {fmt(F0, e)} (⟨F⟩(0.02) = {scale:.3g}); small-v exponent {fmt(b, be)}",
                                    F0, e, params=dict(h=h, k0=c.k0), **intercept_values(F0, e, scale)))
    data["F0"] = np.array([F0s[h][:2] for h in c.h])
    m = role == 0
    lab = list(labels[m])
    trapped = sum(l in ("0", "1") for l in lab)
    lower = lab.count("0")
    p = trapped / len(lab)
    claims.append(TRAPPED.judge(f"{trapped}/{len(lab)} runs trapped ({lower} lower wall V=0, {lab.count('1')} upper "
                                f"wall V=v); states: {state_summary(lab)}", p, math.sqrt(p * (1 - p) / len(lab)),
                                params=dict(tol=STATE_TOL), p=p))
    # 1d: mu overlap at small v, -> 0
    mus = []
    for h in c.h:
        mm = (role == 0) & (H == h)
        o = np.argsort(Vw[mm])
        mus.append(A.extrapolate_zero(Vw[mm][o], mu[mm][o], k=c.k0)[:2])
    mus = np.array(mus)
    vmin = min(c.v)
    mu_small = np.array([mu[(role == 0) & (H == h) & (Vw == 0.01)][0] for h in c.h]) if 0.01 in c.v else \
        np.array([mu[(role == 0) & (H == h) & (Vw == vmin)][0] for h in c.h])
    mu_02 = np.array([np.interp(0.02, np.sort(Vw[(role == 0) & (H == h)]),
                                mu[(role == 0) & (H == h)][np.argsort(Vw[(role == 0) & (H == h)])]) for h in c.h])
    spread = float(mu_small.std() / abs(mu_small.mean()))
    claims.append(MU_ZERO.judge("μ_0 = " + ", ".join(f"{fmt(a, b)} (h={h})" for (a, b), h in zip(mus, c.h)),
                                float(np.max(np.abs(mus[:, 0]))), float(np.max(mus[:, 1])), params=dict(k0=c.k0),
                                heights=[intercept_values(a, b, ms) for (a, b), ms in zip(mus, mu_02)]))
    claims.append(MU_OVERLAP.judge(f"relative spread of μ(v=0.01) over h: {spread:.2f} (μ = "
                                   + ", ".join(f"{x:.3g}" for x in mu_small) + ")", spread, spread=spread))
    data["mu0"] = mus
    # 1e: nu grows as h falls
    nu = []
    for h in c.h_nu:
        mm = (role == 1) & (H == h)
        o = np.argsort(Vw[mm])
        nu.append(F[mm][o][0] / Vw[mm][o][0])
    nu = np.array(nu)
    data.update(nu_h=np.array(c.h_nu), nu=nu)
    steps_h = np.diff(nu[np.argsort(c.h_nu)])  # as h rises
    frac = float(np.mean(steps_h < 0))
    claims.append(NU_GROWS.judge(f"ν(h={min(c.h_nu)}) = {nu[np.argmin(c.h_nu)]:.3g}, ν(h={max(c.h_nu)}) = "
                                 f"{nu[np.argmax(c.h_nu)]:.3g}; {frac:.0%} of steps in h monotone", frac,
                                 params=dict(v_nu=min(c.v_nu)), frac=frac))
    # 1f: trajectories
    shifts = []
    for k, r in enumerate(np.nonzero(role == 3)[0]):
        v = Vw[r]
        P = 1 / v
        pos = res.series["position"][r]
        m = (t >= c.t_end - P) & (t <= c.t_end)
        x, y = pos[m, 0], pos[m, 1]
        if labels[r] == "1":  # upper-wall trap: frame of the upper wall, half-turned
            xr = (x - (scenes[r].upper_offset + v * t[m]) - 1.0) % 1.0
            xr, y = 1.0 - xr, 1.56 - y
        else:
            xr = (x - 1.0) % 1.0
        mid = 0.5 * (xr.min() + xr.max()) - 0.5
        shifts.append(mid)
        data[f"f_x{k}"] = xr[:: max(1, len(xr) // 2000)] + 1.0
        data[f"f_y{k}"] = y[:: max(1, len(y) // 2000)]
    data["f_v"] = Vw[role == 3]
    data["f_shift"] = np.array(shifts)
    s0, s1 = shifts
    claims.append(TRAJECTORY.judge(f"midpoint shift {s0:+.3f} at v={c.v_slow}, {s1:+.3f} at v={c.v_fast} "
                                   f"(traps: {labels[role == 3][0]}, {labels[role == 3][1]})", s1, s0=s0, s1=s1))
    params = dict(particles=1, t_end=c.t_end, average_from=c.avg_from, dt=res.run["dt"],
                  integrator=res.run["integrator"], initial="docs/MODEL.md default (x=1.05, y=h/2, v=(-0.05,-0.05))")
    context["fig1"] = dict(F=F, H=H, v=Vw, role=role)
    return FigureData("fig1", data, params, claims)
