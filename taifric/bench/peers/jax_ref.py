"""JAX peer: the N = 1 step as a pure function of one replica's state, ``jax.vmap`` over
replicas, the time loop a ``lax.fori_loop``, all under ``jax.jit`` (float64).

Same scene, schemes ("rk4", "verlet") and operation order as the C and Numba peers.
Optional (``pip install taifric[bench]``); ``available()`` says whether jax imports.
Threads: decided at the first ``run`` of a process (jax is imported then); one thread sets
``--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1`` in XLA_FLAGS first.
"""
from __future__ import annotations

import importlib.util
import os

import numpy as np

_jax = None
_compiled = {}


def available() -> bool:
    return importlib.util.find_spec("jax") is not None


def _import(threads: int):
    global _jax
    if _jax is None:
        if threads == 1:
            flags = os.environ.get("XLA_FLAGS", "")
            os.environ["XLA_FLAGS"] = (flags + " --xla_cpu_multi_thread_eigen=false "
                                       "intra_op_parallelism_threads=1").strip()
        import jax
        jax.config.update("jax_enable_x64", True)
        jax.config.update("jax_platforms", "cpu")
        _jax = jax
    return _jax


def _build(integrator: str):
    jax = _jax
    jnp = jax.numpy
    lax = jax.lax

    def rhs(x, y, vx, vy, X, par):
        K, eta, r1, r2, m, h, s, V = par
        Fx = 0.0
        Fy = 0.0
        R = 0.0
        for w in range(2):
            u = x - 1.0 - ((s + X) if w == 1 else 0.0)
            cy = h if w == 1 else 0.0
            wv = V if w == 1 else 0.0
            j0 = jnp.floor(u)
            for q in range(2):
                sx = u - (j0 + q)
                sy = y - cy
                d = jnp.sqrt(sx * sx + sy * sy)
                ov = r1 + r2 - d
                nx = sx / d
                ny = sy / d
                f = jnp.where(ov > 0.0, K * ov + eta * ((wv - vx) * nx + (0.0 - vy) * ny), 0.0)
                Fx = Fx + f * nx
                Fy = Fy + f * ny
                if w == 1:
                    R = R + f * nx
        return Fx / m, Fy / m, R

    def rk4_replica(st, par, dt, n_steps, n_window):
        V = par[7]
        hh = 0.5 * dt
        sixth = dt / 6.0

        def body(k, c):
            x, y, vx, vy, X, IF = c
            IF = jnp.where(k == n_window, 0.0, IF)
            a1x, a1y, f1 = rhs(x, y, vx, vy, X, par)
            v2x = vx + hh * a1x
            v2y = vy + hh * a1y
            a2x, a2y, f2 = rhs(x + hh * vx, y + hh * vy, v2x, v2y, X + hh * V, par)
            v3x = vx + hh * a2x
            v3y = vy + hh * a2y
            a3x, a3y, f3 = rhs(x + hh * v2x, y + hh * v2y, v3x, v3y, X + hh * V, par)
            v4x = vx + dt * a3x
            v4y = vy + dt * a3y
            a4x, a4y, f4 = rhs(x + dt * v3x, y + dt * v3y, v4x, v4y, X + dt * V, par)
            return (x + sixth * (vx + 2.0 * v2x + 2.0 * v3x + v4x),
                    y + sixth * (vy + 2.0 * v2y + 2.0 * v3y + v4y),
                    vx + sixth * (a1x + 2.0 * a2x + 2.0 * a3x + a4x),
                    vy + sixth * (a1y + 2.0 * a2y + 2.0 * a3y + a4y),
                    X + sixth * (V + 2.0 * V + 2.0 * V + V),
                    IF + sixth * (f1 + 2.0 * f2 + 2.0 * f3 + f4))

        return jnp.stack(lax.fori_loop(0, n_steps, body, tuple(st[q] for q in range(6))))

    def verlet_replica(st, par, dt, n_steps, n_window):
        V = par[7]
        hh = 0.5 * dt
        x, y, vx, vy, X, IF = (st[q] for q in range(6))
        ax, ay, f = rhs(x, y, vx, vy, X, par)

        def body(k, c):
            x, y, vx, vy, X, IF, ax, ay, f = c
            IF = jnp.where(k == n_window, 0.0, IF)
            hx = vx + hh * ax
            hy = vy + hh * ay
            x = x + dt * hx
            y = y + dt * hy
            X = X + dt * V
            bx, by, g = rhs(x, y, hx + hh * ax, hy + hh * ay, X, par)
            return (x, y, hx + hh * bx, hy + hh * by, X, IF + hh * (f + g), bx, by, g)

        out = lax.fori_loop(0, n_steps, body, (x, y, vx, vy, X, IF, ax, ay, f))
        return jnp.stack(out[:6])

    one = rk4_replica if integrator == "rk4" else verlet_replica
    return jax.jit(jax.vmap(one, in_axes=(0, None, None, None, None)))


def run(problem, threads: int = 1):
    """Advance ``problem`` (a PeerProblem); returns the final states [R, 6]."""
    if not available():
        raise RuntimeError("jax is not installed (pip install taifric[bench])")
    jax = _import(int(threads))
    if problem.integrator not in _compiled:
        _compiled[problem.integrator] = _build(problem.integrator)
    fn = _compiled[problem.integrator]
    st = jax.numpy.asarray(np.asarray(problem.state0, np.float64))
    par = jax.numpy.asarray(np.asarray(problem.par, np.float64))
    out = fn(st, par, float(problem.dt), int(problem.n_steps), int(problem.n_window))
    return np.asarray(jax.block_until_ready(out), np.float64)
