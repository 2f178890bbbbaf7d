"""C reference: ``ref.c`` compiled at run time with ``cc -O3`` (and OpenMP) into a temp dir.

``load(flags)`` returns a ctypes library or None (with the reason in ``last_error``)
when no compiler is found. Variants: "c" (-O3, portable), "c-native" (-O3
-march=native: FMA and AVX-512 allowed), both with ``run_scalar`` and ``run_simd``.
"""
from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile

import numpy as np

from . import INTEGRATOR_CODES

SOURCE = os.path.join(os.path.dirname(__file__), "ref.c")
VARIANTS = {"c": ["-O3"], "c-native": ["-O3", "-march=native", "-fno-math-errno"]}
_cache = {}
last_error = ""


def compiler():
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def load(variant: str = "c", simd_width: int = 8):
    """Compile (once per process) and load a variant; None if it cannot be built."""
    global last_error
    key = (variant, simd_width)
    if key in _cache:
        return _cache[key]
    cc = compiler()
    if cc is None:
        last_error = "no C compiler (cc, gcc, clang) on PATH"
        _cache[key] = None
        return None
    tmp = tempfile.mkdtemp(prefix="taifric-cref-")
    out = os.path.join(tmp, f"ref_{variant}_{simd_width}.so")
    base = [cc, *VARIANTS[variant], "-fPIC", "-shared", f"-DSIMD_W={simd_width}", SOURCE, "-o", out, "-lm"]
    lib = None
    for extra in (["-fopenmp"], []):
        try:
            subprocess.run(base[:1] + extra + base[1:], check=True, capture_output=True, text=True)
            lib = ctypes.CDLL(out)
            lib.openmp = bool(extra)
            break
        except (subprocess.CalledProcessError, OSError) as exc:
            last_error = getattr(exc, "stderr", "") or str(exc)
    if lib is not None:
        dp = ctypes.POINTER(ctypes.c_double)
        for fn in (lib.run_scalar, lib.run_simd):
            fn.argtypes = [ctypes.c_int, ctypes.c_int, dp, dp, ctypes.c_double, ctypes.c_long,
                           ctypes.c_long, ctypes.c_int]
            fn.restype = None
    _cache[key] = lib
    return lib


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
