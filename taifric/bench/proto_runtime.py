"""Prototype: a register kernel with a runtime loop over the particles (N = 3 ... 16).

    python -m taifric.bench.proto_runtime [--ns 3,5,10] [--budget 2e6] [--repeat 3]

Not part of the engine: it measures whether compiling N in (the register engine unrolls
its particle loops, ``kernels.MAX_COMPILED_PARTICLES``) is needed for speed above N = 2,
or whether one kernel whose loops over particles and pairs run at run time serves every
N ≤ ``MAXN`` with a short compile. Its state is a local vector of 6 MAXN + 3 numbers,
indexed at run time (Taichi keeps a dynamically indexed local as a stack array instead of
scalarising it), laid out as ref_model.c's (per particle x̃, y, v_x, v_y, θ, ω; then X,
∫F dt, ∫N dt), and each right-hand side is ref_model.c's ``rhs`` operation for operation
(normal forces only: the scenes of the N = 10 rows), so its final states equal the C
model's bit for bit, which the benchmark checks on every row.

What it leaves out (the engine has them): tangential forces and history, rotation, the
schedule, records, guard, contact flags, noise, drives other than the velocity drive. It
is the lower bound of what a runtime-loop engine would cost, as ``proto_kernel.py`` is for
N = 1 (the engine ran 1.2-1.4x its prototype there).

Rows: for each N, rk4 and verlet, R = 8, one thread, CPU ns per particle-step, interleaved
(taifric's engine as built for that N: N compiled in, or from MAX_COMPILED_PARTICLES + 1 the
engine's register kernel of run-time N, which this prototype led to; "runtime": that kernel
forced where N is compiled in; the general engine kernels_v1; this prototype; the C model),
best of ``repeat``; and the cold compile (empty offline cache, a fresh process) of the
prototype's kernel, once per integrator (one kernel for every N).
"""
import argparse
import dataclasses
import functools
import json
import os
import sys
import tempfile
from typing import NamedTuple

import numpy as np
import taichi as ti

STRIDE = 6
MAXN = 16
BLOCK = 128


class _Par(NamedTuple):
    n: object
    L: object
    K: object
    eta: object
    r1: object
    r2: object
    m: object
    h: object
    s: object
    V: object
    reach: object


@ti.func
def _rhs(p: ti.template(), y: ti.template(), d: ti.template()):
    """d = dy/dt at y (ref_model.c's rhs, normal forces, contacts where δ > 0)."""
    n = p.n
    for q in range(STRIDE * n + 3):
        d[q] = 0.0
    for i in range(n):
        d[STRIDE * i] = y[STRIDE * i + 2]
        d[STRIDE * i + 1] = y[STRIDE * i + 3]
    F = 0.0
    Nw = 0.0
    for i in range(n):
        b = STRIDE * i
        Fx = 0.0
        Fy = 0.0
        for w in ti.static(range(2)):
            shift = 0.0
            cy = 0.0
            wv = 0.0
            if ti.static(w == 1):
                shift = p.s + y[STRIDE * n]
                cy = p.h
                wv = p.V
            u = y[b] - 1.0 - shift
            first = ti.cast(ti.ceil(u - p.reach), ti.i32)
            count = ti.cast(ti.floor(u + p.reach), ti.i32) - first + 1
            for q in range(count):
                sx = u - ti.cast(first + q, ti.f64)
                sy = y[b + 1] - cy
                dist = ti.sqrt(sx * sx + sy * sy)
                ov = p.r1 + p.r2 - dist
                if ov > 0.0:
                    nx = sx / dist
                    ny = sy / dist
                    fn = p.K * ov + p.eta * ((wv - y[b + 2]) * nx + (0.0 - y[b + 3]) * ny)
                    fx = fn * nx
                    fy = fn * ny
                    Fx += fx
                    Fy += fy
                    if ti.static(w == 1):
                        F += fx
                        Nw -= fy
        d[b + 2] += Fx
        d[b + 3] += Fy
        for j in range(i + 1, n):
            c = STRIDE * j
            dx = y[b] - y[c]
            sx = dx - p.L * ti.round(dx / p.L)
            sy = y[b + 1] - y[c + 1]
            dist = ti.sqrt(sx * sx + sy * sy)
            ov = 2.0 * p.r1 - dist
            if ov > 0.0:
                nx = sx / dist
                ny = sy / dist
                fn = p.K * ov + p.eta * ((y[c + 2] - y[b + 2]) * nx + (y[c + 3] - y[b + 3]) * ny)
                fx = fn * nx
                fy = fn * ny
                d[b + 2] += fx
                d[b + 3] += fy
                d[c + 2] -= fx
                d[c + 3] -= fy
    for i in range(n):
        d[STRIDE * i + 2] /= p.m
        d[STRIDE * i + 3] /= p.m
        d[STRIDE * i + 5] = 0.0
    d[STRIDE * n] = p.V
    d[STRIDE * n + 1] = F
    d[STRIDE * n + 2] = Nw


@functools.lru_cache(maxsize=None)
def build(integrator: str, maxn: int = MAXN):
    """The prototype kernel for ``integrator`` ("rk4" or "verlet"), any N ≤ maxn."""
    size = STRIDE * maxn + 3
    vec = ti.types.vector(size, ti.f64)
    verlet = integrator == "verlet"

    @ti.kernel
    def advance(st: ti.types.ndarray(), par: ti.types.ndarray(), dt: ti.f64, n_steps: ti.i64, n_window: ti.i64):
        p = ti.static(_Par(ti.cast(par[0], ti.i32), par[1], par[2], par[3], par[6], par[7], par[8], par[10],
                           par[11], par[12], par[17]))
        ti.loop_config(block_dim=BLOCK)
        for it in range(st.shape[0] * BLOCK):
            if it % BLOCK == 0:
                r = it // BLOCK
                n = p.n
                dim = STRIDE * n + 3
                s = vec(0.0)
                tmp = vec(0.0)
                k0 = vec(0.0)
                k1 = vec(0.0)
                k2 = vec(0.0)
                k3 = vec(0.0)
                for q in range(dim):
                    s[q] = st[r, q]
                if ti.static(verlet):
                    _rhs(p, s, k0)
                step = ti.i64(0)
                while step < n_steps:
                    if step == n_window:
                        s[STRIDE * n + 1] = 0.0
                        s[STRIDE * n + 2] = 0.0
                    if ti.static(verlet):
                        # ref_model.c's verlet (rotation off: θ, ω stay)
                        for q in range(dim):
                            tmp[q] = s[q]
                        for i in range(n):
                            for c in ti.static(range(2)):
                                q = STRIDE * i
                                hv = s[q + 2 + c] + 0.5 * dt * k0[q + 2 + c]
                                tmp[q + c] = s[q + c] + dt * hv
                                tmp[q + 2 + c] = hv + 0.5 * dt * k0[q + 2 + c]
                                k2[q + 2 + c] = hv  # the half-step velocity
                            q = STRIDE * i
                            hw = s[q + 5] + 0.5 * dt * k0[q + 5]
                            tmp[q + 4] = s[q + 4] + dt * hw
                            tmp[q + 5] = hw + 0.5 * dt * k0[q + 5]
                            k2[q + 5] = hw
                        tmp[STRIDE * n] = s[STRIDE * n] + dt * p.V
                        _rhs(p, tmp, k1)
                        for i in range(n):
                            for c in ti.static((2, 3, 5)):
                                q = STRIDE * i + c
                                tmp[q] = k2[q] + 0.5 * dt * k1[q]
                        for c in ti.static((1, 2)):
                            q = STRIDE * n + c
                            tmp[q] = s[q] + 0.5 * dt * (k0[q] + k1[q])
                        for q in range(dim):
                            s[q] = tmp[q]
                            k0[q] = k1[q]
                    else:
                        _rhs(p, s, k0)
                        for q in range(dim):
                            tmp[q] = s[q] + 0.5 * dt * k0[q]
                        _rhs(p, tmp, k1)
                        for q in range(dim):
                            tmp[q] = s[q] + 0.5 * dt * k1[q]
                        _rhs(p, tmp, k2)
                        for q in range(dim):
                            tmp[q] = s[q] + dt * k2[q]
                        _rhs(p, tmp, k3)
                        sixth = dt / 6.0
                        for q in range(dim):
                            s[q] = s[q] + sixth * (k0[q] + 2.0 * k1[q] + 2.0 * k2[q] + k3[q])
                    step += 1
                for q in range(dim):
                    st[r, q] = s[q]

    return advance


def run(problem, maxn: int = MAXN):
    """Advance ``problem`` (a peers.scene.ModelProblem, normal forces, rk4 or verlet); final
    states [R, 6 N + 3] as ref_model.c's run_model returns them."""
    if problem.tangential or problem.rotation or problem.clamp or problem.integrator not in ("rk4", "verlet"):
        raise ValueError("the prototype implements normal forces (no clamp, no rotation) with rk4 and verlet")
    if problem.particles > maxn:
        raise ValueError(f"the prototype holds N <= {maxn}")
    st = np.ascontiguousarray(problem.state0, np.float64).copy()
    build(problem.integrator, maxn)(st, np.ascontiguousarray(problem.par_vector(), np.float64), float(problem.dt),
                                    int(problem.n_steps), int(problem.n_window))
    return st


# ---------------------------------------------------------------------------- benchmark
def _problem(n: int, integrator: str, replicas: int, n_steps: int):
    import taifric as tf
    from taifric.bench import common
    from taifric.bench.peers.scene import model_problem_from_simulation
    scene = tf.Scene(**common.SCENES.get(n, dict(particles=n, height=1.3, velocity=0.03)))
    dt = tf.integrators.default_dt(integrator, [scene])

    def make(engine):
        sim = tf.Simulation(common.scenes(n, replicas) if n in common.SCENES else
                            tf.replicate(scene.replace(perturb=1e-3, seed=5), replicas),
                            common.protocol_for(n_steps, dt), dt=dt, integrator=integrator, lanes="off")
        if engine == "general":
            common.use_former_engine(sim)
        elif engine == "runtime":  # the engine's register kernel of run-time N, also where N is compiled in
            from taifric import kernels
            rt = kernels._registers_for(kernels.run_time_features(sim.features))
            sim._advance, sim._probe = rt["advance"], rt["probe"]
        return sim

    return make, model_problem_from_simulation(make("engine"))


def _speed_worker(ns, budget: float, repeat: int):
    import taifric as tf
    from taifric import layout as Lo
    from taifric.bench import common
    from taifric import kernels
    from taifric.bench.peers import c_ref
    tf.init(threads=1)
    rows = []
    for n in ns:
        for integ in ("rk4", "verlet"):
            R = 8
            n_steps = common.steps_for(budget, R, n, 200)
            make, problem = _problem(n, integ, R, n_steps)
            times = {"engine": [], "general": [], "proto": [], "C model": []}
            if n <= kernels.MAX_COMPILED_PARTICLES[integ]:  # else "engine" is the run-time-N kernel
                times["runtime"] = []
            finals = {}
            for engine in times:
                if engine not in ("proto", "C model"):
                    make(engine).advance(2)  # compile or load
            run(problem)
            c_ref.run_model(problem)
            for _ in range(repeat):
                for engine in times:
                    if engine not in ("proto", "C model"):
                        sim = make(engine)
                        with common.Timer() as t:
                            sim.advance(sim.n_steps)
                        finals[engine] = sim.acc[:, 0, Lo.A_F].copy()
                    elif engine == "proto":
                        with common.Timer() as t:
                            finals["proto"] = run(problem)
                    else:
                        with common.Timer() as t:
                            finals["C model"] = c_ref.run_model(problem, threads=1)
                    times[engine].append(t.cpu / (R * n * problem.n_steps) * 1e9)
            F_proto = problem.F_mean(finals["proto"])
            row = dict(n=n, integrator=integ, R=R, **{k: min(v) for k, v in times.items()},
                       bits_proto_c=bool(np.array_equal(finals["proto"], finals["C model"])),
                       F_proto_minus_engine=float(np.max(np.abs(F_proto - finals["engine"]))),
                       F_general_minus_engine=float(np.max(np.abs(finals["general"] - finals["engine"]))),
                       **({"F_runtime_minus_engine": float(np.max(np.abs(finals["runtime"] - finals["engine"])))}
                          if "runtime" in finals else {}),
                       load=os.getloadavg()[0])
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    return rows


def _compile_worker(integ: str, maxn: int):
    """Seconds to compile and launch the prototype once (N = 3), in this process (no taifric
    kernel is built in it, so the peak RSS is the prototype's)."""
    import resource
    import time
    import taifric as tf
    from taifric.bench.peers.scene import ModelProblem
    tf.init(threads=1)
    n = 3
    positions = np.array([[[1.0 + i, 0.65] for i in range(n)]])
    problem = ModelProblem(integ, positions, np.zeros_like(positions), 1e-3, 4, 2, 1.3, 0.03, float(n))
    t0 = time.perf_counter()
    run(problem, maxn)
    return dict(compile_s=time.perf_counter() - t0,
                rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)


def _spawn(args, env=None):
    from .engine_v2 import _spawn as spawn
    return spawn(args, env, module="taifric.bench.proto_runtime")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ns", default="3,5,10")
    ap.add_argument("--budget", type=float, default=2e6, help="particle-steps per timed run")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--maxn", default=str(MAXN), help="compile rows: MAXN values, comma separated")
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--compile", default="", help=argparse.SUPPRESS)
    ap.add_argument("--speed", default="", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.compile:
        integ, maxn = a.compile.split(":")
        print(json.dumps(_compile_worker(integ, int(maxn))))
        return
    if a.speed:
        print(json.dumps(_speed_worker([int(x) for x in a.speed.split(",")], a.budget, a.repeat)))
        return
    print(f"load average at start: {os.getloadavg()}", flush=True)
    for integ in ("rk4", "verlet"):
        for maxn in (int(x) for x in a.maxn.split(",")):
            cache = tempfile.mkdtemp(prefix="ti-cold-")
            r = _spawn(["--compile", f"{integ}:{maxn}"], {"TI_OFFLINE_CACHE_FILE_PATH": cache})
            print(json.dumps(dict(integrator=integ, maxn=maxn, cold=True, **r)), flush=True)
    if not a.no_speed:
        for row in _spawn(["--speed", a.ns, "--budget", str(a.budget), "--repeat", str(a.repeat)]):
            print(json.dumps(row), flush=True)
    print(f"load average at end: {os.getloadavg()}", flush=True)


if __name__ == "__main__":
    main()
