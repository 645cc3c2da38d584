import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import norm
from sklearn.naive_bayes import GaussianNB

from streamosr.errors import ConfigError
from streamosr_haptics.operators.recogniser.gate import (
    GaussianClasses,
    NaiveBayesClassifier,
    NoveltyGate,
)
from streamosr_haptics.operators.recogniser.scaling import FeatureScaler


def _data(seed=0):
    rng = np.random.default_rng(seed)
    X = np.vstack([rng.normal(m, s, (30, 4)) for m, s in ((0.0, 1.0), (5.0, 0.5), (-4.0, 2.0))])
    y = np.repeat(["a", "b", "c"], 30)
    return X, y


def test_hand_checked_two_points_per_class():
    # class a: points 0 and 2 in every feature -> mean 1, var 1 (ddof=0); class b: 10, 12 -> 11, 1
    X = np.array([[0.0] * 4, [2.0] * 4, [10.0] * 4, [12.0] * 4])
    y = np.array(["a", "a", "b", "b"])
    g = GaussianClasses(var_smoothing=0.0).fit(X, y)
    x = np.array([[1.5, 1.0, 0.0, 2.0]])
    expect_a = norm.logpdf(x[0], 1.0, 1.0).sum()
    expect_b = norm.logpdf(x[0], 11.0, 1.0).sum()
    np.testing.assert_allclose(g.class_log_likelihood(x)[0], [expect_a, expect_b], rtol=1e-12)
    gate = NoveltyGate(tau_nov=-10.0, var_smoothing=0.0).fit(X, y)
    # mixture: ln(0.5 p(x|a) + 0.5 p(x|b))
    np.testing.assert_allclose(gate.score_samples(x), [np.logaddexp(expect_a, expect_b) + np.log(0.5)])
    gmax = NoveltyGate(tau_nov=-10.0, score="max", var_smoothing=0.0).fit(X, y)
    np.testing.assert_allclose(gmax.score_samples(x), [max(expect_a, expect_b)])


def test_matches_sklearn():
    X, y = _data()
    g = GaussianClasses().fit(X, y)
    nb = GaussianNB().fit(X, y)
    np.testing.assert_allclose(g.joint_log_likelihood(X), nb.predict_joint_log_proba(X), rtol=1e-10)
    clf = NaiveBayesClassifier().fit(X, y)
    assert (clf.predict(X) == nb.predict(X)).all()
    np.testing.assert_allclose(clf.predict_proba(X), nb.predict_proba(X), atol=1e-12)
    gate = NoveltyGate(tau_nov=0.0).fit(X, y)
    np.testing.assert_allclose(gate.score_samples(X), logsumexp(nb.predict_joint_log_proba(X), axis=1))


def test_known_iff_score_at_least_tau():
    X, y = _data()
    probe = np.array([[0.0] * 4, [40.0] * 4])
    s = NoveltyGate(tau_nov=0.0).fit(X, y).score_samples(probe)
    assert s[0] > s[1]
    at = NoveltyGate(tau_nov=float(s[0])).fit(X, y)
    assert at.is_known(probe).tolist() == [True, False]  # score == tau is known (>=)
    above = NoveltyGate(tau_nov=float(np.nextafter(s[0], np.inf))).fit(X, y)
    assert above.is_known(probe).tolist() == [False, False]


@pytest.mark.parametrize("rate", [0.05, 0.2])
def test_calibration_hits_target_rate_out_of_fold(rate):
    X, y = _data(1)
    g = NoveltyGate(target_novel_rate=rate, seed=3).fit(X, y)
    oof = g.calibration_scores_
    assert abs(np.mean(oof < g.tau_nov_) - rate) <= 1.0 / len(X)
    # out-of-fold scores are lower than in-sample ones: the cv threshold is lower
    tr = NoveltyGate(target_novel_rate=rate, calibration="train").fit(X, y)
    assert g.tau_nov_ < tr.tau_nov_
    # fresh known samples: about the target rate called novel
    Xn, yn = _data(2)
    assert abs(np.mean(~g.is_known(Xn)) - rate) < 0.1


def test_calibration_is_seeded():
    X, y = _data()
    assert NoveltyGate(seed=1).fit(X, y).tau_nov_ == NoveltyGate(seed=1).fit(X, y).tau_nov_


# exact: the restored run repeats the same element-wise operations in the same order on the bits the state kept (no BLAS in this code: operators/recogniser/exact_linalg.py)
@pytest.mark.exact
def test_snapshot_round_trip():
    X, y = _data()
    g = NoveltyGate().fit(X, y)
    h = NoveltyGate.from_state(g.to_state())
    assert h.tau_nov_ == g.tau_nov_
    np.testing.assert_array_equal(h.score_samples(X), g.score_samples(X))


@pytest.mark.parametrize("kw,match", [
    ({"score": "mean"}, "setting 'score' must be one of 'mixture', 'max'; got 'mean'"),
    ({"calibration": "grid"}, "setting 'calibration' must be one of 'cv', 'train', 'split'"),
    ({"target_novel_rate": 1.0}, r"setting 'target_novel_rate' must be a float in \[0.0, 1.0\); got 1.0"),
    ({"cv_folds": 1}, "setting 'cv_folds' must be an integer >= 2; got 1"),
])
def test_bad_settings(kw, match):
    with pytest.raises(ValueError, match=match):
        NoveltyGate(**kw)


def test_bad_training_input():
    with pytest.raises(ValueError, match="must be finite"):
        NoveltyGate().fit(np.array([[np.nan, 1, 1, 1], [1, 1, 1, 1]]), np.array(["a", "a"]))


def test_scaler_log_then_standardise():
    X = np.array([[10.0, 1.0, 0.2, 0.5], [1000.0, 100.0, 0.4, 0.7], [100.0, 10.0, 0.3, 0.6]])
    s = FeatureScaler().fit(X)
    Z = s.transform(X)
    np.testing.assert_allclose(Z.mean(axis=0), 0, atol=1e-12)
    np.testing.assert_allclose(Z.std(axis=0), 1)
    np.testing.assert_allclose(Z[:, 0], Z[:, 1])  # log10 spacing identical
    np.testing.assert_allclose(s.inverse_transform(Z), X)
    with pytest.raises(ValueError, match="finite and positive in stiffness, viscosity"):
        FeatureScaler().fit(np.array([[-1.0, 1, 1, 1]]))
    with pytest.raises(ConfigError, match=r"setting 'log_columns' must be some of .*\(unknown property 'mass'\)"):
        FeatureScaler(log_columns=("mass",))


def test_a_training_set_of_alike_rows_gives_finite_scores_not_nan():
    """GaussianNB's smoothing is var_smoothing x the largest feature variance: 0 when every
    row is alike (a calibration fold of one row), and its zero variances gave NaN scores and
    a NaN tau_nov. The floor keeps them finite; the row is its own class's best match."""
    import warnings

    X = np.array([[1.0, 2.0, 3.0, 4.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a log(0) or 0 / 0 is a RuntimeWarning
        g = GaussianClasses().fit(X, np.array(["a"]))
        ll = g.class_log_likelihood(np.vstack([X, X + 1.0]))
        gate = NoveltyGate(seed=0).fit(np.vstack([X, X, X + 0.5]), np.array(["a", "a", "b"]))
    assert g.epsilon_ > 0 and np.isfinite(ll).all() and ll[0, 0] > ll[1, 0]
    assert np.isfinite(gate.tau_nov_)
