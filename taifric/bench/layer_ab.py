"""Many-disc kernels against another tree's, on the same arrays (a kernel change's A/B).

    python3.11 -m taifric.bench.layer_ab OLD_TREE [--sizes 3000,10000,30000] [--rounds 5] [--repeat 2]

OLD_TREE is a checkout (``git archive <commit> | tar -x -C /tmp/old``) whose
``taifric/layer/kernels.py`` takes the same arguments as this tree's (a change inside the kernels).
Each job is one process: that file is loaded as a module of this package (its relative imports
resolve to this tree's contact laws, drives and geometry), one simulation is made, and its timed
blocks are advanced alternately by the old and by this tree's kernels, the least time of
``--rounds`` kept for each. The same arrays and the same state for both, so neither the host's
noise (on the 2-core VM a process runs up to 1.7x slower than the one before it, idle) nor the
state's evolution favours one. Then two short runs from the same start, one with each kernel set:
"same bits" says whether their final states, ⟨F⟩ and ⟨N⟩ are equal bit for bit.

Rows: normal forces and tangential (K_t, η_t, rotation) layers, one replica, replicas path on one
thread (CPU time) and march on two (wall time); scene as taifric.bench.layer's but polydisperse
(±10 %) under a normal load. Writes LAYER-KERNELS-AB.md (and .json) into renders/bench.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DT = 2.5e-4
FORMS = (("normal", 1, "replicas"), ("tangential", 1, "replicas"), ("tangential", 2, "discs"))


def _scene(n: int, tangential: bool):
    import numpy as np
    import taifric as tf
    from taifric.layer.packing import place
    L, h = n / 4, 5.0
    radii = 0.425 * (1 + 0.1 * np.random.default_rng(3).uniform(-1, 1, n))
    pos = place(n, L, h, radii, seed=3)
    vel = np.random.default_rng(4).uniform(-0.05, 0.05, (n, 2))
    extra = dict(kt=42.0, eta_t=8.39, rotation=True) if tangential else {}
    return tf.Scene(particles=n, box_length=L, height=h, velocity=0.05, radii=tuple(radii), normal_load=60.0,
                    initial=tf.InitialState.make(pos, vel), **extra)


def _old_kernels(path: str):
    """OLD_TREE's kernels.py as the module taifric.layer._kernels_ab (relative imports: this tree's)."""
    spec = importlib.util.spec_from_file_location("taifric.layer._kernels_ab", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def worker(job: dict) -> dict:
    import numpy as np
    import taifric as tf
    from taifric.layer import LayerSimulation
    tf.init(threads=job["threads"])
    old = _old_kernels(job["kernels"])
    n, rounds = job["n"], job["rounds"]
    scene = _scene(n, job["form"] == "tangential")
    steps = max(200, int(job["budget"] / n))

    def make(t_end):
        sim = LayerSimulation(scene, tf.Protocol(t_end=t_end), dt=DT, parallel=job["parallel"])
        features = sim.features.__dict__
        kernels = {"now": (sim._kernels, sim._single),
                   "old": (old.build(old.LayerFeatures(**features)),
                           old.build(old.LayerFeatures(**{**features, "steps_per_launch": 1})))}
        return sim, kernels

    sim, kernels = make((2 * rounds * steps + 200) * DT)
    for name in ("old", "now"):       # compile and warm both
        sim._kernels, sim._single = kernels[name]
        sim.advance(sim.step + 50)
    clock = time.process_time if job["threads"] == 1 else time.perf_counter
    best = dict.fromkeys(kernels, math.inf)
    for _ in range(rounds):
        for name in ("old", "now"):
            sim._kernels, sim._single = kernels[name]
            t0 = clock()
            sim.advance(sim.step + steps)
            best[name] = min(best[name], clock() - t0)
    runs = {}
    for name in ("old", "now"):       # the bits: the same start, each kernel set alone
        check, ks = make(500 * DT)
        check._kernels, check._single = ks[name]
        runs[name] = check.run()
    same = all(np.array_equal(getattr(runs["old"], key), getattr(runs["now"], key))
               for key in ("final_state", "F_mean", "N_mean"))
    per = steps * n
    return dict(job, steps=steps, old_ns=best["old"] / per * 1e9, now_ns=best["now"] / per * 1e9,
                ratio=best["old"] / best["now"], same_bits=bool(same), clock="cpu" if job["threads"] == 1 else "wall")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("old_tree", nargs="?", help="a checkout whose taifric/layer/kernels.py is the 'old' column")
    p.add_argument("--sizes", default="3000,10000,30000", help="comma-separated N (default 3000,10000,30000)")
    p.add_argument("--rounds", type=int, default=5, help="alternating timed blocks per kernel set (default 5)")
    p.add_argument("--repeat", type=int, default=2, help="processes per row, the median ratio kept (default 2)")
    p.add_argument("--budget", type=float, default=3e6, help="particle-steps per timed block (default 3e6)")
    p.add_argument("--out", default=os.path.join(REPO, "renders", "bench", "LAYER-KERNELS-AB.md"))
    p.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(json.loads(args.worker))))
        return 0
    if not args.old_tree:
        p.error("OLD_TREE: a checkout to compare with is needed")
    source = os.path.join(os.path.abspath(args.old_tree), "taifric", "layer", "kernels.py")
    if not os.path.isfile(source):
        p.error(f"OLD_TREE: {args.old_tree} has no taifric/layer/kernels.py")
    try:
        sizes = [int(x) for x in args.sizes.split(",")]
    except ValueError:
        p.error(f"--sizes: {args.sizes!r} is not a comma-separated list of integers (N >= 100)")
    if any(n < 100 for n in sizes):
        p.error(f"--sizes: {args.sizes!r}: every N must be >= 100")
    for name in ("rounds", "repeat"):
        if getattr(args, name) < 1:
            p.error(f"--{name}: {getattr(args, name)} must be an integer >= 1")
    if not args.budget > 0:
        p.error(f"--budget: {args.budget} must be > 0 (particle-steps)")
    with tempfile.TemporaryDirectory() as tmp:
        kernels = os.path.join(tmp, "kernels_old.py")   # a copy: Taichi reads the source when it compiles
        shutil.copyfile(source, kernels)
        jobs = [((n, form, threads), dict(n=n, form=form, threads=threads, parallel=parallel, rounds=args.rounds,
                                          budget=args.budget, kernels=kernels))
                for n in sizes for form, threads, parallel in FORMS if threads <= (os.cpu_count() or 1)]
        t0, load0 = time.time(), os.getloadavg()
        runs = {}
        for _ in range(args.repeat):
            for key, job in jobs:
                out = subprocess.run([sys.executable, "-m", "taifric.bench.layer_ab", "--worker", json.dumps(job)],
                                     capture_output=True, text=True, cwd=REPO)
                res = (json.loads(out.stdout.strip().splitlines()[-1]) if out.returncode == 0 else
                       dict(job, error=(out.stderr.strip().splitlines() or ["failed"])[-1]))
                print(json.dumps(dict(key=list(key), **res)), file=sys.stderr, flush=True)   # progress
                runs.setdefault(key, []).append(res)
    from .common import cpu_name, write_table
    load1 = os.getloadavg()
    lines = ["# Many-disc kernels: this tree's against another's on the same arrays", "",
             f"ns per particle-step (one thread: CPU time of the replicas path; two threads: wall time of march), "
             f"one replica; in each process one simulation whose blocks are advanced alternately by the old "
             f"kernels ({args.old_tree}) and this tree's, least of {args.rounds} each; of {args.repeat} processes "
             f"per row the one of median ratio. 'same bits': two runs of 500 steps from the same start, one per "
             f"kernel set, equal bit for bit (final state, ⟨F⟩, ⟨N⟩). {cpu_name() or 'CPU unknown'}, "
             f"{os.cpu_count()} threads, load average {load0[0]:.1f} at the start, {load1[0]:.1f} at the end, "
             f"{time.time() - t0:.0f} s. `python3.11 -m taifric.bench.layer_ab <old tree> --sizes {args.sizes} "
             f"--rounds {args.rounds} --repeat {args.repeat}`.", "",
             "| N | forces | threads | old | now | old / now | same bits | ratios of the processes |",
             "|" + " --- |" * 8]
    tab = {}
    for key, rs in runs.items():
        good = sorted((r for r in rs if "error" not in r), key=lambda r: r["ratio"])
        tab[key] = good[(len(good) - 1) // 2] if good else rs[0]
        row = tab[key]
        n, form, threads = key
        if "error" in row:
            lines.append(f"| {n} | {form} | {threads} | error: {row['error']} | | | | |")
            continue
        same = "yes" if all(r["same_bits"] for r in good) else "NO"
        ratios = ", ".join(f"{r['ratio']:.3f}" for r in good)
        lines.append(f"| {n} | {form} | {threads} | {row['old_ns']:.1f} | {row['now_ns']:.1f} | {row['ratio']:.3f} | "
                     f"{same} | {ratios} |")
    write_table(args.out, lines, [dict(key=list(k), **v) for k, v in tab.items()])
    return 0


if __name__ == "__main__":
    sys.exit(main())
