from __future__ import annotations

import importlib.util
import pathlib

import numpy as np
import pytest

from streamosr.errors import ConfigError, DataError, NotFittedError
from streamosr_haptics.operators.baselines.novelty import (
    GMMNovelty,
    IsolationForestNovelty,
    NearestNonOutlier,
)

_spec = importlib.util.spec_from_file_location("_blobs", pathlib.Path(__file__).with_name("_blobs.py"))
_blobs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_blobs)

DETECTORS = [
    lambda: IsolationForestNovelty(known_rate=0.95, random_state=0),
    lambda: GMMNovelty(known_rate=0.95, random_state=0),
    lambda: GMMNovelty(covariance_type="diag", known_rate=0.95, random_state=0),
    lambda: NearestNonOutlier(known_rate=0.95),
]


@pytest.mark.parametrize("make", DETECTORS)
def test_separates_known_from_far_novel_blobs(make):
    Xk, yk = _blobs.blobs(_blobs.KNOWN, n=60, seed=1)
    Xt, _ = _blobs.blobs(_blobs.KNOWN, n=20, seed=2)
    Xn, _ = _blobs.blobs(_blobs.NOVEL, n=20, seed=3)
    det = make().fit(Xk, yk)
    assert det.predict_known(Xt).mean() >= 0.8
    assert det.predict_known(Xn).mean() <= 0.02
    # the training acceptance rate is the requested one
    assert det.predict_known(Xk).mean() == pytest.approx(0.95, abs=0.02)


def test_known_rate_moves_threshold_without_refit():
    Xk, yk = _blobs.blobs(_blobs.KNOWN, seed=1)
    det = GMMNovelty(known_rate=0.99, random_state=0).fit(Xk, yk)
    gmm = det.gmm_
    t99 = det.threshold_
    det.set_known_rate(0.5)
    assert det.gmm_ is gmm and det.threshold_ > t99
    assert det.predict_known(Xk).mean() == pytest.approx(0.5, abs=0.02)


def test_nno_classifies_with_its_metric_ncm_and_tau_is_a_distance():
    Xk, yk = _blobs.blobs(_blobs.KNOWN, seed=1)
    Xt, yt = _blobs.blobs(_blobs.KNOWN, n=20, seed=2)
    nno = NearestNonOutlier(known_rate=0.95).fit(Xk, yk)
    assert (nno.predict(Xt) == yt).mean() == 1.0
    assert nno.tau_ > 0
    # admissible iff the distance to the nearest mean is at most tau
    d = -nno.score_samples(Xt)
    np.testing.assert_array_equal(nno.predict_known(Xt), d <= nno.tau_)


def test_nno_metric_learning_lowers_the_ncm_loss():
    rng = np.random.default_rng(0)
    # class differences live in feature 0 only; feature 1 is large noise
    X = np.column_stack([np.repeat([0.0, 1.0, 2.0], 40) + rng.normal(0, 0.1, 120),
                         rng.normal(0, 5.0, 120)])
    y = np.repeat([0, 1, 2], 40)
    nno = NearestNonOutlier(weight_decay=1e-3).fit(X, y)
    W = nno.W_
    # the learned metric stretches the informative feature relative to the noise
    assert np.linalg.norm(W[:, 0]) > 3 * np.linalg.norm(W[:, 1])


def test_errors():
    with pytest.raises(ConfigError, match="'known_rate' must be a float in \\(0.0, 1.0\\]"):
        GMMNovelty(known_rate=0)
    with pytest.raises(ConfigError, match="'covariance_type' must be one of"):
        GMMNovelty(covariance_type="round")
    with pytest.raises(NotFittedError, match="not fitted yet"):
        IsolationForestNovelty().predict_known([[0, 0, 0, 0]])
    Xk, yk = _blobs.blobs(_blobs.KNOWN, seed=1)
    det = NearestNonOutlier().fit(Xk, yk)
    with pytest.raises(DataError, match="must have 4 features"):
        det.predict_known([[0.0, 1.0]])
    with pytest.raises(DataError, match="NaN or infinite"):
        det.fit(np.array([[np.nan, 0, 0, 0], [0, 0, 0, 0]]), [0, 1])
    with pytest.raises(DataError, match="one label per row"):
        det.fit(Xk, yk[:-1])
