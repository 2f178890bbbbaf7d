"""Fig 10: two particles with rotation and η_t = 0.1η on a long stepped ramp: F_0 = 0 and V = v/2
at h = 1.56; F_0 > 0 and V = 2v/3 at small v for h = 1.51, 1.46."""
from __future__ import annotations

import numpy as np

from .. import analysis as A
from ..claims import Claim, Q, Rule, fmt, intercept_values, nonzero_rule, registry, zero_rule
from .common import ETA, LOCK23, F0_table, FigureData, ramp_ensemble, state_of_fit, steps

NAME = "fig10"
QUICK = dict(h=[1.56, 1.51, 1.46], replicas=2, ramp=[0.01, 0.02, 0.03, 0.05, 0.1, 0.2, 0.3, 0.4],
             stage=900.0, window=600.0, k0=3)
FULL = dict(h=[1.56, 1.51, 1.46], replicas=4, ramp=[0.01 * (n + 1) for n in range(40)],
            stage=2500.0, window=1200.0, k0=3)
SMOKE = dict(replicas=1, stage=200.0, window=100.0, ramp=[0.01, 0.02, 0.03])


def estimate(c) -> float:
    return 2.6 * len(c.h) * c.replicas * steps(c.stage * len(c.ramp))


#: the paper's V = v/2 holds below this v at h = 1.56
HALF_BELOW = 0.34
#: "small v" of the 2/3 claim: stages with v at most this
SMALL_V = 0.03
F0_ZERO = Claim("F0_zero", "10a", "N=2, η_t=0.1η, h=1.56: ⟨F⟩ → 0", "F_0 = 0", Rule(zero_rule()),
                reasons={"does not": "nonzero intercept"})
_HALF = Q("p", f"fraction of (start, stage) points with v < {HALF_BELOW:g} at 1/2")
HALF = Claim("half", "10b", f"h=1.56: V = v/2 for v < {HALF_BELOW:g}", "V/v = 1/2", Rule(_HALF.eq(1), partly=_HALF > 0.5),
             reasons={"partly": "not all at v/2", "does not": "not all at v/2"})
F0_NONZERO = Claim("F0_nonzero", "10a", "N=2, η_t=0.1η, h={h}: F_0 > 0", "F_0 > 0", Rule(nonzero_rule()),
                   reasons={"does not": "F_0 not clearly > 0"})
_P23 = Q("p", f"fraction of small-v (v ≤ {SMALL_V:g}) points at 2/3 or 1/3")
SMALL_V_23 = Claim("small_v_23", "10b", "h={h}: V = 2v/3 at small v; 1, 5/6, 1/3 at larger v", "2/3; others 1, 5/6, 1/3",
                   Rule(_P23 >= 0.5, partly=_P23 > 0),
                   reasons={"partly": "2/3 not the small-v state", "does not": "2/3 not the small-v state"})
CLAIMS = registry(globals())


def run(run, c, context):
    res, hh, ic = ramp_ensemble(run, c, seed=1000, eta_t=0.1 * ETA, rotation=True)
    v = res.stage_velocity[0]
    ratio = res.stage_V[:, :, 0] / v[None, :]
    labels = np.array([A.identify_fraction(r) for r in ratio], dtype=object)
    tab = F0_table(res, hh, c.k0, labels)
    data = dict(h=hh, ic=ic, v=v, F=res.stage_F_mean, ratio=ratio, F0=tab[:, 0], F0_err=tab[:, 1],
                labels=labels.astype(str))
    claims = []
    p56 = np.nonzero((hh == 1.56) & (ic == 0))[0]
    if len(p56):
        p = p56[0]
        claims.append(F0_ZERO.judge(f"F_0 = {fmt(tab[p, 0], tab[p, 1])}", tab[p, 0], tab[p, 1],
                                    **intercept_values(tab[p, 0], tab[p, 1], res.stage_F_mean[p, 1])))
        m = hh == 1.56
        small = v < HALF_BELOW
        lab = labels[m][:, small].ravel()
        p_ = float(np.mean(lab == "1/2"))
        claims.append(HALF.judge(f"{p_:.0%} of (start, stage) points at 1/2; paper start {' '.join(labels[p][small])}",
                                 p_, p=p_))
    for h in (1.51, 1.46):
        q = np.nonzero((hh == h) & (ic == 0))[0]
        if not len(q):
            continue
        p = q[0]
        claims.append(F0_NONZERO.judge(
            f"F_0 = {fmt(tab[p, 0], tab[p, 1])} (paper start, state {state_of_fit(labels[p])}, {int(tab[p, 4])} stages; "
            f"⟨F⟩(v={v[0]:g}) = {res.stage_F_mean[p, 0]:.3g}); over starts {fmt(np.nanmean(tab[hh == h, 0]), np.nanstd(tab[hh == h, 0]))}",
            tab[p, 0], tab[p, 1], params=dict(h=h), **intercept_values(tab[p, 0], tab[p, 1], res.stage_F_mean[p, 1])))
        sm = v <= SMALL_V
        lab = labels[hh == h][:, sm].ravel()
        p_ = float(np.mean(np.isin(lab.astype(str), LOCK23)))
        others = sorted(set(labels[hh == h][:, ~sm].ravel()))
        claims.append(SMALL_V_23.judge(f"{p_:.0%} of small-v (v ≤ {SMALL_V:g}) points at 2/3; larger v states {others}",
                                       p_, params=dict(h=h), p=p_))
    params = dict(ramp=list(c.ramp), stage=c.stage, eta_t=0.1 * ETA, rotation=True, kt=0.0, replicas_per_h=c.replicas)
    return FigureData("fig10", data, params, claims)
