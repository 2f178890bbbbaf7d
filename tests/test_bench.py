"""The benchmark suite runs, and its peers solve the same problem as taifric.

No wall-clock assertions: only that the benchmark code runs at tiny sizes and that
every peer (NumPy, Numba, C, the Taichi prototype) reproduces taifric's <F> for the
same scene, start, integrator and dt to a relative 1e-12 (measured: ~1e-15, float64
round-off; the peers follow the engine's operation order).
"""
import argparse
import os
import subprocess
import sys
from importlib import resources

import numpy as np
import pytest

import taifric as tf
from taifric.bench import common
from taifric.bench.peers import c_ref, numba_ref, numpy_ref, problem_from_simulation

TOL = 1e-12


def _problem(integrator, replicas=3, n_steps=1200, dt=5e-4):
    sim = tf.Simulation(common.scenes(1, replicas), common.protocol_for(n_steps, dt), dt=dt,
                        integrator=integrator, chunk_steps=10 ** 9)
    prob = problem_from_simulation(sim)
    F = np.asarray(sim.run().F_mean, float)
    return prob, F


def _check(prob, F, state):
    Fp = prob.F_mean(state)
    assert np.all(np.isfinite(Fp))
    np.testing.assert_allclose(Fp, F, rtol=TOL, atol=0)


@pytest.mark.parametrize("integrator", ["rk4", "verlet"])
def test_numpy_peer_matches_taifric(integrator):
    prob, F = _problem(integrator, n_steps=600)
    _check(prob, F, numpy_ref.run(prob))


@pytest.mark.parametrize("integrator", ["rk4", "verlet"])
def test_numba_peer_matches_taifric(integrator):
    if not numba_ref.available():
        pytest.skip("numba not installed")
    prob, F = _problem(integrator)
    _check(prob, F, numba_ref.run(prob, threads=1))


@pytest.mark.parametrize("integrator", ["rk4", "verlet"])
@pytest.mark.parametrize("variant,simd", [("c", False), ("c-native", False), ("c-native", True)])
def test_c_peer_matches_taifric(integrator, variant, simd):
    if c_ref.load(variant) is None:
        pytest.skip(f"C reference unavailable: {c_ref.last_error}")
    prob, F = _problem(integrator, replicas=5)  # 5 replicas: the SIMD path pads a lane group
    _check(prob, F, c_ref.run(prob, threads=1, variant=variant, simd=simd))


@pytest.mark.parametrize("integrator", ["rk4", "verlet"])
@pytest.mark.parametrize("variant", ["registers", "flags", "table"])
def test_taichi_prototype_matches_taifric(integrator, variant):
    from taifric.bench import proto_kernel
    prob, F = _problem(integrator)
    _check(prob, F, proto_kernel.run(prob, sync=variant == "flags", table=variant == "table"))


def test_taichi_prototype_slots_matches_taifric():
    from taifric.bench import proto_kernel
    prob, F = _problem("rk4")
    _check(prob, F, proto_kernel.run_slots(prob))


def test_peer_problem_refuses_other_scenes():
    sim = tf.Simulation(tf.Scene(particles=2, height=1.46), tf.Protocol(t_end=0.01), dt=5e-4, integrator="rk4")
    with pytest.raises(ValueError):
        problem_from_simulation(sim)


def test_peers_job_runs_in_a_worker():
    """The worker path of the suite (fresh process, 1 thread) at a tiny size."""
    res = common.run_job("peers", dict(threads=1, integrator="verlet", dt=5e-4, replicas=[2], budget=200,
                                       min_steps=100, numpy_max_R=2, numpy_budget=100, repeat=1))
    row = res["rows"][0]
    assert row["taifric"]["ns"] > 0
    for name, d in row.items():
        if isinstance(d, dict) and "dF" in d:
            assert d["dF"] <= TOL, (name, d)


def test_workprecision_job_runs():
    res = common.run_job("workprecision", dict(threads=1, integrator="rk4-event", dts=[0.005, 0.0025],
                                               t_traj=0.4, t_long=2.0, avg_from=1.0, record_every=0.04))
    assert [r["dt"] for r in res["rows"]] == [0.005, 0.0025]
    for r in res["rows"]:
        assert r["long"]["status"] == "ok" and np.isfinite(r["long"]["F"])
        assert len(r["traj"]["pos"]) == len(r["traj"]["times"]) >= 10


def test_bench_subcommand_registers():
    from taifric import bench_cli
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    bench_cli.add_parser(sub)
    args = parser.parse_args(["bench", "--quick", "--out", "x", "--only", "peers"])
    assert args.quick and args.out == "x" and args.only == ["peers"] and callable(args.func)


@pytest.mark.parametrize("integrator", ["rk4", "verlet"])
def test_taichi_lanes_match_taifric(integrator):
    """Replicas in vector lanes (5 replicas: the last lane group is padded)."""
    from taifric.bench import proto_kernel
    prob, F = _problem(integrator, replicas=5)
    _check(prob, F, proto_kernel.run_lanes(prob, width=4))


def test_lanes_job_runs_unscalarized():
    """The lanes job initialises Taichi itself (real_matrix_scalarize=False) in a worker."""
    res = common.run_job("lanes", dict(threads=1, scalarize=False, integrators=["verlet"], dt={"verlet": 5e-4},
                                       replicas=[3], widths=[4], budget=300, min_steps=100, repeat=1))
    rows = {r["case"]: r for r in res["rows"]}
    assert "error" not in rows["Taichi lanes 4"], rows["Taichi lanes 4"]
    assert rows["Taichi lanes 4"]["dF"] <= TOL


def test_the_c_sources_ship_as_package_data():
    """taifric bench works from a wheel: the C peer's source resolves inside the package."""
    ref = resources.files("taifric.bench.peers") / "ref.c"
    assert ref.is_file() and "run_scalar" in ref.read_text()
    assert os.path.samefile(c_ref.source(), str(ref))


def test_benchmarks_shim_runs_the_packaged_suite():
    """`python -m benchmarks` (a checkout) is a shim for `python -m taifric.bench`: same parser."""
    for module in ("benchmarks", "taifric.bench"):
        out = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=60)
        assert out.returncode == 0 and "--only" in out.stdout and "workprecision" in out.stdout, out.stderr

