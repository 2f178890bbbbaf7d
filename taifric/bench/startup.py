"""Start-up cost of a short ``taifric simulate`` (issue 9 item 4): measurement only.

``measure(repeat)`` times, each best of ``repeat`` fresh processes:

- the whole command from the shell: ``python -m taifric.cli simulate --t-end 10``
  (one replica, the defaults: N = 1, rk4-event, dt = 5e-3, 2000 steps), offline cache warm;
- its parts, in the order the command meets them (``PARTS``, one fresh process each time):
  interpreter start (``python -c pass``), ``import numpy``, ``import taichi`` (with numpy
  loaded), the rest of ``import taifric``, the CLI's parser (it imports every subcommand
  module), ``ti.init``, building the ``Simulation`` (packing, the start check), the compile
  of its probe kernel and of the advance kernel from the offline cache (a first call minus a
  second identical one), the run itself (the 2000 steps), and the result with its JSON;
- the largest imports, from ``python -X importtime`` (cumulative, two levels deep).

Run alone: ``python -m taifric.bench.startup [repeat]``; in the suite: ``taifric bench --only startup``.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

from . import common

COMMAND = ["-m", "taifric.cli", "simulate", "--t-end", "10"]

#: one fresh process: each part timed with perf_counter, printed as JSON on the last line
PARTS_SCRIPT = r"""
import json, sys, time
t = [time.perf_counter()]
import numpy
t.append(time.perf_counter())
import taichi
t.append(time.perf_counter())
import taifric as tf
t.append(time.perf_counter())
from taifric import cli
parser = cli.build_parser()
args = parser.parse_args(["simulate", "--t-end", "10", "--json"])
t.append(time.perf_counter())
tf.init()
t.append(time.perf_counter())
from taifric import cli_simulate
protocol = tf.Protocol(t_end=10)
sim = tf.Simulation(cli_simulate.scenes_from_args(args), protocol)
t.append(time.perf_counter())
result = sim.run()
t.append(time.perf_counter())
sim2 = tf.Simulation(cli_simulate.scenes_from_args(args), protocol)
t.append(time.perf_counter())
result = sim2.run()
t.append(time.perf_counter())
text = json.dumps(result.to_dict())
t.append(time.perf_counter())
d = [b - a for a, b in zip(t, t[1:])]
out = {"import numpy": d[0], "import taichi": d[1], "import taifric (rest)": d[2],
       "CLI parser (imports every subcommand)": d[3], "ti.init": d[4],
       "Simulation(...): pack and check the start": d[7],
       "probe kernel compile from the offline cache": d[5] - d[7],
       "advance kernel compile from the offline cache": d[6] - d[8], "the run (2000 steps, 1 chunk)": d[8],
       "result and JSON": d[9]}
print(json.dumps(out))
"""

#: the parts in the order of the command, and whether each is on the command's path
PARTS = ["python start", "import numpy", "import taichi", "import taifric (rest)",
         "CLI parser (imports every subcommand)", "ti.init", "Simulation(...): pack and check the start",
         "probe kernel compile from the offline cache", "advance kernel compile from the offline cache",
         "the run (2000 steps, 1 chunk)", "result and JSON"]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = common.PACKAGE_ROOT + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("MPLBACKEND", "Agg")
    return env


def _wall(args, cwd, env, timeout=300):
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed (rc {proc.returncode}): {proc.stderr[-400:]}")
    return wall, proc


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


def run_parts(cwd=None) -> dict:
    """One fresh process walking the command's path (PARTS_SCRIPT): seconds per part."""
    _, proc = _wall(["-c", PARTS_SCRIPT], cwd or tempfile.mkdtemp(prefix="taifric-startup-"), _env())
    return json.loads(proc.stdout.strip().splitlines()[-1])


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
        f"`python -m taifric.cli simulate --t-end 10` (one replica, rk4-event, dt = 5e-3, 2000 steps), the offline "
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
    argv = sys.argv[1:] if argv is None else argv
    print(markdown(measure(int(argv[0]) if argv else 5)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
