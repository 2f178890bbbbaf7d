"""Fig 4: one particle pulled through a spring (M = 5, k = 5, v = 0.08, h = 1.5): stick-slip."""
from __future__ import annotations

import numpy as np

import taifric as tf

from .. import analysis as A
from ..claims import Claim, Q, Rule, fmt, largest, registry
from .common import FigureData, broad_scenes, steps, sub

NAME = "fig4"
QUICK = dict(h=1.5, v=0.08, replicas=4, t_end=1500.0, t_from=200.0, rec=0.1)
FULL = dict(h=1.5, v=0.08, replicas=8, t_end=10000.0, t_from=500.0, rec=0.1)
SMOKE = dict(t_end=600.0, replicas=2)


def estimate(c) -> float:
    return c.replicas * steps(c.t_end)


#: the paper's slip length ΔX
PAPER_SLIP = 21.0
_FRAC = Q("frac", "fraction of runs with slips (Ẋ > 3v)")
STICK_SLIP = Claim("stick_slip", "4b", "spring drive (M=5, k=5, v=0.08, h=1.5): stick-slip", "stick-slip",
                   Rule(_FRAC.eq(1), partly=_FRAC > 0),
                   reasons={"partly": "no slips in some runs", "does not": "no slips in some runs"})
_DX = abs(Q("m", "⟨ΔX⟩") - PAPER_SLIP)
SLIP_LENGTH = Claim("slip_length", "4b", "each slip advances the wall by ΔX ≈ 21", "ΔX ≈ 21",
                    Rule(_DX <= largest(2 * Q("s", "std"), 0.1 * PAPER_SLIP), partly=_DX < 6),
                    reasons={"partly": "mean slip {m:.3g}", "does not": "mean slip {m:.3g}"})
CLAIMS = registry(globals())


def run(run, c, context):
    base = tf.Scene(particles=1, height=c.h, velocity=c.v, drive="spring", wall_mass=5.0, spring=5.0)
    scenes = [base] + broad_scenes(base, c.replicas - 1, seed=400)
    res = run(scenes, tf.Protocol(t_end=c.t_end, average_from=c.t_end / 2), record=("X", "pull"),
              record_every=c.rec)
    t = res.times
    slips, per_rep = [], []
    for r in range(len(scenes)):
        X = res.series["X"][r, :, 0]
        ev = A.detect_slips(t, X, c.v, t_from=c.t_from)
        per_rep.append(len(ev))
        slips.append(ev)
    allev = np.concatenate(slips) if slips else np.zeros((0, 3))
    dX = allev[:, 2] if len(allev) else np.zeros(0)
    m = float(dX.mean()) if len(dX) else np.nan
    s = float(dX.std()) if len(dX) > 1 else np.nan
    ts, us = sub(t, res.series["pull"][0, :, 0] - res.series["X"][0, :, 0], 0, c.t_end)
    data = dict(t=ts, u=us, slips=allev, per_replica=np.array(per_rep))
    claims = []
    n_slip = int(np.sum(np.array(per_rep) > 0))
    claims.append(STICK_SLIP.judge(f"{n_slip}/{len(scenes)} runs stick-slip, {len(dX)} slips after t={c.t_from:g}",
                                   n_slip / len(scenes), frac=n_slip / len(scenes)))
    claims.append(SLIP_LENGTH.judge(f"ΔX = {fmt(m, s)} (mean ± std over {len(dX)} slips)", m, s, m=m, s=s))
    params = dict(h=c.h, v=c.v, wall_mass=5.0, spring=5.0, t_end=c.t_end,
                  slip_rule="Ẋ > 3 v, merged within 5 t.u.")
    return FigureData("fig4", data, params, claims)
