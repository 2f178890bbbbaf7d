"""Would the Genesis fork's source-keyed kernel cache get a short run under 0.7 s? (issue 9 item 4)

    python3.11 -m taifric.bench.fastcache --gstaichi-python /tmp/gvenv/bin/python [--repeat 5]

Taichi 1.7 re-runs its Python front end on every offline-cache hit (ARCHITECTURE.md, "Start-up");
gstaichi (PyPI, the Genesis fork) keys a ``@ti.kernel(fastcache=True)`` on its source text and skips
the front end on a hit. Neither is imported here: a toy kernel (an RK4-like loop of 4 x ``--calls``
inlined ``ti.func`` calls: a front end the size of taifric's default kernel) is written to a temporary
folder and run in fresh processes, each with its own offline cache: Taichi 1.7 (this interpreter),
gstaichi without fastcache and gstaichi with it (``--gstaichi-python``: an interpreter that has
gstaichi, e.g. a venv made for it). Each variant runs once to fill its cache, then ``--repeat``
fresh processes; the table gives the best of them for the import, ``ti.init`` and the first call
(warm cache), and the result (the same number in all three). Measurement only; writes
renders/bench/FASTCACHE.md.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

from .common import cpu_name, table, write_table

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

TOY = '''
import json, sys, time
t0 = time.perf_counter()
import {module} as ti
t1 = time.perf_counter()
ti.init(arch=ti.cpu, default_fp=ti.f64, offline_cache=True, offline_cache_file_path={cache!r}{extra_init})
t2 = time.perf_counter()


@ti.func
def rhs(x, v, k: ti.template()):
    a = -x
    for s in ti.static(range(k)):
        a += 0.001 * ti.sin(x + s) * ti.cos(v * s)
    return a


@ti.kernel{decorator}
def advance(x: ti.types.ndarray(), v: ti.types.ndarray(), n: ti.i32, h: ti.f64, k: ti.template()):
    for r in range(x.shape[0]):
        xr = x[r]
        vr = v[r]
        for _ in range(n):
            for stage in ti.static(range(4)):   # four inlined copies of rhs, as RK4's stages
                a = rhs(xr, vr, k)
                xr += h * vr
                vr += h * a
        x[r] = xr
        v[r] = vr


import numpy as np
x = np.ones(8)
v = np.zeros(8)
t3 = time.perf_counter()
advance(x, v, 10, 1e-3, {calls})
t4 = time.perf_counter()
print(json.dumps(dict(imports=t1 - t0, init=t2 - t1, first_call=t4 - t3, total=t4 - t0, x=float(x[0]))))
'''

#: (name, module, extra ti.init arguments, kernel decorator's arguments)
VARIANTS = (("Taichi 1.7 (offline cache)", "taichi", "", ""),
            ("gstaichi, no fastcache", "gstaichi", "", ""),
            ("gstaichi, fastcache", "gstaichi", ", src_ll_cache=True", "(fastcache=True)"))


def write_toy(folder: str, k: int, calls: int) -> str:
    """The toy script of VARIANTS[k] in ``folder`` (its offline cache beside it); returns its path."""
    name, module, extra_init, decorator = VARIANTS[k]
    script = os.path.join(folder, f"toy{k}.py")
    with open(script, "w") as f:
        f.write(TOY.format(module=module, cache=os.path.join(folder, f"cache{k}"), extra_init=extra_init,
                           decorator=decorator, calls=calls))
    return script


def run_toy(python: str, script: str) -> dict:
    out = subprocess.run([python, "-W", "ignore", script], capture_output=True, text=True, timeout=600,
                         env=dict(os.environ, TI_SKIP_VERSION_CHECK="ON"))
    if out.returncode != 0:
        last = (out.stderr.strip().splitlines() or ["no output"])[-1]
        raise SystemExit(f"fastcache: {python} {os.path.basename(script)} failed: {last}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gstaichi-python", required=True, help="an interpreter with gstaichi installed")
    p.add_argument("--repeat", type=int, default=5, help="warm fresh processes per variant (default 5)")
    p.add_argument("--calls", type=int, default=200, help="unrolled terms of the toy's rhs (default 200)")
    p.add_argument("--out", default=os.path.join(REPO, "renders", "bench", "FASTCACHE.md"))
    args = p.parse_args(argv)
    if args.repeat < 1:
        p.error(f"--repeat: must be >= 1, got {args.repeat}")
    if args.calls < 1:
        p.error(f"--calls: must be >= 1, got {args.calls}")
    if not os.access(args.gstaichi_python, os.X_OK):
        p.error(f"--gstaichi-python: not an executable: {args.gstaichi_python}")
    rows, records = [], []
    with tempfile.TemporaryDirectory() as tmp:
        scripts = []
        for k, (name, module, _, _) in enumerate(VARIANTS):
            script = write_toy(tmp, k, args.calls)
            python = sys.executable if module == "taichi" else args.gstaichi_python
            scripts.append((name, python, script, run_toy(python, script)))   # the cold run fills the cache
        runs = {name: [] for name, *_ in scripts}
        for _ in range(args.repeat):   # interleaved: the VM's speed drifts over seconds
            for name, python, script, _ in scripts:
                runs[name].append(run_toy(python, script))
    for name, python, script, cold in scripts:
        best = {key: min(r[key] for r in runs[name]) for key in ("imports", "init", "first_call", "total")}
        rows.append([name, cold["first_call"], best["imports"], best["init"], best["first_call"], best["total"],
                     f"{cold['x']:.12f}"])
        records.append(dict(variant=name, python=python, cold=cold, warm=runs[name]))
    lines = ["# Source-keyed kernel cache (gstaichi's fastcache) against Taichi 1.7's offline cache", "",
             f"Toy kernel: 4 x {args.calls} inlined terms; best of {args.repeat} fresh processes per variant, "
             f"interleaved; {cpu_name()}. `python3.11 -m taifric.bench.fastcache --gstaichi-python "
             f"{args.gstaichi_python}`.", "",
             table(["variant", "first call, cold cache (s)", "import, with numpy (s)", "ti.init (s)",
                    "first call, warm cache (s)", "import to result (s)", "x after the run"], rows, "{:.3f}")]
    write_table(args.out, lines, records)
    return 0


if __name__ == "__main__":
    sys.exit(main())
