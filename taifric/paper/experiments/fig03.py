"""Fig 3: static friction of one particle: F_c under a constant force against F_m, the maximum
of F(t) at constant velocity; μ_s = F_c/N against h."""
from __future__ import annotations

import numpy as np

import taifric as tf

from ..claims import Claim, Q, Rule, registry
from .common import FigureData, ok_status, steps

NAME = "fig3"
QUICK = dict(h=[1.44, 1.48, 1.52, 1.56, 1.60, 1.64, 1.68], v=0.02, t_const=200.0, rec=0.02,
             grid=np.linspace(0.80, 1.10, 13), refine=9, t_hold=100.0)
FULL = dict(h=list(np.round(np.arange(1.44, 1.70, 0.02), 3)), v=0.02, t_const=500.0, rec=0.01,
            grid=np.linspace(0.80, 1.10, 25), refine=11, t_hold=500.0)
SMOKE = dict(h=[1.52, 1.64], grid=np.linspace(0.9, 1.1, 5), refine=3, t_hold=50.0)


def estimate(c) -> float:
    n = len(c.h)
    return n * steps(c.t_const) + n * (len(c.grid) + c.refine) * steps(c.t_hold)


_MX = Q("mx", "max over h of |F_c − F_m|/F_m")
FC_EQUALS_FM = Claim("fc_fm", "3a", "F_c (constant force) = F_m (max of F(t) at v=0.02)", "F_c = F_m",
                     Rule(_MX <= 0.05, partly=_MX <= 0.15),
                     reasons={"partly": "F_c and F_m differ", "does not": "F_c and F_m differ"})
FC_FALLS = Claim("fc_falls", "3a", "F_c falls monotonically with h", "monotone decrease",
                 Rule(Q("dec", "F_c decreases at every step of h").true()),
                 reasons={"does not": "F_c not monotone in h"})
_POS = Q("pos", "all μ_s > 0").true()
MU_S = Claim("mu_s", "3b", "μ_s = F_c/N slightly decreasing with h, nonzero", "nonzero, slightly decreasing",
             Rule(_POS & (Q("slope", "linear slope dμ_s/dh") < 0), partly=_POS),
             reasons={"partly": "μ_s increases with h", "does not": "μ_s not positive"})
CLAIMS = registry(globals())


def run(run, c, context):
    base = tf.Scene(particles=1, velocity=c.v)
    scenes = [base.replace(height=h) for h in c.h]
    resA = run(scenes, tf.Protocol(t_end=c.t_const, average_from=c.t_const / 2),
               record=("F", "position"), record_every=c.rec)
    Fm = resA.stage_F_max[:, 0]
    t = resA.times
    P = 1 / c.v

    def start_state(i, Fex):
        Fs = resA.series["F"][i, :, 0]
        m = np.nonzero(t >= c.t_const - P)[0]
        imax = m[np.argmax(Fs[m])]
        lo = max(imax - int(0.5 * P / c.rec), 0)
        seg = np.nonzero(Fs[lo:imax + 1] >= Fex)[0]
        k = lo + seg[0] if len(seg) and Fex < Fs[imax] else imax
        x, y = resA.series["position"][i, k]
        return tf.InitialState.make([[x, y]], [[0.0, 0.0]], wall_position=c.v * t[k], wall_velocity=0.0)

    def force_round(grids):
        sc, who = [], []
        for i, h in enumerate(c.h):
            for Fex in grids[i]:
                sc.append(tf.Scene(particles=1, height=h, drive="force", force=float(Fex),
                                   initial=start_state(i, Fex)))
                who.append((i, float(Fex), sc[-1].initial.wall_position))
        res = run(sc, tf.Protocol(t_end=c.t_hold, average_from=c.t_hold / 2))
        Xf = res.final_state[:, 6]
        Vf = res.final_state[:, 7]
        stuck = (np.abs(Xf - np.array([w[2] for w in who])) < 0.5) & (np.abs(Vf) < 1e-3) & ok_status(res)
        return who, stuck, res.N_mean

    g1 = [Fm[i] * np.asarray(c.grid) for i in range(len(c.h))]
    who1, st1, N1 = force_round(g1)
    g2 = []
    for i in range(len(c.h)):
        fx = np.array([w[1] for w, _ in zip(who1, st1) if w[0] == i])
        s = np.array([s for w, s in zip(who1, st1) if w[0] == i])
        lo = fx[s].max() if s.any() else fx.min() * 0.9
        hi_c = fx[(~s) & (fx > lo)]
        hi = hi_c.min() if len(hi_c) else fx.max() * 1.05
        g2.append(np.linspace(lo, hi, c.refine + 2)[1:-1])
    who2, st2, N2 = force_round(g2)
    who = who1 + who2
    stuck = np.concatenate([st1, st2])
    Nall = np.concatenate([N1, N2])
    Fc, Fc_err, Ns, nonmono = [], [], [], []
    for i in range(len(c.h)):
        idx = [k for k, w in enumerate(who) if w[0] == i]
        fx = np.array([who[k][1] for k in idx])
        s = stuck[idx]
        if s.any():
            kk = np.argmax(np.where(s, fx, -np.inf))
            f_st = fx[kk]
            above = fx[(~s) & (fx > f_st)]
            f_sl = above.min() if len(above) else np.nan
            Fc.append(0.5 * (f_st + f_sl) if np.isfinite(f_sl) else f_st)
            Fc_err.append(0.5 * (f_sl - f_st) if np.isfinite(f_sl) else np.nan)
            Ns.append(Nall[idx][kk])
            nonmono.append(int(np.sum((~s) & (fx < f_st))))
        else:
            Fc.append(np.nan), Fc_err.append(np.nan), Ns.append(np.nan), nonmono.append(0)
    Fc, Fc_err, Ns = np.array(Fc), np.array(Fc_err), np.array(Ns)
    mus = Fc / Ns
    H = np.array(c.h)
    rel = (Fc - Fm) / Fm
    data = dict(h=H, F_m=Fm, F_c=Fc, F_c_err=Fc_err, N_c=Ns, mu_s=mus, rel=rel,
                grid_h=np.array([H[w[0]] for w in who]), grid_F=np.array([w[1] for w in who]),
                grid_stuck=stuck)
    claims = []
    mx = float(np.nanmax(np.abs(rel)))
    claims.append(FC_EQUALS_FM.judge(f"max |F_c − F_m|/F_m = {mx:.3f} over {len(H)} heights (F_c resolution "
                                     f"±{np.nanmax(Fc_err / Fc):.3f}); non-monotone stick/slip grid points: {sum(nonmono)}",
                                     mx, float(np.nanmax(Fc_err / Fc)), mx=mx))
    o = np.argsort(H)
    dec = bool(np.all(np.diff(Fc[o]) < 0))
    claims.append(FC_FALLS.judge(f"F_c = {Fc[o][0]:.3g} at h={H[o][0]} … {Fc[o][-1]:.3g} at h={H[o][-1]}; "
                                 f"monotone: {dec}", Fc[o][-1], Fc_err[o][-1], dec=dec))
    slope = np.polyfit(H[np.isfinite(mus)], mus[np.isfinite(mus)], 1)[0]
    pos = bool(np.all(mus[np.isfinite(mus)] > 0))
    claims.append(MU_S.judge(f"μ_s from {np.nanmin(mus):.3f} to {np.nanmax(mus):.3f}; slope dμ_s/dh = {slope:.3g}",
                             float(np.nanmean(mus)), float(np.nanstd(mus)), pos=pos, slope=slope))
    params = dict(v_const=c.v, t_const=c.t_const, t_hold=c.t_hold, wall_mass=5.0,
                  method="F_ex grid (×F_m) then a refined grid between the last stuck and first slipping; "
                         "each force run starts from the constant-velocity state where F first reaches F_ex "
                         "(rising branch), all velocities 0; stuck = |ΔX| < 0.5 and |Ẋ| < 1e-3 at t_hold")
    context["fig3"] = dict(h=H, mu_s=mus)
    return FigureData("fig3", data, params, claims)
