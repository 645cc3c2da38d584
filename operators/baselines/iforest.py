"""Isolation Forest (Liu, Ting & Zhou 2008) grown for all trees at once, level by level, in numpy.

scikit-learn's :class:`~sklearn.ensemble.IsolationForest` builds each tree
through its generic bagging machinery: per tree it clones an estimator, sets
its random state through ``get_params``, validates the parameters and the
input, then grows a few dozen nodes in Cython. On the experiments' training
splits (100-250 rows, 4 features) that overhead is ~1.3 ms per tree, so one
forest of 100 trees costs ~0.14 s to fit and ~15 ms to score, and tuning fits
thousands of forests (docs/BASELINES.md, "Isolation Forest backend").

This module implements the same algorithm with the same rules as
scikit-learn 1.x, vectorised over every node of one depth of every tree:

* each tree sees ``max_samples`` rows drawn without replacement;
* a node splits while its depth is below ``ceil(log2(max_samples))``, it
  holds at least 2 rows and some feature is not constant on them (range
  above 1e-7); the feature is drawn uniformly among the non-constant ones
  and the threshold uniformly in ``[min, max)`` of that feature's values in
  the node (rows ``<= threshold`` go left);
* a sample's path length is its leaf's depth plus ``c(n)``, the average
  path length of an unsuccessful search in a binary search tree of the
  leaf's ``n`` training rows (``c(1) = 0``, ``c(2) = 1``,
  ``c(n) = 2 (ln(n - 1) + 0.5772...) - 2 (n - 1) / n``);
* ``score_samples`` is ``-2 ** (-mean path length / c(max_samples))``,
  as scikit-learn's (higher = more normal).

The random draws differ from scikit-learn's, so scores agree in
distribution, not bit for bit (``tests/baselines/test_iforest.py`` checks
the agreement against scikit-learn on the same data).

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> X = rng.normal(size=(200, 2))
>>> forest = IsolationTrees(n_estimators=100, max_samples=128, seed=0).fit(X)
>>> s = forest.score_samples(np.array([[0.0, 0.0], [6.0, 6.0]]))
>>> bool(s[0] > s[1]), forest.max_depth
(True, 7)
"""

from __future__ import annotations

import numpy as np

__all__ = ["IsolationTrees", "average_path_length"]

_EULER_GAMMA = 0.5772156649015329
#: features with a smaller range in a node count as constant there (scikit-learn's FEATURE_THRESHOLD)
_CONSTANT = 1e-7


def average_path_length(n: np.ndarray) -> np.ndarray:
    """``c(n)``: the average path length of an unsuccessful BST search among ``n`` points.

    >>> average_path_length(np.array([1, 2, 3])).round(4).tolist()
    [0.0, 1.0, 1.2074]
    """
    n = np.asarray(n, dtype=np.float64)
    out = np.zeros_like(n)
    out[n == 2] = 1.0
    big = n > 2
    m = n[big]
    out[big] = 2.0 * (np.log(m - 1.0) + _EULER_GAMMA) - 2.0 * (m - 1.0) / m
    return out


class _Level:
    """The nodes of one depth of every tree: feature (-1 = leaf), threshold, rows, first child."""

    __slots__ = ("child", "feature", "size", "threshold")

    def __init__(self, feature: np.ndarray, threshold: np.ndarray, size: np.ndarray,
                 child: np.ndarray) -> None:
        self.feature, self.threshold, self.size, self.child = feature, threshold, size, child


class IsolationTrees:
    """``n_estimators`` isolation trees of ``max_samples`` rows each, seeded by ``seed``.

    Parameters
    ----------
    n_estimators : int
        Number of trees.
    max_samples : int
        Rows drawn (without replacement) to grow each tree; at most the
        number of rows given to :meth:`fit`.
    seed : int
        Seed of every random draw (``numpy.random.default_rng``).
    """

    def __init__(self, n_estimators: int = 100, max_samples: int = 256, seed: int = 0) -> None:
        if n_estimators < 1 or max_samples < 1:
            raise ValueError(f"n_estimators and max_samples must be >= 1; got {n_estimators}, "
                             f"{max_samples}")
        self.n_estimators, self.max_samples, self.seed = n_estimators, max_samples, seed
        self.max_depth = int(np.ceil(np.log2(max(max_samples, 2))))
        self.levels_: list[_Level] = []

    def fit(self, X: np.ndarray) -> IsolationTrees:
        """Grow the trees on the rows of ``X`` (n, d)."""
        X = np.asarray(X, dtype=np.float64)
        n, d = X.shape
        if self.max_samples > n:
            raise ValueError(f"max_samples ({self.max_samples}) is more than the {n} rows given")
        rng = np.random.default_rng(self.seed)
        T, m = self.n_estimators, self.max_samples
        rows = np.argsort(rng.random((T, n)), axis=1)[:, :m].ravel()
        V = X[rows]                                   # (T*m, d): each tree's rows, tree-major
        node = np.repeat(np.arange(T), m)             # each row's node in the current level
        self.levels_ = []
        for depth in range(self.max_depth + 1):
            n_nodes = int(node.max()) + 1 if node.size else 0
            order = np.argsort(node, kind="stable")
            node, V = node[order], V[order]
            size = np.bincount(node, minlength=n_nodes)
            start = np.concatenate(([0], np.cumsum(size)[:-1]))
            lo = np.minimum.reduceat(V, start, axis=0)
            hi = np.maximum.reduceat(V, start, axis=0)
            varying = (hi - lo) > _CONSTANT
            split = varying.any(axis=1) & (size >= 2) & (depth < self.max_depth)
            feature = np.full(n_nodes, -1, dtype=np.int64)
            threshold = np.zeros(n_nodes)
            child = np.full(n_nodes, -1, dtype=np.int64)
            k = int(split.sum())
            if k:
                pick = np.where(varying[split], rng.random((k, d)), -1.0).argmax(axis=1)
                a = lo[split, pick]
                b = hi[split, pick]
                thr = a + rng.random(k) * (b - a)
                thr = np.where(thr >= b, a, thr)
                feature[split], threshold[split] = pick, thr
                child[split] = 2 * np.arange(k)
            self.levels_.append(_Level(feature, threshold, size, child))
            if not k:
                break
            keep = split[node]
            node, V = node[keep], V[keep]
            right = V[np.arange(node.size), feature[node]] > threshold[node]
            node = child[node] + right
        return self

    def path_lengths(self, X: np.ndarray) -> np.ndarray:
        """Mean path length of each row of ``X`` over the trees (depth + ``c(leaf rows)``)."""
        if not self.levels_:
            raise ValueError("IsolationTrees is not fitted yet: call fit first")
        X = np.asarray(X, dtype=np.float64)
        q = X.shape[0]
        T = self.n_estimators
        total = np.zeros(q)
        node = np.repeat(np.arange(T), q)              # (tree, row) pairs, tree-major
        row = np.tile(np.arange(q), T)
        for depth, lv in enumerate(self.levels_):
            f = lv.feature[node]
            leaf = f < 0
            if leaf.any():
                total += np.bincount(row[leaf], weights=depth + average_path_length(lv.size[node[leaf]]),
                                     minlength=q)
                inner = ~leaf
                node, row, f = node[inner], row[inner], f[inner]
            if not node.size:
                break
            right = X[row, f] > lv.threshold[node]
            node = lv.child[node] + right
        return total / T

    def score_samples(self, X: np.ndarray) -> np.ndarray:
        """scikit-learn's ``score_samples``: ``-2 ** (-E[h(x)] / c(max_samples))``.

        With one row per tree ``c`` is 0 and, as in scikit-learn, every score is -0.5.
        """
        c = float(average_path_length(np.array([self.max_samples]))[0])
        h = self.path_lengths(X)
        if c == 0.0:
            return np.full(h.shape, -0.5)
        return -(2.0 ** (-h / c))
