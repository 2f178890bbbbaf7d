"""Runtime: precision and threads are per process (subprocesses here)."""
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import taifric as tf

_SCRIPT = textwrap.dedent("""
    import sys, numpy as np, taifric as tf
    tf.init(precision=sys.argv[1])
    scenes = tf.sweep(tf.Scene(particles=1), height=[1.6, 1.64], velocity=[0.02, 0.05])
    res = tf.Simulation(scenes, tf.Protocol(t_end=150, average_from=50), record=("F",), record_every=1).run()
    np.save(sys.argv[2], np.stack([res.F_mean, res.N_mean]))
    print(res.status, res.series["F"].dtype)
""")


def test_float32_runs_and_agrees_on_the_normal_force(tmp_path):
    """float32 is fine for ⟨N⟩ (1e-3) but not for the small residual ⟨F⟩ (measured 70 % off
    at v = 0.02, README): it is a speed option, not a default."""
    out = {}
    for prec in ("f64", "f32"):
        path = tmp_path / f"{prec}.npy"
        subprocess.run([sys.executable, "-c", _SCRIPT, prec, str(path)], check=True, capture_output=True)
        out[prec] = np.load(path)
    assert np.all(np.isfinite(out["f32"]))
    assert np.allclose(out["f32"][1], out["f64"][1], rtol=1e-3)


def test_init_twice_with_other_settings_is_refused():
    tf.init()  # same settings: fine
    with pytest.raises(tf.ParameterError, match="init"):
        tf.init(precision="f32")
    with pytest.raises(tf.ParameterError, match="arch"):
        tf.init(arch="metal")
