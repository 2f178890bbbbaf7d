"""Contact laws, one small test each (paper eqs. 1-4 as fixed in docs/MODEL.md), and the
analytic restitution of the linear spring-dashpot."""

import numpy as np
import pytest
import taichi as ti

import taifric as tf

from conftest import analytic_restitution, free_scene, run
from taifric.contact import lever_arm, normal_force, slip_velocity, spring_energy, tangential_force


@ti.kernel
def _laws(out: ti.types.ndarray()):
    out[0] = normal_force(0.01, 0.5, 4200.0, 83.9, False)
    out[1] = normal_force(0.001, -1.0, 4200.0, 83.9, False)
    out[2] = normal_force(0.001, -1.0, 4200.0, 83.9, True)
    out[3] = slip_velocity(ti.math.vec2(0.3, -0.2), ti.math.vec2(0.0, -1.0), 0.4, 2.0, 0.5, -1.0)
    out[4] = tangential_force(0.02, 0.3, 42.0, 8.39)
    out[5] = lever_arm(0.425, 0.02, False)
    out[6] = lever_arm(0.425, 0.02, True)
    out[7] = spring_energy(0.01, 4200.0)


def test_contact_laws_read_like_their_equations():
    out = np.zeros(8)
    _laws(out)
    assert out[0] == pytest.approx(4200 * 0.01 + 83.9 * 0.5)          # K δ + η (v_j - v_i)·n
    assert out[1] == pytest.approx(4200 * 0.001 - 83.9)                # unclamped: pulls while separating
    assert out[2] == 0.0                                               # clamped at zero
    assert out[3] == pytest.approx(0.2 - 0.4 * 2.0 - 0.5 * (-1.0))     # (v_j - v_i)·t - r_i ω_i - r_j ω_j
    assert out[4] == pytest.approx(42 * 0.02 + 8.39 * 0.3)
    assert out[5] == pytest.approx(0.425) and out[6] == pytest.approx(0.415)
    assert out[7] == pytest.approx(0.5 * 4200 * 1e-4)


@pytest.mark.parametrize("integrator, dt", [("rk4-event", None), ("rk4", 5e-4), ("verlet", 2.5e-4)])
def test_head_on_wall_restitution_matches_linear_spring_dashpot(integrator, dt):
    """Drop onto the top of a lower semicircle: e = exp(-ζπ/√(1-ζ²)) ≈ 0.025, within 1 %
    (rk4-event at its default dt; verlet needs dt = 2.5e-4: at 5e-4 it is 1.2 % off)."""
    scene = free_scene([[1.0, 0.95]], [[0.0, -1.0]])
    e = analytic_restitution(scene.mass)
    assert e == pytest.approx(0.0249, abs=2e-4)
    res = run(scene, 0.2, integrator=integrator, dt=dt)
    vx, vy = res.final_state[0, 2], res.final_state[0, 3]
    assert vx == 0.0
    assert vy / 1.0 == pytest.approx(e, rel=0.01)


def test_event_located_restitution_converges_at_fourth_order():
    """Events are located exactly, so only RK4's truncation inside the contact is left:
    the error falls as dt^4 (measured 1.8e-4 at the default dt = 5e-3, 8.6e-6 at 2e-3,
    6.1e-7 at 1e-3, 4.0e-8 at 5e-4: ratios 14 and 15 per halving)."""
    scene = free_scene([[1.0, 0.95]], [[0.0, -1.0]])
    e = analytic_restitution(scene.mass)
    err = [abs(run(scene, 0.2, integrator="rk4-event", dt=dt).final_state[0, 3] / e - 1)
           for dt in (5e-3, 2e-3, 1e-3)]
    assert err[0] < 1e-3
    assert err[1] / err[2] > 10


def test_force_repels_and_dissipates_sign_typo_not_reproduced():
    """With the paper's sign of n the force would attract: here the particle bounces back."""
    scene = free_scene([[1.5, 0.79]], [[0.0, -0.3]])
    res = run(scene, 0.5, record=("position",), record_every=0.001)
    y = res.series["position"][0, :, 1]
    assert res.final_state[0, 3] > 0           # moving up after the bounce
    assert y.min() > 0.70                      # never sank through the wall
    assert 0 < res.final_state[0, 3] < 0.3     # lost energy


def test_clamp_changes_only_the_separation_phase():
    base = free_scene([[1.0, 0.95]], [[0.0, -1.0]])
    e_free = run(base, 0.2).final_state[0, 3]
    e_clamped = run(base.replace(clamp=True), 0.2).final_state[0, 3]
    # a clamped dashpot never pulls: the particle leaves earlier and faster
    assert e_clamped > e_free


def _angular_momentum(res, scene, k):
    """Σ m (x v_y − y v_x) + I ω with I = m r1²/2 (docs/MODEL.md), from recorded row k."""
    p = res.series["position"][0, k].reshape(-1, 2)
    v = res.series["velocity"][0, k].reshape(-1, 2)
    inertia = 0.5 * 4.0 * scene.particle_radius ** 2 * scene.particle_radius ** 2
    return np.sum(scene.mass * (p[:, 0] * v[:, 1] - p[:, 1] * v[:, 0])) + inertia * np.sum(res.series["spin"][0, k])


@pytest.mark.parametrize("lever", ["contact", "radius"])
def test_angular_momentum_of_an_oblique_spinning_pair_collision(lever):
    """Torques r_i f_t and r_j f_t: with the contact-point lever r − δ/2 the arms add up to the
    distance of the centres, so total angular momentum is conserved exactly (to the
    integrator's error, 4th order); with the paper's lever r it changes by ∫ δ f_t dt ≠ 0.
    Independent of the engine's own inertia: a wrong I (m r1² instead of m r1²/2) breaks it by 2e-2."""
    scene = free_scene([(1.3, 1.35), (2.5, 1.65)], [(1.0, 0.0), (-1.0, 0.0)], spins=[2.0, -1.0],
                       box_length=4.0, kt=42.0, eta_t=8.39, rotation=True, lever=lever)
    res = tf.Simulation(scene, tf.Protocol(t_end=1.0), dt=1.25e-3, record=("position", "velocity", "spin"),
                        record_every=0.05).run()
    L = np.array([_angular_momentum(res, scene, k) for k in range(res.times.size)])
    change = np.max(np.abs(L - L[0]))
    spin_change = np.abs(res.series["spin"][0, -1] - res.series["spin"][0, 0])
    assert np.all(spin_change > 0.1)          # the collision did exchange angular momentum
    if lever == "contact":
        assert change < 1e-6                   # measured 6.5e-9 (1.2e-7 at dt = 2.5e-3)
    else:
        assert 5e-5 < change < 1e-3            # measured 1.43e-4, the same at dt = 2.5e-3
