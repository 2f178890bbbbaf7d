"""Claims as data (taifric.paper.claims): a verdict flips exactly where a value crosses its
threshold, the rule's text shows the threshold of the same object, and every figure module
registers the claims it judges (checked on a smoke run of every figure in tests/test_paper.py's
fixture style, here on the registries and a few synthetic judgements: no simulation)."""
import math

import pytest

from taifric.paper import claims as C
from taifric.paper import experiments as E


def _claim(rule):
    return C.Claim("k", "1x", "a claim", "paper", rule)


def test_verdict_flips_where_the_value_crosses_the_threshold():
    pv = C.Q("pv", "correlation")
    c = _claim(C.Rule(pv > 0.99, partly=pv > 0.9))
    eps = 1e-12
    assert c.judge("", 0, pv=0.99 + eps)["verdict"] == "reproduces"
    assert c.judge("", 0, pv=0.99)["verdict"] == "partly"          # strict: the threshold itself fails
    assert c.judge("", 0, pv=0.9 + eps)["verdict"] == "partly"
    assert c.judge("", 0, pv=0.9)["verdict"] == "does not"
    assert c.judge("", 0, pv=math.nan)["verdict"] == "does not"   # a missing measurement never reproduces


def test_intercept_rules_flip_at_max_3sigma_and_tenth_of_the_scale():
    zero = _claim(C.Rule(C.zero_rule()))
    nonzero = _claim(C.Rule(C.nonzero_rule()))
    # |F_0| <= max(3σ, 0.1 scale): scale 10 → 1; σ = 0.5 → 1.5 wins
    assert zero.judge("", 0, **C.intercept_values(1.0, math.nan, 10.0))["verdict"] == "reproduces"
    assert zero.judge("", 0, **C.intercept_values(1.0 + 1e-9, math.nan, 10.0))["verdict"] == "does not"
    assert zero.judge("", 0, **C.intercept_values(1.5, 0.5, 10.0))["verdict"] == "reproduces"
    assert zero.judge("", 0, **C.intercept_values(-1.5 - 1e-9, 0.5, -10.0))["verdict"] == "does not"
    # F_0 − 3σ > 0.1 scale (σ unknown: 0)
    assert nonzero.judge("", 0, **C.intercept_values(2.5 + 1e-9, 0.5, 10.0))["verdict"] == "reproduces"
    assert nonzero.judge("", 0, **C.intercept_values(2.5, 0.5, 10.0))["verdict"] == "does not"
    assert nonzero.judge("", 0, **C.intercept_values(1.0 + 1e-9, math.nan, 10.0))["verdict"] == "reproduces"


def test_rule_text_is_written_from_the_same_thresholds():
    for name in E.FIGURES:
        for key, claim in E.claims_of(name).items():
            rule = claim.rule
            for number in rule.constants():
                assert C._num(number) in rule.text(_Params()), (name, key, number)


class _Params(dict):
    """Every placeholder of a rule's text filled with a stand-in."""

    def __missing__(self, key):
        return 1.0


def test_a_changed_threshold_changes_both_verdict_and_text():
    x = C.Q("x", "x")
    a, b = _claim(C.Rule(x < 0.2)), _claim(C.Rule(x < 0.25))
    ra, rb = a.judge("", 0, x=0.22), b.judge("", 0, x=0.22)
    assert (ra["verdict"], rb["verdict"]) == ("does not", "reproduces")
    assert "0.2" in ra["rule"] and "0.25" in rb["rule"] and "0.25" not in ra["rule"]


def test_quantifiers_and_conditions():
    e = C.Q("e", "e")
    near = abs(e - C.Q("paper", "paper")) <= C.largest(2 * C.Q("err", "σ"), 0.002)
    c = _claim(C.Rule(C.every(near, "rows", "h"), partly=C.some(near, "rows", "h")))
    rows = [dict(e=0.050, paper=0.051, err=0.0), dict(e=0.05, paper=0.06, err=0.001)]
    assert c.judge("", 0, rows=rows)["verdict"] == "partly"
    assert c.judge("", 0, rows=rows[:1])["verdict"] == "reproduces"
    assert c.judge("", 0, rows=[])["verdict"] == "does not"     # no row: nothing was shown
    assert "at every h" in c.rule.text() and "partly: at some h" in c.rule.text()
    s = C.Q("state", "state")
    m = _claim(C.Rule(s.isin(("2/3", "1/3"))))
    assert m.judge("", 0, state="1/3")["verdict"] == "reproduces"
    assert m.judge("", 0, state="1/2")["verdict"] == "does not"
    assert "{2/3, 1/3}" in m.judge("", 0, state="x")["rule"]


def test_reasons_and_fixed_verdicts():
    x = C.Q("x", "x")
    c = C.Claim("k", "1", "t", "p", C.Rule(x > 1), reasons={"does not": "x was {x:g}"})
    assert c.judge("", 0, x=0.5)["reason"] == "x was 0.5"
    assert c.judge("", 0, x=2)["reason"] == ""
    d = C.Claim("k", "1", "t", "p", C.Rule(x > 1))
    assert d.judge("", 0, x=0)["reason"] == "fails: x > 1"
    f = C.Claim("k", "1", "t", "p", C.Rule(fixed="partly", note="diagnostic"), reasons={"partly": "why"})
    row = f.judge("", 0)
    assert (row["verdict"], row["reason"], row["rule"]) == ("partly", "why", "diagnostic")
    with pytest.raises(AssertionError):
        C.Rule(fixed="maybe", note="")


def test_every_figure_module_registers_its_claims():
    for name in E.FIGURES:
        reg = E.claims_of(name)
        assert reg, name
        assert all(isinstance(c, C.Claim) and c.key == k for k, c in reg.items())
