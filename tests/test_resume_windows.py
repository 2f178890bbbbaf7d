"""A resumed run gives every observable of a straight run, wherever its averaging window
starts (before, at or after the checkpoint), or is refused in one line when it cannot."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import taifric as tf
from taifric.checkpoint import load_checkpoint, save_checkpoint

SCENE = tf.Scene(particles=2, height=1.46, velocity=0.02, perturb=0.05, seed=7)
KW = dict(record=("F", "position"), record_every=0.5, collisions=True)
OBSERVABLES = ("stage_F_mean", "stage_N_mean", "stage_mu", "stage_F_max", "stage_F_min", "stage_V", "stage_temperature",
               "times", "final_state", "max_overlap")


def assert_same_result(a, b):
    for name in OBSERVABLES:
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert set(a.series) == set(b.series)
    for q in a.series:
        assert np.array_equal(a.series[q], b.series[q]), q
    for ea, eb in zip(a.events, b.events):
        assert np.array_equal(ea, eb)
    assert a.status == b.status


def checkpoint_at(tmp_path, protocol, t_checkpoint):
    sim = tf.Simulation(SCENE, protocol, **KW)
    sim.advance(int(round(t_checkpoint / sim.dt)))
    path = str(tmp_path / "ck.npz")
    save_checkpoint(sim, path)
    return path


@pytest.mark.parametrize("first, resume, straight", [
    # (protocol checkpointed, resume arguments, equivalent straight protocol); checkpoint at t = 50
    (dict(t_end=50.0), dict(t_end=100.0, average_from=75.0), dict(t_end=100.0, average_from=75.0)),  # after
    (dict(t_end=50.0), dict(t_end=100.0, average_from=50.0), dict(t_end=100.0, average_from=50.0)),  # at
    (dict(t_end=50.0), dict(t_end=100.0), dict(t_end=100.0)),            # default window: starts at 50
    (dict(t_end=50.0, average_from=20.0), dict(t_end=100.0), dict(t_end=100.0, average_from=20.0)),  # before
    (dict(t_end=50.0, average_from=0.0), dict(t_end=100.0), dict(t_end=100.0, average_from=0.0)),  # from 0
    (dict(t_end=100.0, average_from=70.0), dict(), dict(t_end=100.0, average_from=70.0)),   # mid-run, after
    (dict(t_end=100.0, average_from=30.0), dict(), dict(t_end=100.0, average_from=30.0)),   # mid-run, before
])
def test_every_observable_of_a_resumed_run_equals_a_straight_run(tmp_path, first, resume, straight):
    path = checkpoint_at(tmp_path, tf.Protocol(**first), 50.0)
    sim, _ = load_checkpoint(path, **resume)
    resumed = sim.run()
    direct = tf.Simulation(SCENE, tf.Protocol(**straight), **KW).run()
    assert_same_result(resumed, direct)
    assert np.all(np.isfinite(resumed.stage_V)) and resumed.V[0, 0] != 0.0


@pytest.mark.parametrize("first, resume", [
    (dict(t_end=50.0), dict(t_end=80.0)),                     # default window would start at 40 < 50
    (dict(t_end=50.0, average_from=20.0), dict(t_end=100.0, average_from=30.0)),
])
def test_a_window_that_would_start_before_the_checkpoint_elsewhere_is_refused(tmp_path, first, resume):
    path = checkpoint_at(tmp_path, tf.Protocol(**first), 50.0)
    with pytest.raises(tf.ParameterError, match="before the checkpoint"):
        load_checkpoint(path, **resume)


def test_a_staged_run_cannot_be_changed_on_resume(tmp_path):
    scene = tf.Scene(particles=1, velocity=(0.01, 0.02))
    sim = tf.Simulation(scene, tf.Protocol(stage_duration=20.0))
    sim.advance(1000)
    save_checkpoint(sim, str(tmp_path / "s.npz"))
    with pytest.raises(tf.ParameterError, match="staged"):
        load_checkpoint(str(tmp_path / "s.npz"), t_end=60.0)


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "taifric.cli", "simulate", *args], capture_output=True,
                          text=True, timeout=600, cwd=cwd,
                          env=dict(os.environ, PYTHONPATH=os.getcwd()))


def test_cli_resume_extending_the_default_window_is_refused_then_right_with_average_from(tmp_path):
    """The issue's N = 1, h = 1.56, v = 0.05 case: checkpoint at 100, resumed to 150."""
    ck = str(tmp_path / "ck.npz")
    common = ["--particles", "1", "--height", "1.56", "--velocity", "0.05"]
    assert cli(*common, "--t-end", "100", "--checkpoint", ck, "--checkpoint-every", "50").returncode == 0
    refused = cli("--resume", ck, "--t-end", "150")
    lines = [l for l in refused.stderr.splitlines() if not l.startswith("[Taichi]")]
    assert refused.returncode == 2 and len(lines) == 1 and "--average-from 50" in lines[0], refused.stderr
    out = cli("--resume", ck, "--t-end", "150", "--average-from", "50", "--json",
              "--output", str(tmp_path / "a.npz"))
    straight = cli(*common, "--t-end", "150", "--average-from", "50", "--json", "--output", str(tmp_path / "b.npz"))
    assert out.returncode == 0 and straight.returncode == 0, out.stderr + straight.stderr
    assert json.loads(out.stdout)["replicas"] == json.loads(straight.stdout)["replicas"]
    assert_same_result(tf.load(str(tmp_path / "a.npz")), tf.load(str(tmp_path / "b.npz")))
    rep = json.loads(out.stdout)["replicas"][0]
    assert rep["V"][0] == pytest.approx(0.05, rel=1e-6) or rep["V"][0] == pytest.approx(0.0, abs=1e-6)
