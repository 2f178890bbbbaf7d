"""taifric.states on synthetic trajectories with known fractions, mirrors and lifetimes."""
import math

import numpy as np
import pytest

from taifric import states


def test_mirror_classes():
    assert states.mirror_class("2/3") == states.mirror_class("1/3") == "1/3|2/3"
    assert states.mirror_class("0") == states.mirror_class("1") == states.TRAPPED
    assert states.mirror_class("3/7") == "3/7|4/7"
    assert states.mirror_class("1/2") == "1/2"
    assert states.mirror_class("other") == "other"
    assert states.is_collision_state("1/3|2/3") and not states.is_collision_state("0|1")
    assert states.class_value("1/3|2/3") == pytest.approx(2 / 3)


def test_window_states_all_discs_must_agree():
    v = 0.02
    V = np.array([[2 / 3, 2 / 3], [1 / 3, 1 / 3], [0.0, 1.0], [0.5, 0.5], [0.9, 0.9], [np.nan, 0.0]]) * v
    assert states.window_states(V, v) == ["1/3|2/3", "1/3|2/3", "other", "1/2", "other", "n/a"]
    # within the tolerance: 0.675 is 2/3, 0.70 is not
    assert states.window_states(np.array([[0.675, 0.66]]) * v, v) == ["1/3|2/3"]
    assert states.window_states(np.array([[0.70, 0.70]]) * v, v) == ["other"]


def _markov(rng, n_windows, window, tau, classes, start):
    """A two-state trajectory with exponential lifetimes tau[c] (window-quantised), the
    state's sign (r or 1 - r) drawn afresh at every entry (mirrors are the same state)."""
    out = []
    c = start
    while len(out) < n_windows:
        stay = max(1, int(round(rng.exponential(tau[c]) / window)))
        fr = classes[c][rng.integers(len(classes[c]))]
        out += [fr] * stay
        c = 1 - c
    return out[:n_windows]


def test_fractions_lifetimes_and_survival_of_a_known_process():
    """States A = {1/3, 2/3} (τ = 400) and B = {0, 1} (τ = 1600), windows of 10: the time
    fractions are τ_A/(τ_A + τ_B) = 0.2 and 0.8, the lifetimes' 95 % intervals hold the true
    τ, the Kaplan–Meier curve of A at t = τ_A is e^-1, and mirrors count as one state."""
    rng = np.random.default_rng(3)
    window, W, R = 10.0, 2000, 40
    classes = [("1/3", "2/3"), ("0", "1")]
    tau = [400.0, 1600.0]
    fr = [_markov(rng, W, window, tau, classes, start=r % 2) for r in range(R)]
    V = np.array([[[float(eval(f))] * 2 for f in row] for row in fr]) * 0.01
    labels = states.window_states(V, 0.01)
    assert set(np.ravel(labels)) == {"1/3|2/3", "0|1"}
    occ = states.occupation(labels)
    late = slice(W // 2, None)  # after the start's memory
    assert np.mean(occ["1/3|2/3"][0][late]) == pytest.approx(0.2, abs=0.03)
    assert np.mean(occ["0|1"][0][late]) == pytest.approx(0.8, abs=0.03)
    table = states.lifetime_table(labels, window)
    for cls, t in (("1/3|2/3", tau[0]), ("0|1", tau[1])):
        life = table[cls]
        # window quantisation biases lifetimes by < window / 2
        assert life["lo"] <= t + window <= life["hi"] + window, (cls, life)
        assert life["tau"] == pytest.approx(t, rel=0.15)
    d, c = states.residences(labels, window)["1/3|2/3"]
    times, surv = states.kaplan_meier(d, c)
    at_tau = surv[np.searchsorted(times, tau[0], side="right") - 1]
    assert at_tau == pytest.approx(math.exp(-1), abs=0.05)
    assert np.all(np.diff(surv) <= 0) and surv[0] == 1.0


def test_a_state_that_never_ends_has_only_a_lower_bound():
    labels = [["1/3|2/3"] * 50 for _ in range(4)]  # 4 replicas, 500 t.u. each, no exit
    life = states.lifetime_table(labels, 10.0)["1/3|2/3"]
    assert life["exits"] == 0 and math.isinf(life["tau"]) and math.isinf(life["hi"])
    assert life["lo"] == pytest.approx(2000 / -math.log(0.025), rel=1e-6)  # 542 t.u.
    assert life["longest"] == 500.0


def test_poisson_interval_matches_garwood_tables():
    assert states.poisson_interval(0) == pytest.approx((0.0, 3.689), abs=1e-3)
    assert states.poisson_interval(1) == pytest.approx((0.0253, 5.572), abs=1e-3)
    assert states.poisson_interval(10) == pytest.approx((4.795, 18.39), abs=1e-2)


def test_censored_kaplan_meier():
    times, surv = states.kaplan_meier([10, 20, 20, 30], [False, False, True, True])
    # at 10: 1 of 4 exits -> 3/4; at 20: 1 of 3 at risk exits -> 1/2; 30 is censored
    assert list(times) == [0, 10, 20] and surv == pytest.approx([1, 0.75, 0.5])
