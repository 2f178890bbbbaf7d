"""`taifric simulate`: the README's examples as written, JSON shape, one-line errors."""
import json
import os
import subprocess
import sys

import pytest

ENV = dict(os.environ, PYTHONUNBUFFERED="1")


def taifric(*args, check=True):
    out = subprocess.run([sys.executable, "-m", "taifric.cli", *args], capture_output=True, text=True,
                         env=ENV, timeout=600)
    if check and out.returncode != 0:
        raise AssertionError(f"exit {out.returncode}: {out.stderr}")
    return out


def test_single_stage_json():
    out = taifric("simulate", "--particles", "1", "--height", "1.64", "--velocity", "0.02",
                  "--t-end", "250", "--average-from", "50", "--json")
    d = json.loads(out.stdout)
    (rep,) = d["replicas"]
    assert rep["height"] == 1.64 and rep["particles"] == 1
    (stage,) = rep["stages"]
    assert set(stage) >= {"v", "t_start", "t_end", "F_mean", "N_mean", "mu", "V"}
    assert stage["t_end"] == 250 and stage["t_average_from"] == 50
    assert rep["F_mean"] == stage["F_mean"] and rep["mu"] == pytest.approx(rep["F_mean"] / rep["N_mean"])
    assert len(rep["V"]) == 1 and abs(rep["V"][0]) < 1e-6


def test_stepped_ramp_json():
    out = taifric("simulate", "--particles", "2", "--height", "1.46", "--velocity", "0.01,0.02,0.03",
                  "--stage-duration", "50", "--json")
    (rep,) = json.loads(out.stdout)["replicas"]
    assert [s["v"] for s in rep["stages"]] == [0.01, 0.02, 0.03]
    assert [s["t_start"] for s in rep["stages"]] == [0, 50, 100]
    assert rep["stages"][1]["t_average_from"] == 75      # second half of each stage
    assert rep["F_mean"] == rep["stages"][-1]["F_mean"]
    assert len(rep["V"]) == 2


def test_sweep_is_the_outer_product():
    out = taifric("simulate", "--particles", "1", "--height", "1.64,1.68", "--velocity", "0.01,0.05",
                  "--sweep", "--t-end", "100", "--json")
    reps = json.loads(out.stdout)["replicas"]
    assert [(r["height"], r["velocity"][0]) for r in reps] == [(1.64, 0.01), (1.64, 0.05), (1.68, 0.01), (1.68, 0.05)]


def test_drives_tangential_and_output_file(tmp_path):
    path = tmp_path / "r.npz"
    out = taifric("simulate", "--drive", "force", "--force", "20", "--wall-mass", "5", "--velocity", "0",
                  "--t-end", "20", "--kt", "42", "--eta-t", "8.39", "--rotation", "--replicas", "3",
                  "--perturb", "0.02", "--seed", "4", "--output", str(path), "--json")
    reps = json.loads(out.stdout)["replicas"]
    assert [r["stream"] for r in reps] == [0, 1, 2] and all(r["rotation"] for r in reps)
    import taifric as tf
    res = tf.load(str(path))
    assert res.parameters[2]["kt"] == 42.0 and res.run["integrator"] == "rk4-event"
    assert res.F_mean.tolist() == [r["F_mean"] for r in reps]
    out = taifric("simulate", "--drive", "spring", "--spring", "5", "--wall-mass", "5", "--velocity", "0.08",
                  "--t-end", "20")
    assert "replica" in out.stdout


@pytest.mark.parametrize("args, name", [
    (["--height", "0"], "height"),
    (["--height", "nan"], "height"),
    (["--dt", "-1"], "dt"),
    (["--dt", "0.5"], "dt"),
    (["--integrator", "euler"], "integrator"),
    (["--drive", "magic"], "drive"),
    (["--particles", "0"], "particles"),
    (["--replicas", "0"], "replicas"),
    (["--box-length", "1.5"], "box_length"),
    (["--velocity", "0.01,0.02", "--height", "1.6,1.7,1.8"], "scene lists"),
    (["--stage-discard", "5"], "stage_discard"),
    (["--stage-duration", "10", "--velocity", "0.01,0.02", "--t-end", "50"], "t_end"),
    (["--average-from", "200"], "average_from"),
    (["--kt", "-1"], "kt"),
    (["--threads", "0"], "threads"),
    (["--height", "1.0"], "height"),
])
def test_bad_input_is_one_line_with_status_2(args, name):
    base = ["simulate", "--t-end", "10"]
    out = taifric(*base, *args, check=False)
    assert out.returncode == 2
    lines = [l for l in out.stderr.splitlines() if not l.startswith("[Taichi]")]
    assert len(lines) == 1, out.stderr
    assert name in lines[0] and "Traceback" not in out.stderr


def test_argparse_errors_are_one_line_too():
    out = taifric("simulate", "--height", "abc", check=False)
    assert out.returncode == 2 and "Traceback" not in out.stderr
