"""The recogniser's parts take their settings from one ``Param`` table each, and a part
used before ``fit`` is a programmer's mistake (``NotFittedError``), never "bad input"."""

from __future__ import annotations

import numpy as np
import pytest

from streamosr.errors import NotFittedError
from streamosr_haptics.operators.recogniser.cluster_estimators import BayesianClusterer
from streamosr_haptics.operators.recogniser.clusterer import CLUSTERER_PARAMS, OnlineClusterer
from streamosr_haptics.operators.recogniser.gate import (
    GATE_PARAMS,
    GaussianClasses,
    NaiveBayesClassifier,
    NoveltyGate,
)
from streamosr_haptics.operators.recogniser.promotion import AutoPromotion
from streamosr_haptics.operators.recogniser.regression import ClusterRegression
from streamosr_haptics.operators.recogniser.scaling import FeatureScaler

X1 = np.zeros((1, 4))


@pytest.mark.parametrize("use", [
    lambda: NoveltyGate().score_samples(X1),
    lambda: NoveltyGate().promote(X1, "new"),
    lambda: NaiveBayesClassifier().predict(X1),
    lambda: NaiveBayesClassifier().predict_proba(X1),
    lambda: GaussianClasses().class_log_likelihood(X1),
    lambda: OnlineClusterer().learn_one(X1[0]),
    lambda: OnlineClusterer().predict_one(X1[0]),
    lambda: BayesianClusterer().new_cluster_parameters(X1[0]),
    lambda: ClusterRegression().predict_mean(X1),
    lambda: FeatureScaler().transform(X1),
])
def test_use_before_fit_is_not_fitted_error(use):
    with pytest.raises(NotFittedError, match="is not fitted yet; call fit"):
        use()


def test_defaults_come_from_the_tables():
    gate, cl = NoveltyGate(), OnlineClusterer()
    assert gate.get_params() == {k: p.default for k, p in GATE_PARAMS.items()}
    assert cl.get_params() == {k: p.default for k, p in CLUSTERER_PARAMS.items()}
    assert FeatureScaler().log_columns == ["stiffness", "viscosity"]
    assert FeatureScaler(log_columns=("friction",)).log_columns == ["friction"]
    assert AutoPromotion().get_params() == {"min_samples": 0, "max_spread": 1.0, "prefix": "auto-"}


def test_bayesian_clusterer_keeps_its_fixed_rule_outside_the_table():
    b = BayesianClusterer(beta=3)
    assert "alpha" not in b.get_params() and (b.alpha, b.tau_update) == (1.0, 1)
    assert b.get_params()["beta"] == 3.0 and b.get_params()["prior_strength"] == 2.0


# exact: the restored run repeats the same element-wise operations in the same order on the bits the state kept (no BLAS in this code: operators/recogniser/exact_linalg.py)
@pytest.mark.exact
def test_snapshots_round_trip_the_settings():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(30, 4))
    y = np.repeat(["a", "b", "c"], 10)
    gate = NoveltyGate(cv_folds=3, score="max").fit(X, y)
    assert NoveltyGate.from_state(gate.to_state()).get_params() == gate.get_params()
    b = BayesianClusterer(prior_strength=5).fit(X, y)
    assert BayesianClusterer.from_state(b.to_state()).get_params() == b.get_params()
    clf = NaiveBayesClassifier(promotion_prior=3).fit(X, y)
    assert NaiveBayesClassifier.from_state(clf.to_state()).promotion_prior == 3.0
