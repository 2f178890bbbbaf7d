"""Fig 2: one particle at h = 1.75 (above h_c): z(t) switching between two levels, ⟨F⟩ ∝ v²."""
from __future__ import annotations

import math

import numpy as np

import taifric as tf

from .. import analysis as A
from ..claims import Claim, Q, Rule, fmt, registry
from .common import FigureData, broad_scenes, steps, sub

NAME = "fig2"
QUICK = dict(h=1.75, v=[0.05, 0.1, 0.2, 0.4], replicas=6, t_end=2500.0, avg_from=100.0, rec=0.25, v_series=0.1)
FULL = dict(h=1.75, v=[0.02, 0.05, 0.1, 0.2, 0.4, 0.8], replicas=8, t_end=20000.0, avg_from=500.0,
            rec=0.5, v_series=0.1)
SMOKE = dict(t_end=300.0, replicas=2)


def estimate(c) -> float:
    return len(c.v) * c.replicas * steps(c.t_end)


#: a level is the time within LEVEL_BAND of z = 0.8 (lower) or h − 0.8 (upper)
LEVEL_BAND = 0.06
_P = Q("p", "fraction of runs that switch at least twice and spend > 10 % at each level")
SWITCHING = Claim("switching", "2a,b", "h=1.75: z(t) switches intermittently between z≈0.8 and z≈0.95",
                  "intermittent switching", Rule(_P >= 0.5, partly=_P > 0, note="levels: z within {band} of 0.8 or h − 0.8"),
                  reasons={"partly": "most runs do not switch between the two levels",
                           "does not": "most runs do not switch between the two levels"})
_D, _SE = abs(Q("b", "b") - 2), Q("sigma", "σ")
#: an exponent with a larger σ is inconclusive: at best partly
MAX_SIGMA = 0.25


def _exponent_reason(v):
    if v["sigma"] > MAX_SIGMA and abs(v["b"] - 2) <= 2 * v["sigma"]:
        return f"inconclusive: σ = {v['sigma']:.2f} > {MAX_SIGMA:g}"
    return f"fitted exponent {v['b']:.2f}, not 2"


BAGNOLD = Claim("bagnold", "2c", "⟨F⟩ ∝ v² at h=1.75 (Bagnold-like)", "exponent 2",
                Rule((_D <= 2 * _SE) & (_SE <= MAX_SIGMA), partly=(_D <= 2 * _SE) | ((_SE <= MAX_SIGMA) & (_D <= 0.5)),
                     note="weighted log-log fit b ± σ of the mean over starts"),
                reasons={"partly": _exponent_reason, "does not": _exponent_reason})
CLAIMS = registry(globals())


def run(run, c, context):
    base = tf.Scene(particles=1, height=c.h)
    scenes = []
    vv = []
    for i, v in enumerate(c.v):
        b = base.replace(velocity=v)
        scenes += [b] + broad_scenes(b, c.replicas - 1, seed=200 + i)
        vv += [v] * c.replicas
    vv = np.array(vv)
    res = run(scenes, tf.Protocol(t_end=c.t_end, average_from=c.avg_from), record=("F", "position"),
              record_every=c.rec)
    F = res.F_mean
    t = res.times
    mean = np.array([np.nanmean(F[vv == v]) for v in c.v])
    sem = np.array([np.nanstd(F[vv == v]) / math.sqrt(max(1, np.sum(vv == v))) for v in c.v])
    b, be, a = A.power_law(c.v, mean, sem)
    # z switching for the series replica
    r = int(np.nonzero(vv == c.v_series)[0][0]) if c.v_series in c.v else 0
    z = res.series["position"][r, :, 1]
    Fser = res.series["F"][r, :, 0]
    levels = []
    sw_all = []
    for k in range(len(scenes)):
        zk = res.series["position"][k, :, 1]
        st = np.where(np.abs(zk - 0.8) < LEVEL_BAND, -1, np.where(np.abs(zk - (c.h - 0.8)) < LEVEL_BAND, 1, 0))
        seq = st[st != 0]
        sw = int(np.sum(seq[1:] != seq[:-1])) if len(seq) else 0
        sw_all.append(sw)
        levels.append((np.mean(st == -1), np.mean(st == 1)))
    levels = np.array(levels)
    sw_all = np.array(sw_all)
    zero_F = int(np.sum(np.abs(F) < 1e-9))
    ts, zs = sub(t, z, 0, min(c.t_end, 1500.0))
    _, Fs = sub(t, Fser, 0, min(c.t_end, 1500.0))
    data = dict(v=vv, F=F, v_grid=np.array(c.v), F_mean=mean, F_sem=sem, exponent=np.array([b, be, a]),
                a_t=ts, a_z=zs, b_F=Fs, switches=sw_all, levels=levels)
    claims = []
    rate = sw_all / (c.t_end / 1000)
    both = (levels[:, 0] > 0.1) & (levels[:, 1] > 0.1)
    p = float(np.mean((sw_all >= 2) & both))
    claims.append(SWITCHING.judge(f"{p:.0%} of {len(scenes)} runs switch (≥2 switches, both levels >10 % of time); "
                                  f"median {np.median(rate):.1f} switches per 1000 t.u.; "
                                  f"{zero_F} runs with ⟨F⟩ = 0 (stuck at one wall)", p,
                                  math.sqrt(p * (1 - p) / len(scenes)), params=dict(band=LEVEL_BAND), p=p))
    claims.append(BAGNOLD.judge(f"exponent {fmt(b, be)} over v ∈ [{min(c.v)}, {max(c.v)}] "
                                f"({c.replicas} starts per v, averages over {c.t_end - c.avg_from:g} t.u.)", b, be,
                                b=b, sigma=be))
    params = dict(h=c.h, t_end=c.t_end, average_from=c.avg_from, replicas=c.replicas,
                  initial="replica 0: docs/MODEL.md default; others broad random (wall phase, position, velocity ±0.2)")
    return FigureData("fig2", data, params, claims)
