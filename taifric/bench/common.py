"""Shared helpers: scenes, timing, subprocess jobs, markdown tables."""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time

#: the scene of each particle count (paper: N = 1 Fig 1, N = 2 Fig 6, N = 10 Fig 8)
SCENES = {1: dict(particles=1, height=1.64, velocity=0.02),
          2: dict(particles=2, height=1.46, velocity=0.02),
          10: dict(particles=10, height=1.3, velocity=0.03)}
#: the folder that holds the imported ``taifric`` package (a checkout or site-packages):
#: worker processes put it first on sys.path, so they measure the same taifric as the parent
PACKAGE_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def scenes(n: int, replicas: int, perturb: float = 1e-3):
    """``replicas`` copies of the N-particle scene, each start perturbed (seeded streams)."""
    import taifric as tf
    base = tf.Scene(**SCENES[n])
    if replicas == 1 or perturb == 0:
        return [base] * replicas
    return tf.replicate(base.replace(perturb=perturb, seed=5), replicas)


def steps_for(budget_particle_steps: float, replicas: int, particles: int, min_steps: int) -> int:
    return max(min_steps, int(budget_particle_steps / (replicas * particles)))


def protocol_for(n_steps: int, dt: float):
    """One stage of n_steps (rounded up to an even number), averaged over its second half."""
    import taifric as tf
    n_steps += n_steps % 2
    return tf.Protocol(t_end=n_steps * dt, average_from=(n_steps // 2) * dt)


def warm(sim_factory):
    """Compile the kernels of a simulation (tiny run) so timings exclude compile time."""
    sim = sim_factory()
    sim.advance(2)


def use_former_engine(sim):
    """``sim`` (a Simulation) switched to the former engine, kernels_v1 (the general path),
    for side-by-side timings; returns ``sim``."""
    from taifric import kernels
    g = kernels._general(sim.features)
    sim._advance, sim._probe = g["advance"], g["probe"]
    return sim


class Timer:
    """Wall-clock and process CPU time of a block (CPU/wall > 1 means several cores worked)."""

    def __enter__(self):
        self.t0 = time.perf_counter()
        self.c0 = time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self.t0
        self.cpu = time.process_time() - self.c0


def best_of(fn, repeat: int, cpu_out: list | None = None):
    """(best wall time, cpu/wall of that run, value of the last call); the best CPU time
    is appended to ``cpu_out`` when given."""
    best = None
    best_cpu = float("inf")
    for _ in range(max(1, repeat)):
        with Timer() as t:
            value = fn()
        best_cpu = min(best_cpu, t.cpu)
        if best is None or t.wall < best[0]:
            best = (t.wall, t.cpu / max(t.wall, 1e-12))
    if cpu_out is not None:
        cpu_out.append(best_cpu)
    return best[0], best[1], value


def run_job(name: str, params: dict, env: dict | None = None, timeout: float = 900) -> dict:
    """Run ``taifric.bench.worker name params`` in a fresh process (one ti.init each); its JSON result."""
    full_env = dict(os.environ)
    full_env["PYTHONPATH"] = PACKAGE_ROOT + os.pathsep + full_env.get("PYTHONPATH", "")
    full_env.setdefault("MPLBACKEND", "Agg")
    # OpenMP (the C peer) and Numba's pool must not spin between their parallel regions:
    # on 2 cores a spinning idle pool halves everybody else (measured: 6x slower C runs)
    full_env.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    full_env.setdefault("KMP_BLOCKTIME", "0")
    if env:
        full_env.update(env)
    proc = subprocess.run([sys.executable, "-m", "taifric.bench.worker", name, json.dumps(params)],
                          capture_output=True, text=True, env=full_env, cwd=PACKAGE_ROOT, timeout=timeout)
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    raise RuntimeError(f"benchmark job {name} failed (rc {proc.returncode}):\n{proc.stderr[-3000:]}")


def cpu_name() -> str:
    """The CPU's model name (/proc/cpuinfo), "" where unknown: each table says which CPU made it."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


def write_table(out: str, lines: list, records: list) -> None:
    """A benchmark's markdown table into ``out`` (its folder made), its runs (JSON-able dicts) into
    the .json beside it, and the table printed."""
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(out, "w") as f:
        f.write("\n".join(lines) + "\n")
    with open(os.path.splitext(out)[0] + ".json", "w") as f:
        json.dump(records, f, indent=1)
    print("\n".join(lines))


def machine() -> dict:
    import numpy
    import taichi
    info = {"python": platform.python_version(), "numpy": numpy.__version__,
            "taichi": taichi.__version__ if hasattr(taichi, "__version__") else "1.7.4",
            "platform": platform.platform(), "cores": os.cpu_count()}
    name = cpu_name()
    if name:
        info["cpu"] = name
    try:
        import numba
        info["numba"] = numba.__version__
    except ImportError:
        info["numba"] = "not installed"
    from .peers import c_ref
    cc = c_ref.compiler()
    if cc:
        try:
            info["cc"] = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()[0]
        except (OSError, IndexError):
            info["cc"] = cc
    else:
        info["cc"] = "none"
    info["taifric engine"] = engine_revision()
    try:
        info["load"] = " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        pass
    return info


def engine_revision() -> str:
    """The engine measured: TAIFRIC_ENGINE_REV, else the git commit of a checkout ('+dirty' with
    local edits), else the installed version (a wheel install has no git)."""
    rev = os.environ.get("TAIFRIC_ENGINE_REV")
    if rev:
        return rev
    import taifric
    if os.path.isdir(os.path.join(PACKAGE_ROOT, ".git")) or os.path.isfile(os.path.join(PACKAGE_ROOT, ".git")):
        try:
            rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=PACKAGE_ROOT, capture_output=True,
                                 text=True, check=True).stdout.strip()
            # edits of the benchmark suite itself do not change the engine measured
            dirty = subprocess.run(["git", "status", "--porcelain", "--", "taifric", ":!taifric/bench"],
                                   cwd=PACKAGE_ROOT, capture_output=True, text=True).stdout.strip()
            return rev + ("+dirty (uncommitted engine edits)" if dirty else "")
        except (OSError, subprocess.CalledProcessError):
            pass
    return f"taifric {taifric.__version__} (installed, no git)"


def table(headers, rows, floatfmt="{:.3g}") -> str:
    """A markdown table."""
    def cell(v):
        if isinstance(v, float):
            return floatfmt.format(v)
        return str(v)
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join(" --- " for _ in headers) + "|"]
    for r in rows:
        out.append("| " + " | ".join(cell(v) for v in r) + " |")
    return "\n".join(out)
