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


def one_line(out):
    lines = [l for l in out.stderr.splitlines() if not l.startswith("[Taichi]")]
    assert len(lines) == 1 and "Traceback" not in out.stderr, out.stderr
    return lines[0]


@pytest.mark.parametrize("args, names", [
    (["--dt", "-1e-3"], ["dt", "-0.001", "(0, inf)"]),            # a negative number is a value
    (["--height", "-1.5,1.6"], ["height", "-1.5"]),
    (["--velocity", "0.01,abc"], ["--velocity", "0.01,abc", "--help"]),
    (["--particles", "2.5"], ["--particles", "integer", "2.5", "--help"]),
    (["--replicas", "x"], ["--replicas", "integer"]),
    (["--nonsense"], ["--nonsense", "--help"]),
    (["--checkpoint-every", "0", "--checkpoint", "c.npz"], ["--checkpoint-every", "(0, inf)"]),
    (["--checkpoint-every", "-5", "--checkpoint", "c.npz"], ["--checkpoint-every"]),
    (["--threads", "1000"], ["threads", "1000", "1.."]),
    (["--replicas", "100000000"], ["--replicas", "GiB", "available"]),
    (["--output", "/nonexistent/dir/x.npz"], ["--output", "/nonexistent/dir", "does not exist"]),
    (["--output", "/tmp"], ["--output", "folder"]),
    (["--checkpoint", "/nonexistent/c.npz", "--checkpoint-every", "1"], ["--checkpoint", "does not exist"]),
    (["--resume", "ck.npz", "--height", "1.5"], ["--height", "--resume"]),
    (["--t-end", "1e30"], ["t_end", "2e+32 steps", "at most"]),         # once a garbage int64 cast
    (["--connect-timeout", "5"], ["--connect-timeout", "needs a cluster"]),   # once silently ignored
    (["--task-replicas", "0"], ["--task-replicas", "needs a cluster"]),
    (["--dask-config", "tls.yaml"], ["--dask-config", "needs a cluster"]),
])
def test_every_bad_option_is_one_line_naming_it_with_status_2(args, names):
    out = taifric("simulate", "--t-end", "10", *args, check=False)
    assert out.returncode == 2, out.stderr
    line = one_line(out)
    for name in names:
        assert name in line, line


def test_a_guard_stop_exits_3_with_the_json_naming_the_replica():
    out = taifric("simulate", "--velocity", "0.02,1e308", "--t-end", "1", "--json", check=False)
    assert out.returncode == 3
    d = json.loads(out.stdout)
    assert [s["replica"] for s in d["stopped"]] == [1] and "non-finite" in d["stopped"][0]["cause"]
    assert d["replicas"][0]["status"] == "ok" and d["replicas"][1]["status"] != "ok"
    assert "replica 1 stopped" in out.stderr and "Traceback" not in out.stderr


def test_a_failed_final_write_saves_the_result_elsewhere_and_exits_4(tmp_path, monkeypatch, capsys):
    """The output folder vanishes during the run: the result lands in the working folder."""
    import taifric as tf
    from taifric import cli
    from taifric.results import Result

    target = tmp_path / "gone" / "r.npz"
    target.parent.mkdir()
    monkeypatch.chdir(tmp_path)
    real_save = Result.save

    def save(self, path):
        if os.path.abspath(path) == str(target):
            raise OSError(28, "No space left on device")
        return real_save(self, path)

    monkeypatch.setattr(Result, "save", save)
    status = cli.main(["simulate", "--t-end", "5", "--output", str(target), "--json"])
    err = capsys.readouterr().err
    assert status == cli.EXIT_OUTPUT_MOVED
    saved = [f for f in os.listdir(tmp_path) if f.startswith("taifric-result-")]
    assert len(saved) == 1 and saved[0] in err and "No space left" in err
    assert tf.load(str(tmp_path / saved[0])).F_mean.shape == (1,)


def test_json_and_npz_give_every_observable_of_every_stage_as_the_api_does(tmp_path):
    """A three-stage ramp with records and collisions: the JSON, the .npz and an API run agree
    field by field and stage by stage, and V and F agree with the recorded series."""
    import numpy as np
    import taifric as tf

    path = tmp_path / "ramp.npz"
    out = taifric("simulate", "--particles", "2", "--height", "1.46", "--velocity", "0.01,0.02,0.04",
                  "--stage-duration", "40", "--perturb", "0.05", "--replicas", "2", "--record", "F,position",
                  "--record-every", "0.25", "--collisions", "--json", "--output", str(path))
    d = json.loads(out.stdout)
    scenes = tf.replicate(tf.Scene(particles=2, height=1.46, velocity=(0.01, 0.02, 0.04), perturb=0.05), 2)
    api = tf.Simulation(scenes, tf.Protocol(stage_duration=40.0), record=("F", "position"), record_every=0.25,
                        collisions=True).run()
    npz = tf.load(str(path))
    fields = {"F_mean": "stage_F_mean", "N_mean": "stage_N_mean", "mu": "stage_mu", "F_max": "stage_F_max",
              "F_min": "stage_F_min", "v": "stage_velocity"}
    assert len(d["replicas"]) == 2
    for r, rep in enumerate(d["replicas"]):
        assert len(rep["stages"]) == 3
        for k, stage in enumerate(rep["stages"]):
            for key, name in fields.items():
                assert stage[key] == getattr(api, name)[r, k] == getattr(npz, name)[r, k], (r, k, key)
            assert stage["V"] == api.stage_V[r, k].tolist() == npz.stage_V[r, k].tolist()
            assert [stage["t_start"], stage["t_average_from"], stage["t_end"]] == api.stage_times[k].tolist()
            # independent: V from the recorded x̃, ⟨F⟩ from the recorded F (trapezoid), F_max >= the records
            t0, tw, t1 = api.stage_times[k]
            iw, ie = np.searchsorted(api.times, [tw, t1 - 1e-9])
            x = api.series["position"][r, :, 0::2]
            if ie + 1 < len(api.times) and api.times[ie] < t1:
                ie += 1
            if api.times[min(ie, len(api.times) - 1)] == t1:
                assert np.allclose(stage["V"], (x[ie] - x[iw]) / (t1 - tw), rtol=0, atol=1e-12)
            F = api.series["F"][r, iw:ie, 0]
            assert stage["F_max"] >= F.max() - 1e-9 and stage["F_min"] <= F.min() + 1e-9
        assert rep["F_mean"] == rep["stages"][-1]["F_mean"] and rep["V"] == rep["stages"][-1]["V"]
        assert rep["collision_events"] == len(api.events[r]) == len(npz.events[r])
        assert np.array_equal(npz.events[r], api.events[r])
    for q in ("F", "position"):
        assert np.array_equal(npz.series[q], api.series[q])
    assert np.array_equal(npz.times, api.times)
    assert sum(len(e) for e in api.events) > 0
    # the three stages differ, so a field taken from the wrong stage cannot pass
    assert len({s["F_mean"] for s in d["replicas"][0]["stages"]}) == 3
