"""taifric atlas: the CI grid end to end, and the verdict rules on synthetic summaries."""
import json
import math
import os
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
    head = text.splitlines()[:6]
    assert head[0].startswith("# taifric atlas")
    answer = json.load(open(os.path.join(out, "atlas.json")))["answer"]
    assert answer in ("YES", "NO", "UNDECIDED")
    assert any(line.startswith(f"**Answer: {answer}") for line in head)
    for name in ("phase_N2.png", "occupation_N2.png", "survival_N2.png", "friction_N2.png", "phase_N10-L10.png"):
        assert os.path.getsize(os.path.join(out, name)) > 1000
    data = json.load(open(os.path.join(out, "atlas.json")))
    # every (h, v, σ) point of the grid, with its replicas and the temperature measured
    n2 = [p for p in data["points"] if p["block"] == "N2"]
    assert len(n2) == 1 * 2 * 2 and all(p["replicas"] == 2 for p in n2)
    quiet = {p["v"]: p["temperature"] for p in n2 if p["sigma"] == 0}
    assert all(math.isfinite(t) and t >= 0 for t in quiet.values())
    again = cli("--test", "--out", out, "--replot")
    assert again.returncode == 0, again.stderr
    assert open(os.path.join(out, "ATLAS.md")).read() == text


def test_bad_options_are_one_line_errors(tmp_path):
    done = cli("--test", "--out", str(tmp_path), "--replot")
    assert done.returncode == 2 and "--replot" in done.stderr and "Traceback" not in done.stderr
    done = cli("--test", "--threads", "0", "--out", str(tmp_path))
    assert done.returncode == 2 and "--threads" in done.stderr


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
