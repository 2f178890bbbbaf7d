"""Cold compile time, peak memory and speed of the register kernels of several checkouts.

    python -m taifric.bench.compile_cost --checkout main=/path/a --checkout this=. \\
        [--cases rk4-event:2,rk4-event:1] [--speed] [--budget 2e6] [--repeat 3]

For each case (integrator : N) and checkout, in turn, one fresh process (``python -c``,
the checkout first on PYTHONPATH, so each process runs its checkout's taifric) with an
empty offline cache (TI_OFFLINE_CACHE_FILE_PATH a new temporary folder) builds the
tangential-spring scene (K_t = 42, η_t = 8, rotation: the ξ history) of bench/common.py's
N-disc scene and launches it once: the seconds of that (the cold compile), the process's
CPU seconds and its peak RSS (ru_maxrss). With ``--speed``: afterwards, on the caches the
cold runs filled, rounds of one process per checkout (interleaved: a, b, c, a, b, c, ...),
each timing ``Simulation.advance`` of 8 replicas on one thread (CPU ns per particle-step,
best of ``repeat`` rounds) and hashing the final state and accumulators, so the bits of
the checkouts are compared too. Speed is quoted as ratios within one run (shared machine).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

#: the ξ-history scene: bench/common.py's N-disc scene with tangential springs and rotation
TANGENTIAL = dict(kt=42.0, eta_t=8.0, rotation=True)

_CHILD = r"""
import hashlib, json, os, resource, sys, time
t0 = time.perf_counter()
import taifric as tf
from taifric.bench import common
tf.init(threads=1)
from taichi.lang import impl
if os.environ.get("BENCH_ADVANCED_OPTIMIZATION") == "0":  # a label ending in +noopt
    impl.current_cfg().advanced_optimization = False
if os.environ.get("BENCH_CFG_OPTIMIZATION") == "0":  # a label ending in +nocfg
    impl.current_cfg().cfg_optimization = False
integ, n, mode, budget = sys.argv[1], int(sys.argv[2]), sys.argv[3], float(sys.argv[4])
extra = json.loads(sys.argv[5])
scene = tf.Scene(**dict(common.SCENES.get(n, dict(particles=n, height=1.3, velocity=0.03)), **extra))
dt = tf.integrators.default_dt(integ, [scene])
R = 8 if mode == "speed" else 1
n_steps = common.steps_for(budget, R, n, 200) if mode == "speed" else 2
scenes = tf.replicate(scene.replace(perturb=1e-3, seed=5), R) if R > 1 else [scene]
t1 = time.perf_counter()
c1 = time.process_time()
sim = tf.Simulation(scenes, common.protocol_for(n_steps, dt), dt=dt, integrator=integ)
sim.advance(2)
t2 = time.perf_counter()
c2 = time.process_time()
out = dict(compile_s=t2 - t1, compile_cpu_s=c2 - c1, import_init_s=t1 - t0,
           rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
if mode == "speed":
    sim = tf.Simulation(scenes, common.protocol_for(n_steps, dt), dt=dt, integrator=integ)
    sim.advance(2)  # the kernel is loaded: time the run alone
    c3 = time.process_time()
    sim.advance(sim.n_steps - 2)
    out["ns"] = (time.process_time() - c3) / (R * n * (sim.n_steps - 2)) * 1e9
    out["bits"] = hashlib.sha1(sim.y[:, 0].tobytes() + sim.acc.tobytes()).hexdigest()[:12]
print(json.dumps(out))
"""


def _run(label: str, checkout: str, cache: str, integ: str, n: int, mode: str, budget: float, extra: dict) -> dict:
    env = dict(os.environ, PYTHONPATH=os.path.abspath(checkout), TI_OFFLINE_CACHE_FILE_PATH=cache,
               BENCH_ADVANCED_OPTIMIZATION="0" if label.endswith("+noopt") else "1",
               BENCH_CFG_OPTIMIZATION="0" if label.endswith("+nocfg") else "1")
    p = subprocess.run([sys.executable, "-c", _CHILD, integ, str(n), mode, str(budget), json.dumps(extra)],
                       capture_output=True, text=True, env=env, cwd=os.path.abspath(checkout), timeout=3600)
    if p.returncode != 0:
        raise RuntimeError(f"{checkout} {integ}:{n}: {p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkout", action="append", required=True,
                    help="label=path of a taifric checkout (a label ending in +noopt: Taichi's "
                         "advanced_optimization off, as the lanes kernels compile; +nocfg: its "
                         "cfg_optimization off)")
    ap.add_argument("--cases", default="rk4-event:2,rk4-event:1", help="integrator:N, comma separated")
    ap.add_argument("--normal", action="store_true", help="normal forces only (no K_t, η_t, rotation)")
    ap.add_argument("--speed", action="store_true")
    ap.add_argument("--budget", type=float, default=2e6, help="particle-steps per timed run")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    checkouts = [c.split("=", 1) for c in a.checkout]
    extra = {} if a.normal else TANGENTIAL
    print(f"load average at start: {os.getloadavg()}", flush=True)
    for case in a.cases.split(","):
        integ, n = case.split(":")
        caches = {}
        for label, path in checkouts:
            caches[label] = tempfile.mkdtemp(prefix="ti-cold-")
            r = _run(label, path, caches[label], integ, int(n), "compile", a.budget, extra)
            print(json.dumps(dict(case=case, checkout=label, load=os.getloadavg()[0], **r)), flush=True)
        if a.speed:
            best = {}
            for _ in range(a.repeat):
                for label, path in checkouts:
                    r = _run(label, path, caches[label], integ, int(n), "speed", a.budget, extra)
                    if label not in best or r["ns"] < best[label]["ns"]:
                        best[label] = r
            for label, _ in checkouts:
                print(json.dumps(dict(case=case, checkout=label, best_ns=best[label]["ns"], bits=best[label]["bits"],
                                      load=os.getloadavg()[0])), flush=True)
    print(f"load average at end: {os.getloadavg()}  {time.strftime('%H:%M:%S')}", flush=True)


if __name__ == "__main__":
    main()
