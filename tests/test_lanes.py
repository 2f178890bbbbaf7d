"""Replicas in SIMD lanes (taifric.lanes) against the scalar register engine: the same bits.

A lane performs the scalar engine's floating-point operations in the same order (Taichi runs
with fast_math off), so states, accumulators, status and stop steps must be bitwise equal,
for N = 1, 2, rk4 and verlet, every drive (a Latin square, as in test_engine.py), schedules,
the guard, white noise; a replica gives the same bits alone or in an ensemble, in any lane,
with R not a multiple of W, on 1 and 2 threads, and through a checkpoint. Whatever lanes do
not serve falls back to the scalar engine. Runs are short: the engines are compared.
"""
import dataclasses
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import taifric as tf
from taifric import kernels, lanes
from taifric import layout as Lo
from taifric.checkpoint import load_checkpoint, save_checkpoint
from taifric.errors import ParameterError
from conftest import free_scene

DRIVES = {"velocity": {}, "force": dict(force=0.05), "spring": dict(wall_mass=5.0, spring=5.0)}
STATE_ARRAYS = ("y", "acc", "ist", "fst")


def _scenes(n, drive, replicas, **kw):
    base = 1.64 if n == 1 else 1.55
    return [tf.Scene(particles=n, height=base - 0.02 * r, drive=drive, velocity=kw.pop("velocity", 0.05),
                     **DRIVES[drive], **kw) for r in range(replicas)]


def _run(scenes, protocol, integrator, engine, width=None, **kw):
    """A finished Simulation on the scalar engine ("off") or the lanes ("on", lane width)."""
    sim = tf.Simulation(scenes, protocol, integrator=integrator, lanes="off", **kw)
    if engine == "on":
        sim.lanes = "on"
        sim._advance = lanes.build(sim.features, "on", width)["advance"]
    sim.run()
    return sim


def _assert_same_bits(a, b, rows_a=slice(None), rows_b=slice(None)):
    for name in STATE_ARRAYS:
        assert np.array_equal(getattr(a, name)[rows_a], getattr(b, name)[rows_b]), name


CASES = [(1, "rk4", "force"), (1, "verlet", "velocity"), (2, "rk4", "spring"), (2, "verlet", "spring")]


@pytest.mark.parametrize("n,integrator,drive", CASES)
def test_lanes_give_the_scalar_engines_bits(n, integrator, drive):
    """Five replicas (one full lane group of 4 and one padded), every drive, N = 1, 2; the
    velocity case runs a two-stage schedule and holds a replica that the guard stops."""
    scenes = _scenes(n, drive, 5)
    protocol = tf.Protocol(t_end=6.0)
    if drive == "velocity":
        scenes = _scenes(n, drive, 4, velocity=(0.05, 0.1))
        scenes.insert(2, free_scene([[1.5, 1.0]], [[0.0, -300.0]], height=2.0, velocity=(0.05, 0.1)))
        protocol = tf.Protocol(stage_duration=3.0)
    a = _run(scenes, protocol, integrator, "off")
    b = _run(scenes, protocol, integrator, "on")
    _assert_same_bits(a, b)
    status = [int(s) for s in a.ist[:, Lo.I_STATUS]]
    if drive == "velocity":
        assert status == [0, 0, Lo.STATUS_OVERLAP, 0, 0]  # the guard stopped one lane alone
    else:
        assert status == [0] * 5
    running = [s == 0 for s in status]
    assert np.all(np.isfinite(a.acc[running, :, Lo.A_F]))


def test_white_noise_and_rotation_give_the_same_bits_in_lanes():
    """σ > 0 in three of five replicas (the others draw nothing; with rotation σ_ω kicks ω, and θ
    integrates it): verlet refreshes its stored derivative only in the kicked lanes."""
    scenes = [s.replace(noise=0.02 * (r % 2 == 0), stream=r, rotation=True)
              for r, s in enumerate(_scenes(1, "velocity", 5))]
    a = _run(scenes, tf.Protocol(t_end=6.0), "verlet", "off")
    b = _run(scenes, tf.Protocol(t_end=6.0), "verlet", "on")
    _assert_same_bits(a, b)
    assert not np.array_equal(a.y[0, 0], a.y[1, 0])
    assert a.y[0, 0, Lo.PTH] != 0.0  # the kicked spin turned the disc


def test_a_replica_gives_the_same_bits_alone_in_any_lane_and_in_a_permuted_ensemble():
    scenes = _scenes(1, "force", 7)  # 7 = 4 + 3: the second group has a padding lane
    proto = tf.Protocol(t_end=4.0)
    ensemble = _run(scenes, proto, "rk4", "on")
    order = [5, 0, 6, 2, 1, 4, 3]
    permuted = _run([scenes[k] for k in order], proto, "rk4", "on")
    _assert_same_bits(ensemble, permuted, rows_a=order)
    for k in (0, 6):
        alone = _run([scenes[k]], proto, "rk4", "on")  # one lane of four, three padding lanes
        _assert_same_bits(ensemble, alone, rows_a=slice(k, k + 1))


def test_both_lane_widths_give_the_scalar_engines_bits():
    scenes = _scenes(1, "force", 9)  # W = 8: one full group and one of a single replica
    a = _run(scenes, tf.Protocol(t_end=3.0), "rk4", "off")
    b = _run(scenes, tf.Protocol(t_end=3.0), "rk4", "on", width=8)
    _assert_same_bits(a, b)


_THREAD_SCRIPT = textwrap.dedent("""
    import sys, numpy as np, taifric as tf
    tf.init(threads=int(sys.argv[1]))
    scenes = [tf.Scene(particles=1, height=1.64 - 0.02 * r, drive="force", force=0.05, velocity=0.05)
              for r in range(9)]
    sim = tf.Simulation(scenes, tf.Protocol(t_end=4.0), integrator="rk4", lanes="on")
    sim.run()
    np.save(sys.argv[2], np.concatenate([sim.y[:, 0].ravel(), sim.acc.ravel()]))
""")


def test_lanes_give_the_same_bits_on_one_and_two_threads(tmp_path):
    outs = []
    for threads in (1, 2):
        out = tmp_path / f"lanes{threads}.npy"
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
        subprocess.run([sys.executable, "-c", _THREAD_SCRIPT, str(threads), str(out)], check=True,
                       capture_output=True, env=env)
        outs.append(np.load(out))
    assert np.array_equal(outs[0], outs[1])
    scenes = [tf.Scene(particles=1, height=1.64 - 0.02 * r, drive="force", force=0.05, velocity=0.05)
              for r in range(9)]
    scalar = _run(scenes, tf.Protocol(t_end=4.0), "rk4", "off")
    assert np.array_equal(outs[0], np.concatenate([scalar.y[:, 0].ravel(), scalar.acc.ravel()]))


def test_a_checkpoint_resumed_through_the_lanes_gives_a_straight_runs_bits(tmp_path):
    scenes = _scenes(2, "spring", 5)
    proto = tf.Protocol(t_end=6.0, average_from=2.0)
    straight = _run(scenes, proto, "verlet", "off")
    sim = tf.Simulation(scenes, proto, integrator="verlet", lanes="on")
    sim.advance(7_777)  # inside the averaging window, mid-chunk
    path = tmp_path / "lanes.npz"
    save_checkpoint(sim, str(path))
    resumed, _ = load_checkpoint(str(path))
    assert resumed.lanes == "on"
    resumed.run()
    _assert_same_bits(straight, resumed)


def _features(**kw):
    return dataclasses.replace(kernels.Features(integrator="verlet", drive="velocity"), **kw)


@pytest.mark.parametrize("change", [dict(integrator="rk4-event"), dict(tangential=True), dict(collisions=True),
                                    dict(regular_walls=False), dict(particles=10, pairs=True),
                                    dict(replica_block=1)])
def test_what_lanes_do_not_serve_falls_back_to_the_scalar_engine(change):
    features = _features(**change)
    assert lanes.unsupported(features) is not None
    assert lanes.build(features, "on") is kernels.build(features)


def test_runs_with_records_and_small_ensembles_in_auto_take_the_scalar_engine(monkeypatch):
    def refuse(*args):
        raise AssertionError("the lanes kernel was called")

    monkeypatch.setattr(lanes, "lanes_kernel", refuse)
    scenes = _scenes(1, "velocity", 5)
    tf.Simulation(scenes, tf.Protocol(t_end=0.5), integrator="verlet", lanes="on", record=("F",)).run()
    tf.Simulation(scenes[:lanes.MIN_REPLICAS - 1], tf.Protocol(t_end=0.5), integrator="verlet").run()
    tf.Simulation(scenes, tf.Protocol(t_end=0.5), integrator="verlet").run()  # auto: too short to pay
    dt = 2.5e-4  # auto, R = 5, just above MIN_PARTICLE_STEPS left: lanes
    long_run = tf.Simulation(scenes, tf.Protocol(t_end=1.01 * lanes.MIN_PARTICLE_STEPS / 5 * dt), dt=dt,
                             integrator="verlet")
    with pytest.raises(AssertionError):
        long_run.advance(10)


def test_a_bad_lanes_option_is_a_one_line_error():
    with pytest.raises(ParameterError, match="lanes"):
        tf.Simulation(tf.Scene(), tf.Protocol(t_end=1.0), lanes="fast")
    p = subprocess.run([sys.executable, "-m", "taifric.cli", "simulate", "--lanes", "fast", "--t-end", "1"],
                       capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and "--lanes" in p.stderr


def test_the_lane_width_gives_every_thread_a_group():
    assert lanes.width_for(8, 1) == 8 and lanes.width_for(8, 2) == 4 and lanes.width_for(16, 2) == 8
    assert lanes.width_for(3, 1) == 4
    assert lanes.candidates(np.array([[1.0, 0.5, 20, 0.975], [1.0, 0.5, 20, 1.0]])) == (2, 3)
