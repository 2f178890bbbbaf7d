"""Checkpoints: resume is bitwise identical; atomic writes; signals write a checkpoint."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import taifric as tf
from taifric.checkpoint import load_checkpoint, save_checkpoint

ENV = dict(os.environ, PYTHONUNBUFFERED="1")


def cli(*args):
    return subprocess.run([sys.executable, "-m", "taifric.cli", "simulate", *args], capture_output=True,
                          text=True, env=ENV, timeout=600)


@pytest.mark.parametrize("integrator", ["rk4-event", "verlet"])
def test_resumed_run_is_bitwise_identical(tmp_path, integrator):
    """--t-end 100 --checkpoint ck.npz --checkpoint-every 50, then --resume ck.npz --t-end 200."""
    ck = tmp_path / "ck.npz"
    common = ["--particles", "2", "--height", "1.46", "--velocity", "0.03", "--replicas", "3",
              "--perturb", "0.05", "--integrator", integrator, "--dt", "5e-4", "--json"]
    first = cli(*common, "--t-end", "100", "--checkpoint", str(ck), "--checkpoint-every", "50")
    assert first.returncode == 0, first.stderr
    resumed = cli("--resume", str(ck), "--t-end", "200", "--json", "--output", str(tmp_path / "a.npz"))
    assert resumed.returncode == 0, resumed.stderr
    straight = cli(*common, "--t-end", "200", "--output", str(tmp_path / "b.npz"))
    assert straight.returncode == 0, straight.stderr
    a, b = tf.load(str(tmp_path / "a.npz")), tf.load(str(tmp_path / "b.npz"))
    assert np.array_equal(a.final_state, b.final_state)
    assert np.array_equal(a.stage_F_mean, b.stage_F_mean)
    assert np.array_equal(a.stage_V, b.stage_V)
    assert json.loads(resumed.stdout)["replicas"][0]["F_mean"] == json.loads(straight.stdout)["replicas"][0]["F_mean"]


@pytest.mark.parametrize("n", [2, 5])  # N = 5: the register engine of run-time N
def test_api_snapshot_restore_with_records_and_events(tmp_path, n):
    scene = tf.Scene(particles=n, height=1.46 if n == 2 else 1.3, velocity=0.03)
    kw = dict(record=("F", "gap"), record_every=0.5, collisions=True)
    proto = tf.Protocol(t_end=60.0, average_from=10.0)
    whole = tf.Simulation(scene, proto, **kw).run()
    sim = tf.Simulation(scene, proto, **kw)
    sim.advance(12_345)
    path = tmp_path / "c.npz"
    save_checkpoint(sim, str(path))
    sim2, _ = load_checkpoint(str(path))
    part = sim2.run()
    assert np.array_equal(part.series["F"], whole.series["F"])
    assert np.array_equal(part.times, whole.times)
    assert np.array_equal(part.events[0], whole.events[0])
    assert part.F_mean[0] == whole.F_mean[0]


def test_sigterm_writes_a_checkpoint_and_says_how_to_resume(tmp_path):
    ck = tmp_path / "sig.npz"
    proc = subprocess.Popen([sys.executable, "-m", "taifric.cli", "simulate", "--particles", "2",
                             "--t-end", "100000", "--checkpoint", str(ck), "--checkpoint-every", "5"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    # the first periodic checkpoint shows the run (and its signal handler) is under way; a fixed
    # sleep raced the start-up on a loaded machine (the signal came before the handler)
    deadline = time.monotonic() + 300
    while not ck.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert ck.exists(), "no periodic checkpoint was written"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143
    assert "--resume" in err and "Traceback" not in err
    sim, meta = load_checkpoint(str(ck))
    assert 0 < sim.step < sim.n_steps


def test_bad_resume_file_is_one_line(tmp_path):
    bad = tmp_path / "x.npz"
    bad.write_bytes(b"not a zip")
    out = cli("--resume", str(bad))
    assert out.returncode == 2 and "Traceback" not in out.stderr and "--resume" in out.stderr


def test_result_files_round_trip_and_reject_foreign_files(tmp_path):
    res = tf.Simulation(tf.Scene(), tf.Protocol(t_end=10.0), record=("F",), record_every=1.0).run()
    p = tmp_path / "r.npz"
    res.save(str(p))
    back = tf.load(str(p))
    assert np.array_equal(back.series["F"], res.series["F"]) and back.parameters == res.parameters
    assert back.version == tf.__version__
    np.savez(tmp_path / "foreign.npz", a=np.zeros(3))
    with pytest.raises(tf.ParameterError, match="result file"):
        tf.load(str(tmp_path / "foreign.npz"))
    with pytest.raises(tf.ParameterError, match="result file"):
        tf.load(str(tmp_path / "missing.npz"))
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".tmp.npz")]


def test_a_failing_checkpoint_write_names_the_file_and_keeps_the_previous_one(tmp_path, monkeypatch, capsys):
    from taifric import results
    from taifric.checkpoint import Checkpointer, every_steps
    from taifric.triggers import Periodic

    sim = tf.Simulation(tf.Scene(), tf.Protocol(t_end=30.0))
    path = str(tmp_path / "ck.npz")
    writer = Checkpointer(path, trigger=Periodic(every_steps(sim, 10.0)))
    sim.writers.append(writer)
    sim.advance(writer.trigger.period)
    writer.write(sim)
    good = np.load(path)["y"].copy()

    def full_disk(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(results.np, "savez", full_disk)
    sim.run()
    assert writer.failed and sim.step == sim.n_steps  # the run went on
    err = capsys.readouterr().err
    assert path in err and "No space left" in err and "previous checkpoint" in err
    monkeypatch.undo()
    sim2, meta = load_checkpoint(path)
    assert meta["time"] == pytest.approx(10.0) and np.array_equal(sim2.y, good)
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".tmp.npz")]


_WRITER = """
import sys, taifric as tf
from taifric.checkpoint import save_checkpoint
tf.init()
sim = tf.Simulation(tf.replicate(tf.Scene(particles=2), 4000), tf.Protocol(t_end=1.0))
k = 0
while True:
    sim.advance(sim.step + 1)
    save_checkpoint(sim, sys.argv[1])
    k += 1
    print(k, flush=True)
"""


@pytest.mark.parametrize("delay", [0.05, 0.2, 0.45])
def test_sigkill_in_the_middle_of_a_checkpoint_write_leaves_the_previous_file_resumable(tmp_path, delay):
    path = str(tmp_path / "ck.npz")
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, path], stdout=subprocess.PIPE, text=True, env=ENV)
    assert proc.stdout.readline().strip() == "1"   # one checkpoint is complete
    time.sleep(delay)                               # then kill during a later write (each takes ~0.3 s of a ~0.3 s loop)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    sim, meta = load_checkpoint(path)
    assert sim.step == meta["step"] >= 1 and np.all(np.isfinite(sim.y))
