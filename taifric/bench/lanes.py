"""Replicas in SIMD lanes against the scalar register engine and C -O3, side by side.

    python -m taifric.bench.lanes [--budget 3e6] [--repeat 3] [--out renders/bench/LANES.md]
                                  [--only-n 1,2] [--integrators rk4-event] [--threads 1]

For N = 1, 2, 10, verlet, rk4 and rk4-event, R = 8 and 512, on 1 and 2 threads (one fresh
process per thread count): ns per particle-step of ``Simulation.advance`` on the scalar
register engine (lanes="off"), the lanes with W = 4 and W = 8 (taifric.lanes; "fallback"
where they do not serve the run: the scalar engine runs it), and the C references compiled
with ``cc -O3``: ref.c (the one-particle scene, rk4 and verlet) and ref_model.c (the whole
model, every N and integrator, OpenMP over replicas on 2 threads). One thread: process CPU
time; two threads: wall time. Interleaved (scalar, W4, W8, C, C model, scalar, ...), best
of ``repeat``; the lanes' final states, accumulators, contact flags and status (with the
collision counts) are compared bitwise with the scalar engine's on every row, and C's ⟨F⟩
with taifric's. The C model also reports the rk4-event sub-steps per step (how often a
replica needs an event-located sub-step); the lanes, how many replica-steps they handed to
the scalar engine.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

#: the folder holding the ``taifric`` package (a checkout: its root, where renders/ is)
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ROWS_N = (1, 2, 10)
INTEGRATORS = ("verlet", "rk4", "rk4-event")
REPLICAS = (8, 512)
ENGINES = ("scalar", "W4", "W8", "C", "C model")


def _worker(threads: int, budget: float, repeat: int, ns=ROWS_N, integrators=INTEGRATORS):
    import numpy as np

    import taifric as tf
    from taifric import lanes
    from taifric.bench import common
    from taifric.bench.peers import c_ref
    from taifric.bench.peers.scene import model_problem_from_simulation, problem_from_simulation
    tf.init(threads=threads)
    out = []
    for n in ns:
        for integ in integrators:
            for R in REPLICAS:
                dt = tf.integrators.default_dt(integ, [tf.Scene(**common.SCENES[n])])
                n_steps = common.steps_for(budget, R, n, 200)

                def make(engine):
                    sim = tf.Simulation(common.scenes(n, R), common.protocol_for(n_steps, dt), dt=dt,
                                        integrator=integ, lanes="off")
                    if engine in ("W4", "W8"):
                        sim._advance = lanes.build(sim.features, "on", int(engine[1:]))["advance"]
                    return sim

                serves = lanes.unsupported(make("scalar").features) is None
                engines = [e for e in ENGINES if serves or e not in ("W4", "W8")]
                if n != 1 or integ == "rk4-event":
                    engines.remove("C")
                problems = {}
                if "C" in engines:
                    problems["C"] = problem_from_simulation(make("scalar"))
                problems["C model"] = model_problem_from_simulation(make("scalar"))
                load = {}
                for engine in engines:  # compile / load (from the offline cache after the first run)
                    t0 = time.perf_counter()
                    if engine.startswith("C"):
                        (c_ref.run if engine == "C" else c_ref.run_model)(problems[engine], threads=threads)
                    else:
                        make(engine).advance(2)
                    load[engine] = time.perf_counter() - t0
                times = {e: [] for e in engines}
                finals, F_mean, scalar_steps = {}, {}, {}
                for _ in range(repeat):
                    for engine in engines:
                        if engine.startswith("C"):
                            p = problems[engine]
                            run = c_ref.run if engine == "C" else c_ref.run_model
                            with common.Timer() as t:
                                st = run(p, threads=threads)
                            steps = p.n_steps
                            F_mean[engine] = float(np.mean(p.F_mean(st)))
                        else:
                            sim = make(engine)
                            with common.Timer() as t:
                                sim.advance(sim.n_steps)
                            steps = sim.n_steps
                            finals[engine] = (sim.y[:, 0].copy(), sim.acc.copy(), sim.active.copy(), sim.ist.copy())
                            if engine in ("W4", "W8") and integ == "rk4-event":
                                scalar_steps[engine] = sum(sim._advance.scalar_steps) / (R * steps)
                            F_mean[engine] = float(np.mean(sim.result().F_mean))
                        sec = t.cpu if threads == 1 else t.wall
                        times[engine].append(sec / (R * n * steps) * 1e9)
                bits = all(all(np.array_equal(x, y) for x, y in zip(finals["scalar"], finals[e]))
                           for e in ("W4", "W8") if e in finals)
                model = problems["C model"]
                row = dict(n=n, integrator=integ, R=R, threads=threads, lanes=serves, bitwise=bits,
                           F_taifric=F_mean["scalar"], F_c=F_mean["C model"],
                           events_per_step=model.substeps / (R * model.n_steps) - 1.0
                           if integ == "rk4-event" else None, first_launch_s=load,
                           lane_scalar_steps=scalar_steps or None, load_average=os.getloadavg(),
                           **{e: (min(times[e]) if e in times else None) for e in ENGINES})
                out.append(row)
                print(json.dumps(row), file=sys.stderr, flush=True)
    return out


def _small_worker(budget: float, repeat: int, integrators=("verlet", "rk4")):
    """Small ensembles (the "auto" rule's MIN_REPLICAS): N = 1, R = 1..4, one thread, scalar
    against one lane group of W = 4 (R < 4: padding lanes), CPU ns per replica-step."""
    import taifric as tf
    from taifric import lanes
    from taifric.bench import common
    tf.init(threads=1)
    out = []
    for integ in integrators:
        for R in (1, 2, 3, 4):
            dt = tf.integrators.default_dt(integ, [tf.Scene(**common.SCENES[1])])
            n_steps = common.steps_for(budget, R, 1, 200)

            def make(engine):
                sim = tf.Simulation(common.scenes(1, R), common.protocol_for(n_steps, dt), dt=dt,
                                    integrator=integ, lanes="off")
                if engine == "W4":
                    sim._advance = lanes.build(sim.features, "on", 4)["advance"]
                return sim

            times = {"scalar": [], "W4": []}
            for engine in times:
                make(engine).advance(2)
            for _ in range(repeat):
                for engine in times:
                    sim = make(engine)
                    with common.Timer() as t:
                        sim.advance(sim.n_steps)
                    times[engine].append(t.cpu / (R * sim.n_steps) * 1e9)
            out.append(dict(integrator=integ, R=R, scalar=min(times["scalar"]), W4=min(times["W4"])))
            print(json.dumps(out[-1]), file=sys.stderr, flush=True)
    return out


def _spawn(args):
    env = dict(os.environ, PYTHONPATH=REPO + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, "-m", "taifric.bench.lanes"] + args, capture_output=True, text=True,
                       env=env, cwd=REPO, timeout=7200)
    if p.returncode != 0:
        raise RuntimeError(p.stderr[-3000:])
    return json.loads(p.stdout.strip().splitlines()[-1])


def _cell(x):
    return "fallback" if x is None else f"{x:.1f}"


def table(rows) -> list:
    lines = ["| N | integrator | R | threads | scalar ns | lanes W=4 ns | lanes W=8 ns | C -O3 ns | C model ns | "
             "C / best lanes | scalar / best lanes | bits | ⟨F⟩ taifric − C |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        best = min([r[e] for e in ("W4", "W8") if r[e] is not None], default=None)
        c = min(r[e] for e in ("C", "C model") if r[e] is not None)
        cells = [r["n"], r["integrator"], r["R"], r["threads"], f"{r['scalar']:.1f}", _cell(r["W4"]),
                 _cell(r["W8"]), "–" if r["C"] is None else f"{r['C']:.1f}", f"{r['C model']:.1f}",
                 f"{c / best:.2f}" if best else "–", f"{r['scalar'] / best:.2f}" if best else "–",
                 ("equal" if r["bitwise"] else "DIFFER") if best else "–", f"{r['F_taifric'] - r['F_c']:.1e}"]
        lines.append("| " + " | ".join(map(str, cells)) + " |")
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=float, default=3e6, help="particle-steps per timed run")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--only-n", default="", help="comma-separated N (default 1,2,10)")
    ap.add_argument("--integrators", default=",".join(INTEGRATORS), help="comma-separated (default all)")
    ap.add_argument("--threads", default="1,2", help="comma-separated thread counts (default 1,2)")
    ap.add_argument("--out", default=os.path.join(REPO, "renders", "bench", "LANES.md"))
    ap.add_argument("--small", action="store_true", help="only small ensembles, R = 1..4 (the auto rule)")
    ap.add_argument("--worker", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--small-worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    ns = tuple(int(x) for x in a.only_n.split(",")) if a.only_n else ROWS_N
    integrators = tuple(a.integrators.split(","))
    if a.worker:
        print(json.dumps(_worker(a.worker, a.budget, a.repeat, ns, integrators)))
        return
    if a.small_worker:
        print(json.dumps(_small_worker(a.budget, a.repeat, integrators)))
        return
    if a.small:
        small = ",".join(integrators) if a.integrators != ",".join(INTEGRATORS) else "verlet,rk4"
        rows = _spawn(["--small-worker", "--budget", str(a.budget), "--repeat", str(a.repeat), "--integrators", small])
        print("| integrator | R | scalar ns | one W=4 group ns | scalar / lanes |\n| --- | --- | --- | --- | --- |")
        for r in rows:
            print(f"| {r['integrator']} | {r['R']} | {r['scalar']:.1f} | {r['W4']:.1f} | {r['scalar'] / r['W4']:.2f} |")
        return
    t_start = time.time()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=REPO).stdout.strip() or "unknown"
    rows = []
    load_start = os.getloadavg()
    for threads in (int(x) for x in a.threads.split(",")):
        rows += _spawn(["--worker", str(threads), "--budget", str(a.budget), "--repeat", str(a.repeat),
                        "--only-n", ",".join(map(str, ns)), "--integrators", ",".join(integrators)])
    load_end = os.getloadavg()
    event = [r for r in rows if r["events_per_step"] is not None and r["threads"] == 1]
    lines = ["# Replicas in SIMD lanes against the scalar engine and C", "",
             f"Generated by `python -m taifric.bench.lanes --budget {a.budget:g} --repeat {a.repeat}` at commit "
             f"{commit} ({time.time() - t_start:.0f} s; load average {load_start[0]:.1f} at the start, "
             f"{load_end[0]:.1f} at the end). Shared 2-core machine: compare within a row (interleaved, "
             "best of the repeats). ns per particle-step: CPU time on 1 thread, wall time on 2 threads. "
             "scalar: the register engine (lanes=\"off\"); W=4, W=8: taifric.lanes (\"fallback\": lanes do not "
             "serve the run, the scalar engine runs it); C -O3: taifric/bench/peers/ref.c (one particle, rk4 and "
             "verlet); C model: ref_model.c (the whole model, every N; OpenMP on 2 threads). best lanes / C: the "
             "faster C over the faster lane width. bits: lanes' final states and accumulators bitwise equal to "
             "the scalar engine's. ⟨F⟩ taifric − C: mean over the replicas.", ""]
    lines += table(rows)
    if event:
        lines += ["", "## rk4-event: how often a replica needs a sub-step", "",
                  "p: extra event-located sub-steps per step and replica (ref_model.c, the same event rule: its "
                  "sub-step count minus one per step) at the default dt. A lane group steps together, so one of "
                  "its W lanes needs one in about 1 − (1 − p)^W of its steps. Lanes W=4, W=8: the measured fraction "
                  "of replica-steps that the lanes handed to the scalar engine (a contact began or ended in the "
                  "step, or the flags were unsettled at a chunk start; taifric.lanes, rk4-event).",
                  "", "| N | R | p | group of 4 | group of 8 | lanes W=4 | lanes W=8 |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for r in event:
            p = min(max(r["events_per_step"], 0.0), 1.0)
            taken = r.get("lane_scalar_steps") or {}
            lines.append(f"| {r['n']} | {r['R']} | {r['events_per_step']:.4f} | {1 - (1 - p) ** 4:.3f} | "
                         f"{1 - (1 - p) ** 8:.3f} | " + " | ".join(
                             f"{taken[e]:.4f}" if e in taken else "–" for e in ("W4", "W8")) + " |")
    first = [r for r in rows if r["threads"] == 1 and r["R"] == 8 and r["lanes"]]
    if first:
        lines += ["", "## First launch (s): compile or load from the offline cache, and 2 steps", "",
                  "One thread, R = 8. The scalar kernel is already loaded by the probe of Simulation() (its own load, "
                  "about 0.4 s, is in ENGINE_V2.md).", "",
                  "| N | integrator | scalar | W=4 | W=8 |", "| --- | --- | --- | --- | --- |"]
        for r in first:
            t = r["first_launch_s"]
            lines.append(f"| {r['n']} | {r['integrator']} | {t['scalar']:.2f} | {t['W4']:.2f} | {t['W8']:.2f} |")
    text = "\n".join(lines) + "\n"
    with open(a.out, "w") as f:
        f.write(text)
    print(text)


if __name__ == "__main__":
    main()
