"""Many-disc benchmark (issue 13): ns per particle-step of the many-disc engine for N = 10^2 … 10^4
on 1 and 2 threads, the crossover with the small-N engine (one replica, Verlet), the launch
structure (steps per launch), and LAMMPS (``pair_style granular`` hooke + velocity damping, the
same contact law, packing, dt, skin; one MPI rank) as an optional peer.

    python3.11 -m taifric.bench.layer [--quick] [--out renders/bench/LAYER.md] [--baseline OLD_TREE]
    python3.11 -m taifric.bench.layer --threads     # 1 against 2 threads, wall time (an idle machine)
    python3.11 -m taifric.bench.layer --threads --one-thread [--baseline OLD_TREE]   # march vs replicas, CPU
    python3.11 -m taifric.bench.layer --threads --two-threads   # march on 2 threads vs replicas on 1, one process
    python3.11 -m taifric.bench.layer --threads --spins --rounds 24   # where march's two threads wait
    python3.11 -m taifric.bench.layer --only-lammps --one-core --repeat 6   # the one-core LAMMPS table alone

``--baseline OLD_TREE`` (a checkout of an older commit, e.g. ``git archive main | tar -x -C /tmp/old``)
runs the same jobs with that tree's engine as well, interleaved with this one's: the "before"
columns. ``--skins`` adds a table of the neighbour-list skin (ours and LAMMPS' at the same skin).

Every configuration runs in its own process (Taichi is initialised once per process, with
its thread count); the configurations of one table are interleaved and the best of
``--repeat`` is kept, so the ratios are measured side by side in one run.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DT = 2.5e-4
SKIN = 0.25          # in units of r1, as the engine's default
RADIUS = 0.425
HEIGHT = 5.0
VELOCITY = 0.05
#: sizes of ``--threads`` (one replica, 1 against 2 threads: the crossover of the parallel modes,
#: between 10^4 and 3·10^4 on the idle machine; the run of these sizes took 245 s there)
THREAD_SIZES = (3000, 10000, 30000, 100000)


def layer_scene(n: int):
    """N discs, L = N/4 wall periods, h = 5 (four to five rows), wall at v = 0.05; a seeded
    jittered-lattice packing (no relaxation, so LAMMPS gets exactly the same start) with small
    seeded velocities."""
    import numpy as np
    import taifric as tf
    from taifric.layer.packing import place
    L = max(4.0, float(math.ceil(n / 4)))
    pos = place(n, L, HEIGHT, np.full(n, RADIUS), seed=11)
    vel = np.random.default_rng(12).uniform(-0.05, 0.05, (n, 2))
    return tf.Scene(particles=n, box_length=L, height=HEIGHT, velocity=VELOCITY,
                    initial=tf.InitialState.make(pos, vel)), pos, vel, L


def _steps(n: int, budget: float) -> int:
    return int(max(200, min(20000, budget / n)))


# ---------------------------------------------------------------------------- workers
def worker(job: dict) -> dict:
    import taifric as tf
    tf.init(threads=job["threads"])
    n = job["n"]
    scene, *_ = layer_scene(n)
    copies = job.get("replicas", 1)
    steps = _steps(n * copies, job["budget"])
    total = steps * 3 + 100
    protocol = tf.Protocol(t_end=total * DT)
    if job["engine"] == "small":
        from taifric.simulation import Simulation
        sim = Simulation(scene, protocol, integrator="verlet", dt=DT)
    else:
        from taifric.layer import LayerSimulation
        sim = LayerSimulation([scene] * copies, protocol, dt=DT, steps_per_launch=job.get("spl", 4),
                              skin=job.get("skin", SKIN), parallel=job.get("parallel"), sort_every=job.get("sort_every"),
                              discs_kernel=job.get("form"))
    sim.advance(100)  # compile and warm
    best, best_cpu = math.inf, math.inf
    for k in range(3):
        t0, c0 = time.perf_counter(), time.process_time()
        sim.advance(100 + (k + 1) * steps)
        best = min(best, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    # CPU time of this process (all its threads): on a shared, overloaded machine it is what
    # one thread's cost is; wall time also counts the time the process waited for a core
    rebuilds = sim.state()["rebuilds"][0] if hasattr(sim, "state") else 0
    per = steps * n * copies   # particle-steps of one timed block
    return dict(job, steps=steps, seconds=best, ns=best / per * 1e9, cpu_ns=best_cpu / per * 1e9,
                mode=getattr(sim, "parallel", "replicas"), rebuilds=int(rebuilds))


def _both_paths(job: dict, threads: int, rounds: int):
    """One replica of the scene of ``job["n"]`` discs on ``threads`` threads, as the replicas path
    (one replica: one task, so one thread works whatever the count) and as march (a task per
    thread), each warmed (compiled) by 100 steps; their steps per timed block."""
    import taifric as tf
    from taifric.layer import LayerSimulation
    tf.init(threads=threads)
    n = job["n"]
    scene, *_ = layer_scene(n)
    steps = _steps(n, job["budget"])
    protocol = tf.Protocol(t_end=(steps * rounds + 100) * DT)
    sims = {path: LayerSimulation([scene], protocol, dt=DT, skin=SKIN, parallel=parallel, discs_kernel=form)
            for path, parallel, form in (("replicas", "replicas", None), ("march", "discs", "march"))}
    for sim in sims.values():
        sim.advance(100)  # compile and warm
    return sims, steps


def pair_worker(job: dict) -> dict:
    """One process on ``job["threads"]`` threads (default 1): both paths (_both_paths), their timed
    blocks alternating (``rounds`` each), the least CPU time and the least wall time of each kept:
    both see the same load. On one thread the CPU ratio is march's overhead; on two the wall ratio
    is one replica's speed-up from the second thread."""
    rounds = job.get("rounds", 5)
    sims, steps = _both_paths(job, job.get("threads", 1), rounds)
    best = dict.fromkeys(sims, math.inf)
    best_wall = dict.fromkeys(sims, math.inf)
    for k in range(rounds):
        for path, sim in sims.items():
            t0, c0 = time.perf_counter(), time.process_time()
            sim.advance(100 + (k + 1) * steps)
            best[path] = min(best[path], time.process_time() - c0)
            best_wall[path] = min(best_wall[path], time.perf_counter() - t0)
    per = steps * job["n"]
    return dict(job, steps=steps, tasks=sims["march"].tasks,
                **{f"{path}_cpu_ns": t / per * 1e9 for path, t in best.items()},
                **{f"{path}_ns": t / per * 1e9 for path, t in best_wall.items()},
                cpu_ns=best["march"] / best["replicas"], ns=best_wall["march"] / best_wall["replicas"])


def spins_worker(job: dict) -> dict:
    """One two-thread process: launches of both paths (_both_paths) alternating (``rounds`` each,
    ``steps`` per launch), each launch's wall time and march's spin counts per task and barrier
    (LayerSimulation.barrier_spins)."""
    sims, steps = _both_paths(job, 2, job["rounds"])
    launches = []
    for k in range(job["rounds"]):
        times = {}
        for path, sim in sims.items():
            t0 = time.perf_counter()
            sim.advance(100 + (k + 1) * steps)
            times[path] = time.perf_counter() - t0
        launches.append(dict(speed_up=times["replicas"] / times["march"], spins=sims["march"].barrier_spins().tolist()))
    return dict(job, steps=steps, tasks=sims["march"].tasks, launches=launches)


LAMMPS_INPUT = """units lj
dimension 2
atom_style sphere
boundary p f p
atom_modify map array
comm_modify vel yes
read_data {data}
group discs type 1
group lower type 2
group upper type 3
set group discs mass {mass}
pair_style granular
pair_coeff * * hooke {k} {eta} tangential linear_nohistory 0.0 0.0 damping velocity
neighbor {skin} bin
neigh_modify delay 0 every 1 check yes exclude type 2 2 exclude type 3 3 exclude type 2 3
fix integrate discs nve/sphere disc
fix plane all enforce2d
fix drive upper move linear {v} 0.0 0.0
timestep {dt}
thermo {steps}
run 100
run {steps}
"""


def lammps_job(job: dict) -> dict:
    """One LAMMPS run of the same scene: discs of type 1, wall semicircles as frozen discs
    (radius 1/2 at integer x, y = 0; upper at x + s, y = h moved with the wall)."""
    import numpy as np
    exe = shutil.which("lmp") or shutil.which("lmp_serial")
    n = job["n"]
    scene, pos, vel, L = layer_scene(n)
    steps = _steps(n, job["budget"])
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        for i in range(n):
            rows.append((1, 2 * RADIUS, 4 / math.pi, pos[i, 0] - 1.0, pos[i, 1]))
        for j in range(int(L)):
            rows.append((2, 1.0, 1.0, j + 0.0, 0.0))
            rows.append((3, 1.0, 1.0, (j + scene.upper_offset) % L, HEIGHT))
        with open(os.path.join(tmp, "layer.data"), "w") as f:
            f.write(f"layer\n\n{len(rows)} atoms\n3 atom types\n0 {L} xlo xhi\n-1.0 {HEIGHT + 1.0} ylo yhi\n"
                    f"-0.5 0.5 zlo zhi\n\nAtoms # sphere\n\n")
            for a, (t, d, rho, x, y) in enumerate(rows, 1):
                f.write(f"{a} {t} {d} {rho} {x:.17g} {y:.17g} 0.0\n")
            f.write("\nVelocities\n\n")
            for a in range(1, len(rows) + 1):
                vx, vy = (vel[a - 1] if a <= n else (VELOCITY if rows[a - 1][0] == 3 else 0.0, 0.0))
                f.write(f"{a} {vx:.17g} {vy:.17g} 0 0 0 0\n")
        with open(os.path.join(tmp, "in.layer"), "w") as f:
            f.write(LAMMPS_INPUT.format(data="layer.data", mass=4 * RADIUS ** 2, k=scene.stiffness,
                                        eta=scene.damping, skin=job.get("skin", SKIN) * RADIUS, v=VELOCITY, dt=DT,
                                        steps=steps))
        best, best_cpu = math.inf, math.inf
        for _ in range(3):
            out = subprocess.run([exe, "-in", "in.layer", "-log", "none", "-screen", "log.txt"], cwd=tmp,
                                 capture_output=True, text=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
            text = open(os.path.join(tmp, "log.txt")).read() if os.path.exists(os.path.join(tmp, "log.txt")) else ""
            loops = [line for line in text.splitlines() if line.startswith("Loop time of")]
            if out.returncode != 0 or len(loops) < 2:
                return dict(job, error=(out.stderr or text)[-300:])
            loop = float(loops[-1].split()[3])
            use = [line for line in text.splitlines() if "% CPU use" in line]
            share = float(use[-1].split("%")[0]) / 100 if use else 1.0   # LAMMPS' own CPU-use figure
            best = min(best, loop)
            best_cpu = min(best_cpu, loop * share)
    return dict(job, steps=steps, seconds=best, ns=best / steps / n * 1e9, cpu_ns=best_cpu / steps / n * 1e9)


def run_job(job: dict) -> dict:
    """One worker process, in this checkout or (job["tree"]) another one's engine."""
    tree = job.get("tree") or REPO
    # a pair job runs this file's pair_worker on the tree's engine (an older tree may not have it)
    cmd = [sys.executable] + ([os.path.abspath(__file__)] if job.get("pair") else ["-m", "taifric.bench.layer"]) + \
        ["--worker", json.dumps(job)]
    out = subprocess.run(cmd, cwd=tree, capture_output=True, text=True,
                         env=dict(os.environ, PYTHONPATH=tree))
    if out.returncode != 0:
        return dict(job, error=out.stderr.strip().splitlines()[-1] if out.stderr.strip() else "failed")
    return json.loads(out.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------------------- the tables
def interleaved(jobs, repeat, by="cpu_ns"):
    """Run every job ``repeat`` times, interleaved; keep the one of least CPU time (``by="ns"``:
    wall time, on an idle machine)."""
    best = {}
    for _ in range(repeat):
        for key, job in jobs:
            res = lammps_job(job) if job.get("engine") == "lammps" else run_job(job)
            print(json.dumps(dict(key=list(key), **res)), file=sys.stderr, flush=True)   # progress
            if "error" in res:
                best.setdefault(key, res)
                continue
            # best of the repeats by CPU time (what the tables compare on this shared machine)
            if key not in best or "error" in best[key] or res[by] < best[key][by]:
                best[key] = res
    return best


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="fewer sizes and steps (CI smoke)")
    p.add_argument("--repeat", type=int, default=None, help="interleaved passes, best kept (default 2; --threads: 3)")
    p.add_argument("--out", default=os.path.join(REPO, "renders", "bench", "LAYER.md"))
    p.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    p.add_argument("--only-lammps", action="store_true", help="only the first tables (cost against N, LAMMPS, threads)")
    p.add_argument("--one-core", action="store_true",
                   help="with --only-lammps: only the one-core table (the replicas path and LAMMPS), so that more "
                        "--repeat passes fit (on a noisy machine the best of many processes)")
    p.add_argument("--budget", type=float, default=None, help="particle-steps per timed block (default 2e6)")
    p.add_argument("--sizes", default=None, help="comma-separated N of the first table (default 100,...,10000)")
    p.add_argument("--baseline", default=None, help="another checkout: its engine in the 'before' columns")
    p.add_argument("--skins", default=None, help="comma-separated skins (units of r1) for a skin table at N = 1000, 10^4")
    p.add_argument("--threads", action="store_true",
                   help="only the wall-time table of 1 against 2 threads for both paths (for an idle machine; "
                        "default sizes 3000,10000,30000,100000, best of 3 by wall time)")
    p.add_argument("--one-thread", action="store_true",
                   help="with --threads: only one thread, march against the replicas path by CPU time (what a "
                        "shared machine can measure; with --baseline, that tree's as well, interleaved)")
    p.add_argument("--two-threads", action="store_true",
                   help="with --threads: one process on two threads, one replica's replicas path (one thread "
                        "works) against march (two tasks), their blocks alternating: the speed-up by wall time, "
                        "both paths under the same load")
    p.add_argument("--spins", action="store_true",
                   help="with --threads: where two threads lose time: march's spin counts per task and barrier "
                        "in each launch, launches alternating with the replicas path (use --rounds 24)")
    p.add_argument("--rounds", type=int, default=5,
                   help="with --one-thread, --two-threads or --spins: alternating timed blocks (launches) per path")
    args = p.parse_args(argv)
    if args.worker:
        job = json.loads(args.worker)
        run = spins_worker if job.get("spins") else pair_worker if job.get("pair") else worker
        print(json.dumps(run(job)))
        return 0
    if (args.one_thread or args.two_threads or args.spins) and not args.threads:
        p.error("--one-thread, --two-threads and --spins go with --threads")
    if args.one_thread + args.two_threads + args.spins > 1:
        p.error("one of --one-thread, --two-threads, --spins")
    if args.rounds < 1:
        p.error(f"--rounds: {args.rounds} must be an integer >= 1")
    if args.threads and args.spins:
        return _spins_main(args)
    if args.threads and args.one_thread:
        return _one_thread_main(args)
    if args.threads and args.two_threads:
        return _two_threads_main(args)
    if args.threads:
        return _threads_main(args)
    if args.one_core and not args.only_lammps:
        p.error("--one-core goes with --only-lammps")
    args.repeat = args.repeat or 2
    budget = args.budget or (2e5 if args.quick else 2e6)
    sizes = [100, 1000] if args.quick else [100, 300, 1000, 3000, 10000]
    if args.sizes:
        sizes = [int(x) for x in args.sizes.split(",")]
    small_sizes = [10, 64] if args.quick else [2, 5, 10, 20, 64, 300, 1000, 3000, 10000]
    have_lammps = shutil.which("lmp") or shutil.which("lmp_serial")
    base = os.path.abspath(args.baseline) if args.baseline else None
    if base and not os.path.isfile(os.path.join(base, "taifric", "bench", "layer.py")):
        p.error(f"--baseline: {base} is not a taifric checkout with taifric/bench/layer.py")
    try:
        skins = [float(x) for x in args.skins.split(",")] if args.skins else []
    except ValueError:
        p.error(f"--skins: {args.skins!r} is not a comma-separated list of numbers (units of r1, > 0)")
    if any(not x > 0 for x in skins):
        p.error(f"--skins: {args.skins!r}: every skin must be > 0 (units of r1)")
    t0, load0 = time.time(), os.getloadavg()[0]
    jobs = []
    for n in sizes:
        common = dict(engine="layer", n=n, budget=budget)
        for name, tree in (("before", base), ("now", None)):
            if name == "before" and not base:
                continue
            jobs.append(((n, name, "replicas", 1), dict(common, threads=1, parallel="replicas", tree=tree)))
            for threads in (() if args.one_core else (1, 2)):
                jobs.append(((n, name, "discs", threads), dict(common, threads=threads, parallel="discs", tree=tree)))
        if have_lammps:
            jobs.append(((n, "lammps", "", 1), dict(engine="lammps", n=n, threads=1, budget=budget)))
    for n in ([1000, 10000] if skins else []):
        for skin in skins:
            jobs.append(((n, "skin", skin, 1), dict(engine="layer", n=n, budget=budget, threads=1, parallel="replicas",
                                                    skin=skin)))
            if have_lammps:
                jobs.append(((n, "lammps-skin", skin, 1), dict(engine="lammps", n=n, threads=1, budget=budget,
                                                               skin=skin)))
    scaling = interleaved(jobs, args.repeat)
    cross, launch = {}, {}
    if not args.only_lammps:
        cross, launch = _other_tables(args, budget, small_sizes)
    lines = _header(args, t0, load0)
    lines += _cost_lines(scaling, sizes, base, have_lammps) + ([] if args.one_core else
                                                                _thread_lines(scaling, sizes, base))
    if skins:
        lines += _skin_lines(scaling, skins)
    if not args.only_lammps:
        lines += _crossover_lines(cross, small_sizes) + _launch_lines(launch)
    errors = [r for tab in (scaling, cross, launch) for r in tab.values() if "error" in r]
    if errors:
        lines += ["", "Errors: " + "; ".join(f"{e['engine']} N={e['n']}: {e['error']}" for e in errors[:5])]
    from taifric.bench.common import write_table   # (not at the top: pair jobs run this file by path)
    write_table(args.out, lines, [dict(key=list(k), **v) for k, v in scaling.items()])
    return 0


def _threads_main(args):
    """The 1-against-2-threads table in wall time, one replica against the size: replicas in
    parallel (one replica: one task, one thread whatever the count; two replicas: one task each)
    and discs in parallel (one replica, its discs over the threads: ``march``, and ``step`` on two
    threads for reference), the crossover where one replica's discs on two threads beat it on one
    thread of replicas in parallel (``DISCS_PARALLEL_FROM``)."""
    sizes = [int(x) for x in args.sizes.split(",")] if args.sizes else list(THREAD_SIZES)
    budget = args.budget or 4e6
    repeat = args.repeat or 3
    jobs = []
    for n in sizes:
        common = dict(engine="layer", n=n, budget=budget)
        jobs += [((n, "replicas", 1, 1), dict(common, threads=1, parallel="replicas", replicas=1))]
        jobs += [((n, "replicas", 2, t), dict(common, threads=t, parallel="replicas", replicas=2)) for t in (1, 2)]
        jobs += [((n, "march", 1, t), dict(common, threads=t, parallel="discs", form="march", replicas=1))
                 for t in (1, 2)]
        jobs += [((n, "step", 1, 2), dict(common, threads=2, parallel="discs", form="step", replicas=1))]
    t0, load0 = time.time(), os.getloadavg()[0]
    tab = interleaved(jobs, repeat, by="ns")
    g = lambda n, *k: _get(tab, (n,) + k, "ns")
    c = lambda n, *k: _get(tab, (n,) + k, "cpu_ns")
    lines = ["# Many-disc engine: one against two threads (wall time)", "",
             f"Wall ns per particle-step, best of {repeat} interleaved passes by wall time (run it on an idle "
             f"machine: load average {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end, "
             f"{os.cpu_count()} CPU threads, {time.time() - t0:.0f} s). Scene as below (L = N/4, h = 5, v = 0.05). "
             "Replicas in parallel: one task per replica (2 replicas give the second thread work). Discs in "
             "parallel, one replica: 'march' (the CPU's kernel: one task per thread for a whole launch, half "
             "lists, the tasks meeting at spin barriers, three or four per step) and 'step' (CUDA's: a Taichi "
             "parallel loop per phase, two per step, full lists, 4 steps per launch). 'march 2 th. vs replicas "
             "1 th.': one replica's one-thread path against march on two (above 1: the engine should take "
             "discs in parallel from that N on, simulation.DISCS_PARALLEL_FROM). CPU ratio: CPU time of march "
             f"on 2 threads / 1 thread (1.0: no extra work; spinning at barriers counts). "
             f"`python3.11 -m taifric.bench.layer --threads" + (f" --sizes {args.sizes}" if args.sizes else "")
             + (f" --budget {args.budget:g}" if args.budget else "") + f" --repeat {repeat}`.", "",
             "| N | replicas, 1 replica, 1 thread | replicas, 2 replicas, 1 thread | 2 threads | speed-up | "
             "march, 1 thread | march, 2 threads | speed-up | step, 2 threads | march 2 th. vs replicas 1 th. | "
             "march CPU ratio 2/1 |",
             "|" + " --- |" * 11]
    for n in sizes:
        r1, r21, r22 = g(n, "replicas", 1, 1), g(n, "replicas", 2, 1), g(n, "replicas", 2, 2)
        d1, d2, s2 = g(n, "march", 1, 1), g(n, "march", 1, 2), g(n, "step", 1, 2)
        ratio = c(n, "march", 1, 2) / c(n, "march", 1, 1)
        lines.append(f"| {n} | {r1:.1f} | {r21:.1f} | {r22:.1f} | {r21 / r22:.2f} | {d1:.1f} | {d2:.1f} | "
                     f"{d1 / d2:.2f} | {s2:.1f} | {r1 / d2:.2f} | {ratio:.2f} |")
    return _write_thread_table(args, "LAYER-THREADS.md", lines, tab)


def _one_thread_main(args):
    """One replica on one thread: march's CPU ns per particle-step against the replicas path's
    (``advance``), both in one process, their blocks alternating (pair_worker: the least of
    ``--rounds`` each); the process of median march / replicas of ``--repeat`` kept; with
    ``--baseline`` the other tree's engine as well, its processes interleaved with these (before/after
    in one run). What a shared machine can measure of march's overhead; its two-thread scaling needs
    the idle machine (``--threads``)."""
    sizes = [int(x) for x in args.sizes.split(",")] if args.sizes else [10000, 30000]
    budget = args.budget or 6e6
    repeat = args.repeat or 3
    base = os.path.abspath(args.baseline) if args.baseline else None
    trees = (("before", base), ("now", None)) if base else (("now", None),)
    jobs = [((n, name), dict(engine="layer", pair=True, n=n, budget=budget, rounds=args.rounds, tree=tree))
            for n in sizes for name, tree in trees]
    t0, load0 = time.time(), os.getloadavg()
    # per row the process of median march / replicas (cpu_ns of a pair job: that ratio)
    runs, tab = _median_processes(jobs, repeat, "cpu_ns")
    load1 = os.getloadavg()
    c = lambda n, m, path: _get(tab, (n, m), f"{path}_cpu_ns")
    head = "| N | " + " | ".join(f"{m} replicas | {m} march | {m} march / replicas" for m, _ in trees) + " |"
    lines = ["# Many-disc engine: march on one thread against the replicas path (CPU time)", "",
             f"CPU ns per particle-step, one replica, one thread; in each process both paths, their timed blocks "
             f"alternating ({args.rounds} each, least CPU time kept); of {repeat} interleaved processes per row the "
             f"one of median march / replicas (load average {load0[0]:.1f}/{load0[1]:.1f} at the start, {load1[0]:.1f}/{load1[1]:.1f} "
             f"at the end (1/5 min), {time.time() - t0:.0f} s). `python3.11 -m taifric.bench.layer --threads "
             f"--one-thread --rounds {args.rounds}" + (f" --sizes {args.sizes}" if args.sizes else "") + (" --baseline <tree>" if base else "")
             + (f" --budget {args.budget:g}" if args.budget else "") + f" --repeat {repeat}`.", "",
             head, "|" + " --- |" * (head.count("|") - 1)]
    for n in sizes:
        row = [str(n)]
        for m, _ in trees:
            rep, mar = c(n, m, "replicas"), c(n, m, "march")
            row += [f"{rep:.1f}", f"{mar:.1f}", f"{mar / rep:.2f}"]
        lines.append("| " + " | ".join(row) + " |")
    return _write_thread_table(args, "LAYER-ONE-THREAD.md", lines, tab)


def _two_threads_main(args):
    """One replica: march on two threads against the replicas path (on one of them), both in one
    two-thread process, their blocks alternating (pair_worker: the least wall time of ``--rounds``
    each); of ``--repeat`` processes per row the one of median speed-up kept. The speed-up is the
    issue's target (1.8 on two threads); side by side in one process, so the load on the machine
    slows both paths alike."""
    sizes = [int(x) for x in args.sizes.split(",")] if args.sizes else list(THREAD_SIZES)
    budget = args.budget or 4e6
    repeat = args.repeat or 3
    jobs = [((n,), dict(engine="layer", pair=True, n=n, budget=budget, rounds=args.rounds, threads=2)) for n in sizes]
    t0, load0 = time.time(), os.getloadavg()
    runs, tab = _median_processes(jobs, repeat, "ns")   # per row the process of median march / replicas wall time
    load1 = os.getloadavg()
    lines = ["# Many-disc engine: one replica on two threads (march) against one thread (replicas path)", "",
             f"Wall ns per particle-step, one replica, in one process of two threads: the replicas path (one "
             f"replica is one task: one thread works) and march (a task per thread), their timed blocks "
             f"alternating ({args.rounds} each, least wall time kept); of {repeat} interleaved processes per row "
             f"the one of median speed-up (load average {load0[0]:.1f}/{load0[1]:.1f} at the start, "
             f"{load1[0]:.1f}/{load1[1]:.1f} at the end (1/5 min), {time.time() - t0:.0f} s, "
             f"{_cpu()}). Speed-up: replicas' wall time / march's (the target: 1.8). CPU ratio: march's "
             f"CPU time (both threads, spinning at barriers included) / the replicas path's. "
             f"`python3.11 -m taifric.bench.layer --threads --two-threads --rounds {args.rounds}"
             + (f" --sizes {args.sizes}" if args.sizes else "") + (f" --budget {args.budget:g}" if args.budget else "")
             + f" --repeat {repeat}`.", "",
             "| N | replicas, 1 thread | march, 2 threads | speed-up | CPU ratio | speed-ups of the processes |",
             "|" + " --- |" * 6]
    for n in sizes:
        row = tab[(n,)]
        if "error" in row:
            lines.append(f"| {n} | error: {row['error']} | | | | |")
            continue
        ups = ", ".join(f"{1 / r['ns']:.2f}" for r in runs[(n,)] if "ns" in r)
        lines.append(f"| {n} | {row['replicas_ns']:.1f} | {row['march_ns']:.1f} | {1 / row['ns']:.2f} | "
                     f"{row['march_cpu_ns'] / row['replicas_cpu_ns']:.2f} | {ups} |")
    return _write_thread_table(args, "LAYER-TWO-THREADS.md", lines, tab)


def _spins_main(args):
    """Where two threads lose time, one replica: per N one two-thread process, launches alternating
    between the replicas path and march (spins_worker); per launch march's speed-up over the replicas
    path and its spin counts (the turns of each task's spin loops, by barrier). The table: the median
    speed-up, that of the third of launches with the fewest and with the most turns, each barrier's
    share of the turns, and in how many launches task 0 waited more than task 1."""
    from taifric.layer.kernels import SPIN_PHASES
    sizes = [int(x) for x in args.sizes.split(",")] if args.sizes else [10000, 30000]
    budget = args.budget or 4e6
    t0, load0 = time.time(), os.getloadavg()
    tab = {}
    for n in sizes:
        res = run_job(dict(engine="layer", spins=True, n=n, budget=budget, rounds=args.rounds))
        print(json.dumps(dict(key=[n], **{k: v for k, v in res.items() if k != "launches"})), file=sys.stderr, flush=True)
        tab[(n,)] = res
    load1 = os.getloadavg()
    lines = ["# Many-disc engine: where one replica on two threads loses time (march's spin counts)", "",
             f"One two-thread process per N: {args.rounds} launches of the replicas path (one thread works) and "
             f"{args.rounds} of march (two tasks) alternating, {budget:g} particle-steps each; after each march "
             f"launch the turns of each task's spin loops by barrier (LayerSimulation.barrier_spins; 'wall': "
             f"waiting for G and the wall's move, then the barriers after A, L, E, S). Speed-up: the replicas "
             f"launch's wall time / march's. {_cpu()}, load average {load0[0]:.1f} at the start, {load1[0]:.1f} "
             f"at the end, {time.time() - t0:.0f} s. `python3.11 -m taifric.bench.layer --threads --spins "
             f"--rounds {args.rounds}" + (f" --sizes {args.sizes}" if args.sizes else "")
             + (f" --budget {args.budget:g}" if args.budget else "") + "`.", "",
             "| N | launches | speed-up, median | fewest turns (third) | most turns (third) | "
             + " | ".join(f"{p} share" for p in SPIN_PHASES) + " | task 0 waited more |",
             "|" + " --- |" * (6 + len(SPIN_PHASES))]
    for (n,), res in tab.items():
        if "error" in res:
            lines.append(f"| {n} | error: {res['error']} |" + " |" * (5 + len(SPIN_PHASES)))
            continue
        rows = sorted(res["launches"], key=lambda r: sum(map(sum, r["spins"])))
        third = max(1, len(rows) // 3)
        ups = sorted(r["speed_up"] for r in rows)
        mean = lambda rs: sum(r["speed_up"] for r in rs) / len(rs)
        phase = [sum(r["spins"][w][p] for r in rows for w in range(len(r["spins"]))) for p in range(len(SPIN_PHASES))]
        total = max(1, sum(phase))
        task0 = sum(1 for r in rows if len(r["spins"]) > 1 and sum(r["spins"][0]) > sum(r["spins"][1]))
        lines.append(f"| {n} | {len(rows)} | {ups[len(ups) // 2]:.2f} | {mean(rows[:third]):.2f} | "
                     f"{mean(rows[-third:]):.2f} | " + " | ".join(f"{x / total:.2f}" for x in phase)
                     + f" | {task0} of {len(rows)} |")
    return _write_thread_table(args, "LAYER-SPINS.md", lines, tab)


def _median_processes(jobs, repeat, by):
    """Every pair job ``repeat`` times, interleaved: (all runs by key, per key the run of median ``by``)."""
    runs = {}
    for _ in range(repeat):
        for key, job in jobs:
            res = run_job(job)
            print(json.dumps(dict(key=list(key), **res)), file=sys.stderr, flush=True)   # progress
            runs.setdefault(key, []).append(res)
    tab = {key: sorted(rs, key=lambda r: r.get(by, math.inf))[(len(rs) - 1) // 2] for key, rs in runs.items()}
    return runs, tab


def _write_thread_table(args, name, lines, tab):
    """The table (and the errors) into ``name`` beside ``--out``, the runs into its .json; printed."""
    errors = [r for r in tab.values() if "error" in r]
    if errors:
        lines += ["", "Errors: " + "; ".join(f"N={e['n']} {e.get('parallel')}: {e['error']}" for e in errors[:5])]
    from taifric.bench.common import write_table
    write_table(os.path.join(os.path.dirname(args.out), name), lines, [dict(key=list(k), **v) for k, v in tab.items()])
    return 0


def _get(tab, key, field="cpu_ns"):
    return tab.get(key, {}).get(field, float("nan"))


def _cost_lines(scaling, sizes, base, have_lammps):
    lines = ["## One core against LAMMPS", "",
             "CPU ns per particle-step, one thread, replicas in parallel (the engine's choice for one replica "
             "on the CPU): 'before' is the baseline tree's engine (full neighbour lists), 'now' this one's "
             "(half lists). CPU time: ours `time.process_time` over the timed block, LAMMPS its loop time × its "
             "own '% CPU use' (one MPI rank, OMP_NUM_THREADS=1).", ""]
    head = "| N | " + ("before | " if base else "") + "now | LAMMPS | " + \
        ("LAMMPS / before | " if base else "") + "LAMMPS / now | " + ("before / now | " if base else "") + \
        "list rebuilds (now, whole run) |"
    lines += [head, "|" + " --- |" * (head.count("|") - 1)]
    for n in sizes:
        b, a, c = _get(scaling, (n, "before", "replicas", 1)), _get(scaling, (n, "now", "replicas", 1)), \
            _get(scaling, (n, "lammps", "", 1))
        row = [str(n)] + ([f"{b:.1f}"] if base else []) + [f"{a:.1f}", f"{c:.1f}" if have_lammps else "absent"]
        row += ([f"{c / b:.2f}"] if base else []) + [f"{c / a:.2f}"] + ([f"{b / a:.2f}"] if base else [])
        row.append(str(scaling.get((n, "now", "replicas", 1), {}).get("rebuilds", "")))
        lines.append("| " + " | ".join(row) + " |")
    return lines


def _thread_lines(scaling, sizes, base):
    lines = ["", "## Two threads: discs in parallel", "",
             "CPU ns per particle-step of the discs-in-parallel kernel (4 steps per launch) on 1 and on 2 "
             "threads, each in its own process; on 2 threads the CPU time adds both threads. On a shared, "
             "oversubscribed machine wall time mostly measures waiting for a core, so the scaling is given as "
             "CPU time: ratio = CPU(2 threads) / CPU(1 thread), 1.0 if the second thread did no extra work "
             "(barrier waits, spinning); the best wall speed-up two idle cores could give is then 2 / ratio. "
             "Wall ns for reference only.", ""]
    names = (("before", "now") if base else ("now",))
    head = "| N | " + " | ".join(f"{m} 1 thread | {m} 2 threads | {m} ratio | {m} 2/ratio" for m in names) + \
        " | now wall 1 thread | now wall 2 threads |"
    lines += [head, "|" + " --- |" * (head.count("|") - 1)]
    for n in sizes:
        row = [str(n)]
        for m in names:
            one, two = _get(scaling, (n, m, "discs", 1)), _get(scaling, (n, m, "discs", 2))
            row += [f"{one:.1f}", f"{two:.1f}", f"{two / one:.2f}", f"{2 * one / two:.2f}"]
        row += [f"{_get(scaling, (n, 'now', 'discs', t), 'ns'):.0f}" for t in (1, 2)]
        lines.append("| " + " | ".join(row) + " |")
    return lines


def _skin_lines(scaling, skins):
    lines = ["", "## Neighbour-list skin (one thread, replicas in parallel; LAMMPS at the same skin)", "",
             "| N | skin (r1) | ours (CPU ns) | list rebuilds | LAMMPS (CPU ns) | LAMMPS / ours |",
             "| --- | --- | --- | --- | --- | --- |"]
    for n in (1000, 10000):
        for skin in skins:
            a, c = _get(scaling, (n, "skin", skin, 1)), _get(scaling, (n, "lammps-skin", skin, 1))
            rb = scaling.get((n, "skin", skin, 1), {}).get("rebuilds", "")
            lines.append(f"| {n} | {skin} | {a:.1f} | {rb} | {c:.1f} | {c / a:.2f} |")
    return lines


def _cpu():
    from taifric.bench.common import cpu_name   # (not at the top: pair jobs run this file by path)
    return cpu_name() or platform.processor() or platform.machine()


def _header(args, t0, load0):
    return ["# Many-disc engine: ns per particle-step", "",
            f"Machine: {_cpu()}, {os.cpu_count()} CPU threads, possibly shared with "
            f"other jobs (load average {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end): "
            "absolute numbers are slow and noisy; compare only the ratios, each table measured side by side "
            f"(interleaved, best of {args.repeat}) in one run. Scene: N discs, L = N/4, h = 5, v = 0.05, "
            f"r1 = 0.425, dt = {DT}, skin {SKIN} r1 unless stated, same jittered-lattice packing and velocities "
            f"for every engine. Total time {time.time() - t0:.0f} s. `python3.11 -m taifric.bench.layer"
            + (f" --baseline <tree>" if args.baseline else "") + (f" --skins {args.skins}" if args.skins else "")
            + (" --only-lammps" if args.only_lammps else "") + (" --one-core" if args.one_core else "")
            + (f" --sizes {args.sizes}" if args.sizes else "")
            + (f" --budget {args.budget:g}" if args.budget else "") + f" --repeat {args.repeat}`.", ""]


def _other_tables(args, budget, small_sizes):
    cjobs = []
    for n in small_sizes:
        if n <= 64:
            cjobs.append(((n, "small", 1), dict(engine="small", n=n, threads=1, budget=budget / 4)))
        for parallel in ("replicas", "discs"):
            cjobs.append(((n, parallel, 2), dict(engine="layer", n=n, threads=2, budget=budget / 4,
                                                 parallel=parallel)))
    cross = interleaved(cjobs, args.repeat)
    ljobs = []
    for n in ([100, 1000] if args.quick else [100, 1000, 10000]):
        for spl in (1, 4, 16):
            ljobs.append(((n, spl), dict(engine="layer", n=n, threads=2, budget=budget / 2, spl=spl,
                                         parallel="discs")))
    launch = interleaved(ljobs, args.repeat)
    return cross, launch


def _crossover_lines(cross, small_sizes):
    lines = ["", "## Crossover, one replica, Verlet: the small-N engine (O(N²) pairs, one task per replica) "
              "against the many-disc engine with replicas in parallel (one task per replica, time loop inside) "
              "and with discs in parallel (a launch per 4 steps, 2 threads)", "",
              "| N | small-N engine | layer, replicas in parallel | layer, discs in parallel (2 threads) | small / layer-replicas | layer-replicas / layer-discs |",
              "| --- | --- | --- | --- | --- | --- |"]
    for n in small_sizes:
        g = lambda e: cross.get((n, e, 1 if e == "small" else 2), {}).get("ns", float("nan"))
        lines.append(f"| {n} | {g('small'):.0f} | {g('replicas'):.0f} | {g('discs'):.0f} | "
                     f"{g('small') / g('replicas'):.2f} | {g('replicas') / g('discs'):.2f} |")
    return lines


def _launch_lines(launch):
    lines = ["", "## Launch structure: steps per kernel launch (2 threads)", "",
              "| N | 1 step | 4 steps | 16 steps |", "| --- | --- | --- | --- |"]
    for n in sorted({k[0] for k in launch}):
        lines.append("| " + " | ".join([str(n)] + [f"{launch.get((n, s), {}).get('ns', float('nan')):.0f}"
                                                  for s in (1, 4, 16)]) + " |")
    return lines


if __name__ == "__main__":
    sys.exit(main())
