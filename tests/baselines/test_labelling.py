"""Online and hindsight labels of every clusterer; the oracle clusterer."""

from __future__ import annotations

import numpy as np
import pytest

from streamosr_haptics.operators.recogniser.clusterer import OnlineClusterer
from streamosr_haptics.workflows.experiments.labelling import align_newest, online_and_hindsight
from streamosr_haptics.workflows.experiments.methods import GRIDS
from streamosr_haptics.workflows.experiments.oracle import OracleClusterer
from streamosr_haptics.workflows.experiments.tuning import ari_all


def _data(seed=0):
    rng = np.random.default_rng(seed)
    known = [(0, 0, 0, 0), (3, 0, 0, 0), (0, 3, 0, 0), (0, 0, 3, 0)]
    Zf = np.vstack([rng.normal(c, 0.3, (20, 4)) for c in known])
    yf = np.repeat([f"k{i}" for i in range(4)], 20)
    novel = [(8, 8, 0, 0), (-8, 0, 8, 0), (0, -8, 0, 8)]
    Zr = np.vstack([rng.normal(c, 0.3, (15, 4)) for c in novel])
    yr = np.repeat(["a", "b", "c"], 15)
    order = rng.permutation(len(yr))
    return Zf, yf, Zr[order], yr[order]


def test_align_keeps_ids_across_renaming_and_gives_new_ones():
    assert align_newest(np.array([4, 4, 9]), np.array([1, 1, 0, 0])) == 9
    assert align_newest(np.array([4, 4, 9]), np.array([1, 1, 0, 2])) == 10
    assert align_newest(np.array([4, 4]), np.array([1, 1, -1])) == -1
    assert align_newest(np.zeros(0, dtype=int), np.array([3])) == 0


@pytest.mark.parametrize("name", ["K-means", "IOKM", "DBSCAN", "DenStream", "DBSTREAM", "ours",
                                  "ours, improved"])
def test_every_clusterer_gives_both_labellings(name):
    Zf, yf, Zr, yr = _data()
    cfg = {"DBSCAN": {"eps": 1.0, "min_samples": 3},
           "DenStream": {"epsilon": 1.0, "mu": 2.5, "n_samples_init": 10},
           "DBSTREAM": {"clustering_threshold": 1.0, "minimum_weight": 1.0},
           "ours": {"alpha": 1.0, "beta": 2.0}}.get(name, GRIDS["clustering"][name][0])
    online, hind = online_and_hindsight(name, cfg, Zf, yf, Zr, n_clusters=3, seed=0)
    assert online.shape == hind.shape == (len(yr),)
    assert ari_all(yr, hind) > 0.9, name  # three far-apart blobs
    if name == "K-means":  # a re-run on the prefix, ids matched: no renaming cost
        assert ari_all(yr, online) > 0.9
    if name in ("ours", "ours, improved"):  # fixed at arrival, and right from the start
        assert ari_all(yr, online) > 0.9, name


def test_ours_online_labels_are_learn_one_and_hindsight_the_final_clusters():
    Zf, yf, Zr, yr = _data(1)
    cfg = {"alpha": 1.0, "beta": 2.0}
    online, hind = online_and_hindsight("ours", cfg, Zf, yf, Zr, n_clusters=3, seed=2)
    cl = OnlineClusterer(alpha=1.0, beta=2.0, seed=2).fit(Zf, yf)
    direct = np.array([cl.learn_one(z) for z in Zr])
    direct[cl.remove_outliers()] = -1
    np.testing.assert_array_equal(online, direct)
    np.testing.assert_array_equal(hind, [cl.predict_one(z) for z in Zr])


def test_oracle_replaces_only_the_estimate():
    Zf, yf, _, _ = _data()
    truth = {"a": (np.full(4, 5.0), np.full(4, 0.2))}
    x = np.array([4.0, 4.0, 4.0, 4.0])
    kw = {"alpha": 0.4, "beta": 1.5, "seed": 0}
    both = OracleClusterer(truth=truth, mean=True, var=True, **kw).fit(Zf, yf)
    both.label_ = "a"
    mean, var = both.new_cluster_parameters(x)
    np.testing.assert_allclose(mean, 0.6 * 5.0 + 0.4 * 4.0)
    np.testing.assert_allclose(var, np.maximum(1.5 * 0.2, both.var_floor_))
    only_var = OracleClusterer(truth=truth, mean=False, var=True, **kw).fit(Zf, yf)
    only_var.label_ = "a"
    ours = OnlineClusterer(**kw).fit(Zf, yf)
    np.testing.assert_allclose(only_var.new_cluster_parameters(x)[0],
                               ours.new_cluster_parameters(x)[0])
