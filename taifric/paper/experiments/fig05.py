"""Fig 5: two particles on a stepped velocity ramp: F_0 ≈ 0 at h = 1.56, F_0 > 0 at h = 1.51 and
1.46, the height h_c2 where it ends, and μ_k = F_0/N_0 against Fig 3's μ_s."""
from __future__ import annotations

import numpy as np

from .. import analysis as A
from ..claims import (Claim, Q, Rule, every, fmt, intercept_values, largest, nonzero_rule, registry, some,
                      zero_rule)
from .common import F0_table, FigureData, ramp_ensemble, state_of_fit, state_summary, steps

NAME = "fig5"
QUICK = dict(h=[1.44, 1.46, 1.48, 1.51, 1.54, 1.56], replicas=3, ramp=[0.01, 0.02, 0.03, 0.04], stage=900.0,
             window=600.0, k0=3)
FULL = dict(h=[1.44, 1.46, 1.48, 1.50, 1.51, 1.52, 1.54, 1.55, 1.56, 1.58, 1.60], replicas=4,
            ramp=[0.01 * (n + 1) for n in range(10)], stage=2500.0, window=1200.0, k0=3)
SMOKE = dict(h=[1.46, 1.51, 1.56], replicas=2, stage=200.0, window=100.0, ramp=[0.01, 0.02, 0.03])


def estimate(c) -> float:
    return 2 * len(c.h) * c.replicas * steps(c.stage * len(c.ramp))


#: the paper's h_c2
PAPER_HC2 = 1.55
_SCALE = "⟨F⟩(v={v1:g})"
F0_ZERO = Claim("F0_zero", "5a", "N=2, h={h}: ⟨F⟩ ∝ v (F_0 ≈ 0)", "F_0 ≈ 0",
                Rule(zero_rule(_SCALE), note="line through {k0} smallest v"),
                reasons={"does not": "nonzero intercept"})
F0_NONZERO = Claim("F0_nonzero", "5a", "N=2, h={h}: nonzero F_0", "F_0 > 0",
                   Rule(nonzero_rule(_SCALE), partly=some(nonzero_rule(_SCALE), "starts", "start"),
                        note="paper start; line through the smallest-v stages of the ramp's most common locking state "
                             "(transient stages left out)"),
                   reasons={"partly": "F_0 not clearly above 0 with the paper's start",
                            "does not": "F_0 not clearly above 0 with the paper's start"})
_EST = Q("est", "h_c2")
HC2 = Claim("hc2", "5b", "F_0 > 0 below h_c2 ≈ 1.55 (paper start)", "h_c2 ≈ 1.55",
            Rule((abs(_EST - PAPER_HC2) <= largest(Q("err", "its half-interval"), 0.02))
                 & Q("clean", "F_0 > 0 at every h below it").true(), partly=_EST.finite(),
                 note="h_c2 = midpoint between the largest h with F_0 > 0 and the next h"),
            reasons={"partly": "F_0 > 0 region differs from h < 1.55", "does not": "F_0 > 0 region differs from h < 1.55"})
MU_K = Claim("mu_k", "5c", "kinetic μ_k = F_0/N_0 < static μ_s (Fig 3b)", "μ_k < μ_s",
             Rule(every(Q("mu_k", "μ_k") < Q("mu_s", "μ_s"), "heights", "h with F_0 > 0")),
             reasons={"does not": lambda v: "μ_k ≥ μ_s somewhere" if v["heights"] else "no kinetic friction found"})
#: the same text as MU_K: REPORT.md joins a claim's rows of the noise-free and noisy passes by their text
MU_K_NO_FIG3 = Claim("mu_k_no_fig3", "5c", MU_K.text, "μ_k < μ_s",
                     Rule(fixed="partly", note="needs fig3 (μ_s)"),
                     reasons={"partly": "μ_s not computed in this run (run fig3 too)"})
CLAIMS = registry(globals())


def run(run, c, context):
    res, hh, ic = ramp_ensemble(run, c, seed=500)
    v = res.stage_velocity[0]
    ratio = res.stage_V[:, :, 0] / v[None, :]
    labels = np.array([A.identify_fraction(r) for r in ratio], dtype=object)
    tab = F0_table(res, hh, c.k0, labels)
    data = dict(h=hh, ic=ic, v=v, F=res.stage_F_mean, N=res.stage_N_mean, ratio=ratio, F0=tab[:, 0],
                F0_err=tab[:, 1], N0=tab[:, 2])
    claims = []
    par = dict(k0=c.k0, v1=v[1])

    def at(h):
        m = hh == h
        p = np.nonzero(m & (ic == 0))[0][0]
        return p, m

    def intercept(q):
        return intercept_values(tab[q, 0], tab[q, 1], res.stage_F_mean[q, 1])

    for h in (1.56,):
        if h in c.h:
            p, m = at(h)
            claims.append(F0_ZERO.judge(f"F_0 = {fmt(tab[p, 0], tab[p, 1])} (paper start); over starts "
                                        f"{fmt(np.nanmean(tab[m, 0]), np.nanstd(tab[m, 0]))}; V/v states "
                                        f"{state_summary(labels[m, 0])}", tab[p, 0], tab[p, 1],
                                        params=dict(par, h=h), **intercept(p)))
    for h in (1.51, 1.46):
        if h in c.h:
            p, m = at(h)
            starts = [intercept(q) for q in np.nonzero(m)[0]]
            nz = sum(nonzero_rule().holds(s) for s in starts)
            claims.append(F0_NONZERO.judge(
                f"F_0 = {fmt(tab[p, 0], tab[p, 1])} (paper start, fitted in state "
                f"{state_of_fit(labels[p])} on {int(tab[p, 4])} stages; V/v by stage "
                f"{' '.join(labels[p])}; ⟨F⟩(v={v[0]:g}) = {res.stage_F_mean[p, 0]:.3g} at "
                f"V/v = {ratio[p, 0]:.2f}); {nz}/{m.sum()} starts with F_0 > 0", tab[p, 0], tab[p, 1],
                params=dict(par, h=h), starts=starts, **intercept(p)))
    # 5b: h_c2
    sig = np.array([nonzero_rule().holds(intercept(at(h)[0])) for h in c.h])
    H = np.array(c.h)
    hc2 = float(H[sig].max()) if sig.any() else np.nan
    above = H[~sig]
    hc2_hi = float(above[above > hc2].min()) if np.isfinite(hc2) and np.any(above > hc2) else np.nan
    est = 0.5 * (hc2 + hc2_hi) if np.isfinite(hc2_hi) else hc2
    err = 0.5 * (hc2_hi - hc2) if np.isfinite(hc2_hi) else np.nan
    clean = np.isfinite(hc2) and bool(np.all(sig[H <= hc2]))
    claims.append(HC2.judge(f"h_c2 ≈ {fmt(est, err)}; F_0 > 0 at h = {list(H[sig])}", est, err,
                            est=est, err=err, clean=clean))
    # 5c: mu_k < mu_s
    mu_k = np.array([tab[at(h)[0], 0] / tab[at(h)[0], 2] for h in c.h])
    data["mu_k"] = mu_k
    f3 = context.get("fig3")
    if f3 is not None:
        mu_s = np.interp(H, f3["h"], f3["mu_s"], left=np.nan, right=np.nan)
        data["mu_s"] = mu_s
        m = np.isfinite(mu_s) & sig
        ours = ", ".join(f"h={h}: μ_k={a:.3f} vs μ_s={b:.3f}" for h, a, b in zip(H[m], mu_k[m], mu_s[m])) \
            if m.any() else "no h with F_0 > 0 to compare"
        claims.append(MU_K.judge(ours, float(np.nanmax(mu_k[m] / mu_s[m])) if m.any() else np.nan,
                                 heights=[dict(mu_k=a, mu_s=b) for a, b in zip(mu_k[m], mu_s[m])]))
    else:
        claims.append(MU_K_NO_FIG3.judge(f"μ_k = {', '.join(f'{x:.3f}' for x in mu_k)} (fig3 not run: no μ_s)", np.nan))
    params = dict(ramp=list(c.ramp), stage=c.stage, window=c.window, replicas_per_h=c.replicas,
                  initial="replica 0 per h: paper start (x=1.05, 2.102; y=h/2; v=(-0.05,-0.05)); others broad random")
    return FigureData("fig5", data, params, claims)
