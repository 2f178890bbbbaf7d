"""Taichi initialisation: once per process, never at import time."""
from __future__ import annotations

import contextlib
import os

import taichi as ti

from . import taichi_patches
from .errors import ParameterError

ARCHS = ("cpu", "cuda")
PRECISIONS = ("f64", "f32")
_state = {"initialised": False, "arch": None, "precision": None, "threads": None}


def init(arch: str = "cpu", precision: str = "f64", threads: int | None = None, quiet: bool = True):
    """Initialise Taichi for taifric (idempotent when called again with the same settings).

    arch: "cpu" (default, needs nothing else) or "cuda"; precision: "f64" (default) or
    "f32" (default_fp of the whole process); threads: CPU threads (default: all cores).
    Calling it again with other settings raises: Taichi cannot be re-initialised safely.
    """
    if arch not in ARCHS:
        raise ParameterError("arch", f"unknown backend {arch!r}", ", ".join(ARCHS))
    if precision not in PRECISIONS:
        raise ParameterError("precision", f"unknown precision {precision!r}", ", ".join(PRECISIONS))
    cores = available_cores()
    if threads is not None and (int(threads) != threads or not 1 <= threads <= cores):
        raise ParameterError("threads", f"got {threads!r}, this machine has {cores} CPU threads",
                             f"integers 1..{cores}")
    wanted = (arch, precision, None if threads is None else int(threads))
    if _state["initialised"]:
        have = (_state["arch"], _state["precision"], _state["threads"])
        if wanted[2] is None:
            wanted = (wanted[0], wanted[1], have[2])
        if have != wanted:
            raise ParameterError("init", f"taifric already initialised with {have}, asked for {wanted}",
                                 "one backend, precision and thread count per process")
        return
    # fast_math off: LLVM may not reorder, fuse or approximate floating-point operations, so a
    # computation gives the same bits however the kernel around it is shaped (register engine
    # and former engine, lanes and scalar; ARCHITECTURE.md). TAIFRIC_FAST_MATH=1 turns it on
    # (benchmarks only).
    kwargs = dict(default_fp=ti.f64 if precision == "f64" else ti.f32,
                  fast_math=os.environ.get("TAIFRIC_FAST_MATH", "0") == "1",
                  advanced_optimization=not light_compile(),
                  log_level=ti.WARN if quiet else ti.INFO)
    if threads is not None:
        kwargs["cpu_max_num_threads"] = int(threads)
    import sys

    taichi_patches.check_setting()
    taichi_patches.apply()  # (done at import already; idempotent)
    taichi_patches.short_source_positions()

    # ti.init prints "[Taichi] Starting on arch=..." on stdout: send it to stderr
    with contextlib.redirect_stdout(sys.stderr):
        if arch == "cuda":
            ti.init(arch=ti.cuda, **kwargs)
        else:
            ti.init(arch=ti.cpu, **kwargs)
    if arch == "cuda" and ti.lang.impl.current_cfg().arch != ti.cuda:
        # Taichi falls back to the CPU when CUDA is missing: say so instead
        raise ParameterError("arch", "CUDA is not available on this machine", "cpu")
    _state.update(initialised=True, arch=arch, precision=precision,
                  threads=None if threads is None else int(threads))
    with _offline_cache_lock(exclusive=False):
        _open_offline_cache()
    import atexit
    atexit.register(_write_offline_cache)


@ti.kernel
def _open_offline_cache():
    """An empty kernel, launched once by ``init``: Taichi reads its offline cache's index at a
    process's first compile, and this makes that happen under ``_offline_cache_lock``."""
    pass


@contextlib.contextmanager
def _offline_cache_lock(exclusive: bool):
    """An flock on ``taifric.lock`` in Taichi's offline-cache folder, shared while a process
    reads the cache's index (its first compile), exclusive while it writes it (at exit).

    Taichi 1.7 guards that index with a lock file it tries five times, 50 ms apart, and then
    gives up with a warning line on stderr: a process that cannot read the index compiles
    every kernel again (a 10 t.u. ``taifric simulate``: 7.5 s instead of 0.9 s), one that
    cannot write it loses the kernels it compiled. Under load two taifric processes met
    there (tests in two processes, Dask workers on one machine); with this lock they wait
    for each other instead. The operating system drops the flock of a process that dies.
    Without fcntl (Windows) or an offline cache, it does nothing."""
    try:
        import fcntl
        from taichi.lang import impl
        cfg = impl.current_cfg()
        folder = cfg.offline_cache_file_path if cfg.offline_cache else None
        fd = None
        if folder:
            os.makedirs(folder, exist_ok=True)
            fd = os.open(os.path.join(folder, "taifric.lock"), os.O_RDWR | os.O_CREAT, 0o644)
    except (ImportError, OSError):
        fd = None
    if fd is None:
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        yield
    finally:
        os.close(fd)  # closing the descriptor releases the flock


def _write_offline_cache():
    """At exit, finalize Taichi's program: that is when Taichi 1.7 writes the kernels this
    process compiled to its offline cache (under ``_offline_cache_lock``). Taichi leaves it to
    the C++ Program's destructor at interpreter teardown, and since the lanes' rk4-event
    modules (d7105dd) that destructor no longer ran there (measured: no cache file written, so
    every process compiled its kernels again: a 10 t.u. ``taifric simulate`` took 7 s instead
    of 0.9 s)."""
    from taichi.lang import impl
    runtime = impl.get_runtime()
    if runtime.prog is not None:
        with _offline_cache_lock(exclusive=True):
            runtime.clear()


def light_compile() -> bool:
    """TAIFRIC_LIGHT_COMPILE=1: compile without Taichi's own IR optimisation passes
    (``advanced_optimization=False``; LLVM's -O passes stay). Measured on the register engine
    (ARCHITECTURE.md, "Light compile"): cold compiles 4-7x faster and 2-3x less memory, the
    same bits (tests/test_runtime.py compares against a default build), runs up to 30 % slower
    (N = 2 rk4-event). The test suite sets it (tests/conftest.py); the default is off."""
    value = os.environ.get("TAIFRIC_LIGHT_COMPILE", "0")
    if value not in ("0", "1"):
        raise ParameterError("TAIFRIC_LIGHT_COMPILE", f"got {value!r}", "0 (default) or 1")
    return value == "1"


class compile_settings:
    """Taichi compile options (``impl.current_cfg()`` attributes) for the launches inside: only
    a first launch compiles and reads them; they are restored at once, so no other kernel
    sees them. ``with compile_settings(cfg_optimization=False): kernel(...)``."""

    def __init__(self, **options):
        self.options = options

    def __enter__(self):
        from taichi.lang import impl
        self.cfg = impl.current_cfg()
        self.saved = {name: getattr(self.cfg, name) for name in self.options}
        for name, value in self.options.items():
            setattr(self.cfg, name, value)

    def __exit__(self, *exc):
        for name, value in self.saved.items():
            setattr(self.cfg, name, value)


class ir_passes(compile_settings):
    """Compile (first launch) with Taichi's IR optimisation passes on or off, whatever
    TAIFRIC_LIGHT_COMPILE says.

        with ir_passes(False): kernel(...)   # the lanes: the passes blow up on W-wide code
        with ir_passes(True): kernel(...)    # the layer: Taichi 1.7 aborts in LLVM without them
    """

    def __init__(self, on: bool):
        super().__init__(advanced_optimization=bool(on))


def with_ir_passes(kernel):
    """``kernel`` launched under ``ir_passes(True)`` (same arguments, same result)."""
    def launch(*args):
        with ir_passes(True):
            return kernel(*args)
    return launch


def available_cores() -> int:
    """CPU threads this process may run on (its affinity mask, else os.cpu_count())."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def ensure_init():
    if not _state["initialised"]:
        init(os.environ.get("TAIFRIC_ARCH", "cpu"), os.environ.get("TAIFRIC_PRECISION", "f64"))


def precision() -> str:
    ensure_init()
    return _state["precision"]


def settings() -> dict:
    return dict(_state)
