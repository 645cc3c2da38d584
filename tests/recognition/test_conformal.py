"""Split-conformal and Mondrian novelty thresholds (operators/recogniser/conformal.py, gate.py)."""

from __future__ import annotations

import numpy as np
import pytest

from streamosr.errors import ConfigError
from streamosr.state import dumps_state, loads_state
from streamosr_haptics.operators.recogniser.conformal import (
    conformal_rank,
    conformal_threshold,
    mondrian_thresholds,
)
from streamosr_haptics.operators.recogniser.gate import NoveltyGate
from streamosr_haptics.operators.recognition.operators import NoveltyGateOperator


@pytest.mark.parametrize(("n", "eps", "k"), [(99, 0.05, 5), (19, 0.05, 1), (18, 0.05, 0),
                                             (9, 0.1, 1), (57, 0.01, 0), (0, 0.5, 0)])
def test_rank_is_floor_of_n_plus_one_times_epsilon(n, eps, k):
    assert conformal_rank(n, eps) == k


def test_threshold_is_the_kth_smallest_and_flags_an_unreachable_epsilon():
    s = np.random.default_rng(0).permutation(np.arange(1.0, 40.0))
    t = conformal_threshold(s, 0.1)
    assert (t.tau, t.rank, t.n, t.feasible) == (4.0, 4, 39, True)
    assert t.bound == pytest.approx(0.1)
    t = conformal_threshold(s[:5], 0.1)
    assert (t.tau, t.feasible) == (float(np.min(s[:5])), False)
    with pytest.raises(ValueError, match="at least one held-out score"):
        conformal_threshold(np.zeros(0), 0.1)
    with pytest.raises(ValueError, match=r"epsilon must be in \(0, 1\)"):
        conformal_threshold(s, 1.0)


def test_the_promise_holds_on_exchangeable_scores():
    """Mean false-novel rate over many calibration draws <= eps (up to Monte Carlo error)."""
    rng = np.random.default_rng(7)
    for eps in (0.05, 0.2):
        rates = []
        for _ in range(400):
            cal, new = rng.normal(size=49), rng.normal(size=200)
            rates.append(np.mean(new < conformal_threshold(cal, eps).tau))
        se = np.std(rates) / np.sqrt(len(rates))
        bound = conformal_rank(49, eps) / 50
        assert np.mean(rates) <= bound + 3 * se
        assert np.mean(rates) >= bound - 1 / 50 - 3 * se  # and not much below: it is tight


def test_mondrian_thresholds_are_per_class():
    y = np.array(["a"] * 19 + ["b"] * 4)
    s = np.concatenate([np.arange(19.0), 100 + np.arange(4.0)])
    ta, tb, tc = mondrian_thresholds(s, y, np.array(["a", "b", "c"]), 0.05)
    assert (ta.tau, ta.feasible) == (0.0, True)
    assert (tb.tau, tb.feasible) == (100.0, False)
    assert tc.tau == -np.inf and not tc.feasible


def _two_classes(seed: int = 0, n: int = 80) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = np.vstack([rng.normal(0, 1, (n, 3)), rng.normal(8, 0.3, (n, 3))])
    return X, np.array(["a"] * n + ["b"] * n)


def test_split_calibration_fits_the_model_without_the_held_out_rows():
    X, y = _two_classes()
    g = NoveltyGate(threshold="conformal", calibration="split", epsilon=0.1, seed=0).fit(X, y)
    assert g.model_.class_count_.tolist() == [60.0, 60.0]
    assert len(g.calibration_scores_) == 40
    assert g.tau_nov_ == np.sort(g.calibration_scores_)[conformal_rank(40, 0.1) - 1]
    # the held-out rows are those a refit on the rest does not see
    again = NoveltyGate(threshold="conformal", calibration="split", epsilon=0.1, seed=0).fit(X, y)
    assert again.tau_nov_ == g.tau_nov_
    other = NoveltyGate(threshold="conformal", calibration="split", epsilon=0.1, seed=1).fit(X, y)
    assert other.tau_nov_ != g.tau_nov_


def test_split_conformal_false_novel_rate_on_fresh_known_samples():
    rates = []
    for seed in range(30):
        X, y = _two_classes(seed, n=40)
        g = NoveltyGate(threshold="conformal", calibration="split", epsilon=0.2, seed=seed).fit(X, y)
        Xt, _ = _two_classes(1000 + seed, n=200)
        rates.append(1 - g.is_known(Xt).mean())
    se = np.std(rates) / np.sqrt(len(rates))
    assert np.mean(rates) <= 0.2 + 2 * se


def test_per_class_thresholds_bound_each_class_and_decide_with_any_class():
    X, y = _two_classes(3, n=60)
    g = NoveltyGate(threshold="conformal", calibration="split", epsilon=0.2, per_class=True,
                    seed=0).fit(X, y)
    assert np.isfinite(g.class_tau_).all() and g.feasible_
    ll = g.model_.class_log_likelihood(X)
    np.testing.assert_array_equal(g.is_known(X), (ll >= g.class_tau_[None]).any(axis=1))
    far = np.array([[40.0, 40, 40]])
    assert not g.is_known(far)[0]
    back = NoveltyGate.from_state(loads_state(dumps_state(g.to_state())))
    np.testing.assert_array_equal(back.is_known(X), g.is_known(X))
    np.testing.assert_array_equal(back.class_tau_, g.class_tau_)


def test_quantile_rule_stays_the_default_and_unchanged():
    X, y = _two_classes(4)
    g = NoveltyGate(seed=0).fit(X, y)
    assert g.threshold == "quantile"
    assert g.tau_nov_ == float(np.quantile(g.calibration_scores_, 0.05))


def test_bad_settings_are_named():
    with pytest.raises(ConfigError, match="setting 'threshold' must be one of 'quantile', 'conformal'"):
        NoveltyGate(threshold="cp")
    with pytest.raises(ConfigError, match=r"setting 'epsilon' must be a float in \(0.0, 1.0\); got 0.0"):
        NoveltyGate(epsilon=0.0)
    with pytest.raises(ConfigError, match=r"setting 'epsilon' must be a float in \(0.0, 1.0\); got 1.0"):
        NoveltyGate(epsilon=1.0)
    with pytest.raises(ConfigError, match="epsilon"):
        NoveltyGateOperator(epsilon=1.0)
    with pytest.raises(ConfigError, match="calibration"):
        NoveltyGateOperator(calibration="loo")
