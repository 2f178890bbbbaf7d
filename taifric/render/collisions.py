"""Collision plots of a particle chain (paper Fig 8b, 8c) from a :class:`Recording`.

- :func:`contact_intervals`: (pair, t_begin, t_end) from the engine's collision events.
- :func:`collision_segments`: the spatio-temporal plot's segments: at every record time t,
  each pair in contact is linked by a horizontal line from x_i to x_j (minimum image) at
  height t; x horizontal, t vertical (Fig 8c).
- :func:`collision_plot`, :func:`trajectory_plot`: static figures (PNG), the latter x̃_i(t)
  with the reference line x̃ = x̃(0) + ratio v t (Fig 8b, ratio = 3/7).
"""
from __future__ import annotations

import numpy as np

from ..geometry import BOX_ORIGIN
from .frames import Recording, pair_list, wrap_x


def contact_intervals(events, t_end: float):
    """[(pair, t_begin, t_end)] from event rows (t, pair, +1 begins / -1 ends); a contact
    open at the start begins at 0, one open at the end ends at ``t_end``."""
    out = []
    events = np.asarray(events, float).reshape(-1, 3)
    if not len(events):
        return out
    order = np.lexsort((events[:, 0], events[:, 1]))
    ev = events[order]
    for p in np.unique(ev[:, 1]).astype(int):
        rows = ev[ev[:, 1] == p]
        start = None
        for t, _, kind in rows:
            if kind > 0:
                if start is None:
                    start = t
            else:
                out.append((p, 0.0 if start is None else start, t))
                start = None
        if start is not None:
            out.append((p, start, float(t_end)))
    return out


def contact_matrix(rec: Recording) -> np.ndarray:
    """[T, pairs] bool: pair in contact at record time t_k (gap < 0 there, or a contact
    interval from the events overlapping [t_k - Δ/2, t_k + Δ/2), Δ = record spacing, so
    short collisions between two records are not lost)."""
    T = len(rec.times)
    n = rec.particles
    P = n * (n - 1) // 2
    m = np.zeros((T, P), bool)
    if rec.gaps.size:
        m |= rec.gaps < 0
    half = 0.5 * rec.record_every
    for p, a, b in contact_intervals(rec.events, rec.t_end):
        k0 = int(np.searchsorted(rec.times, a - half, side="right"))
        k1 = int(np.searchsorted(rec.times, b + half, side="left"))
        m[k0:k1, p] = True
    return m


def collision_segments(rec: Recording, t_range=None, max_rows=None):
    """Segments [S, 2, 2] ((x_i, t), (x_j, t)) of pairs in contact, sorted by t, and
    their times [S]. A pair across the periodic boundary gives two segments (one per image).

    t_range: (t0, t1) kept; max_rows: at most this many sampled times in it (every k-th
    record, so that lines stay apart in a plot of limited height)."""
    pairs = pair_list(rec.particles)
    if not len(pairs):
        return np.zeros((0, 2, 2)), np.zeros(0)
    m = contact_matrix(rec)
    t0, t1 = t_range if t_range is not None else (rec.times[0], rec.times[-1])
    rows = np.nonzero((rec.times >= t0 - 1e-9) & (rec.times <= t1 + 1e-9))[0]
    if max_rows is not None and len(rows) > max_rows:
        rows = rows[::int(np.ceil(len(rows) / max_rows))]
    sub = np.zeros_like(m)
    sub[rows] = m[rows]
    k, p = np.nonzero(sub)
    L = rec.scene.length
    t = rec.times[k]
    xi = wrap_x(rec.positions[k, pairs[p, 0], 0], L)
    dx = rec.positions[k, pairs[p, 1], 0] - rec.positions[k, pairs[p, 0], 0]
    dx -= L * np.round(dx / L)
    xj = xi + dx
    segs = [np.stack([np.stack([xi, t], 1), np.stack([xj, t], 1)], 1)]
    times = [t]
    hi = BOX_ORIGIN + L
    out_r = xj > hi
    out_l = xj < BOX_ORIGIN
    for mask, shift in ((out_r, -L), (out_l, L)):
        if np.any(mask):
            s = segs[0][mask].copy()
            s[:, :, 0] += shift
            segs.append(s)
            times.append(t[mask])
    segs = np.concatenate(segs)
    times = np.concatenate(times)
    order = np.argsort(times, kind="stable")
    return segs[order], times[order]


def figure(size=(640, 480)):
    """A matplotlib Figure of ``size`` pixels on an Agg canvas (no pyplot, no display)."""
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    fig = Figure(figsize=(size[0] / 100, size[1] / 100), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def collision_plot(rec: Recording, path=None, size=(480, 640), t_range=None, ax=None, max_rows=None):
    """Spatio-temporal collision plot (Fig 8c): x horizontal over the box, t vertical.
    max_rows: sampled times shown (default: one per 2 pixels of height). Writes a PNG
    when ``path`` is given; returns the figure (or the axes given)."""
    from matplotlib.collections import LineCollection
    t0, t1 = t_range if t_range is not None else (float(rec.times[0]), float(rec.times[-1]))
    segs, times = collision_segments(rec, (t0, t1), max_rows or size[1] // 2)
    keep = slice(None)
    fig = None
    if ax is None:
        fig = figure(size)
        ax = fig.add_subplot(111)
    ax.add_collection(LineCollection(segs[keep], colors="black", linewidths=0.6))
    ax.set_xlim(BOX_ORIGIN, BOX_ORIGIN + rec.scene.length)
    ax.set_ylim(t0, t1)
    ax.set_xlabel("x")
    ax.set_ylabel("t")
    sc = rec.scene
    ax.set_title(f"collisions, N = {sc.particles}, L = {sc.length:g}, h = {sc.height:g}, "
                 f"v = {sc.velocity[0]:g}", fontsize=9)
    return _finish(fig, ax, path)


def _finish(fig, ax, path):
    """A figure made here is laid out, saved when ``path`` is given, and returned; an axis
    handed in by the caller is returned as it is."""
    if fig is None:
        return ax
    fig.tight_layout()
    if path is not None:
        fig.savefig(path)
    return fig


def trajectory_plot(rec: Recording, path=None, size=(640, 480), ratio: float = 3.0 / 7.0, ax=None):
    """x̃_i(t) of every particle (Fig 8b) with the line x̃ = <x̃(0)> + ratio v t
    (``ratio`` = 3/7 for the chain; None draws none). Writes a PNG when ``path`` is given."""
    fig = None
    if ax is None:
        fig = figure(size)
        ax = fig.add_subplot(111)
    t = rec.times
    sc = rec.scene
    v = sc.velocity[0]
    for i in range(rec.particles):
        ax.plot(t, rec.positions[:, i, 0], lw=0.8)
    if ratio is not None:
        x0 = float(np.mean(rec.positions[0, :, 0]))
        ax.plot(t, x0 + ratio * v * (t - t[0]), "k--", lw=1.4,
                label=f"x̃(0) + {_fraction(ratio)} v t")
        ax.legend(loc="upper left", fontsize=8, frameon=False)
    half = len(t) // 2
    if len(t) > 2:
        V = (rec.positions[-1, :, 0] - rec.positions[half, :, 0]) / (t[-1] - t[half])
        ax.text(0.98, 0.02, f"V/v over the second half: {np.mean(V) / v:.3f} (mean), "
                f"{np.min(V) / v:.3f}..{np.max(V) / v:.3f}", transform=ax.transAxes, ha="right",
                va="bottom", fontsize=8)
    ax.set_xlabel("t")
    ax.set_ylabel("x̃ (unwrapped)")
    ax.set_title(f"N = {sc.particles}, L = {sc.length:g}, h = {sc.height:g}, v = {v:g}", fontsize=9)
    return _finish(fig, ax, path)


def _fraction(x):
    from fractions import Fraction
    f = Fraction(x).limit_denominator(12)
    return f"({f.numerator}/{f.denominator})" if f.denominator != 1 else f"{f.numerator}"
