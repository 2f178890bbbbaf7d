"""CUDA check (issue 9 item 5): the CUDA-relevant tests and a throughput table on the GPU.

Run it on a machine with an NVIDIA GPU and driver, from a taifric checkout (the tests are
not shipped in the wheel; without them only the table is made):

    python3.11 -m taifric.bench.cuda                 # tests + table, writes renders/bench/CUDA.md
    python3.11 -m taifric.bench.cuda --quick         # R up to 1e4, shorter runs (a smoke check)
    python3.11 -m taifric.bench.cuda --no-tests --out /tmp/cuda

What it does, in a few minutes:

1. the tests whose results depend on the backend (``TESTS``: contact laws, integrator
   orders, replica independence and bitwise resume, and the engine against the independent
   C model over whole wall periods) with ``TAIFRIC_TEST_ARCH=cuda`` (tests/conftest.py
   initialises Taichi on CUDA then);
2. rk4-event at the engine's default dt for R = 1e2, 1e3, 1e4, 1e5, 1e6 replicas at N = 1, 2
   and 10 (the scenes of the peers table): particle-steps per second of the kernel work, the
   time to build the ensemble, and ⟨F⟩ of the first 8 replicas against a CPU run of the same
   8 replicas (same starts, steps and dt), as the largest relative difference.

Where CUDA is absent it prints one line and exits with status 2, having run nothing.
"""
from __future__ import annotations

import argparse
import ctypes
import os
import subprocess
import sys
import time

from . import common

#: the backend-dependent tests (pytest node selections, run from the checkout root)
TESTS = [
    "tests/test_contact.py",
    "tests/test_integrators.py",
    "tests/test_simulation.py::test_replica_is_bitwise_the_same_alone_and_inside_an_ensemble",
    "tests/test_simulation.py::test_stepped_ramp_carries_the_state_over_and_averages_each_stage",
    "tests/test_simulation.py::test_guard_stops_only_the_bad_replica",
    "tests/test_simulation.py::test_rolling_particle_with_tangential_damping_moves_at_half_the_wall_velocity",
    "tests/test_simulation.py::test_tangential_history_resets_when_a_contact_ends",
    "tests/test_checkpoint.py::test_resumed_run_is_bitwise_identical",
    "tests/test_bench.py::test_engine_matches_the_independent_c_model_over_whole_wall_periods",
]
REPLICAS = [100, 1000, 10000, 100000, 1000000]
PARTICLES = [1, 2, 10]
DT = {"1": 5e-3, "2": 2.5e-3, "10": 2.5e-3}      # the engine's rk4-event defaults
CHECK = 8                                        # replicas whose <F> is compared with the CPU
AGREE = 1e-9                                     # relative <F> difference called agreement


def cuda_devices() -> tuple[int, str]:
    """(number of CUDA devices, reason when 0), asking the driver directly (no Taichi noise)."""
    names = ["nvcuda.dll"] if sys.platform == "win32" else ["libcuda.so.1", "libcuda.so"]
    lib = None
    for name in names:
        try:
            lib = ctypes.CDLL(name)
            break
        except OSError:
            continue
    if lib is None:
        return 0, "no CUDA driver (libcuda not found)"
    if lib.cuInit(0) != 0:
        return 0, "the CUDA driver found no usable GPU (cuInit failed)"
    count = ctypes.c_int(0)
    if lib.cuDeviceGetCount(ctypes.byref(count)) != 0 or count.value < 1:
        return 0, "no CUDA device"
    return count.value, ""


def run_tests(root: str) -> dict:
    if not os.path.isdir(os.path.join(root, "tests")):
        return dict(skipped="the tests are not in this install (run from a checkout)")
    env = dict(os.environ, TAIFRIC_TEST_ARCH="cuda", MPLBACKEND="Agg")
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *TESTS], cwd=root,
                          env=env, capture_output=True, text=True)
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    return dict(rc=proc.returncode, summary=lines[-1] if lines else proc.stderr[-300:],
                failures=[ln for ln in lines if ln.startswith("FAILED")][:20], wall=time.perf_counter() - t0)


def throughput(quick: bool) -> dict:
    replicas = REPLICAS[:3] if quick else REPLICAS
    steps = {"1": 400, "2": 400, "10": 200} if quick else {"1": 2000, "2": 2000, "10": 1000}
    p = dict(integrator="rk4-event", particles=PARTICLES, replicas=replicas, dt=DT, steps=steps, check=CHECK,
             repeat=2, max_setup=60 if quick else 240)
    gpu = common.run_job("cuda_throughput", dict(p, arch="cuda"), timeout=3000)
    cpu = common.run_job("cuda_throughput", dict(p, arch="cpu", replicas=[CHECK], threads=None), timeout=3000)
    F_cpu = {r["N"]: r["F"] for r in cpu["rows"]}
    for r in gpu["rows"]:
        if "F" in r:
            ref = F_cpu[r["N"]][:len(r["F"])]
            r["dF"] = max(abs(a - b) / max(abs(b), 1e-300) for a, b in zip(r["F"], ref))
    return dict(gpu=gpu, cpu=cpu, steps=steps)


def gpu_name() -> str:
    try:
        out = subprocess.run(["nvidia-smi", "--query-gpu=name,memory.total,driver_version", "--format=csv,noheader"],
                             capture_output=True, text=True, timeout=30).stdout.strip()
        return out or "unknown GPU"
    except (OSError, subprocess.SubprocessError):
        return "unknown GPU (no nvidia-smi)"


def markdown(tests: dict, table: dict, info: dict, quick: bool) -> str:
    rows = []
    for r in table["gpu"]["rows"]:
        if "skipped" in r:
            rows.append([r["N"], f"{r['R']:.0e}", "skipped: " + r["skipped"], "", "", "", ""])
            continue
        rows.append([r["N"], f"{r['R']:.0e}", f"{r['rate'] / 1e9:.3g}", f"{r['wall']:.2f}", f"{r['setup']:.1f}",
                     f"{r['dF']:.1e}" + ("" if r["dF"] <= AGREE else " (differs)"), f"{r['ok']}/{r['R']}"])
    if "skipped" in tests:
        test_line = "Tests: skipped: " + tests["skipped"] + "."
    else:
        test_line = (f"Tests on CUDA (`TAIFRIC_TEST_ARCH=cuda`, {len(TESTS)} selections, {tests['wall']:.0f} s): "
                     f"{tests['summary']} (exit status {tests['rc']}).")
        if tests["failures"]:
            test_line += "\n\n" + "\n".join(f"- {f}" for f in tests["failures"])
    return "\n".join([
        "# taifric on CUDA" + (" (--quick)" if quick else ""), "",
        f"GPU: {info['gpu']}. Host: {info['cpu']}. taifric engine {info['engine']}; generated by "
        f"`python -m taifric.bench.cuda{' --quick' if quick else ''}` in {info['wall']:.0f} s.", "",
        test_line, "",
        "## Throughput", "",
        f"rk4-event at the engine's default dt (N = 1: 5e-3, N = 2 and 10: 2.5e-3), steps per run "
        f"{table['steps']}; scenes of the peers table (N = 1: h = 1.64, v = 0.02; N = 2: h = 1.46, L = 2; "
        f"N = 10: h = 1.3, v = 0.03, L = 10). G particle-steps/s: kernel work (`Simulation.advance`, "
        "host-device copies included), best of 2 for R <= 1e3. Setup: building the Simulation (Python "
        f"packing). <F> vs CPU: largest relative difference over the first {CHECK} replicas against the same "
        f"replicas on the CPU (agreement: <= {AGREE:g}).", "",
        common.table(["N", "replicas", "G particle-steps/s", "kernel s", "setup s", "<F> vs CPU", "replicas ok"],
                     rows), ""])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m taifric.bench.cuda", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="renders/bench", help="folder for CUDA.md (default renders/bench)")
    ap.add_argument("--quick", action="store_true", help="R up to 1e4 and shorter runs")
    ap.add_argument("--no-tests", action="store_true", help="only the throughput table")
    args = ap.parse_args(argv)
    n, why = cuda_devices()
    if n == 0:
        print(f"taifric.bench.cuda: CUDA is not available here ({why}); nothing was run", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    root = common.PACKAGE_ROOT
    tests = dict(skipped="--no-tests") if args.no_tests else run_tests(root)
    table = throughput(args.quick)
    info = dict(gpu=gpu_name(), cpu=common.machine().get("cpu", "?"), engine=common.engine_revision(),
                wall=time.perf_counter() - t0)
    text = markdown(tests, table, info, args.quick)
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "CUDA.md")
    with open(path, "w") as f:
        f.write(text)
    print(text)
    print(f"wrote {path}", file=sys.stderr)
    return 0 if tests.get("rc", 0) == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
