"""taifric: kinetic friction by a few inelastic discs between rough walls (Sakaguchi's model),
simulated with Taichi kernels over many replicas.

    import taifric as tf
    tf.init()                                   # once per process (CPU, float64)
    scene = tf.Scene(particles=1, height=1.64, velocity=0.02)
    result = tf.Simulation(scene, tf.Protocol(t_end=2500, average_from=500)).run()
    print(result.F_mean, result.V)
"""
__version__ = "0.1.0"

import os as _os

# Taichi prints a banner on stdout at import; stdout belongs to results (--json).
_os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")
# ti.init starts a thread that posts the Taichi version and a machine id to
# metadata.taichi.graphics (once a day; on every run where that fails, as offline): a
# simulation library makes no network call, and the thread competes with start-up.
_os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

from . import taichi_patches as _taichi_patches  # noqa: E402

_taichi_patches.apply()  # before the modules below define their ti.funcs (start-up; no result changes)

from .errors import ParameterError  # noqa: E402
from .geometry import critical_height, trough_height
from .results import Result
from .runtime import init
from .scene import InitialState, Scene, replicate, sweep
from .simulation import Protocol, Simulation
from . import triggers, writers  # noqa: E402  (tf.triggers.Periodic, tf.writers.ProgressBar)

load = Result.load

__all__ = ["init", "Scene", "InitialState", "Simulation", "Protocol", "Result", "load", "sweep",
           "replicate", "critical_height", "trough_height", "ParameterError", "triggers", "writers", "__version__"]
