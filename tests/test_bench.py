"""The benchmark suite runs, its peers solve the same problem as taifric, and an
independent C model (taifric/bench/peers/ref_model.c, written from MODEL.md) agrees with
the engine for pairs, tangential forces with rotation and rk4-event over whole wall periods.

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
from taifric.bench.peers import c_ref, jax_ref, numba_ref, numpy_ref, problem_from_simulation, warp_ref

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
@pytest.mark.parametrize("peer", ["warp", "jax"])
def test_warp_and_jax_peers_match_taifric(integrator, peer):
    module = {"warp": warp_ref, "jax": jax_ref}[peer]
    if not module.available():
        pytest.skip(f"{peer} not installed (pip install taifric[bench])")
    prob, F = _problem(integrator, replicas=3, n_steps=600)
    _check(prob, F, module.run(prob, threads=1))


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


@pytest.mark.parametrize("integrator,n,dt", [("verlet", 1, 5e-4), ("rk4-event", 2, 2.5e-3)])
def test_peers_job_runs_in_a_worker(integrator, n, dt):
    """The worker path of the suite (fresh process, 1 thread) at a tiny size; every peer present
    (rk4-event, N = 2: the C model with the perturbed starts of the ensemble) gives taifric's <F>."""
    res = common.run_job("peers", dict(threads=1, integrator=integrator, dt=dt, particles=n, replicas=[2], budget=200,
                                       min_steps=100, numpy_max_R=2, numpy_budget=100, repeat=1,
                                       peers=["C -O3", "NumPy", "C model (ref_model.c)", "taifric former engine"]))
    row = res["rows"][0]  # no JIT compiles (Numba, Warp, JAX); the former engine: one Taichi kernel
    assert row["taifric former engine"]["dF"] == 0.0  # the same bits as the register engine
    assert row["taifric"]["ns"] > 0
    if integrator == "rk4-event" and c_ref.load_model() is not None:
        assert "dF" in row["C model (ref_model.c)"]
    for name, d in row.items():
        if isinstance(d, dict) and "dF" in d:
            # the C model's events are located to |δ| < 1e-12 on either side of 0 (measured up to 7e-12)
            assert d["dF"] <= (MODEL_TOL_F if name.startswith("C model") else TOL), (name, d)


def test_workprecision_job_runs():
    res = common.run_job("workprecision", dict(threads=1, integrator="rk4-event", dts=[0.005, 0.0025],
                                               t_traj=0.4, t_long=2.0, avg_from=1.0, record_every=0.04))
    assert [r["dt"] for r in res["rows"]] == [0.005, 0.0025]
    for r in res["rows"]:
        assert r["long"]["status"] == "ok" and np.isfinite(r["long"]["F"])
        assert len(r["traj"]["pos"]) == len(r["traj"]["times"]) >= 10


@pytest.mark.parametrize("integrator, dt", [("verlet", 0.04 / 2 ** 6), ("rk4", 0.04 / 2 ** 5)])
def test_refcheck_c_schemes_match_taifric(integrator, dt):
    """The C series of the cost table (ref_model.c, plain schemes at fixed steps) integrates the
    scene taifric does: the same <F> (measured: bitwise equal), so their costs compare like for like."""
    from taifric.bench.peers import c_ref
    if c_ref.load_model("c") is None:
        pytest.skip(c_ref.last_error)
    horizon = dict(threads=1, t_long=4.0, avg_from=2.0)
    c = common.run_job("refcheck", dict(horizon, runs=[(integrator, dt)]))["rows"][0]
    t = common.run_job("workprecision", dict(horizon, integrator=integrator, dts=[dt], t_traj=0.2,
                                             record_every=0.04))["rows"][0]["long"]
    assert c["status"] == t["status"] == "ok"
    assert abs(c["F"] - t["F"]) <= 1e-12 * abs(t["F"])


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


# ---------------------------------------------------------------------------- the whole model against C
# An independent basis (issue 12): taifric/bench/peers/ref_model.c is written from MODEL.md, and the
# start, the window and every number below come from MODEL.md, not from the engine. Runs over three
# whole wall periods (v = 0.1: period 10; window t = 20-50). Tolerances: the operations match but not
# their order and contraction (Taichi's fast math), so the two differ by float64 round-off: measured
# <F> 8e-15 .. 1.2e-13 relative, <N> <= 8e-16, final states within 3.2e-14 (verlet with pairs,
# tangential forces and rotation: 4e-14 and 4.4e-15). We allow 1e-10 and 1e-9. The wrong moment of inertia (m r1^2) moves <F> by 2e-3 .. 8e-3 and the other lever by 8e-4.
# The scenes are non-chaotic: at h = 1.46 and 1.51 two discs amplify round-off to O(1) within 50 t.u.
# (measured), at h = 1.56 and 1.62 they do not; at 1.62 they collide across the box edge.
MODEL_TOL_F = 1e-10
MODEL_TOL_STATE = 1e-9
MODEL_V, MODEL_T0, MODEL_T1 = 0.1, 20.0, 50.0
KT, ETA_T = 0.01 * 0.42e4, 0.1 * 83.9       # Fig 11's K_t = 0.01 K; Fig 9's eta_t = 0.1 eta


def _model_start(n, h):
    """MODEL.md's starts: x1 = 1.05 (x2 = 2.102 for two discs, L = 2), y = h/2, v = (-0.05, -0.05)."""
    xs = [1.05, 2.102][:n]
    return np.array([[[x, h / 2] for x in xs]]), np.array([[[-0.05, -0.05]] * n])


MODEL_CASES = {
    # name: (N, h, integrator, dt, Scene extras)
    "pairs-event": (2, 1.62, "rk4-event", 2.5e-3, {}),
    "pairs-rk4": (2, 1.62, "rk4", 5e-4, {}),
    "tangential-rotation-event": (1, 1.64, "rk4-event", 2.5e-3, dict(kt=KT, eta_t=ETA_T, rotation=True)),
    "tangential-rotation-contact-lever": (1, 1.64, "rk4-event", 2.5e-3,
                                          dict(kt=KT, eta_t=ETA_T, rotation=True, lever="contact")),
    "pairs-tangential-rotation-event": (2, 1.62, "rk4-event", 2.5e-3, dict(kt=KT, eta_t=ETA_T, rotation=True)),
    "pairs-tangential-rotation-verlet": (2, 1.62, "verlet", 2.5e-4, dict(kt=KT, eta_t=ETA_T, rotation=True)),
}
_model_runs = {}


def _model_run(name):
    """(engine Result, the ModelProblem, C final state) of a MODEL_CASES entry (cached per session)."""
    if name not in _model_runs:
        from taifric.bench.peers import ModelProblem
        n, h, integ, dt, extra = MODEL_CASES[name]
        pos, vel = _model_start(n, h)
        scene = tf.Scene(particles=n, height=h, velocity=MODEL_V, initial=tf.InitialState.make(pos[0], vel[0]),
                         **extra)
        res = tf.Simulation(scene, tf.Protocol(t_end=MODEL_T1, average_from=MODEL_T0), dt=dt, integrator=integ,
                            record=("position", "gap") if n > 1 else (), record_every=0.01 if n > 1 else None).run()
        prob = ModelProblem(integ, pos, vel, dt, int(round(MODEL_T1 / dt)), int(round(MODEL_T0 / dt)), h, MODEL_V,
                            float(n), **extra)
        _model_runs[name] = (res, prob, c_ref.run_model(prob) if c_ref.load_model() else None)
    return _model_runs[name]


@pytest.mark.parametrize("name", list(MODEL_CASES))
def test_engine_matches_the_independent_c_model_over_whole_wall_periods(name):
    if c_ref.load_model() is None:
        pytest.skip(f"C reference unavailable: {c_ref.last_error}")
    res, prob, st = _model_run(name)
    n = prob.particles
    assert res.status[0] == "ok"
    np.testing.assert_allclose(res.F_mean[0], prob.F_mean(st)[0], rtol=MODEL_TOL_F, atol=0)
    np.testing.assert_allclose(res.N_mean[0], prob.N_mean(st)[0], rtol=MODEL_TOL_F, atol=0)
    engine_final = np.asarray(res.final_state[0][:6 * n], float).reshape(n, 6)  # layout: (x̃, y, vx, vy, θ, ω)
    np.testing.assert_allclose(engine_final, prob.particle_states(st)[0], rtol=0, atol=MODEL_TOL_STATE)
    if prob.integrator == "rk4-event":
        assert prob.substeps > prob.n_steps  # contact events were located (steps were split)
    if prob.rotation:
        assert np.max(np.abs(engine_final[:, 5])) > 1e-3  # the discs spin: the torques acted


def test_the_pair_scene_collides_across_the_box_edge():
    """The N = 2 cases test pair forces and the minimum image: the discs touch (d < 0), and
    they do so at least once while |x1 - x2| (wrapped into the box) exceeds L/2."""
    res, prob, _ = _model_run("pairs-event")
    gap = np.asarray(res.series["gap"][0], float)[:, 0]
    pos = np.asarray(res.series["position"][0], float)
    dx = np.mod(pos[:, 0] - 1.0, 2.0) - np.mod(pos[:, 2] - 1.0, 2.0)
    assert np.any(gap < 0)
    assert np.any((gap < 0) & (np.abs(dx) > 1.0))


def test_the_model_reference_tells_wrong_physics_apart():
    """The tolerance above is far below what a wrong engine would give: the C model with the
    moment of inertia m r1^2 (instead of m r1^2 / 2) or the other lever differs from the
    engine by more than 1e5 times MODEL_TOL_F."""
    import dataclasses
    if c_ref.load_model() is None:
        pytest.skip(f"C reference unavailable: {c_ref.last_error}")
    for name in ("tangential-rotation-event", "pairs-tangential-rotation-event"):
        res, prob, _ = _model_run(name)
        wrong = dataclasses.replace(prob, inertia=2 * prob.inertia)
        F_wrong = wrong.F_mean(c_ref.run_model(wrong))[0]
        assert abs(F_wrong - res.F_mean[0]) > 1e5 * MODEL_TOL_F * abs(res.F_mean[0]), name
    res, prob, _ = _model_run("tangential-rotation-event")
    other = dataclasses.replace(prob, lever="contact")
    F_other = other.F_mean(c_ref.run_model(other))[0]
    assert abs(F_other - res.F_mean[0]) > 1e5 * MODEL_TOL_F * abs(res.F_mean[0])


def test_startup_parts_cover_the_command_and_importtime_parses():
    """The start-up section walks every part of the command (one fresh process) and reads
    ``python -X importtime`` two levels deep."""
    from taifric.bench import startup
    parts = startup.run_parts()
    assert set(startup.PARTS) - {"python start"} <= set(parts)
    assert parts["ti.init"] > 0 and parts["import taichi"] > 0
    sample = ("import time: self [us] | cumulative | imported package\n"
              "import time:       100 |        100 |   numpy.core\n"
              "import time:       200 |        900 |   taichi\n"
              "import time:        50 |       1500 | taifric\n"
              "import time:        10 |         10 |     taichi.deep\n")
    assert startup.parse_importtime(sample) == [("taifric", 1.5e-3), ("↳ taichi", 9e-4), ("↳ numpy.core", 1e-4)]


def test_cuda_check_refuses_in_one_line_without_cuda(tmp_path):
    """python -m taifric.bench.cuda where no GPU is: one line, exit status 2, nothing written."""
    from taifric.bench import cuda
    if cuda.cuda_devices()[0] > 0:
        pytest.skip("a CUDA device is present")
    out = subprocess.run([sys.executable, "-m", "taifric.bench.cuda", "--out", str(tmp_path)], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 2
    assert len(out.stderr.strip().splitlines()) == 1 and "CUDA is not available" in out.stderr
    assert out.stdout == "" and not os.listdir(tmp_path)


def test_cuda_throughput_job_and_report_run_on_the_cpu():
    """The GPU script's job and report, exercised on the CPU at a tiny size: the first replicas'
    <F> of the larger ensemble equal those of the smaller one (bitwise: replica independence)."""
    from taifric.bench import cuda
    p = dict(integrator="rk4-event", particles=[1, 2], replicas=[3, 10], dt=cuda.DT, steps={"1": 40, "2": 40},
             check=cuda.CHECK, repeat=1, arch="cpu", threads=1)
    res = common.run_job("cuda_throughput", p)
    rows = {(r["N"], r["R"]): r for r in res["rows"]}
    for n in (1, 2):
        small, big = rows[(n, 3)], rows[(n, 10)]
        assert small["ok"] == 3 and big["ok"] == 10 and big["rate"] > 0
        assert len(big["F"]) == cuda.CHECK and big["F"][:3] == small["F"]
    for r in res["rows"]:
        r["dF"] = 0.0
    text = cuda.markdown(dict(skipped="test"), dict(gpu=res, cpu=res, steps=p["steps"]),
                         dict(gpu="none", cpu="cpu", engine="test", wall=0.0), quick=True)
    assert text.count("\n| 1 |") == 2 and text.count("\n| 2 |") == 2


def test_c_peers_are_skipped_with_a_one_line_note_without_a_compiler(tmp_path):
    """No cc, gcc or clang on PATH: the C rows say 'skipped' with the reason, the others still run."""
    res = common.run_job("peers", dict(threads=1, integrator="rk4", dt=5e-4, replicas=[2], budget=200, min_steps=100,
                                       numpy_max_R=2, numpy_budget=100, repeat=1,
                                       peers=["C -O3", "C model (ref_model.c)", "NumPy"]),
                         env={"PATH": str(tmp_path), "CC": ""})
    row = res["rows"][0]
    for name in ("C -O3", "C model (ref_model.c)"):
        assert row[name] == {"skipped": "no C compiler (cc, gcc, clang) on PATH"}
    assert row["NumPy"]["dF"] <= TOL


@pytest.mark.parametrize("integrator", ["rk4", "verlet"])
def test_runtime_loop_prototype_gives_the_c_models_bits(integrator):
    """bench/proto_runtime.py (particle loops at run time, one kernel for any N <= 16) integrates
    N discs with walls and pairs operation for operation as ref_model.c: bitwise equal final
    states for N = 3 and 5 (the pairs meet), so its ns compare like for like."""
    from taifric.bench import proto_runtime
    from taifric.bench.peers.scene import ModelProblem
    if c_ref.load_model("c") is None:
        pytest.skip(c_ref.last_error)
    rng = np.random.default_rng(3)
    for n in (3, 5):
        x = 1.0 + (np.arange(n) + 0.5) * 0.9 + rng.uniform(-0.05, 0.05, (2, n))
        positions = np.stack([x, 0.65 + rng.uniform(-0.05, 0.05, (2, n))], axis=2)
        velocities = rng.uniform(-0.5, 0.5, (2, n, 2))
        problem = ModelProblem(integrator, positions, velocities, 2e-3, 600, 300, 1.3, 0.03, float(n))
        final = proto_runtime.run(problem)
        assert np.all(np.isfinite(final))
        assert np.array_equal(final, c_ref.run_model(problem))


def test_a_partial_bench_run_says_which_cpu_made_each_section(tmp_path, monkeypatch):
    """`taifric bench --only X` keeps the other sections of the folder's earlier run: the
    provenance line names the CPU of each (the machine under a checkout can change between runs)."""
    import json
    from taifric.bench import startup, suite
    old = {"machine": {"cpu": "Some Other CPU", "taifric engine": "abc1234", "load": "0.1"}, "quick": False,
           "md": {"peers": "## Peers\n"}, "peers": {}}
    (tmp_path / "results.json").write_text(json.dumps(old))
    monkeypatch.setattr(startup, "section", lambda quick=False: ("## Start-up\n", {"rows": []}))
    suite.run_all(out=str(tmp_path), only=["startup"])
    text = (tmp_path / "RESULTS.md").read_text()
    line = next(l for l in text.splitlines() if l.startswith("Sections and the run"))
    here = suite.common.machine().get("cpu", "?")
    assert "peers: abc1234, load 0.1, earlier run, Some Other CPU" in line
    assert f"startup: " in line and line.rstrip(".").endswith(here)
    assert json.loads((tmp_path / "results.json").read_text())["provenance"]["startup"]["cpu"] == here


def test_the_many_disc_two_thread_table_times_both_paths_in_one_process(tmp_path):
    """`python -m taifric.bench.layer --threads --two-threads` at a tiny size: one two-thread
    process runs the replicas path and march (two tasks) on the same scene, and the table row
    holds both paths' positive wall times, their ratio as the speed-up, and the process's."""
    import json
    from taifric.runtime import available_cores
    if available_cores() < 2:
        pytest.skip("needs two CPU threads")
    out = tmp_path / "LAYER.md"
    done = subprocess.run([sys.executable, "-m", "taifric.bench.layer", "--threads", "--two-threads", "--sizes", "400",
                           "--budget", "2e4", "--rounds", "2", "--repeat", "1", "--out", str(out)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    table = (tmp_path / "LAYER-TWO-THREADS.md").read_text()
    assert "Errors" not in table, table
    row = next(line for line in table.splitlines() if line.startswith("| 400 |"))
    replicas, march, speed_up, cpu_ratio, each = (c.strip() for c in row.strip("|").split("|")[1:])
    assert float(replicas) > 0 and float(march) > 0 and float(cpu_ratio) > 0
    assert float(speed_up) == pytest.approx(float(replicas) / float(march), abs=0.01) and each == speed_up
    (run,) = json.loads((tmp_path / "LAYER-TWO-THREADS.json").read_text())
    assert run["threads"] == 2 and run["tasks"] == 2 and run["steps"] > 0


def test_the_many_disc_kernel_ab_runs_both_kernel_sets_on_one_simulation(tmp_path):
    """`python -m taifric.bench.layer_ab OLD_TREE` with this checkout as the old tree: every row
    (normal and tangential forces, one and two threads) has both timings and the same bits (the
    same kernels), and a tree without kernels is a one-line error."""
    from taifric.bench import layer_ab
    out = tmp_path / "AB.md"
    cmd = [sys.executable, "-m", "taifric.bench.layer_ab"]
    done = subprocess.run(cmd + [layer_ab.REPO, "--sizes", "300", "--rounds", "1", "--repeat", "1", "--budget", "3e4",
                                 "--out", str(out)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = [line for line in out.read_text().splitlines() if line.startswith("| 300 |")]
    assert len(rows) == (3 if os.cpu_count() >= 2 else 2)
    for row in rows:
        _, forces, threads, old, now, ratio, same, _ = (c.strip() for c in row.strip("|").split("|"))
        assert float(old) > 0 and float(now) > 0 and same == "yes", row
    bad = subprocess.run(cmd + [str(tmp_path)], capture_output=True, text=True)
    assert bad.returncode == 2 and "OLD_TREE" in bad.stderr and "Traceback" not in bad.stderr


def test_the_many_disc_spin_table_counts_march_barriers_in_each_launch(tmp_path):
    """`python -m taifric.bench.layer --threads --spins` at a tiny size: launches of both paths in one
    two-thread process; the row's barrier shares (wall, A, L, E, S) add up to 1 and every launch was
    counted."""
    from taifric.runtime import available_cores
    if available_cores() < 2:
        pytest.skip("needs two CPU threads")
    out = tmp_path / "LAYER.md"
    done = subprocess.run([sys.executable, "-m", "taifric.bench.layer", "--threads", "--spins", "--sizes", "400",
                           "--budget", "2e4", "--rounds", "3", "--out", str(out)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    row = next(line for line in (tmp_path / "LAYER-SPINS.md").read_text().splitlines() if line.startswith("| 400 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "3" and float(cells[2]) > 0 and cells[-1].endswith("of 3")
    shares = [float(c) for c in cells[5:10]]
    assert min(shares) >= 0 and sum(shares) == pytest.approx(1.0, abs=0.03)


def test_fastcache_toy_runs_on_taichi_twice_from_its_cache_and_options_are_checked(tmp_path):
    """python -m taifric.bench.fastcache: the Taichi 1.7 variant of its toy (tiny) runs, the second
    process from the offline cache the first wrote, with the same result; bad options are one line."""
    from taifric.bench import fastcache
    script = fastcache.write_toy(str(tmp_path), 0, calls=2)
    cold = fastcache.run_toy(sys.executable, script)
    warm = fastcache.run_toy(sys.executable, script)
    assert os.listdir(tmp_path / "cache0")
    assert warm["x"] == cold["x"] and 0.99 < warm["x"] < 1.0          # x'' = -x + ... from x = 1, v = 0
    assert all(warm[k] > 0 for k in ("imports", "init", "first_call", "total"))
    for argv, name in ((["--gstaichi-python", str(tmp_path / "none")], "--gstaichi-python"),
                       (["--gstaichi-python", sys.executable, "--repeat", "0"], "--repeat")):
        out = subprocess.run([sys.executable, "-m", "taifric.bench.fastcache", *argv], capture_output=True, text=True,
                             timeout=60)
        assert out.returncode == 2 and name in out.stderr and out.stdout == ""
