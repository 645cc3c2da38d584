"""The numpy Isolation Forest against scikit-learn's, and its own rules."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.ensemble import IsolationForest

from streamosr_haptics.operators.baselines.iforest import IsolationTrees, average_path_length
from streamosr_haptics.operators.baselines.novelty import IsolationForestNovelty


def _data(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = np.vstack([rng.normal(0.0, 1.0, (120, 4)), rng.normal(4.0, 0.5, (30, 4))])
    Q = np.vstack([X, rng.normal(0.0, 3.0, (150, 4))])
    return X, Q


@pytest.mark.parametrize("rows", [45, 150])
def test_scores_agree_with_sklearn_as_closely_as_two_sklearn_seeds(rows):
    """With many trees both forests estimate the same expected path length.

    The gap between ours and scikit-learn's is compared with the gap between two
    scikit-learn forests of other seeds: a rule that differed (depth limit, the
    c(n) leaf term, the threshold range, the normaliser) would stand out of that noise.
    """
    X, Q = _data()
    n = 1500
    ref = IsolationForest(n_estimators=n, max_samples=rows, random_state=0).fit(X).score_samples(Q)
    other = IsolationForest(n_estimators=n, max_samples=rows, random_state=7).fit(X).score_samples(Q)
    ours = IsolationTrees(n, rows, seed=0).fit(X).score_samples(Q)
    rms = lambda a, b: float(np.sqrt(np.mean((a - b) ** 2)))  # noqa: E731
    # measured: 0.92 / 1.08 here; a depth limit one short gives 1.38 / 1.63, c(n) 10 % low 2.0 / 2.3
    assert rms(ours, ref) < 1.25 * rms(other, ref)
    assert abs(ours.mean() - ref.mean()) < 0.5 * rms(other, ref)
    assert np.corrcoef(ours, ref)[0, 1] > 0.995


def test_outlier_scores_lower_and_seed_makes_it_deterministic():
    X, _ = _data()
    a = IsolationTrees(100, 128, seed=3).fit(X)
    b = IsolationTrees(100, 128, seed=3).fit(X)
    q = np.array([[0.0, 0.0, 0.0, 0.0], [9.0, -9.0, 9.0, -9.0]])
    np.testing.assert_array_equal(a.score_samples(q), b.score_samples(q))
    s = a.score_samples(q)
    assert s[0] > s[1]
    c = IsolationTrees(100, 128, seed=4).fit(X).score_samples(q)
    assert not np.array_equal(c, s)


def test_identical_rows_make_every_tree_one_leaf():
    """No feature varies: nothing splits, every path is c(max_samples), score -0.5."""
    X = np.ones((20, 3))
    f = IsolationTrees(10, 16, seed=0).fit(X)
    assert len(f.levels_) == 1
    np.testing.assert_allclose(f.path_lengths(np.zeros((2, 3))), average_path_length(np.array([16]))[0])
    np.testing.assert_allclose(f.score_samples(np.zeros((2, 3))), -0.5)


def test_a_constant_feature_is_never_split_on():
    rng = np.random.default_rng(1)
    X = np.column_stack([rng.normal(size=64), np.full(64, 2.0), rng.normal(size=64)])
    f = IsolationTrees(20, 64, seed=0).fit(X)
    used = np.concatenate([lv.feature[lv.feature >= 0] for lv in f.levels_])
    assert used.size and 1 not in set(used.tolist())
    # the leaves hold every tree's rows, and no leaf is deeper than ceil(log2(64)) = 6
    leaves = sum(int(lv.size[lv.feature < 0].sum()) for lv in f.levels_)
    assert leaves == 20 * 64 and len(f.levels_) <= f.max_depth + 1 == 7


def test_one_row_per_tree_scores_like_sklearn():
    X, Q = _data()
    ours = IsolationTrees(10, 1, seed=0).fit(X).score_samples(Q)
    ref = IsolationForest(n_estimators=10, max_samples=1, random_state=0).fit(X).score_samples(Q)
    np.testing.assert_array_equal(ours, ref)
    np.testing.assert_array_equal(ours, -0.5)


def test_average_path_length_is_the_bst_formula():
    n = np.array([0, 1, 2, 3, 10, 256])
    h = np.log(n[3:] - 1.0) + np.euler_gamma
    expected = np.concatenate([[0.0, 0.0, 1.0], 2 * h - 2 * (n[3:] - 1.0) / n[3:]])
    np.testing.assert_allclose(average_path_length(n), expected)


def test_errors():
    with pytest.raises(ValueError, match="max_samples \\(50\\) is more than the 10 rows"):
        IsolationTrees(5, 50).fit(np.zeros((10, 2)))
    with pytest.raises(ValueError, match="must be >= 1"):
        IsolationTrees(0, 5)
    with pytest.raises(ValueError, match="not fitted yet"):
        IsolationTrees(5, 5).score_samples(np.zeros((1, 2)))


@pytest.mark.parametrize("backend", ["numpy", "sklearn"])
def test_detector_backends_rank_the_same_rows_as_outliers(backend):
    X, Q = _data()
    det = IsolationForestNovelty(n_estimators=300, max_samples=0.6, backend=backend,
                                 random_state=0).fit(X, np.zeros(len(X), int))
    ref = IsolationForestNovelty(n_estimators=300, max_samples=0.6, backend="sklearn",
                                 random_state=1).fit(X, np.zeros(len(X), int))
    assert np.corrcoef(det.score_samples(Q), ref.score_samples(Q))[0, 1] > 0.98
    assert det.predict_known(X).mean() == pytest.approx(0.95, abs=0.01)


def test_bench_baselines_reports_both_backends_and_their_ratio():
    """The benchmark runs and compares with scikit-learn in the same run (no timing asserted)."""
    import argparse

    from streamosr_haptics.workflows.bench import BENCHMARKS

    r = BENCHMARKS["baselines"](argparse.Namespace(quick=True, repeats=1))
    for k in ("iforest_fit", "iforest_score", "ari"):
        assert r[f"{k}_speedup"] > 0
    assert r["iforest_score_correlation"] > 0.95
