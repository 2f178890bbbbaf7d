"""A prototype Taichi kernel for the N = 1 normal-force scene: the state in registers.

Not part of the engine: it measures what the engine's design costs. It runs the same
problem as the peers (``peers.PeerProblem``: taifric's "rk4" or "verlet", same start,
same dt) with the engine's padded replica loop (one replica per block of 1024
iterations, so small ensembles use every thread), but

- the replica's state lives in local variables for the whole time loop (the engine
  reads and writes ``y[r, slot, q]`` ndarray elements for every stage, ~11 components
  and 8 slots per replica);
- the wall lookup is ``floor`` of the particle's x in each wall's frame (the engine walks a
  cell table of dynamic length through ndarrays);
- no per-step guard loop, records, stage schedule or contact flags.

The difference in ns per particle-step between this and ``taifric`` is the price of the
engine's generality; see RESULTS.md, "Peers".
"""


import functools

import numpy as np
import taichi as ti

BLOCK = 1024


@ti.func
def _contact(sx, sy, wv, vx, vy, K, eta, rsum):
    d = ti.sqrt(sx * sx + sy * sy)
    ov = rsum - d
    fx = 0.0
    fy = 0.0
    if ov > 0.0:
        nx = sx / d
        ny = sy / d
        f = K * ov + eta * ((wv - vx) * nx + (0.0 - vy) * ny)
        fx = f * nx
        fy = f * ny
    return fx, fy


@ti.func
def _rhs(x, y, vx, vy, X, K, eta, rsum, m, h, s, V):
    u = x - 1.0
    j0 = ti.floor(u)
    f1x, f1y = _contact(u - j0, y, 0.0, vx, vy, K, eta, rsum)
    f2x, f2y = _contact(u - (j0 + 1.0), y, 0.0, vx, vy, K, eta, rsum)
    uu = x - 1.0 - (s + X)
    k0 = ti.floor(uu)
    f3x, f3y = _contact(uu - k0, y - h, V, vx, vy, K, eta, rsum)
    f4x, f4y = _contact(uu - (k0 + 1.0), y - h, V, vx, vy, K, eta, rsum)
    Fx = f1x + f2x + f3x + f4x
    Fy = f1y + f2y + f3y + f4y
    return Fx / m, Fy / m, f3x + f4x


@functools.lru_cache(maxsize=None)
def build(verlet: bool):
    @ti.kernel
    def advance(st: ti.types.ndarray(), par: ti.types.ndarray(), dt: ti.f64, n_steps: ti.i64,
                n_window: ti.i64):
        K = par[0]
        eta = par[1]
        rsum = par[2] + par[3]
        m = par[4]
        h = par[5]
        s = par[6]
        V = par[7]
        hh = 0.5 * dt
        sixth = dt / 6.0
        ti.loop_config(block_dim=BLOCK)
        for it in range(st.shape[0] * BLOCK):
            if it % BLOCK == 0:
                r = it // BLOCK
                x = st[r, 0]
                y = st[r, 1]
                vx = st[r, 2]
                vy = st[r, 3]
                X = st[r, 4]
                IF = st[r, 5]
                if ti.static(verlet):
                    ax, ay, f = _rhs(x, y, vx, vy, X, K, eta, rsum, m, h, s, V)
                    k = ti.i64(0)
                    while k < n_steps:
                        if k == n_window:
                            IF = 0.0
                        hx = vx + hh * ax
                        hy = vy + hh * ay
                        x = x + dt * hx
                        y = y + dt * hy
                        X = X + dt * V
                        bx, by, g = _rhs(x, y, hx + hh * ax, hy + hh * ay, X, K, eta, rsum, m, h, s, V)
                        vx = hx + hh * bx
                        vy = hy + hh * by
                        IF = IF + hh * (f + g)
                        ax = bx
                        ay = by
                        f = g
                        k += 1
                else:
                    k = ti.i64(0)
                    while k < n_steps:
                        if k == n_window:
                            IF = 0.0
                        a1x, a1y, f1 = _rhs(x, y, vx, vy, X, K, eta, rsum, m, h, s, V)
                        v2x = vx + hh * a1x
                        v2y = vy + hh * a1y
                        a2x, a2y, f2 = _rhs(x + hh * vx, y + hh * vy, v2x, v2y, X + hh * V,
                                            K, eta, rsum, m, h, s, V)
                        v3x = vx + hh * a2x
                        v3y = vy + hh * a2y
                        a3x, a3y, f3 = _rhs(x + hh * v2x, y + hh * v2y, v3x, v3y, X + hh * V,
                                            K, eta, rsum, m, h, s, V)
                        v4x = vx + dt * a3x
                        v4y = vy + dt * a3y
                        a4x, a4y, f4 = _rhs(x + dt * v3x, y + dt * v3y, v4x, v4y, X + dt * V,
                                            K, eta, rsum, m, h, s, V)
                        x += sixth * (vx + 2.0 * v2x + 2.0 * v3x + v4x)
                        y += sixth * (vy + 2.0 * v2y + 2.0 * v3y + v4y)
                        vx += sixth * (a1x + 2.0 * a2x + 2.0 * a3x + a4x)
                        vy += sixth * (a1y + 2.0 * a2y + 2.0 * a3y + a4y)
                        X += sixth * (V + 2.0 * V + 2.0 * V + V)
                        IF += sixth * (f1 + 2.0 * f2 + 2.0 * f3 + f4)
                        k += 1
                st[r, 0] = x
                st[r, 1] = y
                st[r, 2] = vx
                st[r, 3] = vy
                st[r, 4] = X
                st[r, 5] = IF

    return advance


def run(problem, threads=None):
    """Advance ``problem`` (threads: those of the process's ti.init); final states [R, 6]."""
    st = np.ascontiguousarray(problem.state0, np.float64).copy()
    build(problem.integrator == "verlet")(st, np.asarray(problem.par, np.float64), float(problem.dt),
                                          int(problem.n_steps), int(problem.n_window))
    return st
