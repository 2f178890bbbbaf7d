"""taifric atlas: the CI grid end to end, and the verdict rules on synthetic summaries."""
import json
import math
import os
import re
import subprocess
import sys

import numpy as np

from taifric import atlas as A

ENV = dict(os.environ, PYTHONUNBUFFERED="1")


def cli(*args):
    return subprocess.run([sys.executable, "-m", "taifric.cli", "atlas", *args], capture_output=True, text=True,
                          env=ENV, timeout=600)


def test_test_grid_end_to_end_and_replot_is_identical(tmp_path):
    out = str(tmp_path / "atlas")
    done = cli("--test", "--out", out, "--threads", "2")
    assert done.returncode == 0, done.stderr
    text = open(os.path.join(out, "ATLAS.md")).read()
    head = text.splitlines()[:8]
    assert head[0].startswith("# taifric atlas")
    answer = json.load(open(os.path.join(out, "atlas.json")))["answer"]
    assert answer in ("YES", "NO", "UNDECIDED")
    assert any(re.match(rf"\*\*Answer \(rules 1–7[^*]*\): {answer}\b", line) for line in head)
    for name in ("phase_N2.png", "occupation_N2.png", "survival_N2.png", "friction_N2.png", "phase_N10-L10.png",
                 "lifetime_pooled.png", "survival_pooled.png"):
        assert os.path.getsize(os.path.join(out, name)) > 1000
    data = json.load(open(os.path.join(out, "atlas.json")))
    assert data["map_answer"] in ("YES", "NO", "UNDECIDED")
    assert any(re.match(rf"\*\*Map answer \(rules 1–6[^*]*\): {data['map_answer']}\b", line) for line in head)
    # the rotation variant is in the map; the follow-up block pools with the map (rule 7a)
    assert {p["variant"] for p in data["points"] if p["block"] == "N2"} == {"paper", "rotation"}
    pooled = {(p["variant"], p["v"], p["sigma"]): p for p in data["pooled"] if p["block"] == "N2"}
    follow = pooled[("paper", 0.02, 1e-4)]
    assert follow["blocks"] == ["N2", "N2-follow"] and follow["replicas"] == 3 and follow["duplicates"] == 0
    assert follow["record"] == 3 * 4 * 150.0  # 3 replicas × (at least 4) windows of 3/v = 150 t.u.
    # every (h, v, σ) point of the grid, with its replicas and the temperature measured
    n2 = [p for p in data["points"] if p["block"] == "N2"]
    assert len(n2) == 1 * 2 * 2 * 2 and all(p["replicas"] == 2 for p in n2)  # h × v × σ × variants
    quiet = {p["v"]: p["temperature"] for p in n2 if p["sigma"] == 0}
    assert all(math.isfinite(t) and t >= 0 for t in quiet.values())
    again = cli("--test", "--out", out, "--replot")
    assert again.returncode == 0, again.stderr
    assert open(os.path.join(out, "ATLAS.md")).read() == text


def test_bad_options_are_one_line_errors(tmp_path):
    done = cli("--test", "--out", str(tmp_path), "--replot")
    assert done.returncode == 2 and "--replot" in done.stderr and "Traceback" not in done.stderr
    for args, name in ((("--threads", "0"), "--threads"), (("--workers", "0"), "--workers"),
                       (("--workers", "2", "--scheduler", "tcp://127.0.0.1:1"), "--scheduler"),
                       (("--followup", "--only", "N2"), "--followup"), (("--followup",), "--followup"),
                       (("--only", "N3"), "--only")):
        done = cli("--test", *args, "--out", str(tmp_path))
        assert done.returncode == 2 and name in done.stderr and "Traceback" not in done.stderr, (args, done.stderr)
        assert len(done.stderr.strip().splitlines()) == 1


def test_dask_path_gives_the_same_bits_as_one_process():
    """A block (settled starts relaxed on the cluster too) through 2 local Dask workers equals
    the same block run in this process, bitwise."""
    from taifric import cluster, runtime
    runtime.ensure_init()
    block = A.Block("N2", 2, 2.0, (1.46,), (0.04,), (0.0, 1e-4), ("paper",), ("paper", "settled"), 1, 150.0)
    here = A.run_block(block)
    with cluster.connect(workers=2, threads=1, timeout=120) as client:
        there = A.run_block(block, client=client)
    assert len(here) == len(there) == 1
    for key in ("F", "T"):
        assert np.array_equal(here[0][key], there[0][key], equal_nan=True)
    assert here[0]["classes"] == there[0]["classes"] and here[0]["status"] == there[0]["status"]


def _run(block, classes, F, family="N2", v=0.01):
    R = len(classes)
    return dict(block=block, family=family, variant="paper", v=v, window=3 / v, classes=classes,
                F=[np.asarray(f, float) for f in F], T=[np.zeros(len(c)) for c in classes],
                replicas=[dict(h=1.46, sigma=1e-5, start="paper", seed=k) for k in range(R)], status=["ok"] * R)


def test_rule_7_pooling_duplicates_and_rare_classes():
    """Replicas of one point pool over the blocks of a family; one that repeats another's
    record bitwise over their common length counts once (the longer kept); a class seen once,
    ended, in < 1 % of the record is rare (set aside), one seen once but censored is not."""
    c, o = "1/3|2/3", "other"
    map_run = _run("N2", [[c, o, c, o], [o, o, c, c]], [[1, 2, 3, 4], [5, 6, 7, 8]])
    # the follow-up: replica 0 is map replica 0 run longer (same start and stream), replica 1 new
    long_rows = [[c, o, c, o] + [o] * 396, [o] * 199 + ["1/2"] + [o] * 200]
    follow = _run("N2-follow", long_rows, [[1, 2, 3, 4] + [9.0] * 396, np.arange(400.0) + 100])
    (p,) = A.pooled_points([map_run, follow])
    assert p["replicas"] == 3 and p["duplicates"] == 1 and p["blocks"] == ["N2", "N2-follow"]
    assert p["record"] == (400 + 4 + 400) * 300
    assert p["lifetimes"][c]["residences"] == 2 + 1  # the kept long replica's two, the map's second replica's one
    half = p["lifetimes"]["1/2"]
    assert half["residences"] == 1 and half["exits"] == 1 and half["hi"] > A.LONG_LIFE
    assert A.is_rare(half, p["record"])
    f0 = {("N2", "paper", 1.46, 1e-5, "1/2"): dict(F0=5.0, err=0.1, positive=True)}
    answer, long_lived, undecided, rare = A.verdict([p], f0)
    assert answer == "UNDECIDED" and [r["cls"] for r in undecided] == ["1/2"]
    answer, long_lived, undecided, rare = A.verdict([p], f0, rare_rule=True)
    assert [r["cls"] for r in rare] == ["1/2"] and not any(r["cls"] == "1/2" for r in undecided)
    # a lone residence still running at the end is judged by rule 2, never rare
    censored = dict(residences=1, exits=0, exposure=300.0)
    assert not A.is_rare(censored, 1e6)
    # and a lone ended one that holds >= 1 % of the record is not rare either
    assert not A.is_rare(dict(residences=1, exits=1, exposure=0.01 * 1e5), 1e5)


def _point(h, v, sigma, cls, lifetime, F, exits, exposure, block="N2", variant="paper"):
    return dict(block=block, variant=variant, h=h, v=v, sigma=sigma, window=3 / v, replicas=4, windows=10,
                occupation={cls: 1.0}, final={cls: 1.0}, F_class={cls: (F, 0.01 * F, 40)}, F_all=(F, 0.01 * F),
                temperature=0.0, lifetimes={cls: lifetime(exits, exposure)}, labels=[[cls] * 10] * 4, stopped=0)


def _life(exits, exposure):
    from taifric import states
    d = np.full(max(exits, 1), exposure / max(exits, 1))
    c = np.zeros(d.size, bool) if exits else np.ones(1, bool)
    return states.mean_lifetime(d, c)


def test_verdict_rules_on_synthetic_points():
    """A 2/3 class with friction that never ends over 4e4 t.u. → YES; the same class with
    ⟨F⟩ ∝ v → NO (no F_0 > 0); short residences → NO; too little exposure → UNDECIDED;
    h_c2 is the midpoint above the last h with F_0 > 0."""
    long_friction = [_point(1.46, v, 1e-5, "1/3|2/3", _life, 10.0 + v, 0, 4e4) for v in (0.01, 0.02, 0.03)]
    f0 = A.f0_table(long_friction)
    assert f0[("N2", "paper", 1.46, 1e-5, "1/3|2/3")]["positive"]
    assert A.verdict(long_friction, f0)[0] == "YES"
    viscous = [_point(1.46, v, 1e-5, "1/3|2/3", _life, 100 * v, 0, 4e4) for v in (0.01, 0.02, 0.03)]
    assert A.verdict(viscous, A.f0_table(viscous))[0] == "NO"
    short = [_point(1.46, v, 1e-5, "1/3|2/3", _life, 10.0, 30, 9000) for v in (0.01, 0.02)]
    assert A.verdict(short, A.f0_table(short))[0] == "NO"
    brief = [_point(1.46, v, 1e-5, "1/3|2/3", _life, 10.0, 0, 5000) for v in (0.01, 0.02)]
    assert A.verdict(brief, A.f0_table(brief))[0] == "UNDECIDED"
    # noise-free or large-noise points do not answer the small-noise question
    loud = [_point(1.46, v, 1e-2, "1/3|2/3", _life, 10.0, 0, 4e4) for v in (0.01, 0.02)]
    assert A.verdict(loud, A.f0_table(loud))[0] == "NO"
    grid = [_point(h, v, 0.0, "1/3|2/3" if h < 1.5 else "0|1", _life, (10.0 if h < 1.5 else 100 * v), 3, 3000)
            for h in (1.40, 1.46, 1.52) for v in (0.01, 0.02)]
    (h, err, pos), = A.h_c2(grid, A.f0_table(grid)).values()
    assert pos == [1.40, 1.46] and h == (1.46 + 1.52) / 2 and err == (1.52 - 1.46) / 2
