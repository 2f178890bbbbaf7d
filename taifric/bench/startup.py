"""Start-up cost of a short ``taifric simulate`` (issue 9 item 4): measurement only.

``measure(repeat)`` times, each best of ``repeat`` fresh processes:

- the whole command from the shell: ``python -m taifric simulate --t-end 10 --json``
  (one replica, the defaults: N = 1, rk4-event, dt = 5e-3, 2000 steps), offline cache warm;
- its parts, in the order the command meets them (``PARTS``, one fresh process each time):
  interpreter start (``python -c pass``), ``import numpy``, ``import taichi`` (with numpy
  loaded), the rest of ``import taifric``, the CLI's parser (it imports every subcommand
  module), ``ti.init``, building the ``Simulation`` (packing, the start check), the load of
  its one kernel from the offline cache (the probe is the advance kernel's probe mode: a first
  Simulation() minus a second identical one), what the first run costs beyond a second one,
  the run itself (the 2000 steps), and the result with its JSON;
- the largest imports, from ``python -X importtime`` (cumulative, two levels deep).

Run alone: ``python -m taifric.bench.startup [repeat]``; in the suite: ``taifric bench --only startup``.
Before/after: ``python -m taifric.bench.startup [repeat] --compare OLD_TREE`` (OLD_TREE: a folder
holding an older ``taifric`` package, e.g. ``git archive REV | tar -x -C OLD_TREE``): the same
measurements of both trees in fresh processes, interleaved round by round, best of ``repeat``.
"""
from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time

from . import common

COMMAND = ["-m", "taifric", "simulate", "--t-end", "10", "--json"]

#: one fresh process: each part timed with perf_counter (wall) and process_time (CPU of the
#: process), printed as JSON on the last line
PARTS_SCRIPT = r"""
import json, sys, time
def now():
    return (time.perf_counter(), time.process_time())
t = [now()]
import numpy
t.append(now())
import taichi
t.append(now())
import taifric as tf
t.append(now())
from taifric import cli
argv = ["simulate", "--t-end", "10", "--json"]
try:
    parser = cli.build_parser(argv)  # only the subcommand asked for
except TypeError:  # an older taifric: every subcommand's parser
    parser = cli.build_parser()
args = parser.parse_args(argv)
t.append(now())
tf.init()
t.append(now())
from taifric import cli_simulate
protocol = tf.Protocol(t_end=10)
sim = tf.Simulation(cli_simulate.scenes_from_args(args), protocol)
t.append(now())
result = sim.run()
t.append(now())
sim2 = tf.Simulation(cli_simulate.scenes_from_args(args), protocol)
t.append(now())
result = sim2.run()
t.append(now())
text = json.dumps(result.to_dict())
t.append(now())
both = {}
for clock, name in enumerate(("wall", "cpu")):
    d = [b[clock] - a[clock] for a, b in zip(t, t[1:])]
    both[name] = {"import numpy": d[0], "import taichi": d[1], "import taifric (rest)": d[2],
           "CLI parser (imports the subcommand modules)": d[3], "ti.init": d[4],
           "Simulation(...): pack and check the start": d[7],
           "kernel load from the offline cache (in Simulation(): its probe)": d[5] - d[7],
           "first run minus a second (compile left for the run)": d[6] - d[8],
           "the run (2000 steps, 1 chunk)": d[8], "result and JSON": d[9]}
print(json.dumps(both))
"""

#: the parts in the order of the command, and whether each is on the command's path
PARTS = ["python start", "import numpy", "import taichi", "import taifric (rest)",
         "CLI parser (imports the subcommand modules)", "ti.init", "Simulation(...): pack and check the start",
         "kernel load from the offline cache (in Simulation(): its probe)",
         "first run minus a second (compile left for the run)",
         "the run (2000 steps, 1 chunk)", "result and JSON"]


def _env(root=None):
    env = dict(os.environ)
    env["PYTHONPATH"] = (root or common.PACKAGE_ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("MPLBACKEND", "Agg")
    return env


def _wall(args, cwd, env, timeout=300):
    wall, _, proc = _timed(args, cwd, env, timeout)
    return wall, proc


def _timed(args, cwd, env, timeout=300):
    """(wall seconds, CPU seconds of the child: user + system, the finished process)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed (rc {proc.returncode}): {proc.stderr[-400:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, proc


def parse_importtime(stderr: str, top: int = 12):
    """(module, cumulative seconds) of the imports two levels deep in ``python -X importtime``
    output, largest first; a nested module is prefixed with '↳ '."""
    cumulative = {}
    for line in stderr.splitlines():
        cols = line[len("import time:"):].split("|") if line.startswith("import time:") else []
        if len(cols) != 3 or not cols[1].strip().isdigit():
            continue
        name = cols[2]
        depth = (len(name) - len(name.lstrip()) - 1) // 2  # two more spaces per nesting level
        if depth <= 1:
            key = ("↳ " if depth else "") + name.strip()
            cumulative[key] = cumulative.get(key, 0) + int(cols[1])
    ranked = sorted(cumulative.items(), key=lambda kv: -kv[1])[:top]
    return [(name, us / 1e6) for name, us in ranked]


def import_times(cwd, env, top=12):
    """The largest imports of the command, from ``python -X importtime``."""
    _, proc = _wall(["-X", "importtime", *COMMAND], cwd, env)
    return parse_importtime(proc.stderr, top)


def run_parts(cwd=None, root=None, clock="wall") -> dict:
    """One fresh process walking the command's path (PARTS_SCRIPT): seconds per part, of wall
    time (clock "wall"), of the process's CPU time ("cpu"), or both ({"wall": …, "cpu": …})."""
    _, proc = _wall(["-c", PARTS_SCRIPT], cwd or tempfile.mkdtemp(prefix="taifric-startup-"), _env(root))
    both = json.loads(proc.stdout.strip().splitlines()[-1])
    return both if clock == "both" else both[clock]


def compare(old_root: str, repeat: int = 7) -> dict:
    """The command and its parts for the tree at ``old_root`` and this one, interleaved: in
    every round each tree's command once and its parts once, in fresh processes; best of
    ``repeat`` rounds."""
    trees = {"before": os.path.abspath(old_root), "after": common.PACKAGE_ROOT}
    cwd = tempfile.mkdtemp(prefix="taifric-startup-")
    for root in trees.values():
        _wall(COMMAND, cwd, _env(root))  # warm the offline cache and the page cache
    best = {name: dict(shell=float("inf"), cpu=float("inf"), parts={}, cpu_parts={}) for name in trees}
    python, python_cpu = float("inf"), float("inf")
    for _ in range(repeat):
        wall, cpu, _ = _timed(["-c", "pass"], cwd, _env())
        python, python_cpu = min(python, wall), min(python_cpu, cpu)
        for name, root in trees.items():
            b = best[name]
            wall, cpu, _ = _timed(COMMAND, cwd, _env(root))
            b["shell"], b["cpu"] = min(b["shell"], wall), min(b["cpu"], cpu)
            parts = run_parts(cwd, root, "both")
            for clock, key in (("wall", "parts"), ("cpu", "cpu_parts")):
                for k, v in parts[clock].items():
                    b[key][k] = min(b[key].get(k, float("inf")), v)
    for b in best.values():
        b["parts"]["python start"] = python
        b["cpu_parts"]["python start"] = python_cpu
    return dict(trees=trees, best=best, repeat=repeat,
                imports={name: import_times(cwd, _env(root)) for name, root in trees.items()})


def compare_markdown(d: dict) -> str:
    before, after = d["best"]["before"], d["best"]["after"]
    ms = lambda x: f"{x * 1e3:.0f}"
    rows = []
    for k in PARTS:
        row = [k]
        for key in ("parts", "cpu_parts"):
            a, b = before[key].get(k, float("nan")), after[key].get(k, float("nan"))
            row += [ms(a), ms(b), f"{(b - a) * 1e3:+.0f}"]
        rows.append(row)
    row = ["sum of the parts"]
    for key in ("parts", "cpu_parts"):
        sa, sb = (sum(x[key].get(k, 0.0) for k in PARTS) for x in (before, after))
        row += [ms(sa), ms(sb), f"{(sb - sa) * 1e3:+.0f}"]
    rows.append(row)
    rows.append(["**the command from the shell**", f"**{ms(before['shell'])}**", f"**{ms(after['shell'])}**",
                 f"{(after['shell'] - before['shell']) * 1e3:+.0f}", f"**{ms(before['cpu'])}**",
                 f"**{ms(after['cpu'])}**", f"{(after['cpu'] - before['cpu']) * 1e3:+.0f}"])
    imports = []
    for name in ("before", "after"):
        imports += [[name, m, f"{s * 1e3:.0f}"] for m, s in d["imports"][name]]
    return "\n".join([
        f"`python -m taifric {' '.join(COMMAND[2:])}` (one replica, rk4-event, dt = 5e-3, 2000 steps), "
        f"offline cache warm. Before: {d['trees']['before']}; after: this tree. Wall ms, each the best of "
        f"{d['repeat']} rounds; in every round both trees' command and parts ran once each, in fresh processes "
        "(interleaved, so the machine's load falls on both alike). Parts as in `python -m taifric.bench.startup`.",
        "Wall: perf_counter; CPU: the process's user + system time (process_time in the parts; the "
        "child's rusage for the command), which a loaded machine inflates less than wall time.", "",
        common.table(["part", "wall before", "wall after", "change", "CPU before", "CPU after", "change"], rows),
        "",
        "Largest imports (`python -X importtime`, cumulative ms, one run each):", "",
        common.table(["tree", "module", "ms"], imports), ""])


def measure(repeat: int = 5) -> dict:
    env = _env()
    cwd = tempfile.mkdtemp(prefix="taifric-startup-")
    _wall(COMMAND, cwd, env)  # warm the offline cache and the page cache
    shell = min(_wall(COMMAND, cwd, env)[0] for _ in range(repeat))
    python = min(_wall(["-c", "pass"], cwd, env)[0] for _ in range(repeat))
    parts = {}
    for _ in range(repeat):
        for k, v in run_parts(cwd).items():
            parts[k] = min(parts.get(k, float("inf")), v)
    parts["python start"] = python
    return dict(shell=shell, parts=parts, imports=import_times(cwd, env), repeat=repeat)


def markdown(d: dict) -> str:
    parts = d["parts"]
    total = sum(parts[k] for k in PARTS)
    rows = [[k, f"{parts[k] * 1e3:.0f}", f"{100 * parts[k] / total:.0f} %"] for k in PARTS]
    rows.append(["sum of the parts", f"{total * 1e3:.0f}", ""])
    rows.append(["the command from the shell", f"{d['shell'] * 1e3:.0f}", ""])
    imports = [[name, f"{s * 1e3:.0f}"] for name, s in d["imports"]]
    return "\n".join([
        "## Start-up of a short `taifric simulate`", "",
        f"`python -m taifric simulate --t-end 10 --json` (one replica, rk4-event, dt = 5e-3, 2000 steps), the offline "
        f"cache warm; wall times in ms, each the best of {d['repeat']} fresh processes (the parts: one process "
        "walks the command's path through the public API; the compile is the first run minus a second identical "
        "run). The parts come from other processes than the command's, so their sum differs from its time by the "
        "machine's noise.", "",
        common.table(["part", "ms", "share"], rows), "",
        "Largest imports of the command (`python -X importtime`, cumulative ms, one run; ↳: imported from a "
        "top-level import, not necessarily the row above):", "",
        common.table(["module", "ms"], imports), ""])


def section(quick: bool = False):
    """The suite's section: (markdown, data)."""
    d = measure(1 if quick else 5)
    return markdown(d), d


def main(argv=None) -> int:
    import argparse
    p = argparse.ArgumentParser(prog="python -m taifric.bench.startup", description=__doc__.splitlines()[0])
    p.add_argument("repeat", nargs="?", type=int, default=None,
                   help="fresh processes per measurement, best kept (default 5; 7 with --compare)")
    p.add_argument("--compare", metavar="OLD_TREE", default=None,
                   help="a folder holding an older taifric package: both trees, interleaved")
    args = p.parse_args(argv)
    if args.repeat is not None and args.repeat < 1:
        p.error(f"repeat: got {args.repeat}, allowed: integers >= 1")
    if args.compare is not None:
        if not os.path.isdir(os.path.join(args.compare, "taifric")):
            p.error(f"--compare: {args.compare!r} holds no taifric package (allowed: a folder with taifric/ in it)")
        print(compare_markdown(compare(args.compare, args.repeat or 7)))
        return 0
    print(markdown(measure(args.repeat or 5)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
