"""Fig 11: one particle with a tangential spring K_t and η_t = η: F_0 > 0 without rotation
(growing with K_t), F_0 → 0 with rotation."""
from __future__ import annotations

import numpy as np

import taifric as tf

from .. import analysis as A
from ..claims import Claim, Q, Rule, every, fmt, intercept_values, nonzero_rule, registry, zero_rule
from .common import ETA, K, FigureData, steps

NAME = "fig11"
QUICK = dict(h=[1.68, 1.64], v=[0.005, 0.0075, 0.01, 0.015, 0.02, 0.04, 0.08], kt=[0.005, 0.01, 0.02],
             t_end=600.0, avg_from=200.0, k0=4)
FULL = dict(h=[1.68, 1.64], v=[0.0025, 0.005, 0.01, 0.02, 0.04, 0.08], kt=[0.005, 0.01, 0.02],
            t_end=2500.0, avg_from=500.0, k0=3)
SMOKE = dict(v=[0.01, 0.02, 0.04], kt=[0.01])


def estimate(c) -> float:
    return 1.3 * 2 * len(c.h) * len(c.v) * len(c.kt) * steps(c.t_end)


#: the paper's panels use K_t = MAIN_KT × K
MAIN_KT = 0.01
NONZERO = Claim("F0_nonzero", "11a", f"K_t={MAIN_KT:g}K, η_t=η, no rotation: nonzero F_0", "F_0 > 0",
                Rule(every(nonzero_rule(), "heights", "h")), reasons={"does not": "F_0 not clearly > 0"})
_GROW = Q("frac", "fraction of h where F_0 increases with K_t ∈ {{{kts}}}K")
GROWS = Claim("grows", "11a", "F_0 grows with K_t", "grows", Rule(_GROW.eq(1), partly=_GROW > 0),
              reasons={"partly": "not monotone in K_t", "does not": "not monotone in K_t"})
ZERO_ROT = Claim("F0_zero_rot", "11b", f"K_t={MAIN_KT:g}K, η_t=η, with rotation: F_0 → 0", "F_0 = 0",
                 Rule(every(zero_rule(), "heights", "h")), reasons={"does not": "F_0 nonzero with rotation"})
CLAIMS = registry(globals())


def run(run, c, context):
    claims = []
    data = {}
    F0_norot = {}
    for rot, panel in ((False, "11a"), (True, "11b")):
        pts = [(h, v, kt) for h in c.h for v in c.v for kt in c.kt]
        scenes = [tf.Scene(particles=1, height=h, velocity=v, kt=kt * K, eta_t=ETA, rotation=rot) for h, v, kt in pts]
        res = run(scenes, tf.Protocol(t_end=c.t_end, average_from=c.avg_from))
        H = np.array([p[0] for p in pts])
        Vw = np.array([p[1] for p in pts])
        KT = np.array([p[2] for p in pts])
        F = res.F_mean
        tab = []
        for h in c.h:
            for kt in c.kt:
                m = (H == h) & (KT == kt)
                F0, e, _ = A.extrapolate_zero(Vw[m], F[m], k=c.k0)
                sc = float(np.interp(0.02, np.sort(Vw[m]), F[m][np.argsort(Vw[m])]))
                tab.append((h, kt, F0, e, sc))
        tab = np.array(tab)
        key = "a" if not rot else "b"
        data.update({f"{key}_h": H, f"{key}_v": Vw, f"{key}_kt": KT, f"{key}_F": F, f"{key}_F0": tab,
                     f"{key}_ratio": res.V[:, 0] / Vw})
        main = tab[tab[:, 1] == MAIN_KT]
        if not rot:
            F0_norot.update({r[0]: r[2] for r in main})
        desc = "; ".join(f"h={r[0]}: F_0 = {fmt(r[2], r[3])} (⟨F⟩(0.02) = {r[4]:.3g}"
                         + (f"; {r[2] / F0_norot[r[0]]:.1%} of the F_0 without rotation" if rot and r[0] in F0_norot else "")
                         + ")" for r in main)
        heights = [intercept_values(r[2], r[3], r[4]) for r in main]
        if not rot:
            claims.append(NONZERO.judge(desc, float(main[:, 2].min()), float(main[:, 3].max()), heights=heights))
            grow = []
            for h in c.h:
                r = tab[tab[:, 0] == h]
                grow.append(bool(np.all(np.diff(r[np.argsort(r[:, 1]), 2]) > 0)))
            claims.append(GROWS.judge("; ".join(f"h={h}: " + ", ".join(f"{fmt(r[2], r[3])} (K_t={r[1]}K)"
                                                                       for r in tab[tab[:, 0] == h]) for h in c.h),
                                      float(np.mean(grow)), params=dict(kts=", ".join(map(str, c.kt))),
                                      frac=float(np.mean(grow))))
        else:
            claims.append(ZERO_ROT.judge(desc, float(np.abs(main[:, 2]).max()), float(main[:, 3].max()),
                                         heights=heights))
    params = dict(t_end=c.t_end, average_from=c.avg_from, kt_over_K=list(c.kt), eta_t=ETA)
    return FigureData("fig11", data, params, claims)
