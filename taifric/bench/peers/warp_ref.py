"""NVIDIA Warp peer: a ``@wp.kernel`` with one thread per replica and the time loop inside,
on Warp's CPU device (float64), the scheme written out as in the C and Numba peers.

Optional (``pip install taifric[bench]``); ``available()`` says whether warp imports.
Warp has no setting for the number of CPU threads of a launch, so ``threads`` is ignored:
compare it on the one-thread rows.
"""
from __future__ import annotations

import contextlib
import importlib.util
import sys

import numpy as np

_wp = None
_kernels = {}


def available() -> bool:
    return importlib.util.find_spec("warp") is not None


def _import():
    global _wp
    if _wp is None:
        with contextlib.redirect_stdout(sys.stderr):  # Warp's banner: stdout belongs to results
            import warp as wp
            wp.config.quiet = True
            wp.init()
        _wp = wp
    return _wp


def _build():
    wp = _wp
    f64 = wp.float64

    @wp.func
    def contact(sx: f64, sy: f64, wv: f64, vx: f64, vy: f64, K: f64, eta: f64, rsum: f64):
        d = wp.sqrt(sx * sx + sy * sy)
        ov = rsum - d
        f = f64(0.0)
        nx = sx / d
        ny = sy / d
        if ov > f64(0.0):
            f = K * ov + eta * ((wv - vx) * nx + (f64(0.0) - vy) * ny)
        return wp.vec3d(f * nx, f * ny, f)

    @wp.func
    def rhs(x: f64, y: f64, vx: f64, vy: f64, X: f64, par: wp.array(dtype=f64)):
        K = par[0]
        eta = par[1]
        rsum = par[2] + par[3]
        m = par[4]
        h = par[5]
        s = par[6]
        V = par[7]
        Fx = f64(0.0)
        Fy = f64(0.0)
        R = f64(0.0)
        u = x - f64(1.0)
        j0 = wp.floor(u)
        c = contact(u - j0, y, f64(0.0), vx, vy, K, eta, rsum)
        Fx = Fx + c[0]
        Fy = Fy + c[1]
        c = contact(u - (j0 + f64(1.0)), y, f64(0.0), vx, vy, K, eta, rsum)
        Fx = Fx + c[0]
        Fy = Fy + c[1]
        u = x - f64(1.0) - (s + X)
        j0 = wp.floor(u)
        c = contact(u - j0, y - h, V, vx, vy, K, eta, rsum)
        Fx = Fx + c[0]
        Fy = Fy + c[1]
        R = R + c[0]
        c = contact(u - (j0 + f64(1.0)), y - h, V, vx, vy, K, eta, rsum)
        Fx = Fx + c[0]
        Fy = Fy + c[1]
        R = R + c[0]
        return wp.vec3d(Fx / m, Fy / m, R)

    @wp.kernel
    def rk4_kernel(st: wp.array2d(dtype=f64), par: wp.array(dtype=f64), dt: f64, n_steps: int, n_window: int):
        r = wp.tid()
        x = st[r, 0]
        y = st[r, 1]
        vx = st[r, 2]
        vy = st[r, 3]
        X = st[r, 4]
        IF = st[r, 5]
        V = par[7]
        hh = f64(0.5) * dt
        sixth = dt / f64(6.0)
        two = f64(2.0)
        for k in range(n_steps):
            if k == n_window:
                IF = f64(0.0)
            a1 = rhs(x, y, vx, vy, X, par)
            v2x = vx + hh * a1[0]
            v2y = vy + hh * a1[1]
            a2 = rhs(x + hh * vx, y + hh * vy, v2x, v2y, X + hh * V, par)
            v3x = vx + hh * a2[0]
            v3y = vy + hh * a2[1]
            a3 = rhs(x + hh * v2x, y + hh * v2y, v3x, v3y, X + hh * V, par)
            v4x = vx + dt * a3[0]
            v4y = vy + dt * a3[1]
            a4 = rhs(x + dt * v3x, y + dt * v3y, v4x, v4y, X + dt * V, par)
            x = x + sixth * (vx + two * v2x + two * v3x + v4x)
            y = y + sixth * (vy + two * v2y + two * v3y + v4y)
            vx = vx + sixth * (a1[0] + two * a2[0] + two * a3[0] + a4[0])
            vy = vy + sixth * (a1[1] + two * a2[1] + two * a3[1] + a4[1])
            X = X + sixth * (V + two * V + two * V + V)
            IF = IF + sixth * (a1[2] + two * a2[2] + two * a3[2] + a4[2])
        st[r, 0] = x
        st[r, 1] = y
        st[r, 2] = vx
        st[r, 3] = vy
        st[r, 4] = X
        st[r, 5] = IF

    @wp.kernel
    def verlet_kernel(st: wp.array2d(dtype=f64), par: wp.array(dtype=f64), dt: f64, n_steps: int, n_window: int):
        r = wp.tid()
        x = st[r, 0]
        y = st[r, 1]
        vx = st[r, 2]
        vy = st[r, 3]
        X = st[r, 4]
        IF = st[r, 5]
        V = par[7]
        hh = f64(0.5) * dt
        a = rhs(x, y, vx, vy, X, par)
        for k in range(n_steps):
            if k == n_window:
                IF = f64(0.0)
            hx = vx + hh * a[0]
            hy = vy + hh * a[1]
            x = x + dt * hx
            y = y + dt * hy
            X = X + dt * V
            b = rhs(x, y, hx + hh * a[0], hy + hh * a[1], X, par)
            vx = hx + hh * b[0]
            vy = hy + hh * b[1]
            IF = IF + hh * (a[2] + b[2])
            a = b
        st[r, 0] = x
        st[r, 1] = y
        st[r, 2] = vx
        st[r, 3] = vy
        st[r, 4] = X
        st[r, 5] = IF

    return {"rk4": rk4_kernel, "verlet": verlet_kernel}


def run(problem, threads: int = 1):
    """Advance ``problem`` (a PeerProblem) on Warp's CPU device; returns the final states [R, 6]."""
    if not available():
        raise RuntimeError("warp is not installed (pip install taifric[bench])")
    wp = _import()
    if not _kernels:
        _kernels.update(_build())
    st = wp.array(np.ascontiguousarray(problem.state0, np.float64), dtype=wp.float64, device="cpu")
    par = wp.array(np.asarray(problem.par, np.float64), dtype=wp.float64, device="cpu")
    with contextlib.redirect_stdout(sys.stderr):  # the first launch reports its module compile
        wp.launch(_kernels[problem.integrator], dim=problem.replicas,
                  inputs=[st, par, wp.float64(problem.dt), int(problem.n_steps), int(problem.n_window)], device="cpu")
        wp.synchronize_device("cpu")
    return st.numpy().astype(np.float64)
