"""Engine v2 against the former engine and the register prototype, side by side.

    python -m taifric.bench.engine_v2 [--budget 3e6] [--repeat 3] [--out renders/bench/ENGINE_V2.md]

For N = 1, 2, 10, every integrator, R = 8 and 512 replicas, 1 and 2 threads (one fresh
process per thread count): ns per particle-step of ``Simulation.advance`` with the
register engine (taifric.kernels), the former engine (taifric.kernels_v1, the general path)
and, for N = 1 rk4 and verlet, taifric/bench/proto_kernel.py (the register prototype: no
schedule, records, guard or flags). One thread: process CPU time; two threads: wall time.
Interleaved (old, new, proto, old, new, ...), best of ``repeat``; the bits of the two
engines are compared on every row. Also: compile time of the advance kernel, cold (empty
offline cache) and warm (from the cache), for N = 1, 2, 3, 4.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the checkout root, as bench/lanes.py and bench/layer.py
ROWS_N = (1, 2, 10)
INTEGRATORS = ("rk4-event", "rk4", "verlet")
REPLICAS = (8, 512)


def _worker(threads: int, budget: float, repeat: int, ns=ROWS_N):
    import numpy as np

    import taifric as tf
    from taifric.bench import common
    from taifric import kernels
    tf.init(threads=threads)
    out = []
    fast = os.environ.get("TAIFRIC_FAST_MATH", "0") == "1"
    for n in ns:
        for integ in INTEGRATORS:
            for R in REPLICAS:
                dt = tf.integrators.default_dt(integ, [tf.Scene(**common.SCENES[n])])
                n_steps = common.steps_for(budget, R, n, 200)
                proto_ok = n == 1 and integ in ("rk4", "verlet")

                def make(engine):
                    sim = tf.Simulation(common.scenes(n, R), common.protocol_for(n_steps, dt), dt=dt,
                                        integrator=integ)
                    if engine == "old":
                        common.use_former_engine(sim)
                    return sim

                times = {"old": [], "new": [], "proto": []}
                finals = {}
                for engine in ("old", "new"):
                    make(engine).advance(2)  # compile
                if proto_ok:
                    from taifric.bench import proto_kernel
                    from taifric.bench.peers.scene import problem_from_simulation
                    problem = problem_from_simulation(make("new"))
                    proto_kernel.run(problem)
                for _ in range(repeat):
                    for engine in ("old", "new", "proto"):
                        if engine == "proto":
                            if not proto_ok:
                                continue
                            with common.Timer() as t:
                                proto_kernel.run(problem)
                            steps = problem.n_steps
                        else:
                            sim = make(engine)
                            with common.Timer() as t:
                                sim.advance(sim.n_steps)
                            steps = sim.n_steps
                            finals[engine] = (sim.y[:, 0].copy(), sim.acc.copy())
                        sec = t.cpu if threads == 1 else t.wall
                        times[engine].append(sec / (R * n * steps) * 1e9)
                same = bool(np.array_equal(finals["old"][0], finals["new"][0])
                            and np.array_equal(finals["old"][1], finals["new"][1]))
                compiled = n <= kernels.MAX_COMPILED_PARTICLES[integ]
                out.append(dict(n=n, integrator=integ, R=R, threads=threads, compiled=compiled, bitwise=same, fast_math=fast,
                                **{k: min(v) if v else None for k, v in times.items()}))
                print(json.dumps(out[-1]), file=sys.stderr, flush=True)
    return out


def _features_worker(budget: float, repeat: int):
    """N = 2, one thread, R = 8: the price of the contact flags and the tangential history ξ
    (ndarray slots in the former engine, local entries in the register engine) in both engines."""
    import taifric as tf
    from taifric.bench import common
    tf.init(threads=1)
    variants = {"normal forces only": {}, "η_t (flags tracked)": dict(eta_t=8.0),
                "K_t, η_t, rotation (ξ history)": dict(kt=42.0, eta_t=8.0, rotation=True)}
    out = []
    for integ in INTEGRATORS:
        for label, kw in variants.items():
            scene = tf.Scene(**dict(common.SCENES[2], **kw))
            dt = tf.integrators.default_dt(integ, [scene])
            n_steps = common.steps_for(budget, 8, 2, 200)

            def make(engine):
                sim = tf.Simulation(tf.replicate(scene.replace(perturb=1e-3, seed=5), 8),
                                    common.protocol_for(n_steps, dt), dt=dt, integrator=integ)
                if engine == "old":
                    common.use_former_engine(sim)
                return sim

            times = {"old": [], "new": []}
            for engine in times:
                make(engine).advance(2)
            for _ in range(repeat):
                for engine in times:
                    sim = make(engine)
                    with common.Timer() as t:
                        sim.advance(sim.n_steps)
                    times[engine].append(t.cpu / (8 * 2 * sim.n_steps) * 1e9)
            out.append(dict(integrator=integ, variant=label, old=min(times["old"]), new=min(times["new"])))
            print(json.dumps(out[-1]), file=sys.stderr, flush=True)
    return out


def _compile_worker(integ: str, n: int, engine: str):
    """Seconds to compile (or load) and launch the advance kernel once, in this process."""
    import taifric as tf
    from taifric.bench import common
    from taifric import kernels
    tf.init(threads=1)
    sim = tf.Simulation(tf.Scene(**dict(common.SCENES.get(n, dict(particles=n, height=1.3, velocity=0.03)))),
                        tf.Protocol(t_end=0.1), integrator=integ)
    if engine == "old":
        g = kernels._general(sim.features)
    else:
        g = kernels._registers_for(sim.features)
    sim._advance = g["advance"]
    t0 = time.perf_counter()
    sim.advance(2)
    return time.perf_counter() - t0


_STARTUP = r"""
import time, sys
t0 = time.perf_counter()
import taifric as tf
t1 = time.perf_counter()
tf.init()
t2 = time.perf_counter()
sim = tf.Simulation(tf.Scene(particles=1, height=1.64, velocity=0.02), tf.Protocol(t_end=10.0))
t3 = time.perf_counter()
sim.advance(1)
t4 = time.perf_counter()
res = sim.run()
t5 = time.perf_counter()
print(repr(dict(import_taifric=t1 - t0, ti_init=t2 - t1, simulation_and_probe=t3 - t2,
                first_step=t4 - t3, rest_of_run=t5 - t4)))
"""


def startup(repeat: int):
    """Parts of a short run (N = 1, rk4-event, 10 t.u.) in fresh processes on a warm offline
    cache, best of ``repeat``; and ``taifric simulate --t-end 10`` whole, from the shell."""
    import ast
    env = dict(os.environ, PYTHONPATH=REPO + os.pathsep + os.environ.get("PYTHONPATH", ""))
    parts = []
    for _ in range(repeat + 1):  # the first run fills the cache
        p = subprocess.run([sys.executable, "-c", _STARTUP], capture_output=True, text=True, env=env, cwd=REPO)
        parts.append(ast.literal_eval(p.stdout.strip().splitlines()[-1]))
    best = {k: min(d[k] for d in parts[1:]) for k in parts[0]}
    whole = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "taifric.cli", "simulate", "--t-end", "10", "--json"],
                       capture_output=True, env=env, cwd=REPO, check=True)
        whole.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import taichi as ti; ti.init(arch=ti.cpu)"], capture_output=True,
                   env=env, check=True)
    bare = time.perf_counter() - t0
    return best, min(whole), bare


def _spawn(args, env=None, module="taifric.bench.engine_v2"):
    """The last stdout line (JSON) of ``python -m module args`` run from the checkout root."""
    full = dict(os.environ, PYTHONPATH=REPO + os.pathsep + os.environ.get("PYTHONPATH", ""))
    full.update(env or {})
    p = subprocess.run([sys.executable, "-m", module] + args, capture_output=True, text=True,
                       env=full, cwd=REPO, timeout=3600)
    if p.returncode != 0:
        raise RuntimeError(p.stderr[-3000:])
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=float, default=3e6, help="particle-steps per timed run")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=os.path.join(REPO, "renders", "bench", "ENGINE_V2.md"))
    ap.add_argument("--compile-n", default="1,2,3,4")
    ap.add_argument("--skip-speed", action="store_true")
    ap.add_argument("--startup", action="store_true", help="only the start-up breakdown")
    ap.add_argument("--features", action="store_true", help="only the feature costs (N = 2, 1 thread)")
    ap.add_argument("--only-n", default="", help=argparse.SUPPRESS)
    ap.add_argument("--worker", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--compile", default="", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        ns = tuple(int(x) for x in a.only_n.split(",")) if a.only_n else ROWS_N
        print(json.dumps(_worker(a.worker, a.budget, a.repeat, ns)))
        return
    if a.compile:
        integ, n, engine = a.compile.split(":")
        print(json.dumps(_compile_worker(integ, int(n), engine)))
        return
    if a.features:
        rows = _features_worker(a.budget, a.repeat)
        print("| integrator | N = 2, R = 8 | old ns | new ns | old/new |\n| --- | --- | --- | --- | --- |")
        for r in rows:
            print(f"| {r['integrator']} | {r['variant']} | {r['old']:.1f} | {r['new']:.1f} | {r['old'] / r['new']:.2f} |")
        return
    if a.startup:
        best, whole, bare = startup(a.repeat)
        print("| part | s |\n| --- | --- |")
        for k, v in best.items():
            print(f"| {k} | {v:.3f} |")
        print(f"| whole `taifric simulate --t-end 10 --json` from the shell | {whole:.3f} |")
        print(f"| bare `import taichi; ti.init()` process | {bare:.3f} |")
        return
    t_start = time.time()
    lines = ["# Engine v2: register-local engine against the former engine", "",
             f"Generated by `python -m taifric.bench.engine_v2` (budget {a.budget:g} particle-steps per run, best of "
             f"{a.repeat}, interleaved). Shared 2-core machine: compare within a row. ns per particle-step: "
             "CPU time on 1 thread, wall time on 2 threads. old: the former engine (kernels_v1, state in "
             "ndarray slots); new: the register engine where N is compiled in (else the same general path); "
             "proto: taifric/bench/proto_kernel.py (register prototype without schedule, records, guard, flags). "
             "bits: old and new final states and accumulators bitwise equal.", ""]
    if not a.skip_speed:
        rows = []
        for threads in (1, 2):
            rows += _spawn(["--worker", str(threads), "--budget", str(a.budget), "--repeat", str(a.repeat)])
        # the price of fast_math=False (taifric's setting: the same bits whatever the kernel's shape)
        rows += _spawn(["--worker", "1", "--budget", str(a.budget), "--repeat", str(a.repeat), "--only-n", "1,2"],
                       {"TAIFRIC_FAST_MATH": "1"})
        lines += ["| N | integrator | R | threads | fast_math | compiled in | old ns | new ns | proto ns | old/new | "
                  "new/proto | bits |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for r in rows:
            proto = f"{r['proto']:.1f}" if r["proto"] else "–"
            ratio = f"{r['new'] / r['proto']:.2f}" if r["proto"] else "–"
            lines.append(f"| {r['n']} | {r['integrator']} | {r['R']} | {r['threads']} | "
                         f"{'on' if r['fast_math'] else 'off'} | "
                         f"{'yes' if r['compiled'] else 'no'} | {r['old']:.1f} | {r['new']:.1f} | {proto} | "
                         f"{r['old'] / r['new']:.2f} | {ratio} | {'equal' if r['bitwise'] else 'DIFFER'} |")
        lines.append("")
    lines += ["## Compile time of the advance kernel (s)", "",
              "cold: empty offline cache; warm: a new process on that cache. One thread.", "",
              "| integrator | N | old cold | old warm | new cold | new warm |", "| --- | --- | --- | --- | --- | --- |"]
    for integ in INTEGRATORS:
        for n in [int(x) for x in a.compile_n.split(",")]:
            row = [integ, str(n)]
            for engine in ("old", "new"):
                cache = tempfile.mkdtemp(prefix="ti-cache-")
                env = {"TI_OFFLINE_CACHE_FILE_PATH": cache}
                cold = _spawn(["--compile", f"{integ}:{n}:{engine}"], env)
                warm = _spawn(["--compile", f"{integ}:{n}:{engine}"], env)
                row += [f"{cold:.2f}", f"{warm:.2f}"]
            lines.append("| " + " | ".join(row) + " |")
            print(lines[-1], file=sys.stderr, flush=True)
    lines += ["", f"Total {time.time() - t_start:.0f} s."]
    text = "\n".join(lines) + "\n"
    with open(a.out, "w") as f:
        f.write(text)
    print(text)


if __name__ == "__main__":
    main()
