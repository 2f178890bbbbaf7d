"""Analysis helpers for the paper experiments (pure NumPy, no Taichi).

- Locking states come from :mod:`taifric.states` (the one classification, shared with the
  atlas): :func:`identify_fraction`, :func:`window_ratios`, :func:`state_runs` are its;
  :func:`lifetimes` and :func:`final_state_fractions` summarise its residences and occupation.
- :func:`extrapolate_zero`: F_0 = lim_{v→0} ⟨F⟩ from the small-v points (linear fit,
  intercept with its standard error).
- :func:`detect_slips`: stick-slip events of a spring-driven wall.
- :func:`power_law`: exponent of ⟨F⟩ ∝ v^b with its standard error.
- :func:`broad_initial`: broadly randomised initial conditions that fit between the walls.
"""
from __future__ import annotations


import numpy as np

from ..states import (FRACTIONS, STATE_TOL, fraction_name, identify_fraction, label_value,  # noqa: F401
                      mirror_label, occupation, residences, state_runs, window_ratios)


def lifetimes(label_lists, window):
    """Per state over many replicas: dict label -> dict(runs, mean, max, censored, time_fraction),
    from :func:`taifric.states.residences` (windows of a stopped replica, "n/a", are no state).
    ``mean`` is the mean run length (time) including censored runs (a lower bound then)."""
    total = sum(len(l) for l in label_lists) * window
    out = {}
    for lab, (d, c) in residences(label_lists, window).items():
        out[lab] = dict(censored=int(c.sum()), runs=len(d), mean=float(d.mean()), max=float(d.max()),
                        time_fraction=float(d.sum() / total) if total else np.nan)
    return out


def final_state_fractions(labels):
    """Fraction of replicas per label with the binomial standard error: label -> (p, err, count),
    the one-window :func:`taifric.states.occupation` (a stopped replica, "n/a", has no state)."""
    labels = list(labels)
    occ = occupation([[lab] for lab in labels])
    return {lab: (float(p[0]), float(e[0]), labels.count(lab)) for lab, (p, e) in occ.items()}


def extrapolate_zero(v, F, k: int | None = None, sigma=None):
    """Intercept of a straight-line fit of F against v over the ``k`` smallest v.

    Returns (F_0, standard error, slope). With two points the error is taken from
    ``sigma`` (per-point errors) if given, else NaN. The standard error comes from the
    residuals (or sigma), so a curved ⟨F⟩(v) shows up as a large uncertainty.
    """
    v = np.asarray(v, float)
    F = np.asarray(F, float)
    ok = np.isfinite(v) & np.isfinite(F)
    v, F = v[ok], F[ok]
    order = np.argsort(v)
    v, F = v[order], F[order]
    if k is not None:
        v, F = v[:k], F[:k]
    if len(v) < 2:
        return np.nan, np.nan, np.nan
    A = np.stack([np.ones_like(v), v], axis=1)
    coef, *_ = np.linalg.lstsq(A, F, rcond=None)
    res = F - A @ coef
    dof = len(v) - 2
    if dof > 0:
        s2 = float(res @ res) / dof
    elif sigma is not None:
        s2 = float(np.mean(np.asarray(sigma, float) ** 2))
    else:
        s2 = np.nan
    if sigma is not None:
        s2 = max(s2, float(np.mean(np.asarray(sigma, float)[ok][order][:len(v)] ** 2)))
    cov = s2 * np.linalg.inv(A.T @ A)
    return float(coef[0]), float(np.sqrt(cov[0, 0])), float(coef[1])


def power_law(v, F, F_err=None):
    """Fit log F = a + b log v (weighted by F_err/F when given). Returns (b, err_b, a)."""
    v = np.asarray(v, float)
    F = np.asarray(F, float)
    ok = np.isfinite(v) & np.isfinite(F) & (v > 0) & (F > 0)
    x, y = np.log(v[ok]), np.log(F[ok])
    if len(x) < 2:
        return np.nan, np.nan, np.nan
    if F_err is not None:
        s = np.asarray(F_err, float)[ok] / F[ok]
        s = np.where(np.isfinite(s) & (s > 0), s, np.nanmax(s[np.isfinite(s)]) if np.any(np.isfinite(s)) else 1.0)
        w = 1.0 / np.maximum(s, 1e-6) ** 2
    else:
        w = np.ones_like(x)
    A = np.stack([np.ones_like(x), x], axis=1)
    W = np.diag(w)
    M = A.T @ W @ A
    coef = np.linalg.solve(M, A.T @ W @ y)
    res = y - A @ coef
    dof = max(len(x) - 2, 1)
    chi2 = float(res @ W @ res) / dof
    cov = np.linalg.inv(M) * (max(chi2, 1.0) if F_err is not None else chi2)
    return float(coef[1]), float(np.sqrt(cov[1, 1])), float(coef[0])


def detect_slips(times, X, v, t_from=0.0, factor=3.0, merge=5.0):
    """Slip events of a wall that mostly sticks: contiguous stretches where dX/dt exceeds
    ``factor`` × v (merged when closer than ``merge`` time units). Returns an array
    [E, 3] of (t_start, t_end, ΔX)."""
    t = np.asarray(times, float)
    X = np.asarray(X, float)
    if len(t) < 3:
        return np.zeros((0, 3))
    vel = np.gradient(X, t)
    fast = vel > factor * v
    events = []
    i = 0
    n = len(t)
    while i < n:
        if fast[i]:
            j = i
            while j + 1 < n and fast[j + 1]:
                j += 1
            if events and t[i] - events[-1][1] < merge:
                events[-1][1] = t[j]
                events[-1][3] = j
            else:
                events.append([t[i], t[j], i, j])
            i = j + 1
        else:
            i += 1
    out = []
    for t0, t1, i0, i1 in events:
        a, b = max(i0 - 1, 0), min(i1 + 1, n - 1)
        if t0 >= t_from and b < n - 1:
            out.append((t0, t1, X[b] - X[a]))
    return np.array(out).reshape(-1, 3)


def periodicity(times, F, period):
    """Correlation of F(t) with F(t + period) over the record (1 = exactly periodic)."""
    t = np.asarray(times, float)
    F = np.asarray(F, float)
    if len(t) < 4 or t[-1] - t[0] <= period:
        return np.nan
    lag = int(round(period / (t[1] - t[0])))
    a, b = F[:-lag], F[lag:]
    if a.std() == 0 or b.std() == 0:
        return np.nan
    return float(np.corrcoef(a, b)[0, 1])


def scaling_mismatch(X1, F1, X2, F2, span: float, shifts=None):
    """Mismatch between two resistance-force records plotted against wall displacement:
    F2(X) over its last ``span`` of X against F1(X - s), minimised over the shift s.
    Returns (relative RMS mismatch, best shift); relative to the RMS of F2 about its mean."""
    X1, F1, X2, F2 = (np.asarray(a, float) for a in (X1, F1, X2, F2))
    if len(X1) < 10 or len(X2) < 10:
        return np.nan, np.nan
    grid = np.linspace(X2[-1] - span, X2[-1], 2000)
    if grid[0] < X2[0]:
        return np.nan, np.nan
    f2 = np.interp(grid, X2, F2)
    lo, hi = X1[0] - grid[0], X1[-1] - grid[-1]
    if hi <= lo:
        return np.nan, np.nan
    if shifts is None:
        shifts = np.arange(lo, hi, 0.002)
    best = (np.inf, np.nan)
    scale = float(np.sqrt(np.mean((f2 - f2.mean()) ** 2)))
    for s in shifts:
        f1 = np.interp(grid + s, X1, F1)
        m = float(np.sqrt(np.mean((f1 - f2) ** 2)))
        if m < best[0]:
            best = (m, s)
    return best[0] / scale if scale > 0 else np.nan, float(best[1])


def clusters(gaps_row, n):
    """Cluster sizes (connected components of touching pairs, d < 0) at one record time."""
    parent = list(range(n))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    p = 0
    for i in range(n):
        for j in range(i + 1, n):
            if gaps_row[p] < 0:
                parent[find(i)] = find(j)
            p += 1
    sizes = {}
    for i in range(n):
        r = find(i)
        sizes[r] = sizes.get(r, 0) + 1
    return [s for s in sizes.values() if s > 1]


# ---------------------------------------------------------------- initial conditions
R1, R2 = 0.425, 0.5


def _wall_overlap(x, y, h, s):
    """Deepest overlap of a disc at (x, y) with the lower and upper semicircles."""
    best = -np.inf
    for c in (np.floor(x), np.ceil(x)):
        best = max(best, R1 + R2 - np.hypot(x - c, y))
    u = x - s
    for c in (np.floor(u), np.ceil(u)):
        best = max(best, R1 + R2 - np.hypot(u - c, y - h))
    return best


def broad_initial(n, h, L, rng, speed=0.2, tries=400, slack=0.06):
    """A broadly random start: wall phase s uniform in [0, 1); positions uniform in the box
    and the gap, kept only where they overlap the walls and the other discs by at most
    ``slack`` more than the best of ``tries`` candidates; velocities uniform in ±speed.
    Returns (positions [n, 2], velocities [n, 2], s)."""
    s = float(rng.uniform(0, 1))
    pos = []
    for i in range(n):
        cand = np.stack([rng.uniform(1.0, 1.0 + L, tries), rng.uniform(0.3, h - 0.3, tries)], axis=1)
        ov = np.empty(tries)
        for k, (x, y) in enumerate(cand):
            o = _wall_overlap(x, y, h, s)
            for (px, py) in pos:
                dx = (x - px + L / 2) % L - L / 2
                o = max(o, 2 * R1 - np.hypot(dx, y - py))
            ov[k] = o
        ok = np.nonzero(ov <= max(ov.min(), 0.0) + slack)[0]
        pos.append(tuple(cand[rng.choice(ok)]))
    vel = rng.uniform(-speed, speed, (n, 2))
    return np.array(pos), vel, s
