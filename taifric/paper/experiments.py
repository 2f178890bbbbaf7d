"""Every experiment of the paper (docs/MODEL.md table), one function per figure.

Each ``figN(run, cfg, context)`` builds its ensemble (every parameter point a replica of
one :class:`taifric.Simulation`; a figure whose panels need another compiled model, e.g.
rotation on/off, or a second round that depends on the first, makes one more), and
returns a :class:`FigureData`: the arrays behind the figure (saved to ``data/figN.npz``),
its parameters, and its claims (one dict per claim of the paper, with our measured value,
its uncertainty and a verdict). Nothing here is tuned to the paper's numbers: the
verdict rules are stated in each claim's ``rule``.

``cfg`` is one entry of :data:`MODES` (``quick`` or ``full``); ``run(scenes, protocol,
**kw)`` runs one ensemble (the CLI's runner, which drives the progress bar).
"""
from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np

import taifric as tf

from . import analysis as A

ETA = 83.9
K = 0.42e4
DT = 2e-3


# ------------------------------------------------------------------ modes
def _quick():
    return dict(
        fig1=dict(h=[1.68, 1.64, 1.60], v=[0.005, 0.01, 0.015, 0.02, 0.03, 0.05, 0.08],
                  h_nu=[1.50, 1.53, 1.56, 1.59, 1.62, 1.65, 1.68], v_nu=[0.005, 0.01],
                  v_slow=0.005, v_fast=4.0, t_end=300.0, avg_from=100.0, rec=0.005, k0=4),
        fig2=dict(h=1.75, v=[0.05, 0.1, 0.2, 0.4], replicas=6, t_end=2500.0, avg_from=100.0,
                  rec=0.25, v_series=0.1),
        fig3=dict(h=[1.44, 1.48, 1.52, 1.56, 1.60, 1.64, 1.68], v=0.02, t_const=200.0, rec=0.02,
                  grid=np.linspace(0.80, 1.10, 13), refine=9, t_hold=100.0),
        fig4=dict(h=1.5, v=0.08, replicas=4, t_end=1500.0, t_from=200.0, rec=0.1),
        fig5=dict(h=[1.44, 1.46, 1.48, 1.51, 1.54, 1.56], replicas=3,
                  ramp=[0.01, 0.02, 0.03, 0.04], stage=900.0, window=600.0, k0=3),
        fig6=dict(h=1.46, v=0.02, replicas=16, t_end=1800.0, rec=0.05, window=300.0,
                  snaps=(1700.0, 1710.0), seed_replicas=6, t_seed=900.0,
                  variants=dict(replicas=4, t_end=1200.0), kicks=dict(replicas=8, chunk=25.0, eps=1e-9)),
        fig7=dict(h=1.46, replicas=8, ramp=[0.01, 0.02, 0.03, 0.04], stage=1200.0, window=600.0, rec=0.05, span=2.0,
                  t_hold=3000.0),
        fig8=dict(h=1.3, v=0.03, replicas=4, t_end=700.0, rec=0.5, snap=700.0, ramp_stage=350.0),
        fig9=dict(h=[1.68, 1.64, 1.60], v=[0.005, 0.01, 0.02, 0.04, 0.08], t_end=600.0, avg_from=200.0,
                  k0=3, ramp_v=0.05, de=0.0005, e_max=0.1, hold=60.0, window=40.0, ramp_replicas=1),
        fig10=dict(h=[1.56, 1.51, 1.46], replicas=2, ramp=[0.01, 0.02, 0.03, 0.05, 0.1, 0.2, 0.3, 0.4],
                   stage=900.0, window=600.0, k0=3),
        fig11=dict(h=[1.68, 1.64], v=[0.005, 0.0075, 0.01, 0.015, 0.02, 0.04, 0.08], kt=[0.005, 0.01, 0.02],
                   t_end=600.0, avg_from=200.0, k0=4),
    )


def _full():
    return dict(
        fig1=dict(h=[1.68, 1.64, 1.60], v=[0.0025, 0.005, 0.01, 0.015, 0.02, 0.03, 0.05, 0.08, 0.12, 0.2],
                  h_nu=list(np.round(np.arange(1.46, 1.701, 0.02), 3)), v_nu=[0.0025, 0.005],
                  v_slow=0.005, v_fast=4.0, t_end=2500.0, avg_from=500.0, rec=0.01, k0=4),
        fig2=dict(h=1.75, v=[0.02, 0.05, 0.1, 0.2, 0.4, 0.8], replicas=8, t_end=20000.0, avg_from=500.0,
                  rec=0.5, v_series=0.1),
        fig3=dict(h=list(np.round(np.arange(1.44, 1.70, 0.02), 3)), v=0.02, t_const=500.0, rec=0.01,
                  grid=np.linspace(0.80, 1.10, 25), refine=11, t_hold=500.0),
        fig4=dict(h=1.5, v=0.08, replicas=8, t_end=10000.0, t_from=500.0, rec=0.1),
        fig5=dict(h=[1.44, 1.46, 1.48, 1.50, 1.51, 1.52, 1.54, 1.55, 1.56, 1.58, 1.60], replicas=4,
                  ramp=[0.01 * (n + 1) for n in range(10)], stage=2500.0, window=1200.0, k0=3),
        fig6=dict(h=1.46, v=0.02, replicas=64, t_end=10000.0, rec=0.2, window=300.0,
                  snaps=(2400.0, 2410.0), seed_replicas=16, t_seed=5000.0,
                  variants=dict(replicas=16, t_end=5000.0), kicks=dict(replicas=32, chunk=25.0, eps=1e-9)),
        fig7=dict(h=1.46, replicas=32, ramp=[0.01 * (n + 1) for n in range(10)], stage=2500.0, window=1200.0, rec=0.1,
                  span=6.0, t_hold=10000.0),
        fig8=dict(h=1.3, v=0.03, replicas=16, t_end=5000.0, rec=0.5, snap=2500.0, ramp_stage=2500.0),
        fig9=dict(h=[1.68, 1.64, 1.60], v=[0.0025, 0.005, 0.01, 0.02, 0.04, 0.08, 0.16], t_end=2500.0,
                  avg_from=500.0, k0=3, ramp_v=0.05, de=0.0005, e_max=0.1, hold=200.0, window=120.0, ramp_replicas=4),
        fig10=dict(h=[1.56, 1.51, 1.46], replicas=4, ramp=[0.01 * (n + 1) for n in range(40)],
                   stage=2500.0, window=1200.0, k0=3),
        fig11=dict(h=[1.68, 1.64], v=[0.0025, 0.005, 0.01, 0.02, 0.04, 0.08], kt=[0.005, 0.01, 0.02],
                   t_end=2500.0, avg_from=500.0, k0=3),
    )


def _smoke():
    """Tiny sizes of every figure (tests of the pipeline only: numbers are not meaningful)."""
    q = _quick()
    q["fig1"].update(h_nu=[1.52, 1.60, 1.68], v=[0.005, 0.01, 0.02, 0.04], rec=0.02)
    q["fig2"].update(t_end=300.0, replicas=2)
    q["fig3"].update(h=[1.52, 1.64], grid=np.linspace(0.9, 1.1, 5), refine=3, t_hold=50.0)
    q["fig4"].update(t_end=600.0, replicas=2)
    q["fig5"].update(h=[1.46, 1.51, 1.56], replicas=2, stage=200.0, window=100.0, ramp=[0.01, 0.02, 0.03])
    q["fig6"].update(replicas=2, t_end=600.0, snaps=(500.0, 510.0), seed_replicas=2, t_seed=300.0,
                     variants=dict(replicas=2, t_end=300.0), kicks=dict(replicas=2, chunk=100.0, eps=1e-9))
    q["fig7"].update(replicas=2, stage=400.0, window=200.0, span=1.0, ramp=[0.01, 0.02, 0.03], t_hold=600.0)
    q["fig8"].update(replicas=1, t_end=240.0, snap=240.0, ramp_stage=240.0)
    q["fig9"].update(v=[0.01, 0.02, 0.04], e_max=0.01, de=0.005, hold=30.0, window=20.0)
    q["fig10"].update(replicas=1, stage=200.0, window=100.0, ramp=[0.01, 0.02, 0.03])
    q["fig11"].update(v=[0.01, 0.02, 0.04], kt=[0.01])
    return q


MODES = {"quick": _quick, "full": _full, "smoke": _smoke}
FIGURES = ("fig1", "fig2", "fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "fig10", "fig11")


def config(mode: str, overrides: dict | None = None) -> dict:
    """The settings of every figure in ``mode``; ``overrides`` {fig: {name: value}} replaces some."""
    d = MODES[mode]()
    for k, v in (overrides or {}).items():
        d[k].update(v)
    return {k: SimpleNamespace(**v) for k, v in d.items()}


def weight(particles: int, rotation: bool = False, tangential: bool = False) -> float:
    """Relative cost of one replica-step (measured: N=2 ~2x, N=10 ~15x N=1)."""
    w = {1: 1.0, 2: 2.0}.get(particles, 1.5 * particles)
    return w * (1.3 if (rotation or tangential) else 1.0)


def estimate(name: str, c) -> float:
    """Estimated cost of a figure (replica-steps × weight), for the progress bar's ETA."""
    s = lambda t: t / DT
    if name == "fig1":
        R = len(c.h) * len(c.v) + len(c.h_nu) * len(c.v_nu) + 3
        return R * s(c.t_end)
    if name == "fig2":
        return len(c.v) * c.replicas * s(c.t_end)
    if name == "fig3":
        n = len(c.h)
        return n * s(c.t_const) + n * (len(c.grid) + c.refine) * s(c.t_hold)
    if name == "fig4":
        return c.replicas * s(c.t_end)
    if name == "fig5":
        return 2 * len(c.h) * c.replicas * s(c.stage * len(c.ramp))
    if name == "fig6":
        return 2 * ((c.replicas + 2) * s(c.t_end) + c.seed_replicas * s(c.t_seed) + 2 * s(min(c.t_end, 1200.0)) + c.kicks["replicas"] * s(c.t_end)
                    + 2 * c.variants["replicas"] * s(c.variants["t_end"]))
    if name == "fig7":
        return 2 * (c.replicas + 1) * (s(c.stage * len(c.ramp)) + s(c.t_hold)) + 2 * 6 * s(c.t_hold / 2)
    if name == "fig8":
        return weight(10) * c.replicas * (s(c.t_end) + s(3 * c.ramp_stage))
    if name == "fig9":
        n_e = int(round(c.e_max / c.de)) + 1
        return 1.3 * (len(c.h) * len(c.v) * 2 * s(c.t_end) + len(c.h) * 2 * c.ramp_replicas * s(c.hold * n_e))
    if name == "fig10":
        return 2.6 * len(c.h) * c.replicas * s(c.stage * len(c.ramp))
    if name == "fig11":
        return 1.3 * 2 * len(c.h) * len(c.v) * len(c.kt) * s(c.t_end)
    return 0.0


# ------------------------------------------------------------------ results
@dataclasses.dataclass
class FigureData:
    name: str
    data: dict
    params: dict
    claims: list
    notes: list = dataclasses.field(default_factory=list)


def fmt(x, err=None, digits=3):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "n/a"
    s = f"{x:.{digits}g}"
    if err is not None and np.isfinite(err):
        s += f" ± {err:.2g}"
    return s


def claim(fig, text, paper, ours, value, err, verdict, reason, rule):
    assert verdict in ("reproduces", "partly", "does not"), verdict
    return dict(fig=fig, claim=text, paper=paper, ours=ours, value=_f(value), err=_f(err),
                verdict=verdict, reason=reason, rule=rule)


def _f(x):
    try:
        x = float(x)
    except (TypeError, ValueError):
        return float("nan")
    return x


def zero_verdict(F0, err, scale):
    """≈ 0: |F_0| within max(3σ, 0.1 × scale)."""
    if not np.isfinite(F0):
        return "does not"
    return "reproduces" if abs(F0) <= max(3 * err if np.isfinite(err) else 0, 0.1 * abs(scale)) else "does not"


def nonzero_verdict(F0, err, scale):
    """clearly > 0: F_0 − 3σ > 0.1 × scale."""
    if not np.isfinite(F0):
        return "does not"
    e = err if np.isfinite(err) else 0.0
    return "reproduces" if F0 - 3 * e > 0.1 * abs(scale) else "does not"


#: The model is symmetric under a half-turn plus a Galilean boost (docs/MODEL.md: swaps the walls), which maps a
#: locking state V/v = r to 1 − r with the same ⟨F⟩ and ⟨N⟩. So the paper's 2/3 state and our 1/3 state are
#: the same state seen from the other wall (as V = 0 and V = v are for one particle); claims count both.
LOCK23 = ("2/3", "1/3")
LOCK37 = ("3/7", "4/7")


def mirror_label(label):
    v = A.label_value(label)
    return label if not np.isfinite(v) else A.fraction_name(1 - v)


def _frac_of(labels, targets):
    labels = list(labels)
    n = max(len(labels), 1)
    k = sum(l in targets for l in labels)
    p = k / n
    return p, math.sqrt(max(p * (1 - p), 1.0 / n) / n), k


def broad_scenes(base, count, seed, speed=0.2):
    """``count`` replicas of ``base`` with broadly random starts (wall phase, positions,
    velocities): :func:`analysis.broad_initial`."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        p, v, s = A.broad_initial(base.particles, base.height, base.length, rng, speed)
        out.append(base.replace(initial=tf.InitialState.make(p, v), upper_offset=s, stream=k))
    return out


def _sub(times, series, t0, t1, max_points=4000):
    m = (times >= t0) & (times <= t1)
    idx = np.nonzero(m)[0]
    if len(idx) > max_points:
        idx = idx[:: int(math.ceil(len(idx) / max_points))]
    return times[idx], series[idx]


def _labels_of(ratios, tol=0.02):
    return np.array(A.identify_fraction(ratios, tol), dtype=object)


def _ok(res):
    return np.array([s == "ok" for s in res.status])


def _state_summary(labels):
    fr = A.final_state_fractions(labels)
    return ", ".join(f"{k}: {p:.0%}" for k, (p, e, n) in fr.items())


# ------------------------------------------------------------------ Fig 1
def fig1(run, c, context):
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
    labels = _labels_of(ratio)
    t = res.times
    claims = []
    data = dict(h=H, v=Vw, role=role, F=F, N=N, mu=mu, ratio=ratio, F_max=res.stage_F_max[:, -1])
    # 1b: periodic F(t)
    rb = int(np.nonzero(role == 2)[0][0])
    Fser = res.series["F"][rb, :, 0]
    win = t >= c.avg_from
    per = []
    P = 1 / 0.02
    for k in range(int((c.t_end - c.avg_from) / P) - 1):
        a = (t >= c.avg_from + k * P) & (t < c.avg_from + (k + 1) * P)
        b = (t >= c.avg_from + (k + 1) * P) & (t < c.avg_from + (k + 2) * P)
        n = min(a.sum(), b.sum())
        if n > 10:
            per.append(np.corrcoef(Fser[a][:n], Fser[b][:n])[0, 1])
    per = np.array(per)
    tb, Fb = _sub(t, Fser, c.t_end - 3 * P, c.t_end)
    data.update(b_t=tb, b_F=Fb)
    pv = float(per.mean()) if len(per) else np.nan
    claims.append(claim("1b", "F(t) at h=1.56, v=0.02 is periodic in time", "periodic",
                        f"period-to-period correlation {fmt(pv, per.std() if len(per) > 1 else None, 6)}",
                        pv, per.std() if len(per) > 1 else np.nan,
                        "reproduces" if pv > 0.99 else ("partly" if pv > 0.9 else "does not"),
                        "" if pv > 0.99 else "F(t) not repeating each wall period",
                        "correlation of F over consecutive wall periods > 0.99"))
    # 1c: <F> ∝ v, F_0 ≈ 0; trapped
    F0s = {}
    for h in c.h:
        m = (role == 0) & (H == h)
        F0, e, slope = A.extrapolate_zero(Vw[m], F[m], k=c.k0)
        b, be, _ = A.power_law(Vw[m][np.argsort(Vw[m])][:c.k0 + 1], F[m][np.argsort(Vw[m])][:c.k0 + 1])
        scale = float(np.interp(0.02, np.sort(Vw[m]), F[m][np.argsort(Vw[m])]))
        F0s[h] = (F0, e, slope, scale, b, be)
        v = zero_verdict(F0, e, scale)
        claims.append(claim("1c", f"h={h}: ⟨F⟩ ∝ v, F_0 = lim ⟨F⟩ ≈ 0", "F_0 ≈ 0 (∝ v)",
                            f"F_0 = {fmt(F0, e)} (⟨F⟩(0.02) = {scale:.3g}); small-v exponent {fmt(b, be)}",
                            F0, e, v, "" if v == "reproduces" else "intercept clearly nonzero",
                            "|F_0| <= max(3σ, 0.1 ⟨F⟩(v=0.02)); F_0 from a line through the "
                            f"{c.k0} smallest v"))
    data["F0"] = np.array([F0s[h][:2] for h in c.h])
    m = role == 0
    lab = list(labels[m])
    trapped = sum(l in ("0", "1") for l in lab)
    lower = lab.count("0")
    p = trapped / len(lab)
    claims.append(claim("1c", "particle trapped, V = 0 (h < h_c)", "V = 0",
                        f"{trapped}/{len(lab)} runs trapped ({lower} lower wall V=0, {lab.count('1')} upper "
                        f"wall V=v); states: {_state_summary(lab)}", p, math.sqrt(p * (1 - p) / len(lab)),
                        "reproduces" if p == 1 else ("partly" if p > 0.5 else "does not"),
                        "" if p == 1 else "some runs not trapped",
                        "V/v within 0.02 of 0 (lower trap) or 1 (upper trap, same ⟨F⟩ by symmetry)"))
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
    ok0 = all(abs(a) <= max(3 * b, 0.1 * abs(ms)) for (a, b), ms in zip(mus, mu_02))
    claims.append(claim("1d", "μ = ⟨F⟩/⟨N⟩ → 0 as v → 0", "μ → 0",
                        "μ_0 = " + ", ".join(f"{fmt(a, b)} (h={h})" for (a, b), h in zip(mus, c.h)),
                        float(np.max(np.abs(mus[:, 0]))), float(np.max(mus[:, 1])),
                        "reproduces" if ok0 else "does not", "" if ok0 else "μ intercept nonzero",
                        "every |μ_0| <= max(3σ, 0.1 μ(v=0.02)) (line through the smallest v)"))
    claims.append(claim("1d", "μ curves for the three h overlap at small v", "overlap",
                        f"relative spread of μ(v=0.01) over h: {spread:.2f} (μ = "
                        + ", ".join(f"{x:.3g}" for x in mu_small) + ")", spread, np.nan,
                        "reproduces" if spread < 0.2 else ("partly" if spread < 0.4 else "does not"),
                        "" if spread < 0.2 else "μ differs between heights by more than 20 %",
                        "std/mean of μ over h at v=0.01 < 0.2 (partly < 0.4)"))
    data["mu0"] = mus
    # 1e: nu grows as h falls
    nu = []
    for h in c.h_nu:
        mm = (role == 1) & (H == h)
        o = np.argsort(Vw[mm])
        nu.append(F[mm][o][0] / Vw[mm][o][0])
    nu = np.array(nu)
    data.update(nu_h=np.array(c.h_nu), nu=nu)
    steps = np.diff(nu[np.argsort(c.h_nu)])  # as h rises
    frac = float(np.mean(steps < 0))
    claims.append(claim("1e", "ν = ⟨F⟩/v (small v) grows as h falls", "ν grows as h falls",
                        f"ν(h={min(c.h_nu)}) = {nu[np.argmin(c.h_nu)]:.3g}, ν(h={max(c.h_nu)}) = "
                        f"{nu[np.argmax(c.h_nu)]:.3g}; {frac:.0%} of steps in h monotone", frac, np.nan,
                        "reproduces" if frac == 1 else ("partly" if frac >= 0.7 else "does not"),
                        "" if frac == 1 else "ν not monotone in h",
                        f"ν at v={min(c.v_nu)} decreases at every step of h"))
    # 1f: trajectories
    shifts = []
    for k, r in enumerate(np.nonzero(role == 3)[0]):
        v = Vw[r]
        P = 1 / v
        pos = res.series["position"][r]
        m = (t >= c.t_end - P) & (t <= c.t_end)
        x, y = pos[m, 0], pos[m, 1]
        if labels[r] == "1":  # upper-wall trap: frame of the upper wall, half-turned
            xr = (x - (0.2505 + v * t[m]) - 1.0) % 1.0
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
    ok = abs(s0) < 0.005 and s1 > 0.005 + 3 * abs(s0)
    claims.append(claim("1f", "slip trajectory symmetric about x=1.5 at small v, shifted right at large v",
                        "symmetric at v≈0.005; shifted at v≈4",
                        f"midpoint shift {s0:+.3f} at v={c.v_slow}, {s1:+.3f} at v={c.v_fast} "
                        f"(traps: {labels[role == 3][0]}, {labels[role == 3][1]})", s1, np.nan,
                        "reproduces" if ok else "does not",
                        "" if ok else "asymmetry not as described",
                        "midpoint of the x range over one period: |shift| < 0.005 at small v, > 0.005 + 3|small-v shift| at large v (lower-wall frame)"))
    params = dict(particles=1, t_end=c.t_end, average_from=c.avg_from, dt=res.run["dt"],
                  integrator=res.run["integrator"], initial="docs/MODEL.md default (x=1.05, y=h/2, v=(-0.05,-0.05))")
    context["fig1"] = dict(F=F, H=H, v=Vw, role=role)
    return FigureData("fig1", data, params, claims)


# ------------------------------------------------------------------ Fig 2
def fig2(run, c, context):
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
        st = np.where(np.abs(zk - 0.8) < 0.06, -1, np.where(np.abs(zk - (c.h - 0.8)) < 0.06, 1, 0))
        seq = st[st != 0]
        sw = int(np.sum(seq[1:] != seq[:-1])) if len(seq) else 0
        sw_all.append(sw)
        levels.append((np.mean(st == -1), np.mean(st == 1)))
    levels = np.array(levels)
    sw_all = np.array(sw_all)
    zero_F = int(np.sum(np.abs(F) < 1e-9))
    ts, zs = _sub(t, z, 0, min(c.t_end, 1500.0))
    _, Fs = _sub(t, Fser, 0, min(c.t_end, 1500.0))
    data = dict(v=vv, F=F, v_grid=np.array(c.v), F_mean=mean, F_sem=sem, exponent=np.array([b, be, a]),
                a_t=ts, a_z=zs, b_F=Fs, switches=sw_all, levels=levels)
    claims = []
    rate = sw_all / (c.t_end / 1000)
    both = (levels[:, 0] > 0.1) & (levels[:, 1] > 0.1)
    p = float(np.mean((sw_all >= 2) & both))
    claims.append(claim("2a,b", "h=1.75: z(t) switches intermittently between z≈0.8 and z≈0.95",
                        "intermittent switching",
                        f"{p:.0%} of {len(scenes)} runs switch (≥2 switches, both levels >10 % of time); "
                        f"median {np.median(rate):.1f} switches per 1000 t.u.; "
                        f"{zero_F} runs with ⟨F⟩ = 0 (stuck at one wall)", p, math.sqrt(p * (1 - p) / len(scenes)),
                        "reproduces" if p >= 0.5 else ("partly" if p > 0 else "does not"),
                        "" if p >= 0.5 else "most runs do not switch between the two levels",
                        "≥ half of the runs switch at least twice and spend >10 % at each level"))
    d = abs(b - 2)
    if be > 0.25:  # inconclusive: the error bar alone spans exponents 1.5-2.5
        v = "partly" if d <= 2 * be else "does not"
    else:
        v = "reproduces" if d <= 2 * be else ("partly" if d <= 0.5 else "does not")
    claims.append(claim("2c", "⟨F⟩ ∝ v² at h=1.75 (Bagnold-like)", "exponent 2",
                        f"exponent {fmt(b, be)} over v ∈ [{min(c.v)}, {max(c.v)}] "
                        f"({c.replicas} starts per v, averages over {c.t_end - c.avg_from:g} t.u.)", b, be, v,
                        "" if v == "reproduces" else (f"inconclusive: σ = {be:.2f} > 0.25" if be > 0.25 and d <= 2 * be
                                                      else f"fitted exponent {b:.2f}, not 2"),
                        "|b − 2| <= 2σ with σ <= 0.25 (σ > 0.25: at best partly; |b − 2| <= 0.5: partly); "
                        "weighted log-log fit of the mean over starts"))
    params = dict(h=c.h, t_end=c.t_end, average_from=c.avg_from, replicas=c.replicas,
                  initial="replica 0: docs/MODEL.md default; others broad random (wall phase, position, velocity ±0.2)")
    return FigureData("fig2", data, params, claims)


# ------------------------------------------------------------------ Fig 3
def fig3(run, c, context):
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
        stuck = (np.abs(Xf - np.array([w[2] for w in who])) < 0.5) & (np.abs(Vf) < 1e-3) & _ok(res)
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
    v = "reproduces" if mx <= 0.05 else ("partly" if mx <= 0.15 else "does not")
    claims.append(claim("3a", "F_c (constant force) = F_m (max of F(t) at v=0.02)", "F_c = F_m",
                        f"max |F_c − F_m|/F_m = {mx:.3f} over {len(H)} heights (F_c resolution "
                        f"±{np.nanmax(Fc_err / Fc):.3f}); non-monotone stick/slip grid points: {sum(nonmono)}",
                        mx, float(np.nanmax(Fc_err / Fc)), v, "" if v == "reproduces" else "F_c and F_m differ",
                        "every |F_c − F_m| <= 5 % of F_m (partly 15 %)"))
    o = np.argsort(H)
    dec = bool(np.all(np.diff(Fc[o]) < 0))
    claims.append(claim("3a", "F_c falls monotonically with h", "monotone decrease",
                        f"F_c = {Fc[o][0]:.3g} at h={H[o][0]} … {Fc[o][-1]:.3g} at h={H[o][-1]}; "
                        f"monotone: {dec}", Fc[o][-1], Fc_err[o][-1], "reproduces" if dec else "does not",
                        "" if dec else "F_c not monotone in h", "F_c decreases at every step of h"))
    slope = np.polyfit(H[np.isfinite(mus)], mus[np.isfinite(mus)], 1)[0]
    pos = bool(np.all(mus[np.isfinite(mus)] > 0))
    v = "reproduces" if pos and slope < 0 else ("partly" if pos else "does not")
    claims.append(claim("3b", "μ_s = F_c/N slightly decreasing with h, nonzero", "nonzero, slightly decreasing",
                        f"μ_s from {np.nanmin(mus):.3f} to {np.nanmax(mus):.3f}; slope dμ_s/dh = {slope:.3g}",
                        float(np.nanmean(mus)), float(np.nanstd(mus)), v,
                        "" if v == "reproduces" else "μ_s increases with h" if pos else "μ_s not positive",
                        "all μ_s > 0 and linear slope in h < 0"))
    params = dict(v_const=c.v, t_const=c.t_const, t_hold=c.t_hold, wall_mass=5.0,
                  method="F_ex grid (×F_m) then a refined grid between the last stuck and first slipping; "
                         "each force run starts from the constant-velocity state where F first reaches F_ex "
                         "(rising branch), all velocities 0; stuck = |ΔX| < 0.5 and |Ẋ| < 1e-3 at t_hold")
    context["fig3"] = dict(h=H, mu_s=mus)
    return FigureData("fig3", data, params, claims)


# ------------------------------------------------------------------ Fig 4
def fig4(run, c, context):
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
    ts, us = _sub(t, res.series["pull"][0, :, 0] - res.series["X"][0, :, 0], 0, c.t_end)
    data = dict(t=ts, u=us, slips=allev, per_replica=np.array(per_rep))
    claims = []
    n_slip = int(np.sum(np.array(per_rep) > 0))
    claims.append(claim("4b", "spring drive (M=5, k=5, v=0.08, h=1.5): stick-slip", "stick-slip",
                        f"{n_slip}/{len(scenes)} runs stick-slip, {len(dX)} slips after t={c.t_from:g}",
                        n_slip / len(scenes), np.nan, "reproduces" if n_slip == len(scenes) else
                        ("partly" if n_slip else "does not"), "" if n_slip == len(scenes) else "no slips in some runs",
                        "slips (Ẋ > 3v) in every run"))
    ok = np.isfinite(m) and abs(m - 21) <= max(2 * (s if np.isfinite(s) else 0), 2.1)
    claims.append(claim("4b", "each slip advances the wall by ΔX ≈ 21", "ΔX ≈ 21",
                        f"ΔX = {fmt(m, s)} (mean ± std over {len(dX)} slips)", m, s,
                        "reproduces" if ok else ("partly" if np.isfinite(m) and abs(m - 21) < 6 else "does not"),
                        "" if ok else f"mean slip {m:.3g}", "|⟨ΔX⟩ − 21| <= max(2 std, 10 %)"))
    params = dict(h=c.h, v=c.v, wall_mass=5.0, spring=5.0, t_end=c.t_end,
                  slip_rule="Ẋ > 3 v, merged within 5 t.u.")
    return FigureData("fig4", data, params, claims)


# ------------------------------------------------------------------ N=2 helpers
def _paper_two(h, velocity, **kw):
    return tf.Scene(particles=2, height=h, velocity=velocity, **kw)


def _ramp_ensemble(run, c, seed, **kw):
    scenes, hh, ic = [], [], []
    for i, h in enumerate(c.h):
        b = _paper_two(h, tuple(c.ramp), **kw)
        sc = [b] + broad_scenes(b, c.replicas - 1, seed=seed + i)
        scenes += sc
        hh += [h] * len(sc)
        ic += list(range(len(sc)))
    res = run(scenes, tf.Protocol(stage_duration=c.stage, stage_discard=c.stage - c.window))
    return res, np.array(hh), np.array(ic)


def _F0_table(res, hh, k0, labels):
    """F_0 and N_0 per replica: a line through the (up to) k0 smallest-v stages that are in one
    locking state: the most common named state over the ramp (ties: the one at smaller v). Stages
    in other states (transients, 'other') are left out. Returns [R, 5]: F_0, σ, N_0, σ_N, stages used."""
    v = res.stage_velocity
    out = []
    for r in range(len(hh)):
        lab = list(labels[r])
        named = [l for l in lab if l not in ("other", "n/a")]
        best = max(named, key=lambda l: (named.count(l), -lab.index(l))) if named else None
        use = np.array([l == best for l in lab])
        if use.sum() < 2:
            out.append((np.nan, np.nan, np.nan, np.nan, int(use.sum())))
            continue
        vv, FF, NN = v[r][use][:k0], res.stage_F_mean[r][use][:k0], res.stage_N_mean[r][use][:k0]
        F0, e, _ = A.extrapolate_zero(vv, FF)
        N0, eN, _ = A.extrapolate_zero(vv, NN)
        out.append((F0, e, N0, eN, len(vv)))
    return np.array(out, float)


def _state_of_fit(labels_r):
    lab = list(labels_r)
    named = [l for l in lab if l not in ("other", "n/a")]
    return max(named, key=lambda l: (named.count(l), -lab.index(l))) if named else "none"


# ------------------------------------------------------------------ Fig 5
def fig5(run, c, context):
    res, hh, ic = _ramp_ensemble(run, c, seed=500)
    v = res.stage_velocity[0]
    ratio = res.stage_V[:, :, 0] / v[None, :]
    labels = np.array([A.identify_fraction(r) for r in ratio], dtype=object)
    tab = _F0_table(res, hh, c.k0, labels)
    data = dict(h=hh, ic=ic, v=v, F=res.stage_F_mean, N=res.stage_N_mean, ratio=ratio, F0=tab[:, 0],
                F0_err=tab[:, 1], N0=tab[:, 2])
    claims = []
    scale = res.stage_F_mean[:, 0]

    def at(h):
        m = hh == h
        p = np.nonzero(m & (ic == 0))[0][0]
        return p, m

    for h in (1.56,):
        if h in c.h:
            p, m = at(h)
            v_ = zero_verdict(tab[p, 0], tab[p, 1], res.stage_F_mean[p, 1])
            claims.append(claim("5a", f"N=2, h={h}: ⟨F⟩ ∝ v (F_0 ≈ 0)", "F_0 ≈ 0",
                                f"F_0 = {fmt(tab[p, 0], tab[p, 1])} (paper start); over starts "
                                f"{fmt(np.nanmean(tab[m, 0]), np.nanstd(tab[m, 0]))}; V/v states "
                                f"{_state_summary(labels[m, 0])}", tab[p, 0], tab[p, 1], v_,
                                "" if v_ == "reproduces" else "nonzero intercept",
                                f"|F_0| <= max(3σ, 0.1 ⟨F⟩(v={v[1]})), line through {c.k0} smallest v"))
    for h in (1.51, 1.46):
        if h in c.h:
            p, m = at(h)
            v_ = nonzero_verdict(tab[p, 0], tab[p, 1], res.stage_F_mean[p, 1])
            nz = sum(nonzero_verdict(tab[q, 0], tab[q, 1], res.stage_F_mean[q, 1]) == "reproduces"
                     for q in np.nonzero(m)[0])
            if v_ != "reproduces" and nz:
                v_ = "partly"
            claims.append(claim("5a", f"N=2, h={h}: nonzero F_0", "F_0 > 0",
                                f"F_0 = {fmt(tab[p, 0], tab[p, 1])} (paper start, fitted in state "
                                f"{_state_of_fit(labels[p])} on {int(tab[p, 4])} stages; V/v by stage "
                                f"{' '.join(labels[p])}; ⟨F⟩(v={v[0]:g}) = {res.stage_F_mean[p, 0]:.3g} at "
                                f"V/v = {ratio[p, 0]:.2f}); {nz}/{m.sum()} starts with F_0 > 0", tab[p, 0], tab[p, 1],
                                v_, "" if v_ == "reproduces" else "F_0 not clearly above 0 with the paper's start",
                                "F_0 − 3σ > 0.1 ⟨F⟩(v=0.02); line through the smallest-v stages of the ramp's "
                                "most common locking state (transient stages left out)"))
    # 5b: h_c2
    sig = []
    for h in c.h:
        p, _ = at(h)
        sig.append(nonzero_verdict(tab[p, 0], tab[p, 1], res.stage_F_mean[p, 1]) == "reproduces")
    sig = np.array(sig)
    H = np.array(c.h)
    hc2 = float(H[sig].max()) if sig.any() else np.nan
    above = H[~sig]
    hc2_hi = float(above[above > hc2].min()) if np.isfinite(hc2) and np.any(above > hc2) else np.nan
    est = 0.5 * (hc2 + hc2_hi) if np.isfinite(hc2_hi) else hc2
    err = 0.5 * (hc2_hi - hc2) if np.isfinite(hc2_hi) else np.nan
    clean = np.isfinite(hc2) and bool(np.all(sig[H <= hc2]))
    v_ = "reproduces" if np.isfinite(est) and abs(est - 1.55) <= max(err, 0.02) and clean else \
        ("partly" if np.isfinite(est) else "does not")
    claims.append(claim("5b", "F_0 > 0 below h_c2 ≈ 1.55 (paper start)", "h_c2 ≈ 1.55",
                        f"h_c2 ≈ {fmt(est, err)}; F_0 > 0 at h = {list(H[sig])}", est, err, v_,
                        "" if v_ == "reproduces" else "F_0 > 0 region differs from h < 1.55",
                        "h_c2 = midpoint between the largest h with F_0 > 0 and the next h; within 0.02 of 1.55"))
    # 5c: mu_k < mu_s
    mu_k = np.array([tab[at(h)[0], 0] / tab[at(h)[0], 2] for h in c.h])
    data["mu_k"] = mu_k
    f3 = context.get("fig3")
    if f3 is not None:
        mu_s = np.interp(H, f3["h"], f3["mu_s"], left=np.nan, right=np.nan)
        data["mu_s"] = mu_s
        m = np.isfinite(mu_s) & sig
        if m.any():
            ok = bool(np.all(mu_k[m] < mu_s[m]))
            ours = ", ".join(f"h={h}: μ_k={a:.3f} vs μ_s={b:.3f}" for h, a, b in zip(H[m], mu_k[m], mu_s[m]))
            claims.append(claim("5c", "kinetic μ_k = F_0/N_0 < static μ_s (Fig 3b)", "μ_k < μ_s", ours,
                                float(np.nanmax(mu_k[m] / mu_s[m])), np.nan, "reproduces" if ok else "does not",
                                "" if ok else "μ_k ≥ μ_s somewhere", "μ_k < μ_s at every h with F_0 > 0"))
        else:
            claims.append(claim("5c", "kinetic μ_k < static μ_s", "μ_k < μ_s", "no h with F_0 > 0 to compare",
                                np.nan, np.nan, "does not", "no kinetic friction found", "needs F_0 > 0"))
    else:
        claims.append(claim("5c", "kinetic μ_k < static μ_s", "μ_k < μ_s",
                            f"μ_k = {', '.join(f'{x:.3f}' for x in mu_k)} (fig3 not run: no μ_s)", np.nan, np.nan,
                            "partly", "μ_s not computed in this run (run fig3 too)", "needs fig3"))
    params = dict(ramp=list(c.ramp), stage=c.stage, window=c.window, replicas_per_h=c.replicas,
                  initial="replica 0 per h: paper start (x=1.05, 2.102; y=h/2; v=(-0.05,-0.05)); others broad random")
    return FigureData("fig5", data, params, claims)


# ------------------------------------------------------------------ Fig 6
def _kick(h, v, **kw):
    return tf.Scene(particles=2, height=h, velocity=v, initial=tf.InitialState.make(
        [[1.05, h / 2], [2.102, h / 2]], [[2 * v / 3, 0.0], [2 * v / 3, 0.0]]), **kw)


def _window_labels(res, v, window):
    out, rats = [], []
    for r in range(res.replicas):
        _, rat = A.window_ratios(res.times, res.series["position"][r, :, 0], v, window)
        rats.append(rat)
        out.append(A.identify_fraction(rat) if len(rat) else [])
    return out, rats


def _seed_test(run, res, scenes, r, v, window, count, t_end, rec):
    """Start ``count`` replicas (perturbation 1e-3) from replica r's final state (in 2/3) and
    measure whether they stay in 2/3 in every window."""
    y = res.final_state[r]
    ini = tf.InitialState.make([[y[0], y[1]], [y[6], y[7]]], [[y[2], y[3]], [y[8], y[9]]], wall_position=y[12])
    b = scenes[r].replace(initial=ini, velocity=v)
    sc = tf.replicate(b, count, perturb=1e-3, seed=601)
    rs = run(sc, tf.Protocol(t_end=t_end, average_from=t_end / 2), record=("position",), record_every=rec)
    sl, _ = _window_labels(rs, v, window)
    stay = sum(len(l) > 0 and all(x in LOCK23 for x in l) for l in sl)
    p = stay / len(sl)
    cl = claim("6/7", f"a run started in the 2/3 state stays in it (v={v:g})", "stable (multistable states)",
               f"{stay}/{len(sl)} runs seeded from a 2/3 state (perturbation 1e-3) stay for {t_end:g} t.u.; "
               f"windows: {'; '.join(' '.join(l) for l in sl[:4])}", p,
               math.sqrt(max(p * (1 - p), 1 / len(sl)) / len(sl)),
               "reproduces" if p >= 0.9 else ("partly" if p > 0 else "does not"),
               "" if p >= 0.9 else "the 2/3 state decays", "≥ 90 % stay in 2/3 (or 1/3) in every window")
    return cl, np.array([" ".join(l) for l in sl], dtype=str)


def kicked(run, scenes, t_total, chunk, eps, rec, seed=0):
    """Runs with tiny random kicks: the ensemble advances ``chunk`` time units at a time and
    every replica's positions and velocities get a uniform ±eps perturbation (its own seeded
    stream) between chunks. Breaks the mirror-symmetric saddles by noise instead of by
    floating-point rounding. Returns (times [T], positions [R, T, 2N], V [R, N] over the second half)."""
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


def fig6(run, c, context):
    base = _paper_two(c.h, c.v)
    scenes = [base, _kick(c.h, c.v)] + broad_scenes(base, c.replicas, seed=600)
    res = run(scenes, tf.Protocol(t_end=c.t_end, average_from=c.t_end / 2), record=("position", "gap"),
              record_every=c.rec, collisions=True)
    t = res.times
    labs, rats = _window_labels(res, c.v, c.window)
    final = [l[-1] if len(l) else "n/a" for l in labs]
    life = A.lifetimes(labs, c.window)
    fr = A.final_state_fractions(final)
    ncoll = np.array([int(np.sum(e[:, 2] > 0)) if len(e) else 0 for e in res.events])
    data = dict(t=t[:: max(1, len(t) // 6000)], x1=res.series["position"][0, :: max(1, len(t) // 6000), 0],
                x2=res.series["position"][0, :: max(1, len(t) // 6000), 2],
                window_ratio=np.array([r for r in rats]), final=np.array(final, dtype=str), collisions=ncoll,
                V_over_v=res.V[:, 0] / c.v)
    gap0 = res.series["gap"][0, :, 0]
    tc = float(t[np.argmin(gap0)]) if gap0.min() < 0 else c.t_end - 150  # around the deepest collision
    tc = min(max(tc, 150.0), c.t_end - 150)
    tg, dg = _sub(t, gap0, tc - 150, tc + 150, 6000)
    data.update(d_t=tg, d=dg)
    for k, ts in enumerate(c.snaps):
        i = int(np.argmin(np.abs(t - ts)))
        data[f"snap{k}"] = res.series["position"][0, i]
        data[f"snap{k}_t"] = np.array(t[i])
    claims = []
    p0 = final[0]
    ratio0 = float(res.V[0, 0] / c.v)
    claims.append(claim("6a", "paper start, h=1.46, v=0.02: V ≈ 0.0133 = (2/3) v", "V/v = 2/3",
                        f"paper start: V/v = {ratio0:.3f} over the second half ({p0} in the last window); "
                        f"window states {' '.join(labs[0])}", ratio0, np.nan,
                        "reproduces" if p0 in LOCK23 else "does not",
                        "" if p0 in LOCK23 else f"the paper's start ends in state {p0}",
                        f"V/v of the last {c.window:g}-t.u. window within 0.02 of 2/3 or its mirror 1/3"))
    p23 = _frac_of(final, LOCK23)
    l23 = life.get("2/3") or life.get("1/3")
    ever = sum(any(x in LOCK23 for x in l) for l in labs)
    life_s = ", ".join(f"{k}: mean {d['mean']:.0f} t.u. ({d['runs']} runs, {d['censored']} to the end)"
                       for k, d in life.items())
    v_ = "reproduces" if p23[0] >= 0.25 else ("partly" if ever else "does not")
    claims.append(claim("6/7", "the (2/3) v locking state exists (ensemble of broad starts)", "exists",
                        f"final states over {len(final)} starts: {_state_summary(final)}; 2/3 or 1/3 seen in "
                        f"{ever} runs; lifetimes: {life_s}", p23[0], p23[1], v_,
                        "" if v_ == "reproduces" else ("2/3 appears only transiently or rarely" if ever else
                                                       "no run locks at 2/3"),
                        f"≥ 25 % of runs end in 2/3 or 1/3 (mirror) (partly: any window there); windows of {c.window:g} t.u."))
    nc = ncoll[0] / (c.v * c.t_end)
    claims.append(claim("6b", "mutual collisions (d < 0) recur in the locked state", "d < 0 at collisions",
                        f"paper start: {ncoll[0]} collisions ({nc:.2f} per wall period); all runs: median "
                        f"{np.median(ncoll):.0f}", nc, np.nan,
                        "reproduces" if ncoll[0] > 0 and p0 in LOCK23 else ("partly" if ncoll[0] > 0 else "does not"),
                        "" if ncoll[0] > 0 and p0 in LOCK23 else
                        ("collisions occur, but not in the 2/3 state" if ncoll[0] > 0 else "no collisions"),
                        "collision events recorded for the paper's start, in the 2/3 state"))
    # seeded: start in 2/3 if found
    seeds = [r for r, f in enumerate(final) if f in LOCK23]
    notes = []
    if seeds:
        cl, sl = _seed_test(run, res, scenes, seeds[0], c.v, c.window, c.seed_replicas, c.t_seed, c.rec * 4)
        data["seed_labels"] = sl
        claims.append(cl)
    else:
        claims.append(claim("6/7", "a run started in the 2/3 state stays in it", "stable",
                            "no run of the ensemble ended in 2/3, so none could seed the test; a start kicked "
                            f"to v_x = 2v/3 (replica 1) ended in {final[1]}", 0.0, np.nan, "does not",
                            "the 2/3 state was not found", "needs a run in the 2/3 state"))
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
    cshift = 0.2505 + 3.0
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
    kdev = int(np.argmax(dev > 1e-6)) if np.any(dev > 1e-6) else -1
    Vo, Vm = rm.V[0, 0] / c.v, rm.V[1, 0] / c.v
    near = int(np.sum(amin < 1e-6))
    claims.append(claim("6/7", "(not in the paper) mirror symmetry: starts funnel into a self-symmetric state whose "
                        "breaking is decided by rounding", "—",
                        f"{near}/{len(scenes)} runs come within 1e-6 of a self-mirror-symmetric state (median time "
                        f"{np.median(tmin[amin < 1e-6]) if near else np.nan:.0f}); the paper start and its exact mirror image "
                        f"agree to 1e-6 until t = {tt[kdev] if kdev >= 0 else np.nan:.1f}, then end at V/v = {Vo:.3f} and "
                        f"{Vm:.3f} (exact symmetry: {1 - Vo:.3f})", near / len(scenes), np.nan,
                        "reproduces" if True else "", "",
                        "diagnostic: asymmetry |y1 + y2 − h| + dist(x1 + x2 − s − vt, ℤ) < 1e-6 at some record"))
    claims[-1]["verdict"] = "partly"
    claims[-1]["reason"] = ("not a claim of the paper: explains why broad starts do not sample the states "
                            "independently (one symmetric saddle, its side chosen by floating-point rounding)")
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
    p23k = _frac_of(kfin, LOCK23)
    klife_s = ", ".join(f"{k_}: mean {d['mean']:.0f} t.u. ({d['runs']} runs, {d['censored']} to the end)"
                        for k_, d in klife.items())
    v_ = "reproduces" if p23k[0] >= 0.25 else ("partly" if kever else "does not")
    claims.append(claim("6/7", f"the 2/3 state under noise (paper start, ±{kc['eps']:g} kicks every {kc['chunk']:g} t.u.)",
                        "exists", f"final states over {len(kfin)} noisy runs: {_state_summary(kfin)}; 2/3 or 1/3 seen in {kever}; "
                        f"lifetimes: {klife_s}", p23k[0], p23k[1], v_,
                        "" if v_ == "reproduces" else ("2/3 only transient under noise" if kever else
                                                       "no noisy run reaches 2/3"),
                        f"≥ 25 % of noisy runs end in 2/3 or 1/3 (partly: any window there)"))
    # variants
    vc = c.variants
    var = {}
    sel = scenes[: vc["replicas"]]
    for name, kw, mk in (("clamp", dict(), lambda s: s.replace(clamp=True)),
                         ("dt=1e-3", dict(dt=1e-3), lambda s: s)):
        rv = run([mk(s) for s in sel], tf.Protocol(t_end=vc["t_end"], average_from=vc["t_end"] / 2),
                 record=("position",), record_every=c.rec * 4, **kw)
        lv, _ = _window_labels(rv, c.v, c.window)
        var[name] = [l[-1] if len(l) else "n/a" for l in lv]
    data["variants"] = np.array([f"{k}: " + ",".join(v) for k, v in var.items()], dtype=str)
    base_final = final[: vc["replicas"]]
    vs = "; ".join(f"{k}: {_state_summary(v)}" for k, v in var.items())
    any23 = any(x in LOCK23 for v in var.values() for x in v)
    claims.append(claim("6/7", "model variants (clamped normal force, dt = 1e-3) reach the 2/3 state",
                        "(not in paper: robustness)", f"same {vc['replicas']} starts, {vc['t_end']:g} t.u.: "
                        f"default {_state_summary(base_final)}; {vs}",
                        float(sum(x in LOCK23 for v in var.values() for x in v)), np.nan,
                        "reproduces" if any23 else "does not",
                        "" if any23 else "no variant locks at 2/3 either",
                        "any variant run ends in 2/3 or 1/3"))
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


# ------------------------------------------------------------------ Fig 7
def fig7(run, c, context):
    base = _paper_two(c.h, tuple(c.ramp))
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
    claims.append(claim("7a", "V = (2/3) v over the ramp (paper start)", "V/v = 2/3 for all v",
                        f"paper start by stage: {' '.join(labels[0])}; fraction of {len(scenes)} starts at 2/3 "
                        f"per stage (or mirror 1/3): {', '.join(f'{x:.0%}' for x in frac23)}", float(np.mean(labels[0] == '2/3')),
                        np.nan, "reproduces" if np.all(is23[0]) else
                        ("partly" if np.any(is23) else "does not"),
                        "" if np.all(is23[0]) else "the paper's start is not locked at 2/3 (or its mirror 1/3)",
                        "V/v within 0.02 of 2/3 (or mirror 1/3) at every stage for the paper's start"))
    seen = set(labels.ravel()) | context.get("fig6", {}).get("states", set())
    want = ["0", "1", "1/2", "5/6"]
    found = [w for w in want if w in seen or mirror_label(w) in seen]
    claims.append(claim("7a", "other states V = 0, v, v/2, 5v/6 exist at h=1.46", "0, 1, 1/2, 5/6",
                        f"found {found} of {want} (a state or its mirror 1 − r); all states seen: {sorted(seen)}", len(found) / len(want), np.nan,
                        "reproduces" if len(found) == len(want) else ("partly" if found else "does not"),
                        "" if len(found) == len(want) else f"missing {[w for w in want if w not in found]}",
                        "each state named in any window/stage of figs 6-7"))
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
    ok = np.isfinite(m0) and m0 < 0.2
    claims.append(claim("7b", "F(t) at v=0.03 coincides with F at v=0.01 against wall displacement vt",
                        "curves coincide", f"paper start: relative RMS mismatch {fmt(m0)} over {c.span:g} wall "
                        f"periods (states {labels[0, i1]}, {labels[0, i3]}); runs in the same state at both v: "
                        f"median {fmt(np.nanmedian(mism[same, 0]) if same.any() else np.nan)}", m0, np.nan,
                        "reproduces" if ok and is23[0, i1] else ("partly" if ok else "does not"),
                        "" if ok and is23[0, i1] else
                        ("scaling holds but not in the 2/3 state" if ok else "F(vt) differs between v=0.01 and 0.03"),
                        "relative RMS mismatch < 0.2 (sampled every "
                        f"{c.rec} t.u., best shift in X), in the 2/3 state"))
    F3m = res.stage_F_mean[:, i3]
    in23 = is23[:, i3]
    v_ = "reproduces" if abs(F3m[0] - 11.7) <= 0.1 * 11.7 and is23[0, i3] else (
        "partly" if in23.any() and abs(np.mean(F3m[in23]) - 11.7) <= 1.17 else "does not")
    claims.append(claim("7b", "⟨F⟩ = 11.7 at v = 0.03 (2/3 state)", "11.7",
                        f"paper start {F3m[0]:.3g} ({labels[0, i3]}); all starts {fmt(np.nanmean(F3m), np.nanstd(F3m))}"
                        f"; in 2/3: {fmt(np.mean(F3m[in23]), np.std(F3m[in23])) if in23.any() else 'none'}",
                        F3m[0], np.nanstd(F3m), v_, "" if v_ == "reproduces" else "different state or force",
                        "within 10 % of 11.7 in the 2/3 (or mirror 1/3) state"))
    # force in the 2/3 state at the smallest v of the ramp
    i0 = int(np.argmin(v))
    in0 = is23[:, i0]
    if in0.any():
        F23 = res.stage_F_mean[in0, i0]
        others = res.stage_F_mean[~in0, i0]
        claims.append(claim("7b", f"kinetic friction in the 2/3 state: ⟨F⟩ stays finite at small v (v={v[i0]:g})",
                            "F_0 > 0 (⟨F⟩ = 11.7 at v=0.03)",
                            f"{in0.sum()} starts at 2/3 or 1/3 in the v={v[i0]:g} stage: ⟨F⟩ = {fmt(F23.mean(), F23.std())}; "
                            f"other states there: {fmt(others.mean() if len(others) else np.nan, others.std() if len(others) > 1 else None)}",
                            float(F23.mean()), float(F23.std()),
                            "reproduces" if F23.mean() > 0.5 * 11.7 else ("partly" if F23.mean() > 1 else "does not"),
                            "" if F23.mean() > 0.5 * 11.7 else "⟨F⟩ in the 2/3 state much smaller than the paper's",
                            "mean ⟨F⟩ of the runs in 2/3 at the smallest v > half the paper's 11.7"))
    # lifetime of the states at constant v = min(ramp), same starts, longer
    vh = float(v[i0])
    hold = [s.replace(velocity=vh) for s in scenes]
    rh = run(hold, tf.Protocol(t_end=c.t_hold, average_from=c.t_hold / 2), record=("position", "velocity"),
             record_every=1.0)
    W = 3.0 / vh
    hl, _ = _window_labels(rh, vh, W)
    life = A.lifetimes(hl, W)
    fin = [l[-1] if len(l) else "n/a" for l in hl]
    ever = sum(any(x in LOCK23 for x in l) for l in hl)
    l23 = life.get("2/3") or life.get("1/3")
    data["hold_labels"] = np.array([" ".join(l) for l in hl], dtype=str)
    life_s = ", ".join(f"{k}: mean {d['mean']:.0f} t.u. ({d['runs']} runs, {d['censored']} to the end)"
                       for k, d in life.items())
    v_ = "reproduces" if l23 and l23["censored"] > 0 and l23["max"] >= c.t_hold / 2 else ("partly" if ever else "does not")
    claims.append(claim("6/7", f"the 2/3 state is a lasting locked state (constant v = {vh:g}, {c.t_hold:g} t.u.)",
                        "locked (lasting)",
                        f"{ever}/{len(hl)} starts visit 2/3 or 1/3; final: {_state_summary(fin)}; lifetimes: {life_s}",
                        float(l23["mean"]) if l23 else 0.0, np.nan, v_,
                        "" if v_ == "reproduces" else ("2/3 is a transient: it decays" if ever else "2/3 not reached"),
                        f"some run in 2/3 for at least the last half of the run and to its end (windows of 3/v = {W:g} t.u.)"))
    seeds = [r for r, f in enumerate(fin) if f in LOCK23]
    if seeds:
        cl, sl = _seed_test(run, rh, hold, seeds[0], vh, W, 4, c.t_hold / 2, 1.0)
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
            sl, _ = _window_labels(rs, vh, W)
            stay = sum(len(l) > 0 and all(x in LOCK23 for x in l) for l in sl)
            first = sum(len(l) > 0 and l[0] in LOCK23 for l in sl)
            p = stay / len(sl)
            data["hold_seed_labels"] = np.array([" ".join(l) for l in sl], dtype=str)
            claims.append(claim("6/7", f"replicas started inside the 2/3 (or 1/3) state stay in it (v={vh:g})",
                                "stable (multistable states)",
                                f"6 runs started at t={tt[i]:g} of run {r} (in {hl[r][k]}), perturbation 1e-4: {first}/6 "
                                f"still there in the first window, {stay}/6 in every window of {c.t_hold / 2:g} t.u.; "
                                f"windows: {'; '.join(' '.join(l) for l in sl[:3])}", p,
                                math.sqrt(max(p * (1 - p), 1 / 6) / 6),
                                "reproduces" if p >= 0.9 else ("partly" if p > 0 else "does not"),
                                "" if p >= 0.9 else "the state decays from inside it: a transient",
                                "≥ 90 % in 2/3 (or 1/3) in every window"))
    params = dict(h=c.h, ramp=list(c.ramp), stage=c.stage, window=c.window, replicas=len(scenes), rec=c.rec,
                  t_hold=c.t_hold, initial="0: paper start; others broad random")
    return FigureData("fig7", data, params, claims)


# ------------------------------------------------------------------ Fig 8
def fig8(run, c, context):
    base = tf.Scene(particles=10, height=c.h, velocity=c.v)
    scenes = [base] + broad_scenes(base, c.replicas - 1, seed=800)
    res = run(scenes, tf.Protocol(t_end=c.t_end, average_from=c.t_end / 2), record=("position", "gap"),
              record_every=c.rec, collisions=True)
    t = res.times
    n = 10
    W = 7 / c.v
    labs, mean_rat = [], []
    for r in range(len(scenes)):
        xs = res.series["position"][r, :, 0::2]
        _, rat = A.window_ratios(t, xs, c.v, W)
        mr = rat.mean(axis=1) if len(rat) else np.zeros(0)
        mean_rat.append(mr)
        labs.append(A.identify_fraction(mr, tol=0.02) if len(mr) else [])
    final = [l[-1] if len(l) else "n/a" for l in labs]
    V = res.stage_V[:, -1, :] / c.v
    life = A.lifetimes(labs, W)
    # clusters and propagation (paper start)
    g = res.series["gap"][0]
    sizes = {2: 0, 3: 0, 4: 0, 5: 0}
    for row in g:
        for s in A.clusters(row, n):
            sizes[min(s, 5)] += 1
    ev = res.events[0]
    on = ev[ev[:, 2] > 0] if len(ev) else np.zeros((0, 3))
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    L = 10.0
    pos = res.series["position"][0]
    ex = []
    for tt, p, _ in on:
        i, j = pairs[int(p)]
        k = min(int(np.searchsorted(t, tt)), len(t) - 1)
        xi, xj = pos[k, 2 * i], pos[k, 2 * j]
        d = (xj - xi + L / 2) % L - L / 2
        ex.append((tt, (xi + d / 2 - 1) % L + 1, (xi - 1) % L + 1, (xj - 1) % L + 1))
    ex = np.array(ex).reshape(-1, 4)
    if len(ex) > 2:
        dt_ = np.diff(ex[:, 0])
        dx = (np.diff(ex[:, 1]) + L / 2) % L - L / 2
        near = (dt_ < 20) & (np.abs(dx) > 1e-6) & (np.abs(dx) < 3)
        fpos = float(np.mean(dx[near] > 0)) if near.any() else np.nan
        nn = int(near.sum())
    else:
        fpos, nn = np.nan, 0
    k = int(np.argmin(np.abs(t - c.snap)))
    data = dict(t=t, x=res.series["position"][0, :, 0::2], snap=res.series["position"][0, k], snap_t=np.array(t[k]),
                events=ex[:20000], V=V, final=np.array(final, dtype=str),
                window_ratio=np.array(mean_rat), cluster_counts=np.array([sizes[s] for s in (2, 3, 4, 5)]))
    claims = []
    f0 = final[0]
    allsame = float(np.std(V[0]))
    fr = A.final_state_fractions(final)
    p37 = _frac_of(final, LOCK37)
    ever = sum(any(x in LOCK37 for x in l) for l in labs)
    life_s = ", ".join(f"{kk}: mean {d['mean']:.0f} t.u. ({d['runs']} runs, {d['censored']} to the end)"
                       for kk, d in life.items())
    v_ = "reproduces" if f0 in LOCK37 else ("partly" if ever else "does not")
    claims.append(claim("8b", "N=10, L=10, h=1.3, v=0.03: all particles at V ≈ (3/7) v", "V/v = 3/7 ≈ 0.429",
                        f"default start (x_i = 1.05+i, our choice): window V/v "
                        f"{' '.join(f'{x:.2f}' for x in mean_rat[0])}, last window {f0}; spread over particles "
                        f"(second half) {allsame:.3f}; {len(final)} starts end in {_state_summary(final)}; 3/7 "
                        f"or 4/7 seen in {ever}; lifetimes: {life_s}", float(mean_rat[0][-1]) if len(mean_rat[0]) else np.nan,
                        allsame, v_, "" if v_ == "reproduces" else
                        ("3/7 only in some windows" if ever else "no run locks at 3/7"),
                        f"mean V/v of the last {W:.0f}-t.u. window within 0.02 of 3/7 or its mirror 4/7 (L and starts are ours)"))
    tot = sum(sizes.values())
    c234 = sizes[2] + sizes[3] + sizes[4]
    v_ = "reproduces" if sizes[2] > 0 and (sizes[3] > 0 or sizes[4] > 0) else ("partly" if tot else "does not")
    claims.append(claim("8c", "clusters of 2–4 particles form and vanish", "clusters of 2, 3, 4",
                        f"cluster sightings (every {c.rec} t.u.): size 2: {sizes[2]}, 3: {sizes[3]}, 4: {sizes[4]}, "
                        f"≥5: {sizes[5]}; {len(on)} collisions", float(c234), np.nan, v_,
                        "" if v_ == "reproduces" else "no multi-particle clusters", "clusters of size 2 and 3–4 seen"))
    err = math.sqrt(0.25 / nn) if nn else np.nan
    prop = np.isfinite(fpos) and abs(fpos - 0.5) > 3 * err
    claims.append(claim("8c", "collisions propagate in x", "propagation",
                        f"of {nn} successive nearby collisions, {fmt(fpos, err)} step in +x", fpos, err,
                        "reproduces" if prop else "does not", "" if prop else "no preferred direction",
                        "fraction of +x steps between successive collisions (Δt<20, |Δx|<3) differs from 1/2 by > 3σ"))
    # alternative protocol: the paper's stepped ramp 0.01, 0.02, 0.03 (v = 0.03 reached after two stages)
    ramp = tuple(round(0.01 * (k + 1), 4) for k in range(int(round(c.v / 0.01))))
    alt = [s_.replace(velocity=ramp) for s_ in scenes]
    ra = run(alt, tf.Protocol(stage_duration=c.ramp_stage, stage_discard=c.ramp_stage - 7 / c.v))
    ar = ra.stage_V[:, -1, :].mean(axis=1) / c.v
    al = A.identify_fraction(ar)
    data["ramp_ratio"] = ra.stage_V.mean(axis=2) / ra.stage_velocity
    claims.append(claim("8b", "3/7 locking under the alternative protocol: stepped ramp 0.01, 0.02, 0.03",
                        "V/v = 3/7", f"same {len(alt)} starts, stages of {c.ramp_stage:g} t.u.: V/v at v={c.v:g} "
                        + ", ".join(f"{x:.3f} ({l})" for x, l in zip(ar, al)), float(np.mean(ar)), float(np.std(ar)),
                        "reproduces" if any(x in LOCK37 for x in al) else "does not",
                        "" if any(x in LOCK37 for x in al) else "no run at 3/7 (or its mirror 4/7) either",
                        "any run at 3/7 (within 0.02) over the last 7/v of the v=0.03 stage"))
    params = dict(h=c.h, v=c.v, L=10, t_end=c.t_end, window=W, replicas=len(scenes), ramp_stage=c.ramp_stage,
                  initial="0: docs/MODEL.md default x_i=1.05+i, y=h/2, v=(-0.05,-0.05) (our choice, paper silent); "
                          "others broad random")
    return FigureData("fig8", data, params, claims)


# ------------------------------------------------------------------ Fig 9
def fig9(run, c, context):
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
    labels = np.array(A.identify_fraction(ratio), dtype=object)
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
    okz = all(zero_verdict(a, b, scale) == "reproduces" for a, b in F0s)
    claims.append(claim("9a", "η_t = 0.1η, rotation: ⟨F⟩ larger than for η_t = 0", "larger",
                        f"fraction of (h, v) points with larger ⟨F⟩: {np.mean(larger):.0%}", float(np.mean(larger)),
                        np.nan, "reproduces" if np.mean(larger) == 1 else ("partly" if np.mean(larger) > 0.5 else "does not"),
                        "" if np.mean(larger) == 1 else "⟨F⟩ not larger everywhere", "⟨F⟩(0.1η) > ⟨F⟩(0) at every point"))
    claims.append(claim("9a", "η_t = 0.1η, rotation: ⟨F⟩ → 0 as v → 0", "F_0 = 0",
                        "F_0 = " + ", ".join(f"{fmt(a, b)} (h={h})" for (a, b), h in zip(F0s, c.h)),
                        float(np.nanmax(np.abs(F0s[:, 0]))), float(np.nanmax(F0s[:, 1])),
                        "reproduces" if okz else "does not", "" if okz else "nonzero intercept",
                        "|F_0| <= max(3σ, 0.1 max⟨F⟩(0.02))"))
    m = E > 0
    lab = list(labels[m])
    p = lab.count("1/2") / len(lab)
    claims.append(claim("9b", "η_t = 0.1η, rotation: V = v/2", "V/v = 1/2",
                        f"{lab.count('1/2')}/{len(lab)} runs at 1/2 (V/v = {fmt(np.mean(ratio[m]), np.std(ratio[m]))}); "
                        f"states {_state_summary(lab)}; η_t = 0: {_state_summary(list(labels[~m]))}", p,
                        math.sqrt(max(p * (1 - p), 1 / len(lab)) / len(lab)),
                        "reproduces" if p == 1 else ("partly" if p > 0.5 else "does not"),
                        "" if p == 1 else "not every run at v/2", "V/v within 0.02 of 1/2 in every run"))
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
    flow = (np.abs(ratio_c) > 0.05) & (np.abs(ratio_c - 1) > 0.05)  # not trapped at either wall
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
    fl_states = A.final_state_fractions(A.identify_fraction(fv, tol=0.03)) if len(fv) else {}
    data["c_flow_states"] = np.array([f"{k}: {p:.0%}" for k, (p, e, n) in fl_states.items()], dtype=str)
    claims.append(claim("9c", "flowing state on the e-ramp (v = 0.05) moves at V = v/2", "V/v = 1/2",
                        f"flowing stages: V/v = {fmt(np.mean(fv) if len(fv) else np.nan, np.std(fv) if len(fv) else np.nan)}; "
                        + ", ".join(f"{k}: {p:.0%}" for k, (p, e, n) in fl_states.items()),
                        float(np.mean(np.abs(fv - 0.5) < 0.03)) if len(fv) else np.nan, np.nan,
                        "reproduces" if len(fv) and np.mean(np.abs(fv - 0.5) < 0.03) > 0.9 else
                        ("partly" if len(fv) and np.any(np.abs(fv - 0.5) < 0.03) else "does not"),
                        "flowing stages mostly at other ratios (a symmetric pair V/v ≈ r, 1 − r)"
                        if not (len(fv) and np.mean(np.abs(fv - 0.5) < 0.03) > 0.9) else "",
                        "fraction of flowing stages with |V/v − 1/2| < 0.03 > 90 %"))
    paper_up = {1.68: 0.056, 1.64: 0.0535, 1.60: 0.05}
    paper_dn = {1.68: 0.0555, 1.64: 0.053, 1.60: 0.035}
    for d, pp, name in (("up", paper_up, "e_c (trapped → flowing, e raised from 0)"),
                        ("down", paper_dn, "e_c2 (flowing → trapped, e lowered from 0.1)")):
        parts, good, vals = [], 0, []
        for h in c.h:
            m = np.array([w == (h, d) for w in who])
            x = ecs[m]
            mean = float(np.nanmean(x)) if np.isfinite(x).any() else np.nan
            err = max(float(np.nanstd(x)) if np.isfinite(x).sum() > 1 else 0.0, c.de / 2)
            vals.append(mean)
            parts.append(f"h={h}: {fmt(mean, err)} (paper {pp.get(h, 'n/a')})")
            if h in pp and np.isfinite(mean) and abs(mean - pp[h]) <= max(2 * err, 0.002):
                good += 1
        v_ = "reproduces" if good == len(c.h) else ("partly" if good else "does not")
        claims.append(claim("9c", f"{name} at v=0.05", ", ".join(f"{pp[h]}" for h in c.h), "; ".join(parts),
                            vals[0], np.nan, v_, "" if v_ == "reproduces" else "transition at other e",
                            f"within max(2σ, 0.002) of the paper; trapped = V/v within 0.05 of 0 or 1, else flowing; hold {c.hold:g} t.u. per step"))
    hyst = []
    for h in c.h:
        up = np.nanmean(ecs[np.array([w == (h, "up") for w in who])])
        dn = np.nanmean(ecs[np.array([w == (h, "down") for w in who])])
        hyst.append(up - dn)
    hyst = np.array(hyst)
    big = [h for h, x in zip(c.h, hyst) if np.isfinite(x) and x > 0.005]
    v_ = "reproduces" if big == [1.60] else ("partly" if 1.60 in big else "does not")
    claims.append(claim("9c", "hysteresis e_c − e_c2 only at h = 1.60", "0.015 at 1.60; ≤0.0005 at 1.64, 1.68",
                        ", ".join(f"h={h}: {x:.4f}" for h, x in zip(c.h, hyst)), float(hyst[-1]), c.de, v_,
                        "" if v_ == "reproduces" else "hysteresis pattern differs",
                        "e_c − e_c2 > 0.005 at h=1.60 only"))
    params = dict(t_end=c.t_end, average_from=c.avg_from, eta_t=eta_t, ramp_v=c.ramp_v, de=c.de, hold=c.hold,
                  ramp_replicas=c.ramp_replicas, rotation=True, kt=0.0)
    return FigureData("fig9", data, params, claims)


# ------------------------------------------------------------------ Fig 10
def fig10(run, c, context):
    res, hh, ic = _ramp_ensemble(run, c, seed=1000, eta_t=0.1 * ETA, rotation=True)
    v = res.stage_velocity[0]
    ratio = res.stage_V[:, :, 0] / v[None, :]
    labels = np.array([A.identify_fraction(r) for r in ratio], dtype=object)
    tab = _F0_table(res, hh, c.k0, labels)
    data = dict(h=hh, ic=ic, v=v, F=res.stage_F_mean, ratio=ratio, F0=tab[:, 0], F0_err=tab[:, 1],
                labels=labels.astype(str))
    claims = []
    p56 = np.nonzero((hh == 1.56) & (ic == 0))[0]
    if len(p56):
        p = p56[0]
        v_ = zero_verdict(tab[p, 0], tab[p, 1], res.stage_F_mean[p, 1])
        claims.append(claim("10a", "N=2, η_t=0.1η, h=1.56: ⟨F⟩ → 0", "F_0 = 0", f"F_0 = {fmt(tab[p, 0], tab[p, 1])}",
                            tab[p, 0], tab[p, 1], v_, "" if v_ == "reproduces" else "nonzero intercept",
                            "|F_0| <= max(3σ, 0.1 ⟨F⟩(v=0.02))"))
        m = hh == 1.56
        small = v < 0.34
        lab = labels[m][:, small].ravel()
        p_ = float(np.mean(lab == "1/2"))
        claims.append(claim("10b", "h=1.56: V = v/2 for v < 0.34", "V/v = 1/2",
                            f"{p_:.0%} of (start, stage) points at 1/2; paper start {' '.join(labels[p][small])}",
                            p_, np.nan, "reproduces" if p_ == 1 else ("partly" if p_ > 0.5 else "does not"),
                            "" if p_ == 1 else "not all at v/2", "every stage with v < 0.34 at 1/2"))
    for h in (1.51, 1.46):
        q = np.nonzero((hh == h) & (ic == 0))[0]
        if not len(q):
            continue
        p = q[0]
        v_ = nonzero_verdict(tab[p, 0], tab[p, 1], res.stage_F_mean[p, 1])
        claims.append(claim("10a", f"N=2, η_t=0.1η, h={h}: F_0 > 0", "F_0 > 0", f"F_0 = {fmt(tab[p, 0], tab[p, 1])} "
                            f"(paper start, state {_state_of_fit(labels[p])}, {int(tab[p, 4])} stages; "
                            f"⟨F⟩(v={v[0]:g}) = {res.stage_F_mean[p, 0]:.3g}); over starts {fmt(np.nanmean(tab[hh == h, 0]), np.nanstd(tab[hh == h, 0]))}",
                            tab[p, 0], tab[p, 1], v_, "" if v_ == "reproduces" else "F_0 not clearly > 0",
                            "F_0 − 3σ > 0.1 ⟨F⟩(v=0.02)"))
        sm = v <= 0.03
        lab = labels[hh == h][:, sm].ravel()
        p_ = float(np.mean(np.isin(lab.astype(str), LOCK23)))
        others = sorted(set(labels[hh == h][:, ~sm].ravel()))
        claims.append(claim("10b", f"h={h}: V = 2v/3 at small v; 1, 5/6, 1/3 at larger v", "2/3; others 1, 5/6, 1/3",
                            f"{p_:.0%} of small-v (v ≤ 0.03) points at 2/3; larger v states {others}", p_, np.nan,
                            "reproduces" if p_ >= 0.5 else ("partly" if p_ > 0 else "does not"),
                            "" if p_ >= 0.5 else "2/3 not the small-v state", "≥ half the small-v points at 2/3 (or mirror 1/3)"))
    params = dict(ramp=list(c.ramp), stage=c.stage, eta_t=0.1 * ETA, rotation=True, kt=0.0, replicas_per_h=c.replicas)
    return FigureData("fig10", data, params, claims)


# ------------------------------------------------------------------ Fig 11
def fig11(run, c, context):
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
        main = tab[tab[:, 1] == 0.01]
        if not rot:
            F0_norot.update({r[0]: r[2] for r in main})
        desc = "; ".join(f"h={r[0]}: F_0 = {fmt(r[2], r[3])} (⟨F⟩(0.02) = {r[4]:.3g}"
                         + (f"; {r[2] / F0_norot[r[0]]:.1%} of the F_0 without rotation" if rot and r[0] in F0_norot else "")
                         + ")" for r in main)
        if not rot:
            ok = all(nonzero_verdict(r[2], r[3], r[4]) == "reproduces" for r in main)
            claims.append(claim(panel, "K_t=0.01K, η_t=η, no rotation: nonzero F_0", "F_0 > 0", desc,
                                float(main[:, 2].min()), float(main[:, 3].max()), "reproduces" if ok else "does not",
                                "" if ok else "F_0 not clearly > 0", "F_0 − 3σ > 0.1 ⟨F⟩(v=0.02) at both h"))
            grow = []
            for h in c.h:
                r = tab[tab[:, 0] == h]
                grow.append(bool(np.all(np.diff(r[np.argsort(r[:, 1]), 2]) > 0)))
            claims.append(claim(panel, "F_0 grows with K_t", "grows",
                                "; ".join(f"h={h}: " + ", ".join(f"{fmt(r[2], r[3])} (K_t={r[1]}K)"
                                                                  for r in tab[tab[:, 0] == h]) for h in c.h),
                                float(np.mean(grow)), np.nan, "reproduces" if all(grow) else
                                ("partly" if any(grow) else "does not"), "" if all(grow) else "not monotone in K_t",
                                "F_0 increases with K_t ∈ {" + ", ".join(map(str, c.kt)) + "}K at each h"))
        else:
            ok = all(zero_verdict(r[2], r[3], r[4]) == "reproduces" for r in main)
            claims.append(claim(panel, "K_t=0.01K, η_t=η, with rotation: F_0 → 0", "F_0 = 0", desc,
                                float(np.abs(main[:, 2]).max()), float(main[:, 3].max()),
                                "reproduces" if ok else "does not", "" if ok else "F_0 nonzero with rotation",
                                "|F_0| <= max(3σ, 0.1 ⟨F⟩(v=0.02)) at both h"))
    params = dict(t_end=c.t_end, average_from=c.avg_from, kt_over_K=list(c.kt), eta_t=ETA)
    return FigureData("fig11", data, params, claims)


EXPERIMENTS = {name: globals()[name] for name in FIGURES}
