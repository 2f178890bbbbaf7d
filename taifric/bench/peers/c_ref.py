"""C references, compiled at run time with ``cc -O3`` (and OpenMP) into a temp dir.

- ``ref.c``: the one-particle normal-force scene, taifric's "rk4" and "verlet" (the speed
  floor of the peers table). Variants "c" (-O3, portable) and "c-native" (-O3
  -march=native: FMA and AVX-512 allowed), each with ``run_scalar`` and ``run_simd``.
- ``ref_model.c``: the whole contact model written from MODEL.md (N discs, pairs by the
  minimum image, tangential force with history, rotation, lever, clamp) with "rk4", "verlet"
  and the event-located "rk4-event" (``run_model``, a :class:`~.scene.ModelProblem`).

Both sources ship as package data. ``load``/``load_model`` return a ctypes library, or
None with a one-line reason in ``last_error`` when no compiler is found.
"""
from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile

import numpy as np

from . import INTEGRATOR_CODES


def source(name: str = "ref.c") -> str:
    """Path of a C source shipped as package data (``taifric.bench.peers``, pyproject.toml)."""
    from importlib import resources
    ref = resources.files(__package__) / name
    with resources.as_file(ref) as path:  # a real file in a wheel or a checkout
        return str(path)


SOURCE = source()
MODEL_SOURCE = source("ref_model.c")
VARIANTS = {"c": ["-O3"], "c-native": ["-O3", "-march=native", "-fno-math-errno"]}
#: integrator codes of ref_model.c
MODEL_CODES = {"rk4": 0, "verlet": 1, "rk4-event": 2}
_cache = {}
last_error = ""


def compiler():
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def _compile(src: str, flags: list, tag: str):
    """Build ``src`` into a shared library (OpenMP if the compiler has it); None on failure."""
    global last_error
    cc = compiler()
    if cc is None:
        last_error = "no C compiler (cc, gcc, clang) on PATH"
        return None
    out = os.path.join(tempfile.mkdtemp(prefix="taifric-cref-"), f"{tag}.so")
    base = [cc, *flags, "-fPIC", "-shared", src, "-o", out, "-lm"]
    for extra in (["-fopenmp"], []):
        try:
            subprocess.run(base[:1] + extra + base[1:], check=True, capture_output=True, text=True)
            lib = ctypes.CDLL(out)
            lib.openmp = bool(extra)
            return lib
        except (subprocess.CalledProcessError, OSError) as exc:
            detail = (getattr(exc, "stderr", "") or str(exc)).strip().splitlines()
            last_error = f"{os.path.basename(cc)} failed: {detail[0] if detail else 'no output'}"
    return None


def load(variant: str = "c", simd_width: int = 8):
    """Compile (once per process) and load a variant of ref.c; None if it cannot be built."""
    key = (variant, simd_width)
    if key not in _cache:
        lib = _compile(SOURCE, [*VARIANTS[variant], f"-DSIMD_W={simd_width}"], f"ref_{variant}_{simd_width}")
        if lib is not None:
            dp = ctypes.POINTER(ctypes.c_double)
            for fn in (lib.run_scalar, lib.run_simd):
                fn.argtypes = [ctypes.c_int, ctypes.c_int, dp, dp, ctypes.c_double, ctypes.c_long,
                               ctypes.c_long, ctypes.c_int]
                fn.restype = None
        _cache[key] = lib
    return _cache[key]


def load_model(variant: str = "c"):
    """Compile (once per process) and load ref_model.c; None if it cannot be built."""
    key = ("model", variant)
    if key not in _cache:
        lib = _compile(MODEL_SOURCE, VARIANTS[variant], f"ref_model_{variant}")
        if lib is not None:
            dp = ctypes.POINTER(ctypes.c_double)
            lib.run_model.argtypes = [ctypes.c_int, ctypes.c_int, dp, dp, ctypes.c_double, ctypes.c_long,
                                      ctypes.c_long, ctypes.c_int]
            lib.run_model.restype = ctypes.c_long
        _cache[key] = lib
    return _cache[key]


def run(problem, threads: int = 1, variant: str = "c", simd: bool = False, simd_width: int = 8):
    """Advance ``problem`` (a PeerProblem); returns the final states [R, 6]."""
    lib = load(variant, simd_width)
    if lib is None:
        raise RuntimeError(f"C reference unavailable: {last_error}")
    st = np.ascontiguousarray(problem.state0, np.float64).copy()
    par = np.ascontiguousarray(problem.par, np.float64)
    dp = ctypes.POINTER(ctypes.c_double)
    fn = lib.run_simd if simd else lib.run_scalar
    fn(INTEGRATOR_CODES[problem.integrator], st.shape[0], st.ctypes.data_as(dp), par.ctypes.data_as(dp),
       problem.dt, problem.n_steps, problem.n_window, int(threads))
    return st


def run_model(problem, threads: int = 1, variant: str = "c"):
    """Advance ``problem`` (a ModelProblem) with ref_model.c; returns the final states
    [R, 6 N + 3] (per particle x̃, y, v_x, v_y, θ, ω; then X, ∫F dt, ∫N dt over the window).
    ``problem.substeps`` is set to the rk4-event sub-steps taken (all replicas)."""
    lib = load_model(variant)
    if lib is None:
        raise RuntimeError(f"C reference unavailable: {last_error}")
    st = np.ascontiguousarray(problem.state0, np.float64).copy()
    par = np.ascontiguousarray(problem.par_vector(), np.float64)
    dp = ctypes.POINTER(ctypes.c_double)
    sub = lib.run_model(MODEL_CODES[problem.integrator], st.shape[0], st.ctypes.data_as(dp), par.ctypes.data_as(dp),
                        problem.dt, problem.n_steps, problem.n_window, int(threads))
    if sub < 0:
        raise ValueError(f"ref_model.c cannot hold this model (N = {problem.particles}, L = {problem.box_length})")
    problem.substeps = int(sub)
    return st
