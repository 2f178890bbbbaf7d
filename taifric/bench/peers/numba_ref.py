"""Numba peer: ``@njit(parallel=True)``, ``prange`` over replicas, scalar time loop inside.

Optional dependency (``pip install taifric[bench]``); ``available()`` says whether numba
imports.
"""
from __future__ import annotations

import math

import numpy as np

try:
    import numba
    from numba import njit, prange
except ImportError:  # pragma: no cover - optional
    numba = None

from . import INTEGRATOR_CODES


def available() -> bool:
    return numba is not None


if numba is not None:
    @njit(inline="always")
    def _rhs(x, y, vx, vy, X, K, eta, r1, r2, m, h, s, V):
        Fx = 0.0
        Fy = 0.0
        R = 0.0
        for w in range(2):
            u = x - 1.0 - ((s + X) if w == 1 else 0.0)
            cy = h if w == 1 else 0.0
            wv = V if w == 1 else 0.0
            j0 = math.floor(u)
            for q in range(2):
                sx = u - (j0 + q)
                sy = y - cy
                d = math.sqrt(sx * sx + sy * sy)
                ov = r1 + r2 - d
                if ov > 0.0:
                    nx = sx / d
                    ny = sy / d
                    f = K * ov + eta * ((wv - vx) * nx + (0.0 - vy) * ny)
                    Fx += f * nx
                    Fy += f * ny
                    if w == 1:
                        R += f * nx
        return Fx / m, Fy / m, R

    @njit(parallel=True, cache=False)
    def _run(integrator, st, par, dt, n_steps, n_window):
        K, eta, r1, r2, m, h, s, V = par[0], par[1], par[2], par[3], par[4], par[5], par[6], par[7]
        hh = 0.5 * dt
        sixth = dt / 6.0
        for r in prange(st.shape[0]):
            x, y, vx, vy, X, IF = st[r, 0], st[r, 1], st[r, 2], st[r, 3], st[r, 4], st[r, 5]
            if integrator == 0:
                for k in range(n_steps):
                    if k == n_window:
                        IF = 0.0
                    a1x, a1y, f1 = _rhs(x, y, vx, vy, X, K, eta, r1, r2, m, h, s, V)
                    v2x = vx + hh * a1x
                    v2y = vy + hh * a1y
                    a2x, a2y, f2 = _rhs(x + hh * vx, y + hh * vy, v2x, v2y, X + hh * V,
                                        K, eta, r1, r2, m, h, s, V)
                    v3x = vx + hh * a2x
                    v3y = vy + hh * a2y
                    a3x, a3y, f3 = _rhs(x + hh * v2x, y + hh * v2y, v3x, v3y, X + hh * V,
                                        K, eta, r1, r2, m, h, s, V)
                    v4x = vx + dt * a3x
                    v4y = vy + dt * a3y
                    a4x, a4y, f4 = _rhs(x + dt * v3x, y + dt * v3y, v4x, v4y, X + dt * V,
                                        K, eta, r1, r2, m, h, s, V)
                    x += sixth * (vx + 2.0 * v2x + 2.0 * v3x + v4x)
                    y += sixth * (vy + 2.0 * v2y + 2.0 * v3y + v4y)
                    vx += sixth * (a1x + 2.0 * a2x + 2.0 * a3x + a4x)
                    vy += sixth * (a1y + 2.0 * a2y + 2.0 * a3y + a4y)
                    X += sixth * (V + 2.0 * V + 2.0 * V + V)
                    IF += sixth * (f1 + 2.0 * f2 + 2.0 * f3 + f4)
            else:
                ax, ay, f = _rhs(x, y, vx, vy, X, K, eta, r1, r2, m, h, s, V)
                for k in range(n_steps):
                    if k == n_window:
                        IF = 0.0
                    hx = vx + hh * ax
                    hy = vy + hh * ay
                    x = x + dt * hx
                    y = y + dt * hy
                    X = X + dt * V
                    bx, by, g = _rhs(x, y, hx + hh * ax, hy + hh * ay, X, K, eta, r1, r2, m, h, s, V)
                    vx = hx + hh * bx
                    vy = hy + hh * by
                    IF = IF + hh * (f + g)
                    ax = bx
                    ay = by
                    f = g
            st[r, 0] = x
            st[r, 1] = y
            st[r, 2] = vx
            st[r, 3] = vy
            st[r, 4] = X
            st[r, 5] = IF


def run(problem, threads: int = 1):
    """Advance ``problem``; returns the final states [R, 6]."""
    if numba is None:
        raise RuntimeError("numba is not installed (pip install taifric[bench])")
    numba.set_num_threads(min(int(threads), numba.config.NUMBA_NUM_THREADS))
    st = np.ascontiguousarray(problem.state0, np.float64).copy()
    _run(INTEGRATOR_CODES[problem.integrator], st, np.asarray(problem.par, np.float64),
         float(problem.dt), int(problem.n_steps), int(problem.n_window))
    return st


def compile_now():
    """Trigger the JIT compile (both integrators share one specialisation)."""
    if numba is None:
        return
    st = np.zeros((1, 6))
    st[0, :2] = (1.05, 0.82)
    _run(0, st, np.array([4200.0, 83.9, 0.425, 0.5, 0.7225, 1.64, 0.2505, 0.02]), 1e-3, 1, 0)
