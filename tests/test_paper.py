"""taifric paper: what the model really does (quick-mode experiments), and that the report
carries, for every claim of the paper, a measured value with its uncertainty and a verdict.

Physics checks run the quick mode of figs 1, 3, 9 (constant-v part), 11 once (module
fixture, ~1-2 min on 2 cores); the report check runs every figure at smoke size.
Tolerances are stated next to each assertion.
"""
import json
import os

import numpy as np
import pytest

from taifric.paper import analysis as A
from taifric.paper.cli import add_parser, run_paper, select


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("paper_quick"))
    # fig9's e-ramp (9c) is shrunk: it is not asserted here (its claims are checked in the report test)
    results, wall = run_paper("quick", "fig1,fig3,fig9,fig11", out, progress=False, figures=False,
                              overrides={"fig9": dict(e_max=0.002)})
    return {r.name: r for r in results}, out


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("paper_smoke"))
    results, wall = run_paper("smoke", None, out, progress=False, figures=True, noise_levels=())
    return results, out


def test_one_particle_h164_trapped_and_F_proportional_to_v(quick):
    d = quick[0]["fig1"].data
    m = (d["role"] == 0) & np.isclose(d["h"], 1.64)
    # trapped at the lower wall: |V/v| < 0.02 at every v
    assert np.all(np.abs(d["ratio"][m]) < 0.02), d["ratio"][m]
    v, F = d["v"][m], d["F"][m]
    F0, err, slope = A.extrapolate_zero(v, F, k=4)
    F02 = F[np.isclose(v, 0.02)][0]
    # F_0 ≈ 0: within 10 % of <F>(0.02); <F> ∝ v: small-v exponent 1 ± 0.25
    assert abs(F0) < 0.1 * F02, (F0, F02)
    b, be, _ = A.power_law(v[v <= 0.02], F[v <= 0.02])
    assert abs(b - 1) < 0.25, b


def test_nu_grows_as_h_falls(quick):
    d = quick[0]["fig1"].data
    o = np.argsort(d["nu_h"])
    assert np.all(np.diff(d["nu"][o]) < 0), (d["nu_h"][o], d["nu"][o])


def test_tangential_viscosity_with_rotation_gives_half_velocity(quick):
    d = quick[0]["fig9"].data
    m = d["eta_t"] > 0
    # V = v/2 within 0.02 v at every (h, v)
    assert np.all(np.abs(d["ratio"][m] - 0.5) < 0.02), d["ratio"][m]


def test_tangential_spring_F0_nonzero_without_rotation_zero_with(quick):
    d = quick[0]["fig11"].data
    for key, nonzero in (("a", True), ("b", False)):
        for h, kt, F0, err, scale in d[f"{key}_F0"]:
            if kt != 0.01:
                continue
            if nonzero:  # clearly nonzero: F_0 - 3σ > 0.1 <F>(0.02)
                assert F0 - 3 * err > 0.1 * scale, (h, F0, err, scale)
            else:  # ≈ 0: |F_0| < max(3σ, 0.1 <F>(0.02))
                assert abs(F0) < max(3 * err, 0.1 * scale), (h, F0, err, scale)


def test_static_friction_decreases_with_h_and_equals_Fm(quick):
    d = quick[0]["fig3"].data
    o = np.argsort(d["h"])
    assert np.all(np.diff(d["F_c"][o]) < 0), d["F_c"][o]
    # F_c = F_m within 5 %
    assert np.all(np.abs(d["F_c"] - d["F_m"]) <= 0.05 * d["F_m"]), (d["F_c"], d["F_m"])
    assert np.all(d["mu_s"] > 0)


def test_every_claim_has_value_uncertainty_and_verdict(smoke):
    results, out = smoke
    names = [r.name for r in results]
    assert names == select(None)
    n = 0
    for r in results:
        assert r.claims, r.name
        for c in r.claims:
            n += 1
            assert c["verdict"] in ("reproduces", "partly", "does not")
            assert c["ours"] and c["paper"] and c["rule"]
            # a measured value (or an explicit n/a) in the text, a numeric value or NaN
            assert isinstance(c["value"], float) and isinstance(c["err"], float)
            if c["verdict"] != "reproduces":
                assert c["reason"], c
        assert os.path.exists(os.path.join(out, f"{r.name}.png"))
        with np.load(os.path.join(out, "data", f"{r.name}.npz")) as z:
            params = json.loads(str(z["parameters"]))
            assert params["mode"] == "smoke"
            assert len(json.loads(str(z["claims"]))) == len(r.claims)
    assert n >= 30
    text = open(os.path.join(out, "REPORT.md")).read()
    assert "mode: **smoke**" in text and "wall time" in text
    assert text.count("\n| ") >= n


def test_every_claim_comes_from_its_figure_modules_registry(smoke):
    """A row is judged by a Claim its figure's module defines (taifric.paper.claims): its rule's
    text is that Claim's, so the report's rule and the verdict come from one object."""
    from taifric.paper import experiments as E
    results, _ = smoke
    for r in results:
        reg = E.claims_of(r.name)
        for c in r.claims:
            assert c["key"] in reg, (r.name, c["key"])
            assert c["fig"] == reg[c["key"]].fig or "{" in reg[c["key"]].fig


def test_fraction_identification_and_slips():
    assert A.identify_fraction(0.6667) == "2/3"
    assert A.identify_fraction(0.43) == "3/7"
    assert A.identify_fraction(0.0) == "0"
    assert A.identify_fraction(0.6) == "other"
    t = np.arange(0, 100, 0.1)
    X = np.where(t < 50, 0.0, 20.0) + 0 * t
    X = np.convolve(X, np.ones(5) / 5, mode="same")
    X[-3:] = 20.0
    ev = A.detect_slips(t, X, 0.08)
    assert len(ev) == 1 and abs(ev[0, 2] - 20) < 1e-9
    F0, err, slope = A.extrapolate_zero([0.01, 0.02, 0.03, 0.04], [1.0 + 2 * x for x in (0.01, 0.02, 0.03, 0.04)])
    assert abs(F0 - 1) < 1e-9 and abs(slope - 2) < 1e-9
    b, be, _ = A.power_law([0.1, 0.2, 0.4], [0.01, 0.04, 0.16])
    assert abs(b - 2) < 1e-9


def test_cli_registers_paper():
    import argparse
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="command")
    add_parser(sub)
    a = ap.parse_args(["paper", "--quick", "--only", "fig5,fig7", "--out", "x"])
    assert a.only == "fig5,fig7" and a.out == "x" and callable(a.func)
    from taifric.errors import ParameterError
    with pytest.raises(ParameterError):
        select("fig99")


def test_noisy_passes_have_their_own_report_and_the_main_report_compares(tmp_path):
    """fig5 at smoke size, noise-free and at σ = 1e-6, 1e-4: each noisy pass writes its own
    REPORT.md (saying its σ); the main report opens with the comparison table, every claim
    of fig5 in it with one verdict per condition."""
    out = str(tmp_path)
    results, _ = run_paper("smoke", "fig5", out, progress=False, figures=False, noise_levels=(1e-6, 1e-4))
    main = open(os.path.join(out, "REPORT.md")).read()
    assert "## Noise-free or the small-noise limit?" in main.split("- mode:")[0]
    assert "The paper's claims match **" in main
    for sigma in ("1e-06", "1e-04"):
        sub = open(os.path.join(out, "noise", sigma, "REPORT.md")).read()
        assert f"white noise σ = {float(sigma):g}" in sub
    table = main.split("| fig | claim | noise-free |")[1].split("\n\n")[0]
    assert sum(line.startswith("| 5") for line in table.splitlines()) == len(results[0].claims)
