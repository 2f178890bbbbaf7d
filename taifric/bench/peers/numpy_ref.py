"""NumPy peer: the same step vectorised over replicas (arrays of shape [R]), time loop in Python."""
from __future__ import annotations

import numpy as np


def _rhs(x, y, vx, vy, X, par):
    K, eta, r1, r2, m, h, s, V = par
    Fx = np.zeros_like(x)
    Fy = np.zeros_like(x)
    R = np.zeros_like(x)
    for w in range(2):
        u = x - 1.0 - ((s + X) if w == 1 else 0.0)
        cy = h if w == 1 else 0.0
        wv = V if w == 1 else 0.0
        j0 = np.floor(u)
        for q in range(2):
            sx = u - (j0 + q)
            sy = y - cy
            d = np.sqrt(sx * sx + sy * sy)
            ov = r1 + r2 - d
            nx = sx / d
            ny = sy / d
            f = K * ov + eta * ((wv - vx) * nx + (0.0 - vy) * ny)
            f = np.where(ov > 0.0, f, 0.0)
            Fx += f * nx
            Fy += f * ny
            if w == 1:
                R += f * nx
    return Fx / m, Fy / m, R


def run(problem, threads: int = 1):
    """Advance ``problem``; returns the final states [R, 6] (threads: ignored, NumPy is serial here)."""
    st = np.array(problem.state0, np.float64)
    par = tuple(float(p) for p in problem.par)
    V = par[7]
    dt = problem.dt
    hh = 0.5 * dt
    sixth = dt / 6.0
    x, y, vx, vy, X, IF = (st[:, k].copy() for k in range(6))
    if problem.integrator == "rk4":
        for k in range(problem.n_steps):
            if k == problem.n_window:
                IF[:] = 0.0
            a1x, a1y, f1 = _rhs(x, y, vx, vy, X, par)
            v2x = vx + hh * a1x
            v2y = vy + hh * a1y
            a2x, a2y, f2 = _rhs(x + hh * vx, y + hh * vy, v2x, v2y, X + hh * V, par)
            v3x = vx + hh * a2x
            v3y = vy + hh * a2y
            a3x, a3y, f3 = _rhs(x + hh * v2x, y + hh * v2y, v3x, v3y, X + hh * V, par)
            v4x = vx + dt * a3x
            v4y = vy + dt * a3y
            a4x, a4y, f4 = _rhs(x + dt * v3x, y + dt * v3y, v4x, v4y, X + dt * V, par)
            x = x + sixth * (vx + 2.0 * v2x + 2.0 * v3x + v4x)
            y = y + sixth * (vy + 2.0 * v2y + 2.0 * v3y + v4y)
            vx = vx + sixth * (a1x + 2.0 * a2x + 2.0 * a3x + a4x)
            vy = vy + sixth * (a1y + 2.0 * a2y + 2.0 * a3y + a4y)
            X = X + sixth * (V + 2.0 * V + 2.0 * V + V)
            IF = IF + sixth * (f1 + 2.0 * f2 + 2.0 * f3 + f4)
    else:
        ax, ay, f = _rhs(x, y, vx, vy, X, par)
        for k in range(problem.n_steps):
            if k == problem.n_window:
                IF[:] = 0.0
            hx = vx + hh * ax
            hy = vy + hh * ay
            x = x + dt * hx
            y = y + dt * hy
            X = X + dt * V
            bx, by, g = _rhs(x, y, hx + hh * ax, hy + hh * ay, X, par)
            vx = hx + hh * bx
            vy = hy + hh * by
            IF = IF + hh * (f + g)
            ax, ay, f = bx, by, g
    return np.stack([x, y, vx, vy, X, IF], axis=1)
