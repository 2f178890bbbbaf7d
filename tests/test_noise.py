"""White noise (taifric.noise): the free particle's diffusion, reproducible bits, σ = 0 compiled out."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import taichi as ti

import taifric as tf
from taifric import layout as Lo
from taifric import noise
from taifric.checkpoint import load_checkpoint, save_checkpoint
from taifric.errors import ParameterError

ENV = dict(os.environ, PYTHONUNBUFFERED="1")


def cli(*args):
    return subprocess.run([sys.executable, "-m", "taifric.cli", "simulate", *args], capture_output=True,
                          text=True, env=ENV, timeout=600)


def test_kernel_uniforms_are_the_python_reference_bits():
    """The ti.func generator gives exactly the bits of its Python twin (so the stream is defined)."""
    key = noise.stream_key(7, 3)

    @ti.kernel
    def draw(keys: ti.types.ndarray(), out: ti.types.ndarray()):
        for c in range(out.shape[0]):
            out[c] = noise.uniform(keys[0], ti.cast(c, ti.i64) + ti.i64(1_000_000_000_000))

    out = np.zeros(64)
    draw(np.array([key], np.int64), out)
    ref = [noise.uniform_reference(key, c + 1_000_000_000_000) for c in range(64)]
    assert np.array_equal(out, ref)
    assert np.all((out > 0) & (out < 1))
    assert noise.stream_key(7, 3) != noise.stream_key(7, 4) != noise.stream_key(8, 3)


def test_free_particle_diffuses_with_variance_sigma2_t():
    """h = 3, mid-channel, v = 0, rotation on; 5000 replicas of 8 discs 2 apart (no contact
    in the run): Var v(t) = σ² t within 2 %, Var ω(t) = (σ/r1)² t, Var x(t) = σ² t³/3, and
    the window temperature k T = m σ² T / 3 (x: variance about the drift, σ² T/6; y:
    ⟨v_y²⟩ = σ² T/2, not drift-corrected).

    Standard error of the variance ratio over 2 × 40000 velocity samples: √(1/40000) = 0.5 %.
    """
    R, n_disc, sigma, t_end, dt = 5000, 8, 0.1, 1.0, 5e-3
    start = np.stack([1.5 + 2.0 * np.arange(n_disc), np.full(n_disc, 1.5)], axis=1)
    ini = tf.InitialState.make(start, np.zeros((n_disc, 2)))
    base = tf.Scene(particles=n_disc, box_length=2.0 * n_disc, height=3.0, velocity=0.0, initial=ini,
                    rotation=True, noise=sigma, seed=11)
    res = tf.Simulation(tf.replicate(base, R), tf.Protocol(t_end=t_end, average_from=0.0), dt=dt).run()
    assert all(s == "ok" for s in res.status)
    particles = res.final_state[:, :Lo.PARTICLE_STRIDE * n_disc].reshape(R * n_disc, Lo.PARTICLE_STRIDE)
    v = particles[:, [Lo.PVX, Lo.PVY]]
    ratio = np.mean(v ** 2) / (sigma ** 2 * t_end)  # mean zero exactly (drift-free)
    assert abs(ratio - 1) < 0.02, ratio
    assert abs(np.mean(v)) < 4 * sigma * np.sqrt(t_end / v.size)
    spin_ratio = np.mean(particles[:, Lo.POM] ** 2) / ((sigma / base.particle_radius) ** 2 * t_end)
    assert abs(spin_ratio - 1) < 0.03, spin_ratio
    # positions: the discrete sum has Var = σ² dt³ Σ k² = σ² T³/3 (1 − 3/(2n)) + O(1/n²)
    n = round(t_end / dt)
    x = particles[:, [Lo.PX, Lo.PY]] - np.tile(start, (R, 1))
    x_ratio = np.mean(x ** 2) / (sigma ** 2 * dt ** 3 * (n - 1) * n * (2 * n - 1) / 6)
    assert abs(x_ratio - 1) < 0.03, x_ratio
    temperature = np.mean(res.stage_temperature[:, 0]) / (base.mass * sigma ** 2 * t_end / 3)
    assert abs(temperature - 1) < 0.03, temperature


@pytest.mark.parametrize("integrator", ["rk4-event", "verlet"])
def test_sigma_zero_replica_is_bitwise_the_noise_free_engine(integrator):
    """A σ = 0 replica in an ensemble compiled with noise equals the same scene run alone
    (noise compiled out), bit for bit; the noisy replica differs."""
    base = tf.Scene(particles=2, height=1.46, velocity=0.02, perturb=0.05)
    proto = tf.Protocol(t_end=30.0)
    dt = 1e-3 if integrator == "verlet" else None
    alone = tf.Simulation([base], proto, integrator=integrator, dt=dt, record=("F",), record_every=0.5)
    assert not alone.features.noise
    a = alone.run()
    mixed = tf.Simulation([base, base.replace(noise=1e-3)], proto, integrator=integrator, dt=dt,
                          record=("F",), record_every=0.5)
    assert mixed.features.noise
    b = mixed.run()
    assert np.array_equal(a.final_state[0], b.final_state[0])
    assert np.array_equal(a.series["F"][0], b.series["F"][0])
    assert a.stage_F_mean[0, 0] == b.stage_F_mean[0, 0]
    assert not np.array_equal(b.final_state[0], b.final_state[1])


def _noisy(seed=5, **kw):
    return tf.replicate(tf.Scene(particles=2, height=1.46, velocity=0.02, noise=1e-3, seed=seed, **kw), 2)


@pytest.mark.parametrize("integrator", ["rk4-event", "verlet"])
def test_same_bits_across_chunks_resume_and_ensemble_order(tmp_path, integrator):
    proto = tf.Protocol(t_end=20.0)
    dt = 1e-3 if integrator == "verlet" else None
    whole = tf.Simulation(_noisy(), proto, integrator=integrator, dt=dt).run()
    sim = tf.Simulation(_noisy(), proto, integrator=integrator, dt=dt)
    for stop in (777, 3001, 5555):
        sim.advance(stop)
    save_checkpoint(sim, str(tmp_path / "ck.npz"))
    resumed, _ = load_checkpoint(str(tmp_path / "ck.npz"))
    part = resumed.run()
    assert np.array_equal(part.final_state, whole.final_state)
    assert np.array_equal(part.stage_temperature, whole.stage_temperature)
    # replica 1 alone, and in front of another scene: the same bits (keyed by seed and stream)
    alone = tf.Simulation([_noisy()[1]], proto, integrator=integrator, dt=dt).run()
    assert np.array_equal(alone.final_state[0], whole.final_state[1])
    other = tf.Scene(particles=2, height=1.5, velocity=0.02, noise=1e-2, seed=99)
    swapped = tf.Simulation([other, _noisy()[1]], proto, integrator=integrator, dt=dt).run()
    assert np.array_equal(swapped.final_state[1], whole.final_state[1])
    another_seed = tf.Simulation(_noisy(seed=6), proto, integrator=integrator, dt=dt).run()
    assert not np.array_equal(another_seed.final_state[0], whole.final_state[0])


def test_same_bits_on_one_and_two_threads(tmp_path):
    common = ["--particles", "2", "--height", "1.46", "--velocity", "0.02", "--replicas", "3",
              "--noise", "1e-3", "--seed", "4", "--t-end", "20"]
    outs = []
    for threads in ("1", "2"):
        path = str(tmp_path / f"t{threads}.npz")
        done = cli(*common, "--threads", threads, "--output", path)
        assert done.returncode == 0, done.stderr
        outs.append(tf.load(path))
    assert np.array_equal(outs[0].final_state, outs[1].final_state)
    assert np.array_equal(outs[0].stage_F_mean, outs[1].stage_F_mean)
    assert len({tuple(row) for row in outs[0].final_state}) == 3  # three streams, three trajectories


@pytest.mark.parametrize("value", ["-1e-3", "nan", "inf"])
def test_bad_sigma_is_a_one_line_error(value):
    done = cli("--noise", value, "--t-end", "1")
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert "noise" in lines[-1] and "Traceback" not in done.stderr


def test_bad_scene_noise_parameters():
    with pytest.raises(ParameterError, match="noise"):
        tf.Scene(noise=float("nan"))
    with pytest.raises(ParameterError, match="noise_spin"):
        tf.Scene(noise=0.1, noise_spin=-1.0, rotation=True)
    with pytest.raises(ParameterError, match="stream"):
        tf.Scene(stream=-1)
    assert tf.Scene(noise=0.1, rotation=True).spin_noise == pytest.approx(0.1 / 0.425)
    assert tf.Scene(noise=0.1).spin_noise == 0.0


def test_json_reports_the_temperature():
    done = cli("--particles", "2", "--height", "1.5", "--noise", "5e-2,0", "--t-end", "10", "--json")
    assert done.returncode == 0, done.stderr
    reps = json.loads(done.stdout)["replicas"]
    noisy, quiet = (r["stages"][0]["temperature"] for r in reps)
    assert noisy > 3 * quiet > 0  # σ = 0.05: about 7x the deterministic motion's value
