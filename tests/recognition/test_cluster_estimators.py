"""'ours, improved': founding-sample centre, Bayesian spread; the ridge lambda selection."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from streamosr_haptics.operators.recogniser.cluster_estimators import BayesianClusterer
from streamosr_haptics.operators.recogniser.regression import LAMBDAS, select_lambda


def _train(seed=0):
    rng = np.random.default_rng(seed)
    centres = rng.normal(0, 3, (5, 4))
    X = np.vstack([rng.normal(c, 0.3, (20, 4)) for c in centres])
    return X, np.repeat([f"k{i}" for i in range(5)], 20)


def test_centre_is_the_mean_of_the_real_points_and_spread_the_posterior():
    X, y = _train()
    cl = BayesianClusterer(beta=2.0, prior_strength=5.0, seed=0).fit(X, y)
    pts = np.array([[9.0, 9, 9, 9], [9.1, 9, 8.9, 9], [8.9, 9.2, 9, 9.1]])
    assert [cl.learn_one(p) for p in pts] == [0, 0, 0]
    c = cl.clusters_[0]
    np.testing.assert_allclose(c.mean, pts.mean(axis=0))
    s0 = np.maximum(cl.regression_.predict_var(pts[:1])[0], cl.var_floor_)
    var_n = (5.0 * s0 + ((pts - pts.mean(axis=0)) ** 2).sum(axis=0)) / (5.0 + 3)
    np.testing.assert_allclose(c.var, np.maximum(2.0 * var_n * (1 + 1 / 3), cl.var_floor_))
    assert c.eta == pytest.approx(chi2.ppf(40 / 41, 4))


# exact: the restored run repeats the same element-wise operations in the same order on the bits the state kept (no BLAS in this code: operators/recogniser/exact_linalg.py)
@pytest.mark.exact
def test_snapshot_restore_gives_the_same_labels_afterwards():
    X, y = _train()
    rng = np.random.default_rng(3)
    stream = np.vstack([rng.normal(m, 0.3, (10, 4)) for m in (8.0, -8.0)])[rng.permutation(20)]
    a = BayesianClusterer(seed=1).fit(X, y)
    for z in stream[:7]:
        a.learn_one(z)
    b = BayesianClusterer.from_state(a.to_state())
    assert isinstance(b, BayesianClusterer) and b.prior_strength == a.prior_strength
    assert [a.learn_one(z) for z in stream[7:]] == [b.learn_one(z) for z in stream[7:]]


def test_two_new_objects_like_the_known_ones_make_two_clusters():
    rng = np.random.default_rng(5)
    centres = rng.normal(0, 3, (8, 4))
    X = np.vstack([rng.normal(c, 0.3, (20, 4)) for c in centres[:6]])
    y = np.repeat([f"k{i}" for i in range(6)], 20)
    stream = np.vstack([rng.normal(c, 0.3, (12, 4)) for c in centres[6:]])
    cl = BayesianClusterer(seed=0).fit(X, y)
    labels = [cl.learn_one(z) for z in stream]
    assert len(set(labels[:12])) == 1 and len(set(labels[12:])) == 1 and labels[0] != labels[-1]


def test_bad_prior_strength():
    with pytest.raises(ValueError, match=r"setting 'prior_strength' must be a float > 0.0; got 0"):
        BayesianClusterer(prior_strength=0)


def test_select_lambda_returns_grid_values_and_needs_three_classes():
    X, y = _train()
    lam_mu, lam_var = select_lambda(X, y)
    assert lam_mu in LAMBDAS and lam_var in LAMBDAS
    with pytest.raises(ValueError, match="at least 3 classes"):
        select_lambda(X[:40], y[:40])
