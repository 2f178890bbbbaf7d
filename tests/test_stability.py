"""Stress tests at the edges of the model (property-based) and the stiff cases of the paper."""
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st

import taifric as tf
from taifric.simulation import DEFAULT_OVERLAP_LIMIT

# compile-time feature combinations drawn from a small set (each costs one compile)
TANGENTIAL = [dict(), dict(eta_t=0.1 * 83.9, rotation=True), dict(kt=42.0, eta_t=83.9),
              dict(kt=42.0, eta_t=83.9, rotation=True)]
STRESS = settings(max_examples=24, deadline=None, derandomize=True,
                  suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


def trough_start(n, h, jitter):
    """Discs in the lower troughs at mid-height, with a small seeded jitter."""
    return tf.InitialState.make([[1.5 + i + jitter[i % len(jitter)], h / 2] for i in range(n)],
                                [[0.0, 0.0]] * n)


@STRESS
@given(n=st.integers(1, 10), h=st.floats(1.2, 2.0), v=st.floats(0.0, 5.0),
       drive=st.sampled_from(["velocity", "force", "spring"]), tang=st.sampled_from(range(4)),
       scale=st.floats(0.0, 1.0), jitter=st.lists(st.floats(-0.05, 0.05), min_size=1, max_size=3))
def test_random_valid_scenes_stay_finite_and_inside_the_overlap_bound(n, h, v, drive, tang, scale, jitter):
    extra = {k: (val * scale if k != "rotation" else val) for k, val in TANGENTIAL[tang].items()}
    scene = tf.Scene(particles=n, height=h, velocity=v, drive=drive, force=100 * scale,
                     initial=trough_start(n, h, jitter), **extra)
    res = tf.Simulation(scene, tf.Protocol(t_end=2.0)).run()
    assert res.status == ["ok"]
    assert np.all(np.isfinite(res.final_state))
    assert res.max_overlap[0] < DEFAULT_OVERLAP_LIMIT * scene.particle_radius


@STRESS
@given(n=st.integers(1, 6), h=st.floats(1.3, 2.0), tang=st.sampled_from(range(4)),
       speeds=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=12))
def test_energy_never_rises_in_an_undriven_run(n, h, tang, speeds):
    vel = [[speeds[(2 * i) % len(speeds)], speeds[(2 * i + 1) % len(speeds)]] for i in range(n)]
    ini = tf.InitialState.make([[1.5 + i, h / 2] for i in range(n)], vel,
                               spins=[speeds[i % len(speeds)] for i in range(n)])
    scene = tf.Scene(particles=n, height=h, velocity=0.0, initial=ini, **TANGENTIAL[tang])
    res = tf.Simulation(scene, tf.Protocol(t_end=3.0), record=("energy",), record_every=0.01).run()
    E = res.series["energy"][0, :, 0]
    assert np.all(np.diff(E) <= 1e-9 * max(E[0], 1e-3))


@STRESS
@given(n=st.integers(2, 10), tang=st.sampled_from(range(4)), seed=st.integers(0, 2 ** 16))
def test_momentum_is_conserved_when_only_pair_forces_act(n, tang, seed):
    """Discs in a wide gap (h = 5), random velocities, L = 2N; examples where a disc
    reached a wall are discarded (the walls are outside this law)."""
    rng = np.random.default_rng(seed)
    pos = [[1.0 + 2.0 * i + rng.uniform(0, 1.0), rng.uniform(2.2, 2.8)] for i in range(n)]
    vel = np.stack([rng.uniform(-1, 1, n), rng.uniform(-0.3, 0.3, n)], axis=1)
    ini = tf.InitialState.make(pos, vel, spins=rng.uniform(-2, 2, n))
    scene = tf.Scene(particles=n, height=5.0, velocity=0.0, box_length=2.0 * n, initial=ini,
                     **TANGENTIAL[tang])
    res = tf.Simulation(scene, tf.Protocol(t_end=1.0), record=("position",), record_every=0.01).run()
    y = res.series["position"][0, :, 1::2]
    assume(np.all((y > 0.93) & (y < 4.07)))
    s = res.final_state[0]
    p0 = vel.sum(axis=0)
    p1 = np.array([s[2::6][:n].sum(), s[3::6][:n].sum()])
    assert np.allclose(p1, p0, atol=1e-12)


def _converged(scene, t_end, rel):
    """Run at the default dt and at half of it: both finish, and ⟨F⟩, ⟨N⟩ agree to ``rel``."""
    coarse = tf.Simulation(scene, tf.Protocol(t_end=t_end))
    fine = tf.Simulation(scene, tf.Protocol(t_end=t_end), dt=coarse.dt / 2)
    a, b = coarse.run(), fine.run()
    assert a.status == b.status == ["ok"]
    assert a.F_mean[0] == pytest.approx(b.F_mean[0], rel=rel)
    assert a.N_mean[0] == pytest.approx(b.N_mean[0], rel=rel)
    return a


def test_large_velocity_slip_of_fig_1f_is_stable_and_converged():
    res = _converged(tf.Scene(particles=1, height=1.56, velocity=4.0), 50.0, 1e-4)
    V = res.V[0, 0]
    assert res.F_mean[0] > 1.0 and min(abs(V), abs(V - 4.0)) < 0.05 * 4.0   # dragged hard, trapped in a wall


@pytest.mark.parametrize("rotation", [False, True])
def test_stiff_tangential_case_of_fig_11_is_stable_and_converged(rotation):
    scene = tf.Scene(particles=1, height=1.64, velocity=0.05, kt=0.01 * 4200, eta_t=83.9, rotation=rotation)
    res = _converged(scene, 100.0, 1e-4)
    assert res.F_mean[0] > 0


def test_refuses_dt_above_the_stability_limit_and_warns_above_the_default():
    scene = tf.Scene(particles=2, height=1.46)
    with pytest.raises(tf.ParameterError, match="stability limit"):
        tf.Simulation(scene, tf.Protocol(t_end=1.0), dt=0.011)
    with pytest.warns(UserWarning, match="accuracy default"):
        tf.Simulation(scene, tf.Protocol(t_end=1.0), dt=0.004)


@pytest.mark.parametrize("t_end", [2500.0, pytest.param(2e4, marks=pytest.mark.validate)])
def test_long_ten_particle_run_stays_bounded(t_end):
    """N = 10, h = 1.3 (Fig 8's scene): 1e6 steps in CI, 8e6 behind -m validate (52 s).
    Bounded: no guard stop, the deepest overlap under the limit, the energy finite and below
    the start's (the start overlaps the walls), and every particle's mean velocity between the
    walls' (0 <= V <= v: trapped discs cannot outrun the wall over a long window)."""
    scene = tf.Scene(particles=10, height=1.3, velocity=0.03)
    res = tf.Simulation(scene, tf.Protocol(t_end=t_end), record=("energy",), record_every=10.0).run()
    assert res.status == ["ok"]
    assert res.max_overlap[0] < DEFAULT_OVERLAP_LIMIT * scene.particle_radius
    energy = res.series["energy"][0, :, 0]
    assert np.all(np.isfinite(energy)) and energy[1:].max() < energy[0]
    assert np.all(res.V[0] > -1e-3) and np.all(res.V[0] < 0.03 + 1e-3)
