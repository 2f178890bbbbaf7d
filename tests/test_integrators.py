"""Integrators: energy conservation with η = 0, momentum in pair collisions, convergence in dt."""
import numpy as np
import pytest

import taifric as tf
from conftest import free_scene, run


def bouncing(damping=0.0, **kw):
    """One particle bouncing between the walls, no drive."""
    return free_scene([[1.3, 0.85]], [[0.37, 0.61]], height=1.9, damping=damping, **kw)


def energy_series(scene, integrator, dt, steps):
    res = run(scene, steps * dt, integrator=integrator, dt=dt, record=("energy",), record_every=10 * dt)
    return res.series["energy"][0, :, 0]


def test_event_rk4_conserves_energy_without_damping():
    """Relative drift < 1e-6 over 1e5 steps (measured 1.4e-8 at dt = 2.5e-4)."""
    E = energy_series(bouncing(), "rk4-event", 2.5e-4, 100_000)
    assert np.max(np.abs(E / E[0] - 1)) < 1e-6


def test_event_rk4_energy_error_has_high_order():
    """Halving dt divides the drift over the same 20 time units by about 2^5 (measured 26):
    events are located exactly (a missed or late event would leave first order, ratio 2)."""
    E1 = energy_series(bouncing(), "rk4-event", 1e-3, 20_000)
    E2 = energy_series(bouncing(), "rk4-event", 5e-4, 40_000)
    d1, d2 = abs(E1[-1] / E1[0] - 1), abs(E2[-1] / E2[0] - 1)
    assert d1 / d2 > 16


def test_verlet_energy_is_bounded_without_secular_growth():
    """Verlet at dt = 5e-4: |E/E0 - 1| < 5e-3 over 1e5 steps (measured 3.5e-3), and the
    second half of the run strays no further than twice the first half."""
    E = energy_series(bouncing(), "verlet", 5e-4, 100_000)
    dev = np.abs(E / E[0] - 1)
    half = len(dev) // 2
    assert dev.max() < 5e-3
    assert dev[half:].max() < 2 * dev[:half].max() + 1e-12


def test_damping_only_removes_energy():
    E = energy_series(bouncing(damping=83.9), "rk4-event", 1e-3, 20_000)
    assert np.all(np.diff(E) <= 1e-12 * E[0])
    assert E[-1] < 0.5 * E[0]


@pytest.mark.parametrize("integrator", ["rk4-event", "rk4", "verlet"])
def test_pair_collision_conserves_momentum_to_round_off(integrator):
    """Oblique collision of two discs at mid-gap (no wall contact)."""
    scene = free_scene([[1.4, 1.20], [2.5, 1.28]], [[0.6, 0.02], [-0.4, -0.03]], height=2.5)
    p0 = scene.mass * np.array([0.6 - 0.4, 0.02 - 0.03])
    res = run(scene, 1.5, integrator=integrator, collisions=True)
    s = res.final_state[0]
    p1 = scene.mass * np.array([s[2] + s[8], s[3] + s[9]])
    assert len(res.events[0]) == 2                     # one collision: begins, ends
    assert np.allclose(p1, p0, atol=1e-14)
    assert s[2] < 0.6                                   # it did collide


@pytest.fixture(scope="module")
def convergence_runs():
    """⟨F⟩ at h = 1.64, v = 0.02 over two wall periods (t in [50, 150]) for dt and dt/2."""
    scene = tf.Scene(particles=1, height=1.64, velocity=0.02)
    out = {}
    for integrator, dt in [("rk4-event", 2e-3), ("rk4", 1e-3), ("verlet", 1e-3)]:
        out[integrator] = [run(scene, 150.0, average_from=50.0, integrator=integrator, dt=d).F_mean[0]
                           for d in (dt, dt / 2)]
    return out


@pytest.mark.parametrize("integrator", ["rk4-event", "rk4", "verlet"])
def test_mean_force_converges_in_dt(convergence_runs, integrator):
    coarse, fine = convergence_runs[integrator]
    assert coarse == pytest.approx(fine, rel=5e-3)


def test_event_rk4_mean_force_agrees_between_dt_and_half_dt_to_1e5(convergence_runs):
    coarse, fine = convergence_runs["rk4-event"]
    assert coarse == pytest.approx(fine, rel=1e-5)


def test_integrators_agree_on_the_mean_force(convergence_runs):
    ref = convergence_runs["rk4-event"][1]
    for name in ("rk4", "verlet"):
        assert convergence_runs[name][1] == pytest.approx(ref, rel=5e-3)
