"""'ours, but random' and 'ours, but VAE': only the new-cluster estimator differs from ours."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from streamosr_haptics.operators.baselines.vae import TinyVAE
from streamosr_haptics.operators.recogniser.clusterer import OnlineClusterer
from streamosr_haptics.workflows.experiments.methods import (
    RandomParamsClusterer,
    VAEParamsClusterer,
)


def _train(seed=0):
    rng = np.random.default_rng(seed)
    centres = [(0, 0, 0, 0), (3, 0, 0, 0), (0, 3, 0, 0), (0, 0, 3, 0)]
    X = np.vstack([rng.normal(c, 0.3, (20, 4)) for c in centres])
    return X, np.repeat([f"k{i}" for i in range(4)], 20)


def _novel(seed=1):
    rng = np.random.default_rng(seed)
    centres = [(8, 8, 0, 0), (-8, 0, 8, 0), (0, -8, 0, 8)]
    X = np.vstack([rng.normal(c, 0.3, (15, 4)) for c in centres])
    y = np.repeat([0, 1, 2], 15)
    order = rng.permutation(len(y))
    return X[order], y[order]


@pytest.fixture(scope="module")
def vae():
    X, _ = _train()
    return TinyVAE(epochs=40, random_state=0).fit(X)


def test_alpha_one_centres_new_clusters_on_the_sample(vae):
    X, y = _train()
    x = np.array([5.0, -5.0, 1.0, 2.0])
    rnd = RandomParamsClusterer(alpha=1.0, beta=1.0, seed=0).fit(X, y)
    mean, var = rnd.new_cluster_parameters(x)
    np.testing.assert_allclose(mean, x)
    lo, hi = rnd.var_range_
    assert np.all(var >= np.maximum(lo, rnd.var_floor_) - 1e-12) and np.all(var <= hi + 1e-12)
    vc = VAEParamsClusterer(alpha=1.0, beta=1.0, seed=0)
    vc.vae_ = vae
    vc.fit(X, y)
    assert vc.vae_ is vae  # a given VAE is kept, not retrained
    mean, var = vc.new_cluster_parameters(x)
    np.testing.assert_allclose(mean, x)
    assert np.all(var >= vc.var_floor_)


def test_random_centres_are_random_not_regressed():
    X, y = _train()
    x = np.array([5.0, -5.0, 1.0, 2.0])
    rnd = RandomParamsClusterer(alpha=0.0, seed=0).fit(X, y)
    a = rnd.new_cluster_parameters(x)[0]
    b = rnd.new_cluster_parameters(x)[0]
    assert not np.allclose(a, b)
    lo, hi = rnd.box_
    assert np.all(a >= lo) and np.all(a <= hi)


@pytest.mark.parametrize("cls", [OnlineClusterer, RandomParamsClusterer, VAEParamsClusterer])
def test_same_clusterer_recovers_far_apart_blobs(cls, vae):
    X, y = _train()
    Xn, yn = _novel()
    cl = cls(alpha=1.0, beta=4.0, seed=0)
    if cls is VAEParamsClusterer:
        cl.vae_ = vae
    cl.fit(X, y)
    labels = [cl.learn_one(x) for x in Xn]
    assert adjusted_rand_score(yn, labels) >= 0.9
