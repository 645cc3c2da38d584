"""Incremental Online K-Means (after Abernathy & Celebi 2022).

IOKM grows the codebook one centre at a time (as in binary-splitting
quantisers) and moves the centres with MacQueen's online update, which makes it
deterministic, unlike MacQueen's randomly initialised original:

1. start with one centre, the mean of the data;
2. while there are fewer than ``n_clusters`` centres: split the cluster with the
   largest sum of squared errors along its principal axis (centre +- one
   standard deviation along the leading eigenvector), then make ``passes``
   online passes over the samples *in arrival order*, each sample moving its
   nearest centre ``c_i <- c_i + n_i^(-lr_exponent) (x - c_i)`` with ``n_i``
   the number of samples that centre has absorbed at this level;
3. label every sample with its nearest centre.

The full text of the 2022 paper was not available while this was written; the
splitting rule and the learning-rate schedule (``n^-0.5``, from Thompson,
Celebi & Buck 2020, the same group's online k-means colour quantiser) are a
reconstruction, documented in ``docs/BASELINES.md``.

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> X = np.vstack([rng.normal(c, 0.2, (20, 2)) for c in (0, 5, 10)])
>>> labels = IncrementalOnlineKMeans(n_clusters=3).fit_predict(X)
>>> len(set(labels[:20])), len(set(labels[20:40])), len(set(labels)), bool(labels[0] != labels[-1])
(1, 1, 3, True)
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from streamosr.params import REQUIRED, Configurable, Param
from streamosr_haptics.operators.recogniser.checks import check_fitted, check_matrix

__all__ = ["IncrementalOnlineKMeans"]


@njit(cache=True)
def _online_pass(X: np.ndarray, C: np.ndarray, p: float) -> None:  # pragma: no cover (compiled)
    """One MacQueen pass in arrival order, in place: ``c_i += n_i^-p (x - c_i)``."""
    counts = np.zeros(C.shape[0])
    for r in range(X.shape[0]):
        best, arg = np.inf, 0
        for i in range(C.shape[0]):
            d = 0.0
            for j in range(X.shape[1]):
                d += (C[i, j] - X[r, j]) ** 2
            if d < best:
                best, arg = d, i
        counts[arg] += 1
        rate = counts[arg] ** (-p)
        for j in range(X.shape[1]):
            C[arg, j] += rate * (X[r, j] - C[arg, j])


class IncrementalOnlineKMeans(Configurable):
    """Deterministic incremental (split-then-online-update) k-means.

    Parameters
    ----------
    n_clusters : int
        Number of centres K.
    lr_exponent : float
        ``p`` of the learning rate ``n^-p``, in (0.5, 1] for MacQueen-style
        convergence; 0.5 is accepted (Thompson et al. 2020 found it best).
    passes : int
        Online passes over the samples after each split.
    """

    params = {
        "n_clusters": Param(int, REQUIRED, interval=(1, None), doc="number of centres K"),
        "lr_exponent": Param(float, 0.5, interval=(0.5, 1.0), doc="p of the learning rate n^-p"),
        "passes": Param(int, 1, interval=(1, None), doc="online passes after each split"),
    }

    def setup(self) -> None:
        self.cluster_centers_: np.ndarray | None = None

    @staticmethod
    def _nearest(X: np.ndarray, C: np.ndarray) -> np.ndarray:
        return np.argmin(((X[:, None, :] - C[None]) ** 2).sum(axis=2), axis=1)

    def fit(self, X: Any) -> IncrementalOnlineKMeans:
        """Learn the centres from the samples in their given (arrival) order."""
        X = check_matrix(X)
        k = min(self.n_clusters, len(np.unique(X, axis=0)))
        C = X.mean(axis=0, keepdims=True)
        while C.shape[0] < k:
            lab = self._nearest(X, C)
            sse = np.array([((X[lab == j] - C[j]) ** 2).sum() for j in range(C.shape[0])])
            j = int(np.argmax(sse))
            members = X[lab == j]
            cov = np.atleast_2d(np.cov(members, rowvar=False)) if len(members) > 1 else None
            if cov is None or not np.any(cov):
                step = np.full(X.shape[1], 1e-6)
            else:
                w, v = np.linalg.eigh(cov)
                step = np.sqrt(max(w[-1], 0.0)) * v[:, -1]
            C = np.vstack([C[:j], C[j] - step, C[j + 1:], C[j] + step])
            for _ in range(self.passes):
                _online_pass(X, C, float(self.lr_exponent))
        self.cluster_centers_ = C
        return self

    def predict(self, X: Any) -> np.ndarray:
        """Index of the nearest centre of each row."""
        check_fitted(self, "cluster_centers_")
        assert self.cluster_centers_ is not None
        X = check_matrix(X, n_features=self.cluster_centers_.shape[1])
        return self._nearest(X, self.cluster_centers_)

    def fit_predict(self, X: Any) -> np.ndarray:
        """Fit, then label every sample with its nearest centre."""
        return self.fit(X).predict(X)
