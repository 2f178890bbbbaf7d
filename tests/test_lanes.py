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


def _scenes(n, drive, replicas, velocity=0.05, **kw):
    base = 1.64 if n == 1 else 1.55
    return [tf.Scene(particles=n, height=base - 0.02 * r, drive=drive, velocity=velocity, **DRIVES[drive], **kw)
            for r in range(replicas)]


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


@pytest.mark.parametrize("change", [dict(tangential=True), dict(collisions=True),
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
    assert lanes.width_for(64, 1) == 8 and lanes.width_for(64, 2) == 8
    assert lanes.candidates(np.array([[1.0, 0.5, 20, 0.975], [1.0, 0.5, 20, 1.0]])) == (2, 3)
    # rk4-event: walls of so few semicircles that one step's candidates could share a key
    assert not lanes.windows_alias(np.array([[1.0, 0.5, 1, 0.975], [1.0, 0.5, 1, 0.975]]), (2, 2))
    assert lanes.windows_alias(np.array([[1.0, 0.5, 3, 0.975], [1.0, 0.5, 1, 1.6]]), (2, 4))


# ---------------------------------------------------------------------------- rk4-event in lanes
#: and the contact flags (ist holds the collision counts; `events` is a per-chunk buffer)
EVENT_ARRAYS = STATE_ARRAYS + ("active",)
#: chunks of this many steps: chunk starts fall inside contacts (the flags' sync at a chunk start)
EVENT_CHUNK = 997


def _event_run(scenes, protocol, engine, width=4, chunk=EVENT_CHUNK, **kw):
    """A finished rk4-event Simulation advanced in chunks of ``chunk`` steps on the scalar
    engine ("off") or the lanes ("on"); with the flags after every chunk."""
    sim = tf.Simulation(scenes, protocol, integrator="rk4-event", lanes="off", **kw)
    if engine == "on":
        sim.lanes = "on"
        sim._advance = lanes.build(sim.features, "on", width)["advance"]
    flags = []
    while sim.step < sim.n_steps:
        sim.advance(sim.step + chunk)
        flags.append(sim.active.copy())
    return sim, flags


def _event_scenes(n, replicas):
    """N = 1: the velocity drive, a two-stage schedule, and a replica the guard stops (lane 2);
    N = 2: the spring drive (pair contacts). The stage duration: 10 t.u."""
    if n == 1:
        scenes = _scenes(1, "velocity", replicas - 1, velocity=(0.05, 0.1))
        scenes.insert(2, free_scene([[1.5, 1.0]], [[0.0, -300.0]], height=2.0, velocity=(0.05, 0.1)))
        return scenes
    return _scenes(2, "spring", replicas, velocity=0.1)


@pytest.mark.parametrize("n", [1, 2])
def test_rk4_event_lanes_give_the_scalar_engines_bits(n):
    """Five replicas (a full lane group of 4 and a padded one), 4000 steps in chunks that start
    inside contacts: contacts begin and end (flags go both ways, seen every 50 steps of the
    scalar run), the lanes hand those steps to the scalar engine one lane at a time while the
    others step masked, and every state, accumulator, flag, status, stop step and collision
    count is the scalar engine's (advanced in other chunks: the bits do not depend on them)."""
    scenes = _event_scenes(n, 5)
    protocol = tf.Protocol(stage_duration=10.0) if n == 1 else tf.Protocol(t_end=10.0)
    a, flags = _event_run(scenes, protocol, "off", chunk=50)
    b, _ = _event_run(scenes, protocol, "on")
    for name in EVENT_ARRAYS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    status = [int(x) for x in a.ist[:, Lo.I_STATUS]]
    stopped = [2] if n == 1 else []  # the guard stopped that lane alone
    assert [r for r in range(5) if status[r] != 0] == stopped
    running = [r for r in range(5) if status[r] == 0]
    onsets = sum(int(np.sum((f0 == 0) & (f1 == 1))) for f0, f1 in zip(flags, flags[1:]))
    ends = sum(int(np.sum((f0 == 1) & (f1 == 0))) for f0, f1 in zip(flags, flags[1:]))
    assert onsets > 0 and ends > 0
    if n == 2:
        assert np.all(a.ist[:, Lo.I_EVENTS_TOTAL] > 0)  # pair contacts began and ended (logged)
    taken = np.array(b._advance.scalar_steps)[running]
    assert np.all(taken > 0) and np.all(taken < a.n_steps // 20)  # rare, each lane on its own


def test_an_rk4_event_replica_gives_the_same_bits_alone_in_any_lane_and_in_a_permuted_ensemble():
    scenes = _event_scenes(1, 7)  # 7 = 4 + 3: the second group has a padding lane
    proto = tf.Protocol(stage_duration=6.0)
    ensemble, _ = _event_run(scenes, proto, "on")
    order = [5, 0, 6, 2, 1, 4, 3]
    permuted, _ = _event_run([scenes[k] for k in order], proto, "on")
    for name in EVENT_ARRAYS:
        assert np.array_equal(getattr(ensemble, name)[order], getattr(permuted, name)), name
    for k in (0, 6):
        alone, _ = _event_run([scenes[k]], proto, "on")  # one lane of four, three padding lanes
        for name in EVENT_ARRAYS:
            assert np.array_equal(getattr(ensemble, name)[k:k + 1], getattr(alone, name)), name


_EVENT_THREAD_SCRIPT = textwrap.dedent("""
    import sys, numpy as np, taifric as tf
    from taifric import lanes
    tf.init(threads=int(sys.argv[1]))
    scenes = [tf.Scene(particles=1, height=1.64 - 0.02 * r, velocity=(0.05, 0.1)) for r in range(9)]
    sim = tf.Simulation(scenes, tf.Protocol(stage_duration=6.0), integrator="rk4-event", lanes="off")
    if sys.argv[3] == "on":
        sim._advance = lanes.build(sim.features, "on", 4)["advance"]
    sim.run()
    np.save(sys.argv[2], np.concatenate([sim.y[:, 0].ravel(), sim.acc.ravel(), sim.active.ravel()]))
""")


def test_rk4_event_lanes_give_the_same_bits_on_one_and_two_threads(tmp_path):
    """Nine replicas in three groups of 4 on 1 and 2 threads, and the scalar engine."""
    outs = []
    for threads, engine in ((1, "on"), (2, "on"), (1, "off")):
        out = tmp_path / f"event{threads}{engine}.npy"
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
        subprocess.run([sys.executable, "-c", _EVENT_THREAD_SCRIPT, str(threads), str(out), engine], check=True,
                       capture_output=True, env=env)
        outs.append(np.load(out))
    assert np.array_equal(outs[0], outs[1])
    assert np.array_equal(outs[0], outs[2])


def test_an_rk4_event_checkpoint_resumed_through_the_lanes_gives_a_straight_runs_bits(tmp_path):
    scenes = _event_scenes(2, 5)
    proto = tf.Protocol(t_end=10.0, average_from=4.0)
    straight, _ = _event_run(scenes, proto, "off")
    sim = tf.Simulation(scenes, proto, integrator="rk4-event", lanes="on")
    sim._advance = lanes.build(sim.features, "on", 4)["advance"]
    sim.advance(2_345)  # inside the averaging window, mid-chunk
    path = tmp_path / "event_lanes.npz"
    save_checkpoint(sim, str(path))
    resumed, _ = load_checkpoint(str(path))
    assert resumed.lanes == "on"
    resumed._advance = lanes.build(resumed.features, "on", 4)["advance"]
    resumed.run()
    for name in EVENT_ARRAYS:
        assert np.array_equal(getattr(straight, name), getattr(resumed, name)), name


@pytest.mark.validate
@pytest.mark.parametrize("n", [1, 2])
def test_rk4_event_lanes_of_width_8_give_the_scalar_engines_bits(n):
    """W = 8 (the width "auto" takes for R >= 8 per thread, N = 2 too): 9 replicas, one full
    group and one of a single replica."""
    scenes = _event_scenes(n, 9)
    protocol = tf.Protocol(stage_duration=10.0) if n == 1 else tf.Protocol(t_end=10.0)
    a, _ = _event_run(scenes, protocol, "off")
    b, _ = _event_run(scenes, protocol, "on", width=8)
    for name in EVENT_ARRAYS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
