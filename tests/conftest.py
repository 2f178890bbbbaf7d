"""Shared fixtures: Taichi is initialised once per test session (CPU, float64)."""
import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
# Kernels compile without Taichi's IR optimisation passes (4-7x faster cold compiles, the same
# bits: tests/test_runtime.py::test_light_compile_gives_the_default_builds_bits checks that
# against a default build); set before taifric.init, so subprocesses (CLI, workers) inherit it.
os.environ.setdefault("TAIFRIC_LIGHT_COMPILE", "1")


@pytest.fixture(scope="session", autouse=True)
def taichi_session():
    import taifric
    # TAIFRIC_TEST_ARCH=cuda: the backend-dependent tests on a GPU (python -m taifric.bench.cuda)
    taifric.init(arch=os.environ.get("TAIFRIC_TEST_ARCH", "cpu"), precision="f64")
    yield


def free_scene(positions, velocities, height=3.0, **kw):
    """A scene with explicit initial state and a still wall (v = 0): collision tests."""
    import taifric as tf
    ini = tf.InitialState.make(positions, velocities, angles=kw.pop("angles", None),
                               spins=kw.pop("spins", None))
    kw.setdefault("velocity", 0.0)
    return tf.Scene(particles=len(positions), height=height, initial=ini, **kw)


def run(scenes, t_end, **kw):
    """Run a protocol of one stage (average over the second half unless average_from)."""
    import taifric as tf
    average_from = kw.pop("average_from", None)
    return tf.Simulation(scenes, tf.Protocol(t_end=t_end, average_from=average_from), **kw).run()


def analytic_restitution(mass, stiffness=None, damping=None):
    """Restitution of the linear spring-dashpot (paper eq. 1) for an underdamped contact of
    effective mass ``mass``: e = exp(-ζπ/√(1-ζ²)), ζ = η / (2√(K m)); defaults K, η of the model."""
    import math
    from taifric.contact import NORMAL_DAMPING, NORMAL_STIFFNESS
    stiffness = NORMAL_STIFFNESS if stiffness is None else stiffness
    damping = NORMAL_DAMPING if damping is None else damping
    zeta = damping / (2 * math.sqrt(stiffness * mass))
    return math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))
