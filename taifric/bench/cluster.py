"""Ensembles on a Dask cluster: 1 vs 2 worker processes, the cost of a task, and where the
scheduler becomes the limit on 100-1000 workers.

    python3.11 -m taifric.bench.cluster [--quick] [--out renders/bench]

Writes CLUSTER.md (and cluster.json) under --out. All ratios come from one run on this
machine; it is shared with other jobs, so absolute times are noisy.

The study of many workers is an emulation: one LocalCluster whose worker processes hold
W threads in all, running W × WAVES tasks that each sleep τ (a task of τ seconds of
compute, as a 1-thread worker would run it). The scheduler does the same per-task work as
for W real 1-thread workers (its cost is per task; heartbeats are per worker and are left
out), while the few emulating worker processes do the work of W workers: so the measured
efficiency is a lower bound. Efficiency = ideal makespan (WAVES × τ) / measured makespan.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time

WAVES = 3

_THREADS_SCRIPT = """
import sys, time, taifric as tf
tf.init(threads=int(sys.argv[1]))
scenes = tf.replicate(tf.Scene(particles=1, height=1.64, velocity=0.02), 8, perturb=0.05, seed=3)
tf.Simulation(scenes, tf.Protocol(t_end=1.0)).run()
sim = tf.Simulation(scenes, tf.Protocol(t_end=float(sys.argv[2])))
t0 = time.perf_counter(); sim.run(); print(time.perf_counter() - t0)
"""


def _cpu_seconds():
    t = os.times()
    return t.user + t.system


def _threads_wall(threads, t_end):
    """The same ensemble in one process with ``threads`` Taichi threads (no Dask)."""
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-c", _THREADS_SCRIPT, str(threads), str(t_end)], capture_output=True,
                         text=True, check=True, cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    return float(out.stdout.split()[-1])


def _machine():
    load = os.getloadavg() if hasattr(os, "getloadavg") else ()
    import dask
    import distributed
    return (f"python {platform.python_version()}, dask {dask.__version__}, distributed {distributed.__version__}, "
            f"cores {os.cpu_count()}, load {' '.join(f'{x:.2f}' for x in load)}")


def scaling(quick: bool):
    """Wall time of one ensemble on a LocalCluster of 1 and of 2 one-thread worker processes
    (alternated, best of ``rounds``), tasks of one replica (8 tasks)."""
    import taifric as tf
    from taifric import cluster
    R = 8
    t_end = 6000.0 if quick else 20000.0  # about 1 and 3 s of work per replica here
    scenes = tf.replicate(tf.Scene(particles=1, height=1.64, velocity=0.02), R, perturb=0.05, seed=3)
    proto = tf.Protocol(t_end=t_end)
    rounds = 1 if quick else 2
    times = {1: [], 2: []}
    cores = {1: [], 2: []}
    estimate = None
    with cluster.connect(workers=1, threads=1, timeout=120) as c1, cluster.connect(workers=2, threads=1,
                                                                                   timeout=120) as c2:
        for c in (c1, c2):  # compile on every worker (offline cache) outside the timing
            cluster.run_simulation(tf.Simulation(scenes, tf.Protocol(t_end=1.0)), c, task_replicas=1)
        for _ in range(rounds):
            for n, c in ((1, c1), (2, c2)):
                sim = tf.Simulation(scenes, proto)
                estimate = cluster.replica_seconds(sim) * R
                cpu0 = sum(c.run(_cpu_seconds).values())
                t0 = time.perf_counter()
                cluster.run_simulation(sim, c, task_replicas=1)
                times[n].append(time.perf_counter() - t0)
                cores[n].append((sum(c.run(_cpu_seconds).values()) - cpu0) / times[n][-1])
    threads = {k: _threads_wall(k, t_end) for k in (1, 2)}
    one, two = min(times[1]), min(times[2])
    return dict(replicas=R, t_end=t_end, steps=int(round(t_end / 5e-3)), one_worker_s=one, two_workers_s=two,
                speedup=one / two, model_s=estimate, rounds=rounds,
                cores_one=cores[1][times[1].index(one)], cores_two=cores[2][times[2].index(two)],
                one_thread_s=threads[1], two_threads_s=threads[2], thread_speedup=threads[1] / threads[2])


def overhead(quick: bool):
    """Cost of a task in worker-milliseconds: wall × workers / tasks for tasks with almost
    no compute: a Dask no-op, and a taifric task (build a 1-replica Simulation on the
    worker, run 10 steps, send the Result back). Also what the same taifric work costs in
    this process without Dask."""
    import taifric as tf
    from taifric import cluster
    n = 100 if quick else 300
    scenes = tf.replicate(tf.Scene(particles=1, height=1.64, velocity=0.02), n, perturb=0.05, seed=3)
    proto = tf.Protocol(t_end=0.05)  # 10 steps
    with cluster.connect(workers=2, threads=1, timeout=120) as c:
        cluster.run_simulation(tf.Simulation(scenes[:2], proto), c, task_replicas=1)  # warm
        c.gather(c.map(abs, range(-50, 0)))
        t0 = time.perf_counter()
        c.gather(c.map(abs, range(-n, 0)))
        noop = (time.perf_counter() - t0) * 2 / n
        sim = tf.Simulation(scenes, proto)
        t0 = time.perf_counter()
        cluster.run_simulation(sim, c, task_replicas=1)
        task = (time.perf_counter() - t0) * 2 / n
    tf.Simulation(scenes[:1], proto).run()
    t0 = time.perf_counter()
    for s in scenes[:50]:
        tf.Simulation([s], proto).run()
    local = (time.perf_counter() - t0) / 50
    return dict(tasks=n, noop_ms=noop * 1e3, taifric_task_ms=task * 1e3, same_work_here_ms=local * 1e3)


def list_schedule(lengths, workers):
    """Makespan of ``lengths`` given in order to the first free of ``workers`` (no overhead):
    the best a scheduler can do with these tasks."""
    import heapq
    free = [0.0] * workers
    for t in lengths:
        heapq.heappush(free, heapq.heappop(free) + t)
    return max(free)


def many_workers(quick: bool):
    """Emulated clusters of W one-thread workers (see the module doc): tasks of τ seconds
    ± 20 % (seeded), efficiency = Σ task seconds / (W × makespan), and the task rate."""
    import numpy as np
    from distributed import Client, LocalCluster
    rng = np.random.default_rng(1)
    sizes = (100, 300, 1000)
    taus = (0.1, 1.0) if quick else (0.1, 1.0, 5.0)
    rows = []
    for W in sizes:
        procs = 2
        with LocalCluster(n_workers=procs, threads_per_worker=W // procs, processes=True, host="127.0.0.1",
                          dashboard_address=None, silence_logs=40) as lc, Client(lc) as c:
            c.gather(c.map(time.sleep, [0.0] * 200, pure=False))
            for tau in taus:
                lengths = (tau * rng.uniform(0.8, 1.2, W * WAVES)).tolist()
                t0 = time.perf_counter()
                c.gather(c.map(time.sleep, lengths, pure=False))
                wall = time.perf_counter() - t0
                ideal = list_schedule(lengths, W)
                rows.append(dict(workers=W, tau=tau, tasks=W * WAVES, wall=wall, ideal=ideal,
                                 efficiency=sum(lengths) / (W * wall), ideal_efficiency=sum(lengths) / (W * ideal),
                                 demand=W / tau, rate=W * WAVES / wall))
    return rows


def write(out, res):
    s, o, m = res["scaling"], res["overhead"], res["many"]
    lines = ["# Ensembles on a Dask cluster", "",
             f"Machine: {res['machine']}. Generated by `python3.11 -m taifric.bench.cluster` in {res['wall']:.0f} s. "
             "The machine is shared with other jobs: compare within a table only.", "",
             "## One vs two worker processes", "",
             f"{s['replicas']} replicas, N = 1, rk4-event, {s['steps']} steps each, tasks of one replica, "
             f"LocalCluster of one-thread worker processes (kernels compiled beforehand), best of {s['rounds']}.", "",
             "| run | wall (s) | speed-up | cores the workers got (CPU s / wall s) |", "| --- | --- | --- | --- |",
             f"| 1 worker process | {s['one_worker_s']:.2f} | 1 | {s['cores_one']:.2f} |",
             f"| 2 worker processes | {s['two_workers_s']:.2f} | {s['speedup']:.2f} | {s['cores_two']:.2f} |",
             f"| one process, 1 Taichi thread (no Dask) | {s['one_thread_s']:.2f} | 1 | |",
             f"| one process, 2 Taichi threads (no Dask) | {s['two_threads_s']:.2f} | {s['thread_speedup']:.2f} | |", "",
             "The thread rows are what this machine gave two cores at the same time: the workers' speed-up is "
             "bounded by it (and by the cores column) on a shared machine. Speed-up per core the workers got: "
             f"{s['speedup'] / (s['cores_two'] / s['cores_one']):.2f} (1 = the cluster adds no loss).", "",
             f"Cost model (`taifric.cluster.replica_seconds`): {s['model_s']:.2f} s of work for this ensemble.", "",
             "## What a task costs", "",
             f"{o['tasks']} tasks on 2 one-thread workers; worker-milliseconds per task (wall × workers / tasks).", "",
             "| task | ms |", "| --- | --- |",
             f"| Dask no-op (`abs`) | {o['noop_ms']:.1f} |",
             f"| taifric task: build a 1-replica Simulation on the worker, 10 steps, Result back | "
             f"{o['taifric_task_ms']:.1f} |",
             f"| the same taifric work in this process, no Dask | {o['same_work_here_ms']:.1f} |", "",
             "## Many workers (emulated; see taifric/bench/cluster.py)", "",
             f"W one-thread workers emulated by 2 worker processes of W/2 threads; {WAVES} × W tasks that "
             "sleep τ ± 20 %. Efficiency = Σ task seconds / (W × makespan), submission included; the rate is "
             "tasks per second through the scheduler.",
             "The ideal column is the makespan of the same tasks handed to the first free worker with no "
             "overhead (a list schedule): the gap between it and the measured wall is the scheduler's and "
             "the workers' overhead.",
             "", "| workers W | τ (s) | W / τ asked (tasks/s) | tasks | wall (s) | ideal (s) | efficiency | ideal efficiency "
             "| tasks/s done |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in m:
        lines.append(f"| {r['workers']} | {r['tau']:g} | {r['demand']:.0f} | {r['tasks']} | {r['wall']:.2f} | "
                     f"{r['ideal']:.2f} | {r['efficiency']:.2f} | {r['ideal_efficiency']:.2f} | {r['rate']:.0f} |")
    peak = max(r["rate"] for r in m)
    lines += ["", f"Peak rate here: {peak:.0f} tasks/s, i.e. {1e3 / peak:.2f} ms of scheduler per task at saturation. "
              "W workers running tasks of τ seconds ask for W / τ tasks per second: the scheduler becomes the "
              "limit when W / τ nears that rate, and stays below 5 % busy when τ ≥ 20 × W × (per-task "
              "scheduler cost). Rule used by `taifric.cluster.plan_tasks`: a task is "
              "clamp(total / (4 × threads), max(2 s, 20 × W × SCHEDULER_SECONDS_PER_TASK), 600 s) of work "
              "(the cost model: steps × 5e-7 s × (N + pairs) × 1.3 with tangential forces or rotation, "
              "+ 2 steps per record), and at least as many replicas as a worker has threads.", ""]
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "CLUSTER.md"), "w") as f:
        f.write("\n".join(lines))
    with open(os.path.join(out, "cluster.json"), "w") as f:
        json.dump(res, f, indent=1)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m taifric.bench.cluster", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller runs (a minute)")
    ap.add_argument("--out", default="renders/bench", help="folder of CLUSTER.md (default renders/bench)")
    a = ap.parse_args(argv)
    import taifric as tf
    tf.init()
    t0 = time.perf_counter()
    res = dict(machine=_machine())
    res["scaling"] = scaling(a.quick)
    print("scaling", res["scaling"], flush=True)
    res["overhead"] = overhead(a.quick)
    print("overhead", res["overhead"], flush=True)
    res["many"] = many_workers(a.quick)
    print("many", res["many"], flush=True)
    res["wall"] = time.perf_counter() - t0
    write(a.out, res)
    print(os.path.join(a.out, "CLUSTER.md"))


if __name__ == "__main__":
    main()
