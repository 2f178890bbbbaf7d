"""Property: whatever options and values a user types, `taifric simulate` ends with a documented
exit status and never a traceback, and a run that succeeds prints JSON that parses."""
import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from taifric import cli

GARBAGE = st.sampled_from(["abc", "", "nan", "inf", "-inf", "1e999", "-1", "0", "1,2,x", "--", "-3.5e-2", ","])
SMALL = st.floats(min_value=-0.5, max_value=2.0).map(repr)
COUNT = st.integers(min_value=-2, max_value=3).map(str)


def value(numbers):
    return st.one_of(numbers, GARBAGE)


OPTIONS = {
    "--particles": value(COUNT), "--replicas": value(COUNT), "--height": value(st.sampled_from(["1.46", "1.64", "0.2", "5"])),
    "--velocity": value(SMALL), "--box-length": value(st.sampled_from(["2", "3", "1.5"])), "--kt": value(SMALL),
    "--eta-t": value(SMALL), "--drive": st.sampled_from(["velocity", "force", "spring", "magic"]),
    "--force": value(SMALL), "--wall-mass": value(SMALL), "--spring": value(SMALL), "--perturb": value(SMALL),
    "--seed": value(COUNT), "--t-end": value(st.sampled_from(["0.5", "1", "2"])),
    "--average-from": value(st.sampled_from(["0", "0.2", "5"])), "--stage-duration": value(st.sampled_from(["0.5", "1"])),
    "--stage-discard": value(st.sampled_from(["0.1", "3"])), "--dt": value(st.sampled_from(["1e-3", "0.5", "-1e-3"])),
    "--integrator": st.sampled_from(["rk4-event", "rk4", "verlet", "euler"]), "--threads": value(COUNT),
    "--precision": st.sampled_from(["f64", "f16"]), "--record": st.sampled_from(["F", "F,gap", "nope", "position"]),
    "--record-every": value(st.sampled_from(["0.1", "0", "-1"])), "--checkpoint-every": value(SMALL),
    "--resume": st.sampled_from(["missing.npz", "."]), "--output": st.sampled_from(["out.npz", "/", "no/such/dir/x.npz"]),
}
FLAGS = ["--rotation", "--clamp", "--sweep", "--collisions", "--no-rotation", "--bogus-flag"]

argv_strategy = st.lists(
    st.one_of(st.tuples(st.sampled_from(sorted(OPTIONS))).flatmap(
        lambda k: OPTIONS[k[0]].map(lambda v: [k[0], v])), st.sampled_from(FLAGS).map(lambda f: [f])),
    max_size=6).map(lambda parts: [tok for part in parts for tok in part])


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(argv=argv_strategy)
def test_random_command_lines_end_in_a_documented_status(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    full = ["simulate", "--t-end", "1", *argv, "--json"]
    try:
        status = cli.main(full)
    except SystemExit as exc:  # argparse's one-line error
        status = exc.code
    out, err = capsys.readouterr()
    assert "Traceback" not in err, (full, err)
    assert status in (cli.EXIT_OK, cli.EXIT_BAD_INPUT, cli.EXIT_REPLICA_STOPPED, cli.EXIT_OUTPUT_MOVED), (full, err)
    if status == cli.EXIT_BAD_INPUT:
        lines = [l for l in err.splitlines() if l.strip() and not l.startswith("[Taichi]")]
        assert len(lines) == 1 and "error" in lines[0], (full, err)
    else:
        d = json.loads(out)
        assert len(d["replicas"]) >= 1
        assert all(("F_mean" in r and "stages" in r) for r in d["replicas"])
        if status == cli.EXIT_REPLICA_STOPPED:
            assert d["stopped"]
