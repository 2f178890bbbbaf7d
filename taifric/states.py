"""Locking states and how long they live (shared by ``taifric atlas`` and ``taifric paper``).

A locking state is the ratio V/v of the discs' mean velocity to the wall's, named as a
simple fraction (:func:`identify_fraction`), measured in windows of
fixed length. The model's half-turn + boost symmetry maps a state r onto 1 − r (MODEL.md;
renders/paper/REPORT.md: the branch a run takes at the symmetric saddle is chosen by
rounding), so a state is counted together with its mirror: :func:`mirror_class` names the
pair ("1/3|2/3", "0|1"; "1/2" is its own mirror).

- :func:`identify_fraction`: V/v named as the nearest simple fraction within a tolerance;
  :func:`window_ratios`: V/v over consecutive windows of a trajectory; :func:`state_runs`:
  runs of one label (censored at the end of the record); :func:`mirror_label`: r → 1 − r.
- :func:`window_states`: per window, the class of the whole system (every disc in the same
  fraction, else "other") from windowed velocities V_i (e.g. one protocol stage per window).
- :func:`occupation`: fraction of replicas in each class per window, with binomial errors.
- :func:`residences`: residence times (runs of one class), each flagged censored when the
  run reached the end of the record.
- :func:`kaplan_meier`: survival curve S(t) of residence times with right censoring.
- :func:`mean_lifetime`: exponential mean lifetime τ = exposure / exits with an exact
  (Garwood, Poisson) confidence interval; with no exit only a lower bound.

Classes: "0|1" are the trapped states (a disc stuck to one wall; no collisions needed);
every other named class is a collision-sustained locked state (:func:`is_collision_state`).
"""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

#: the simple fractions a locking ratio V/v is named by (paper: 0, 1/3, 3/7, 1/2, 2/3, 5/6, 1)
FRACTIONS = (0.0, 1 / 6, 1 / 4, 1 / 3, 3 / 7, 1 / 2, 4 / 7, 2 / 3, 3 / 4, 5 / 6, 1.0)
#: V/v within this of a fraction is in that state
STATE_TOL = 0.02


def fraction_name(f: float) -> str:
    fr = Fraction(f).limit_denominator(12)
    return str(fr.numerator) if fr.denominator == 1 else f"{fr.numerator}/{fr.denominator}"


def identify_fraction(ratio, tol: float = STATE_TOL, fractions=FRACTIONS):
    """Name V/v as the nearest simple fraction within ``tol`` ("0", "2/3", ...), else
    "other". Works elementwise on arrays (returns a list then); NaN -> "n/a"."""
    if np.ndim(ratio) > 0:
        return [identify_fraction(r, tol, fractions) for r in np.ravel(ratio)]
    r = float(ratio)
    if not np.isfinite(r):
        return "n/a"
    f = np.asarray(fractions)
    k = int(np.argmin(np.abs(f - r)))
    if abs(f[k] - r) <= tol:
        return fraction_name(f[k])
    return "other"


def label_value(label: str) -> float:
    """The fraction a label names (NaN for other / n/a)."""
    if label in ("other", "n/a"):
        return np.nan
    return float(Fraction(label))


def mirror_label(label: str) -> str:
    """The mirror state 1 − r of a fraction label ("2/3" → "1/3"); other / n/a unchanged."""
    v = label_value(label)
    return label if not np.isfinite(v) else fraction_name(1 - v)


def window_ratios(times, x, v, window):
    """V/v of the unwrapped coordinate ``x`` [T] (or [T, n]) over consecutive windows of
    length ``window`` (time units). Returns (window start times [W], ratios [W] or [W, n])."""
    times = np.asarray(times, float)
    x = np.asarray(x, float)
    if len(times) < 2:
        return np.zeros(0), np.zeros((0,) + x.shape[1:])
    edges = np.arange(times[0], times[-1] + 1e-9, window)
    if len(edges) < 2:
        return np.zeros(0), np.zeros((0,) + x.shape[1:])
    idx = np.searchsorted(times, edges - 1e-9)
    idx = np.clip(idx, 0, len(times) - 1)
    dt = times[idx[1:]] - times[idx[:-1]]
    dx = x[idx[1:]] - x[idx[:-1]]
    shape = (-1,) + (1,) * (x.ndim - 1)
    return edges[:-1], dx / (v * dt.reshape(shape))


def state_runs(labels, window):
    """Runs of equal consecutive labels: list of (label, start index, length in time,
    censored) where censored means the run reached the end of the record."""
    runs = []
    n = len(labels)
    i = 0
    while i < n:
        j = i
        while j + 1 < n and labels[j + 1] == labels[i]:
            j += 1
        runs.append((labels[i], i, (j - i + 1) * window, j == n - 1))
        i = j + 1
    return runs

TRAPPED = "0|1"
OTHER = "other"
UNKNOWN = "n/a"


def mirror_class(label: str) -> str:
    """The class of a fraction label and its mirror 1 − r: "2/3" and "1/3" → "1/3|2/3"."""
    if label in (OTHER, UNKNOWN):
        return label
    r = Fraction(label)
    a, b = sorted((r, 1 - r))
    name = lambda f: str(f.numerator) if f.denominator == 1 else f"{f.numerator}/{f.denominator}"
    return name(a) if a == b else f"{name(a)}|{name(b)}"


def is_collision_state(cls: str) -> bool:
    """A named locked class other than the wall traps 0|1."""
    return cls not in (TRAPPED, OTHER, UNKNOWN)


def class_value(cls: str) -> float:
    """The larger member of a class (2/3 for "1/3|2/3"); NaN for other / n/a."""
    if cls in (OTHER, UNKNOWN):
        return math.nan
    return float(Fraction(cls.split("|")[-1]))


def window_states(V, v, tol: float = 0.02):
    """Class per window from windowed mean velocities.

    V: [W, N] (or [R, W, N]) mean velocity of each disc in each window; v: the wall
    velocity (scalar or broadcastable to [..., W]). A window's class is the mirror class of
    the fraction every disc is within ``tol`` of; "other" if the discs disagree or match no
    fraction; "n/a" where V is not finite. Returns a list [W] (or a list of lists [R][W]).
    """
    V = np.asarray(V, float)
    if V.ndim == 3:
        return [window_states(row, v if np.ndim(v) == 0 else np.asarray(v)[r], tol)
                for r, row in enumerate(V)]
    ratios = V / np.reshape(np.broadcast_to(v, V.shape[:1]), (-1, 1))
    out = []
    for row in ratios:
        if not np.all(np.isfinite(row)):
            out.append(UNKNOWN)
            continue
        names = set(identify_fraction(row, tol))
        out.append(mirror_class(names.pop()) if len(names) == 1 else OTHER)
    return out


def occupation(labels):
    """Fraction of replicas in each class per window.

    labels: [R][W] classes. Returns dict class -> (fraction [W], standard error [W]);
    windows with "n/a" (a stopped replica) are left out of that window's count.
    """
    L = np.asarray(labels, dtype=object)
    valid = L != UNKNOWN
    count = valid.sum(axis=0).astype(float)
    out = {}
    for cls in sorted({c for c in L.ravel() if c != UNKNOWN}, key=_order):
        k = (L == cls).sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            p = np.where(count > 0, k / np.maximum(count, 1), np.nan)
            err = np.sqrt(np.maximum(p * (1 - p), 1.0 / np.maximum(count, 1)) / np.maximum(count, 1))
        out[cls] = (p, err)
    return out


def _order(cls):
    v = class_value(cls)
    return (0 if np.isfinite(v) else 1, v if np.isfinite(v) else 0, cls)


def residences(labels, window: float):
    """Residence times per class: dict class -> (durations [k], censored [k] bool).

    labels: [R][W] classes in windows of ``window`` time units; a run of equal classes is
    one residence (its duration a multiple of the window); a run that reaches the last
    window is censored (the state outlived the record). A run that starts in the first
    window began before the record (the start's transient): it counts as a residence."""
    out = {}
    for row in labels:
        for cls, _, length, censored in state_runs(list(row), window):
            if cls == UNKNOWN:
                continue
            d, c = out.setdefault(cls, ([], []))
            d.append(length)
            c.append(bool(censored))
    return {k: (np.asarray(d, float), np.asarray(c, bool)) for k, (d, c) in out.items()}


def kaplan_meier(durations, censored):
    """Kaplan–Meier survival curve: (times [k], S [k]) as a step function starting at
    (0, 1); S drops at each observed exit time, censored residences leave the risk set."""
    d = np.asarray(durations, float)
    c = np.asarray(censored, bool)
    times = [0.0]
    surv = [1.0]
    s = 1.0
    for t in np.unique(d[~c]):
        at_risk = np.sum(d >= t)
        exits = np.sum((d == t) & ~c)
        if at_risk > 0:
            s *= 1.0 - exits / at_risk
        times.append(float(t))
        surv.append(s)
    return np.array(times), np.array(surv)


def _poisson_cdf(k: int, mu: float) -> float:
    """P(X <= k) for X ~ Poisson(mu) (log-space sum; exact enough for k up to ~1e5)."""
    if mu <= 0:
        return 1.0
    logs = [-mu + j * math.log(mu) - math.lgamma(j + 1) for j in range(k + 1)]
    top = max(logs)
    return min(1.0, math.exp(top) * sum(math.exp(x - top) for x in logs))


def _solve_mu(f, target, lo=0.0, hi=None):
    """mu with f(mu) = target for f decreasing in mu (bisection)."""
    hi = hi or 10.0
    while f(hi) > target:
        hi *= 2
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if f(mid) > target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def poisson_interval(k: int, confidence: float = 0.95):
    """Exact (Garwood) interval for the mean of a Poisson count k."""
    a = 1 - confidence
    # lower: P(X >= k; mu) = a/2, i.e. P(X <= k - 1; mu) = 1 - a/2; upper: P(X <= k; mu) = a/2
    lo = 0.0 if k == 0 else _solve_mu(lambda m: _poisson_cdf(k - 1, m), 1 - a / 2, hi=k + 10.0)
    hi = _solve_mu(lambda m: _poisson_cdf(k, m), a / 2, hi=k + 10.0)
    return lo, hi


def mean_lifetime(durations, censored, confidence: float = 0.95):
    """Mean lifetime of a state assuming a constant exit rate (exponential residences).

    τ̂ = (total time in the state) / (number of observed exits) with the exact interval
    [E / μ_hi, E / μ_lo] from the Poisson interval of the exit count. With no exit,
    τ̂ = inf and the lower bound E / μ_hi (μ_hi = −ln((1 − c)/2)) is all the data say.
    Returns dict(tau, lo, hi, exits, exposure, residences, longest)."""
    d = np.asarray(durations, float)
    c = np.asarray(censored, bool)
    exposure = float(d.sum())
    exits = int(np.sum(~c))
    mu_lo, mu_hi = poisson_interval(exits, confidence)
    tau = exposure / exits if exits else math.inf
    return dict(tau=tau, lo=exposure / mu_hi if exposure > 0 else 0.0,
                hi=exposure / mu_lo if mu_lo > 0 else math.inf,
                exits=exits, exposure=exposure, residences=int(d.size),
                longest=float(d.max()) if d.size else 0.0)


def lifetime_table(labels, window: float, confidence: float = 0.95):
    """mean_lifetime for every class of ``labels`` [R][W]: dict class -> dict."""
    return {cls: mean_lifetime(d, c, confidence)
            for cls, (d, c) in sorted(residences(labels, window).items(), key=lambda kv: _order(kv[0]))}
