"""Scenes and protocols: every bad input is refused before anything runs, naming the parameter."""
import math

import numpy as np
import pytest

import taifric as tf

P = tf.Protocol(t_end=10.0)


@pytest.mark.parametrize("kw, name", [
    (dict(particle_radius=0.0), "particle_radius"),
    (dict(particle_radius=-0.4), "particle_radius"),
    (dict(wall_radius=0.0), "wall_radius"),
    (dict(stiffness=0.0), "stiffness"),
    (dict(stiffness=-1.0), "stiffness"),
    (dict(damping=-1.0), "damping"),
    (dict(wall_mass=0.0), "wall_mass"),
    (dict(kt=-0.1), "kt"),
    (dict(eta_t=(0.0, -1.0)), "eta_t"),
    (dict(height=float("nan")), "height"),
    (dict(velocity=float("inf")), "velocity"),
    (dict(force=float("nan")), "force"),
    (dict(box_length=2.5), "box_length"),
    (dict(particles=2, box_length=1.0), "box_length"),
    (dict(particles=0), "particles"),
    (dict(particles=2.5), "particles"),
    (dict(drive="push"), "drive"),
    (dict(lever="long"), "lever"),
    (dict(rotation="yes"), "rotation"),
    (dict(perturb=-0.1), "perturb"),
])
def test_bad_scene_parameters(kw, name):
    with pytest.raises(tf.ParameterError) as err:
        tf.Scene(**kw)
    assert str(err.value).startswith(name) and "\n" not in str(err.value)


@pytest.mark.parametrize("proto, name", [
    (tf.Protocol(), "t_end"),
    (tf.Protocol(t_end=-1.0), "t_end"),
    (tf.Protocol(t_end=10.0, average_from=10.0), "average_from"),
    (tf.Protocol(t_end=10.0, average_from=-1.0), "average_from"),
    (tf.Protocol(stage_duration=10.0, stage_discard=10.0), "stage_discard"),
    (tf.Protocol(stage_duration=10.0, average_from=1.0), "average_from"),
    (tf.Protocol(stage_duration=10.0, t_end=25.0), "t_end"),
    (tf.Protocol(t_end=10.0, stage_discard=1.0), "stage_discard"),
])
def test_bad_protocols(proto, name):
    with pytest.raises(tf.ParameterError) as err:
        tf.Simulation(tf.Scene(), proto)
    assert str(err.value).startswith(name)


@pytest.mark.parametrize("kw, name", [
    (dict(dt=0.0), "dt"), (dict(dt=-1e-3), "dt"), (dict(dt=float("nan")), "dt"),
    (dict(dt=1.0), "dt"), (dict(integrator="euler"), "integrator"),
    (dict(record=("temperature",)), "record"), (dict(overlap_limit=0.0), "overlap_limit"),
    (dict(chunk_steps=0), "chunk_steps"),
])
def test_bad_run_settings(kw, name):
    with pytest.raises(tf.ParameterError) as err:
        tf.Simulation(tf.Scene(), P, **kw)
    assert str(err.value).startswith(name)


def test_particles_that_cannot_fit_are_refused():
    with pytest.raises(tf.ParameterError, match="height.*do not fit"):
        tf.Simulation(tf.Scene(particles=1, height=1.0), P)


def test_replicas_must_share_the_compiled_choices_and_schedule_length():
    with pytest.raises(tf.ParameterError, match="rotation"):
        tf.Simulation([tf.Scene(), tf.Scene(rotation=True)], P)
    with pytest.raises(tf.ParameterError, match="velocity"):
        tf.Simulation([tf.Scene(velocity=(0.01, 0.02)), tf.Scene(velocity=(0.01, 0.02, 0.03))],
                      tf.Protocol(stage_duration=5.0))
    with pytest.raises(tf.ParameterError, match="replicas"):
        tf.Simulation([], P)
    with pytest.raises(tf.ParameterError, match="replicas"):
        tf.replicate(tf.Scene(), 0)


def test_default_initial_conditions_follow_the_model():
    pos, vel, *_ = tf.Scene(particles=2, height=1.46).initial_state()
    assert pos.tolist() == [[1.05, 0.73], [2.102, 0.73]]
    assert vel.tolist() == [[-0.05, -0.05]] * 2
    pos10, *_ = tf.Scene(particles=10, height=1.3).initial_state()
    assert np.allclose(pos10[:, 0], 1.05 + np.arange(10))
    assert tf.Scene(particles=10).length == 10 and tf.Scene().mass == pytest.approx(4 * 0.425 ** 2)


def test_perturbation_streams_are_reproducible_and_distinct():
    a = tf.replicate(tf.Scene(particles=2), 3, perturb=0.1, seed=9)
    b = tf.replicate(tf.Scene(particles=2), 3, perturb=0.1, seed=9)
    pa = [s.initial_state()[0] for s in a]
    pb = [s.initial_state()[0] for s in b]
    assert all(np.array_equal(x, y) for x, y in zip(pa, pb))
    assert not np.array_equal(pa[0], pa[1])
    assert np.all(np.abs(pa[0] - tf.Scene(particles=2).initial_state()[0]) <= 0.1)


def test_parameters_round_trip():
    s = tf.Scene(particles=2, height=1.5, velocity=(0.01, 0.02), eta_t=3.0, rotation=True,
                 initial=tf.InitialState.make([[1.1, 0.7], [2.2, 0.8]], [[0, 0], [0.1, 0]], spins=[1, 2]))
    back = tf.Scene.from_parameters(s.parameters())
    assert back.parameters() == s.parameters() and back.initial == s.initial
