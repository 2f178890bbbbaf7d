"""Figures laid out like the paper's (matplotlib, Agg): one PNG per figure, the paper's
symbols on the axes, the paper's reported values marked (grey dashed lines / stars)."""
from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

PAPER = dict(color="0.45", ls="--", lw=1.0)
COLORS = ("C0", "C1", "C2", "C3", "C4", "C5")


def _state(ax, h, positions, X=0.0, contacts=None, particles=None, y_offset=0.0, margin=0.3, **scene):
    """Walls and discs of one instant through the renderer's description (taifric.render.frames):
    the scene's own walls (the upper one at offset s + X), discs coloured by the kernel's recorded
    contact counts when given."""
    import taifric as tf
    from ..render.frames import colour_scale, describe_state, draw_state, state_view
    pos = np.asarray(positions, float).reshape(-1, 2)
    sc = tf.Scene(particles=particles or len(pos), height=float(h), **scene)
    desc = describe_state(sc, pos, float(X), values=contacts, view=state_view(sc, margin), wall_depth=0.1)
    cmap, norm = colour_scale("contacts") if contacts is not None else (None, None)
    draw_state(ax, desc, y_offset=y_offset, cmap=cmap, norm=norm)
    return desc


def _finish(fig, out, name, title):
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(os.path.join(out, f"{name}.png"), dpi=90)
    plt.close(fig)


def fig1(d, out):
    fig, ax = plt.subplots(2, 3, figsize=(12, 7))
    a = ax[0, 0]
    from ..geometry import critical_height, trough_height
    # at h = h_c a disc in a lower trough just touches the upper semicircle above it (offset 1/2)
    _state(a, critical_height(), [[1.5, trough_height()]], upper_offset=0.5, margin=0.1)
    a.set_xlim(0.9, 2.1), a.set_ylim(-0.1, 1.8), a.set_aspect("equal"), a.set_title("(a) geometry at h = h_c")
    a = ax[0, 1]
    a.plot(d["b_t"], d["b_F"])
    a.set_xlabel("t"), a.set_ylabel("F"), a.set_title("(b) h=1.56, v=0.02")
    role, h, v = d["role"], d["h"], d["v"]
    for k, hh in enumerate(np.unique(h[role == 0])[::-1]):
        m = (role == 0) & (h == hh)
        o = np.argsort(v[m])
        ax[0, 2].plot(v[m][o], d["F"][m][o], "o-", ms=3, label=f"h={hh}")
        ax[1, 0].plot(v[m][o], d["mu"][m][o], "o-", ms=3, label=f"h={hh}")
    ax[0, 2].set_xlabel("v"), ax[0, 2].set_ylabel("⟨F⟩"), ax[0, 2].set_title("(c) ⟨F⟩ ∝ v (paper)")
    ax[1, 0].set_xlabel("v"), ax[1, 0].set_ylabel("μ = ⟨F⟩/⟨N⟩"), ax[1, 0].set_title("(d) μ → 0 as v → 0 (paper)")
    ax[0, 2].legend(fontsize=7), ax[1, 0].legend(fontsize=7)
    a = ax[1, 1]
    a.semilogy(d["nu_h"], d["nu"], "s-")
    a.axvline(1.7032, **PAPER)
    a.set_xlabel("h"), a.set_ylabel("ν = ⟨F⟩/v"), a.set_title("(e) ν grows as h falls (paper); h_c dashed")
    a = ax[1, 2]
    for k, ls in ((0, "--"), (1, "-")):
        if f"f_x{k}" in d:
            a.plot(d[f"f_x{k}"], d[f"f_y{k}"], ls, label=f"v={d['f_v'][k]:g} (shift {d['f_shift'][k]:+.3f})")
    a.axvline(1.5, **PAPER)
    a.set_xlabel("x (trap frame)"), a.set_ylabel("y"), a.set_title("(f) h=1.56 trajectory over a slip")
    a.legend(fontsize=7)
    _finish(fig, out, "fig1", "Fig. 1: one particle, no rotation")


def fig2(d, out):
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.6))
    ax[0].plot(d["a_t"], d["a_z"], lw=0.6)
    for y in (0.8, 0.95):
        ax[0].axhline(y, **PAPER)
    ax[0].set_xlabel("t"), ax[0].set_ylabel("z"), ax[0].set_title("(a) h=1.75 (paper levels dashed)")
    ax[1].plot(d["a_t"], d["b_F"], lw=0.6)
    ax[1].set_xlabel("t"), ax[1].set_ylabel("F"), ax[1].set_title("(b)")
    a = ax[2]
    a.loglog(d["v"], np.where(d["F"] > 0, d["F"], np.nan), ".", color="0.6", label="each start")
    a.errorbar(d["v_grid"], d["F_mean"], yerr=d["F_sem"], fmt="o", label="mean ± sem")
    b, be, lna = d["exponent"]
    vv = np.geomspace(min(d["v_grid"]), max(d["v_grid"]), 20)
    a.loglog(vv, np.exp(lna) * vv ** b, "C1-", label=f"fit v^{b:.2f}±{be:.2f}")
    a.loglog(vv, d["F_mean"][-1] * (vv / vv[-1]) ** 2, **PAPER, label="paper ∝ v²")
    a.set_xlabel("v"), a.set_ylabel("⟨F⟩"), a.set_title("(c)"), a.legend(fontsize=7)
    _finish(fig, out, "fig2", "Fig. 2: one particle above h_c (h = 1.75)")


def fig3(d, out):
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    a = ax[0]
    a.errorbar(d["h"], d["F_c"], yerr=d["F_c_err"], fmt="D", mfc="none", label="F_c (constant force)")
    a.plot(d["h"], d["F_m"], "+", ms=10, color="C1", label="F_m (v=0.02)")
    st = d["grid_stuck"].astype(bool)
    a.plot(d["grid_h"][st], d["grid_F"][st], ".", color="C2", ms=2, label="stuck")
    a.plot(d["grid_h"][~st], d["grid_F"][~st], "x", color="C3", ms=2, label="slides")
    a.set_xlabel("h"), a.set_ylabel("F_c, F_m"), a.set_title("(a) paper: F_c = F_m"), a.legend(fontsize=7)
    ax[1].plot(d["h"], d["mu_s"], "o-")
    ax[1].set_xlabel("h"), ax[1].set_ylabel("μ_s = F_c/N"), ax[1].set_title("(b) paper: slightly decreasing")
    _finish(fig, out, "fig3", "Fig. 3: maximum static friction, one particle")


def fig4(d, out):
    fig, ax = plt.subplots(1, 1, figsize=(8, 3.4))
    ax.plot(d["t"], d["u"], lw=0.8)
    ax.set_xlabel("t"), ax.set_ylabel("v t − X")
    m = d["slips"][:, 2].mean() if len(d["slips"]) else np.nan
    ax.set_title(f"(b) h=1.5, M=5, k=5, v=0.08: {len(d['slips'])} slips, mean ΔX = {m:.3g} (paper ≈ 21)")
    _finish(fig, out, "fig4", "Fig. 4: stick-slip with a spring drive")


def _ramp_F(ax, d, title):
    h, ic, v = d["h"], d["ic"], d["v"]
    for k, hh in enumerate(sorted(set(np.round(h, 4)), reverse=True)):
        m = np.isclose(h, hh)
        for r in np.nonzero(m)[0]:
            ax.plot(v, d["F"][r], "o-" if ic[r] == 0 else ".:", ms=3, color=COLORS[k % 6],
                    label=f"h={hh}" if ic[r] == 0 else None, alpha=1 if ic[r] == 0 else 0.5)
    ax.set_xlabel("v"), ax.set_ylabel("⟨F⟩"), ax.set_title(title), ax.legend(fontsize=6)


def fig5(d, out):
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.6))
    sel = np.isin(np.round(d["h"], 4), [1.56, 1.51, 1.46])
    _ramp_F(ax[0], {k: (d[k][sel] if k in ("h", "ic", "F") else d[k]) for k in ("h", "ic", "v", "F")},
            "(a) lines: paper start; dotted: random starts")
    p = d["ic"] == 0
    ax[1].errorbar(d["h"][p], d["F0"][p], yerr=d["F0_err"][p], fmt="o", label="paper start")
    ax[1].plot(d["h"][~p], d["F0"][~p], ".", color="0.6", label="random starts")
    ax[1].axvline(1.55, **PAPER, label="paper h_c2")
    ax[1].set_xlabel("h"), ax[1].set_ylabel("F_0"), ax[1].set_title("(b) F_0 (v → 0 fit)"), ax[1].legend(fontsize=7)
    ax[2].plot(d["h"][p], d["mu_k"], "o-", label="μ_k = F_0/N_0")
    if "mu_s" in d:
        ax[2].plot(d["h"][p], d["mu_s"], "D--", mfc="none", label="μ_s (Fig 3)")
    ax[2].set_xlabel("h"), ax[2].set_ylabel("μ_k"), ax[2].set_title("(c)"), ax[2].legend(fontsize=7)
    _finish(fig, out, "fig5", "Fig. 5: two particles, stepped ramp v = 0.01 (n+1)")


def fig6(d, out):
    fig, ax = plt.subplots(2, 2, figsize=(11, 6))
    a = ax[0, 0]
    a.plot(d["t"], d["x1"], "-", label="x̃1")
    a.plot(d["t"], d["x2"], "--", label="x̃2")
    a.plot(d["t"], 1.05 + 0.01333 * d["t"], **PAPER, label="paper 0.01333 t")
    a.set_xlabel("t"), a.set_ylabel("x̃"), a.set_title("(a) paper start, h=1.46, v=0.02"), a.legend(fontsize=7)
    a = ax[0, 1]
    a.plot(d["d_t"], d["d"], lw=0.7)
    a.axhline(0, **PAPER)
    a.set_xlabel("t"), a.set_ylabel("d"), a.set_title("(b) gap d around the deepest collision (d < 0)")
    a = ax[1, 0]
    for j in (0, 1):
        if f"snap{j}" in d:
            ts = float(d[f"snap{j}_t"])
            off = -2.3 * j
            _state(a, float(d["h"]), d[f"snap{j}"], d[f"snap{j}_X"], d[f"snap{j}_contacts"], y_offset=off,
                   margin=0.5)
            a.text(3.55, off + 0.7, f"t={ts:g}", fontsize=8)
    a.set_xlim(0.5, 3.5), a.set_ylim(-2.6, 1.7), a.set_aspect("equal"), a.set_title("(c) snapshots (colour: contacts)")
    a = ax[1, 1]
    wr = d["window_ratio"]
    for r in range(len(wr)):
        a.plot(np.arange(len(wr[r])), wr[r], ".-", lw=0.5, ms=3, alpha=0.7)
    for f in (0, 1 / 2, 2 / 3, 5 / 6, 1):
        a.axhline(f, **PAPER) if f == 2 / 3 else a.axhline(f, color="0.85", lw=0.5)
    a.set_xlabel("window (300 t.u.)"), a.set_ylabel("V/v"), a.set_title("V/v of every start (paper 2/3 dashed)")
    _finish(fig, out, "fig6", "Fig. 6: two particles, h = 1.46, v = 0.02")


def fig7(d, out):
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    a = ax[0]
    for r in range(len(d["ratio"])):
        a.plot(d["v"], d["ratio"][r] * d["v"], "o-" if r == 0 else ".:", ms=3, alpha=1 if r == 0 else 0.5,
               label="paper start" if r == 0 else None)
    a.plot(d["v"], 2 * d["v"] / 3, **PAPER, label="paper V = 2v/3")
    a.set_xlabel("v"), a.set_ylabel("V"), a.set_title("(a) h=1.46, ramp"), a.legend(fontsize=7)
    a = ax[1]
    a.plot(d["b_X3"], d["b_F3"], "-", lw=0.8, label="F at v=0.03")
    if len(d["b_X1"]):
        a.plot(d["b_X1"], d["b_F1"], "--", lw=0.8, label="F at v=0.01 (shifted in vt)")
    a.set_xlabel("v t (wall displacement)"), a.set_ylabel("F")
    a.set_title(f"(b) mismatch {d['mismatch'][0, 0]:.3g}; ⟨F⟩(0.03) paper 11.7"), a.legend(fontsize=7)
    _finish(fig, out, "fig7", "Fig. 7: locking V/v and the scaling F(t) = F'(vt)")


def fig8(d, out):
    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    a = ax[0]
    ts = float(d["snap_t"])
    _state(a, float(d["h"]), d["snap"], d["snap_X"], d["snap_contacts"], margin=0.2)
    a.set_xlim(0.8, 11.2), a.set_ylim(-0.2, 1.5), a.set_aspect("equal"), a.set_title(f"(a) t={ts:g} (colour: contacts)")
    a = ax[1]
    for i in range(d["x"].shape[1]):
        a.plot(d["t"], d["x"][:, i], lw=0.7)
    a.plot(d["t"], 1.05 + (3 / 7) * 0.03 * d["t"], "k--", lw=1.2, label="paper (3/7) v t")
    a.set_xlabel("t"), a.set_ylabel("x̃_i"), a.set_title("(b) default start"), a.legend(fontsize=7)
    a = ax[2]
    e = d["events"]
    if len(e):
        for tt, xm, xi, xj in e[:5000]:
            if abs(xi - xj) < 5:
                a.plot([xi, xj], [tt, tt], "k-", lw=0.6)
            else:
                a.plot([xi], [tt], "k.", ms=1)
    a.set_xlabel("x"), a.set_ylabel("t"), a.set_title("(c) collisions (pair linked at onset)")
    _finish(fig, out, "fig8", "Fig. 8: ten particles, L = 10, h = 1.3, v = 0.03")


def fig9(d, out):
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    H, v, E = d["h"], d["v"], d["eta_t"]
    for k, hh in enumerate(np.unique(H)[::-1]):
        for e, ls in ((0.0, ":"), (E.max(), "-")):
            m = (H == hh) & (E == e)
            o = np.argsort(v[m])
            ax[0].plot(v[m][o], d["F"][m][o], "o" + ls, ms=3, color=COLORS[k],
                       label=f"h={hh}" + (" η_t=0" if e == 0 else ""))
            if e > 0:
                ax[1].plot(v[m][o], d["ratio"][m][o] * v[m][o], "o-", ms=3, color=COLORS[k], label=f"h={hh}")
    vv = np.unique(v)
    ax[1].plot(vv, vv / 2, **PAPER, label="paper V = v/2")
    ax[0].set_xlabel("v"), ax[0].set_ylabel("⟨F⟩"), ax[0].set_title("(a) η_t = 0.1η (solid), 0 (dotted)")
    ax[1].set_xlabel("v"), ax[1].set_ylabel("V"), ax[1].set_title("(b)")
    ax[0].legend(fontsize=6), ax[1].legend(fontsize=6)
    a = ax[2]
    e = d["c_e_up"]
    for k, hh in enumerate(np.unique(d["c_h"])[::-1]):
        for r in np.nonzero(d["c_h"] == hh)[0]:
            up = d["c_dir"][r] == "up"
            x = e if up else e[::-1]
            a.plot(x, d["c_ratio"][r], "-" if up else "--", color=COLORS[k], lw=0.8,
                   label=f"h={hh} {'up' if up else 'down'}")
    for x in (0.056, 0.0535, 0.05):
        a.axvline(x, **PAPER)
    a.set_xlabel("e = η_t/η"), a.set_ylabel("V/v"), a.set_title("(c) v=0.05 (paper e_c dashed)")
    a.legend(fontsize=6)
    _finish(fig, out, "fig9", "Fig. 9: one particle, K_t = 0, tangential viscosity, rotation")


def fig10(d, out):
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    _ramp_F(ax[0], d, "(a) η_t = 0.1η, rotation")
    for k, hh in enumerate(sorted(set(np.round(d["h"], 4)), reverse=True)):
        for r in np.nonzero(np.isclose(d["h"], hh))[0]:
            ax[1].plot(d["v"], d["ratio"][r] * d["v"], "o-" if d["ic"][r] == 0 else ".:", ms=3, color=COLORS[k],
                       label=f"h={hh}" if d["ic"][r] == 0 else None)
    ax[1].plot(d["v"], d["v"] / 2, **PAPER, label="paper v/2 (1.56)")
    ax[1].plot(d["v"], 2 * d["v"] / 3, color="0.3", ls=":", label="paper 2v/3 (1.51, 1.46)")
    ax[1].set_xlabel("v"), ax[1].set_ylabel("V"), ax[1].set_title("(b)"), ax[1].legend(fontsize=6)
    _finish(fig, out, "fig10", "Fig. 10: two particles, η_t = 0.1η, rotation")


def fig11(d, out):
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    for a, key, title in ((ax[0], "a", "(a) no rotation"), (ax[1], "b", "(b) with rotation")):
        H, v, kt, F = d[f"{key}_h"], d[f"{key}_v"], d[f"{key}_kt"], d[f"{key}_F"]
        for k, hh in enumerate(np.unique(H)[::-1]):
            for kk in np.unique(kt):
                m = (H == hh) & (kt == kk)
                o = np.argsort(v[m])
                a.plot(v[m][o], F[m][o], "o-" if kk == 0.01 else ".:", ms=3, color=COLORS[k],
                       label=f"h={hh}, K_t={kk}K")
        a.set_xlabel("v"), a.set_ylabel("⟨F⟩"), a.set_title(title + ", η_t = η"), a.legend(fontsize=6)
        a.set_xlim(left=0), a.set_ylim(bottom=min(0, a.get_ylim()[0]))
    _finish(fig, out, "fig11", "Fig. 11: one particle, tangential spring K_t")


DRAW = {k: v for k, v in globals().items() if k.startswith("fig") and callable(v)}


def draw(fd, out):
    """Draw figure ``fd.name`` from its data dict into ``out/figN.png``."""
    DRAW[fd.name](fd.data, out)


def draw_from_npz(name, out):
    with np.load(os.path.join(out, "data", f"{name}.npz")) as z:
        d = {k: z[k] for k in z.files}
    DRAW[name](d, out)
