"""Ensembles: replica independence, threads, schedules, drives, observables, tangential forces."""
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import taifric as tf
from conftest import free_scene, run


def test_replica_is_bitwise_the_same_alone_and_inside_an_ensemble():
    target = tf.Scene(particles=2, height=1.46, velocity=0.03, perturb=0.05, stream=7)
    others = tf.replicate(tf.Scene(particles=2, height=1.5, velocity=0.02), 64, perturb=0.1, seed=3)
    kw = dict(record=("position", "F"), record_every=0.5, collisions=True)
    alone = run([target], 40.0, **kw)
    mixed = run(others[:30] + [target] + others[30:], 40.0, **kw)
    assert np.array_equal(alone.final_state[0], mixed.final_state[30])
    assert np.array_equal(alone.series["position"][0], mixed.series["position"][30])
    assert np.array_equal(alone.events[0], mixed.events[30])
    assert alone.F_mean[0] == mixed.F_mean[30]


def test_runtime_particle_engine_replica_alone_in_an_ensemble_and_the_guard():
    """N = 5 (the register engine of run-time N): a replica gives the same bits alone and among
    others, one of which the guard stops (alone: the others run on)."""
    target = tf.Scene(particles=5, height=1.3, velocity=0.03, perturb=0.05, stream=7)
    others = tf.replicate(tf.Scene(particles=5, height=1.32, velocity=0.02), 6, perturb=0.1, seed=3)
    bad = free_scene([[0.5 + i, 1.0] for i in range(5)], [[0.0, -300.0]] + [[0.0, 0.0]] * 4, height=2.0)
    kw = dict(record=("position", "F"), record_every=0.5, collisions=True)
    alone = run([target], 10.0, **kw)
    mixed = run(others[:3] + [target, bad] + others[3:], 10.0, **kw)
    assert np.array_equal(alone.final_state[0], mixed.final_state[3])
    assert np.array_equal(alone.series["position"][0], mixed.series["position"][3])
    assert np.array_equal(alone.events[0], mixed.events[3])
    assert alone.F_mean[0] == mixed.F_mean[3]
    assert mixed.status[4].startswith("overlap") and 0 < mixed.stop_time[4] < 0.05
    assert mixed.status[:4] + mixed.status[5:] == ["ok"] * 7


_THREAD_SCRIPT = textwrap.dedent("""
    import sys, numpy as np, taifric as tf
    tf.init(threads=int(sys.argv[1]))
    n = int(sys.argv[3])
    scenes = tf.replicate(tf.Scene(particles=n, height=1.46 if n == 2 else 1.3, velocity=0.02), 16, perturb=0.1,
                          seed=5)
    res = tf.Simulation(scenes, tf.Protocol(t_end=30.0 if n == 2 else 5.0)).run()
    np.save(sys.argv[2], res.final_state)
""")


def _run_script(tmp_path, threads, n):
    out = tmp_path / f"state{threads}.npy"
    subprocess.run([sys.executable, "-c", _THREAD_SCRIPT, str(threads), str(out), str(n)], check=True,
                   capture_output=True)
    return np.load(out)


@pytest.mark.parametrize("n", [2, 5])  # N = 5: the register engine of run-time N
def test_replicas_are_bitwise_the_same_on_one_and_two_threads(tmp_path, n):
    assert np.array_equal(_run_script(tmp_path, 1, n), _run_script(tmp_path, 2, n))


_CORES_SCRIPT = textwrap.dedent("""
    import os, taifric as tf
    tf.init(threads=2)
    def ticks():
        out = {}
        for tid in os.listdir("/proc/self/task"):
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            out[tid] = int(fields[11]) + int(fields[12])
        return out
    scenes = tf.replicate(tf.Scene(particles=1, height=1.64, velocity=0.02), 16, perturb=0.05)
    sim = tf.Simulation(scenes, tf.Protocol(t_end=400.0))
    sim.advance(100)  # compile outside the measurement
    before = ticks()
    sim.run()
    after = ticks()
    d = [after[k] - before.get(k, 0) for k in after]
    print(sum(d) / max(d))
""")


@pytest.mark.skipif((os.cpu_count() or 1) < 2 or not os.path.isdir("/proc/self/task"),
                    reason="needs two cores and Linux /proc")
def test_sixteen_replicas_are_shared_evenly_between_two_threads():
    """Work split = total CPU time of the process over its busiest thread's (from /proc/self/task):
    2.0 when two threads share the replicas evenly, 1.0 when one does all. Unlike user/real
    time it does not depend on what else the machine runs (measured 1.99 on a busy machine)."""
    out = subprocess.run([sys.executable, "-c", _CORES_SCRIPT], check=True, capture_output=True, text=True)
    assert float(out.stdout.strip().splitlines()[-1]) > 1.6


def test_stepped_ramp_carries_the_state_over_and_averages_each_stage():
    scene = tf.Scene(particles=1, height=1.64, velocity=(0.01, 0.02, 0.04))
    res = tf.Simulation(scene, tf.Protocol(stage_duration=200.0)).run()
    assert res.stage_times.tolist() == [[0, 100, 200], [200, 300, 400], [400, 500, 600]]
    assert np.array_equal(res.stage_velocity[0], [0.01, 0.02, 0.04])
    F = res.stage_F_mean[0]
    assert F[0] < F[1] < F[2]
    # the wall position integrates the schedule exactly
    wb = 6
    assert res.final_state[0, wb] == pytest.approx(200 * (0.01 + 0.02 + 0.04), rel=1e-9)


def test_trapped_particle_below_critical_height():
    """h = 1.64 < h_c: V = 0 and ⟨F⟩ grows with v (paper Fig 1c)."""
    scenes = tf.sweep(tf.Scene(particles=1, height=1.64), velocity=[0.01, 0.05])
    res = run(scenes, 400.0, average_from=200.0)
    assert np.all(np.abs(res.V[:, 0]) < 1e-6)
    assert 0 < res.F_mean[0] < res.F_mean[1]
    assert res.F_mean[1] / res.F_mean[0] == pytest.approx(5, rel=0.5)   # roughly ∝ v


def test_resistance_and_normal_force_signs():
    """Pushed by the wall in +x, the particle is pushed along: F > 0 opposes the wall; the
    particles push the wall up: N > 0."""
    res = run(tf.Scene(particles=1, height=1.64, velocity=0.05), 100.0)
    assert res.N_mean[0] > 0
    assert res.F_mean[0] > 0


def test_record_only_what_was_asked():
    res = run(tf.Scene(particles=2, height=1.5), 10.0, record=("F", "gap"), record_every=0.5)
    assert set(res.series) == {"F", "gap"}
    assert res.series["gap"].shape == (1, 20, 1)
    assert np.array_equal(res.times, np.arange(20) * 0.5)


def test_force_drive_holds_below_and_slides_above_static_friction():
    scenes = tf.sweep(tf.Scene(particles=1, height=1.6, drive="force", velocity=0.0), force=[2.0, 80.0])
    res = run(scenes, 200.0, record=("X",), record_every=1.0)
    X = res.series["X"][:, :, 0]
    assert abs(X[0, -1] - X[0, len(X[0]) // 2]) < 1e-3    # at rest
    assert X[1, -1] > 10                                  # slides


def test_spring_drive_sticks_then_slips():
    """M = k = 5, v = 0.08, h = 1.5 (paper Fig 4): the wall sticks, then slips abruptly."""
    res = run(tf.Scene(particles=1, height=1.5, drive="spring", velocity=0.08), 600.0,
              record=("X", "pull"), record_every=1.0)
    X, P = res.series["X"][0, :, 0], res.series["pull"][0, :, 0]
    assert P[-1] == pytest.approx(0.08 * res.times[-1], rel=1e-9)
    assert np.max(np.abs(X[:200])) < 1.0                 # stuck at first
    assert np.diff(X).max() > 5                          # abrupt: > 5 periods in one time unit
    assert X[-1] - X[200] > 15                           # a slip of many wall periods


def test_rolling_particle_with_tangential_damping_moves_at_half_the_wall_velocity():
    """K_t = 0, η_t = 0.1 η, rotation on, h = 1.64, v = 0.05: V ≈ v/2 (paper Fig 9b)."""
    scene = tf.Scene(particles=1, height=1.64, velocity=0.05, eta_t=0.1 * 83.9, rotation=True)
    res = run(scene, 1000.0, average_from=200.0)   # window: 20 rolling periods of 40
    assert res.V[0, 0] == pytest.approx(0.025, rel=1e-3)


def test_tangential_history_resets_when_a_contact_ends():
    scene = tf.Scene(particles=2, height=1.5, velocity=0.05, kt=42.0, eta_t=83.9, rotation=True)
    sim = tf.Simulation(scene, tf.Protocol(t_end=50.0))
    sim.run()
    xi, active = sim.xi[0, 0], sim.active[0]
    assert np.any(active == 1) and np.any(xi[active == 1] != 0)    # history builds up in contacts
    assert np.all(xi[active == 0] == 0)                            # and is gone after them


@pytest.mark.parametrize("rotation", [True, False])
def test_tangential_collisions_never_add_energy(rotation):
    """Undriven, with tangential spring and damping: total energy never rises."""
    scene = free_scene([[1.3, 0.85], [2.4, 1.0]], [[0.5, 0.6], [-0.4, 0.3]], height=1.9,
                       kt=420.0, eta_t=40.0, rotation=rotation, spins=[3.0, -2.0] if rotation else None)
    res = run(scene, 20.0, record=("energy",), record_every=0.002, dt=5e-4)
    E = res.series["energy"][0, :, 0]
    assert np.all(np.diff(E) <= 1e-9 * E[0])
    assert E[-1] < E[0]


def test_guard_stops_only_the_bad_replica():
    # a replica with a huge velocity plunges deep into a wall
    fine = free_scene([[1.5, 1.0]], [[0.0, 0.0]], height=2.0)
    bad = free_scene([[1.5, 1.0]], [[0.0, -300.0]], height=2.0)
    res = run([fine, bad], 1.0)
    assert res.status[0] == "ok"
    assert res.status[1].startswith("overlap")
    assert 0 < res.stop_time[1] < 0.05
    assert np.isnan(res.F_mean[1]) and np.isfinite(res.F_mean[0])


def test_the_memory_estimate_covers_what_a_run_allocates():
    """tracemalloc (which sees NumPy's buffers) over building, running and collecting a run with
    records: the estimate checked before allocation is at least what was used, and not wildly more."""
    import tracemalloc

    from taifric.simulation import memory_estimate

    scene = tf.Scene(particles=2, height=1.46)
    R, record_every = 400, 0.05
    tracemalloc.start()
    try:
        scenes = tf.replicate(scene, R, perturb=0.01)
        sim = tf.Simulation(scenes, tf.Protocol(t_end=20.0), record=("F", "position"), record_every=record_every,
                            collisions=True)
        res = sim.run()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    need = memory_estimate(scene, R, sim.n_steps, 1, 5, sim.rec_every, sim.max_events)
    assert res.series["position"].shape == (R, sim.n_steps // sim.rec_every, 4)
    assert peak <= need <= 6 * peak, (peak, need)
