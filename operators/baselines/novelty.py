"""Novelty detectors compared with the Naive-Bayes gate (paper Table I).

Every detector standardises the features with the training mean and standard
deviation, computes a *knownness* score (higher = more like the training
data) and calls a sample known when its score is at least ``threshold_``.
The threshold is set from ``known_rate``: the fraction of the *training*
samples that must score as known (``threshold_`` = the ``1 - known_rate``
quantile of the training scores). :meth:`set_known_rate` moves the threshold
without refitting, so a grid over ``known_rate`` costs one fit.

* :class:`IsolationForestNovelty` -- the Isolation Forest, score =
  ``score_samples`` (the negated average path-length anomaly score), grown
  by :mod:`~streamosr_haptics.operators.baselines.iforest` (scikit-learn's
  ``IsolationForest`` as ``backend="sklearn"``).
* :class:`GMMNovelty` -- Abderrahmane et al. (2020): a Gaussian mixture fitted
  to all known training samples, score = its log-likelihood ``ln p(x)``.
* :class:`NearestNonOutlier` -- Bendale & Boult (2015): a nearest-class-mean
  classifier in a learned linear metric (Mensink et al. 2013); class ``y`` is
  admissible when ``||W (x - mu_y)|| < tau``; no admissible class = novel.
  Its known samples are classified by the same metric NCM (``predict``).

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> X = np.vstack([rng.normal(0, 1, (50, 2)), rng.normal(10, 1, (50, 2))])
>>> y = np.repeat([0, 1], 50)
>>> det = GMMNovelty(n_components=2, known_rate=0.95, random_state=0).fit(X, y)
>>> det.predict_known(np.array([[0.0, 0.0], [10.0, 10.0], [5.0, -20.0]])).tolist()
[True, True, False]
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.optimize import minimize
from sklearn.mixture import GaussianMixture

from streamosr.params import Configurable, Param
from streamosr_haptics.operators.baselines.iforest import IsolationTrees
from streamosr_haptics.operators.recogniser.checks import check_fitted, check_labels, check_matrix

__all__ = ["GMMNovelty", "IsolationForestNovelty", "NearestNonOutlier", "NoveltyDetector"]


class NoveltyDetector(Configurable):
    """Shared machinery: scaling, the ``known_rate`` threshold, ``predict_known``."""

    params = {
        "known_rate": Param(float, 0.95, interval=(0.0, 1.0), open_low=True,
                            doc="fraction of training samples scored as known; sets threshold_"),
    }

    def setup(self) -> None:
        self.mean_: np.ndarray | None = None
        self.scale_: np.ndarray | None = None
        self.train_scores_: np.ndarray | None = None
        self.threshold_: float | None = None

    # -- subclass hooks -------------------------------------------------------------------
    def _fit_scaled(self, Z: np.ndarray, y: np.ndarray) -> None:
        raise NotImplementedError  # pragma: no cover - abstract

    def _score_scaled(self, Z: np.ndarray) -> np.ndarray:
        raise NotImplementedError  # pragma: no cover - abstract

    # -- public API -----------------------------------------------------------------------
    def fit(self, X: Any, y: Any) -> NoveltyDetector:
        """Fit on the known training samples ``X`` with class labels ``y``."""
        X = check_matrix(X, min_rows=2)
        y = check_labels(y, X.shape[0])
        self.mean_ = X.mean(axis=0)
        sd = X.std(axis=0)
        self.scale_ = np.where(sd > 0, sd, 1.0)
        Z = (X - self.mean_) / self.scale_
        self._fit_scaled(Z, y)
        self.train_scores_ = self._score_scaled(Z)
        self.set_known_rate(self.known_rate)
        return self

    def set_known_rate(self, known_rate: float) -> NoveltyDetector:
        """Move the threshold so ``known_rate`` of the training samples score as known."""
        check_fitted(self, "train_scores_")
        self.known_rate = self.check_setting("known_rate", known_rate)
        assert self.train_scores_ is not None
        self.threshold_ = float(np.quantile(self.train_scores_, 1.0 - self.known_rate))
        return self

    def _scaled(self, X: Any) -> np.ndarray:
        check_fitted(self, "mean_")
        assert self.mean_ is not None and self.scale_ is not None
        X = check_matrix(X, n_features=self.mean_.shape[0])
        return (X - self.mean_) / self.scale_

    def score_samples(self, X: Any) -> np.ndarray:
        """Knownness score of each row (higher = more like the training data)."""
        return self._score_scaled(self._scaled(X))

    def predict_known(self, X: Any) -> np.ndarray:
        """``True`` where a row is judged to belong to a known class."""
        return self.score_samples(X) >= self.threshold_


class IsolationForestNovelty(NoveltyDetector):
    """Isolation Forest (Liu et al. 2008) on the standardised features.

    Parameters
    ----------
    n_estimators : int
        Number of trees.
    max_samples : float
        Fraction of the training samples drawn to grow each tree, in (0, 1]
        (``int(max_samples * n)`` rows, at least 1, as scikit-learn counts them).
    known_rate : float
        Fraction of training samples scored as known; sets ``threshold_``.
    backend : str
        ``"numpy"`` (default): :class:`~streamosr_haptics.operators.baselines.iforest.IsolationTrees`,
        the same algorithm grown level by level for all trees at once, about
        10x faster to fit on the experiments' splits; ``"sklearn"``:
        scikit-learn's :class:`~sklearn.ensemble.IsolationForest`. Their
        random draws differ, so scores agree in distribution, not bit for bit.
    random_state : int
        Seed of the forest.
    """

    params = {
        "n_estimators": Param(int, 100, interval=(1, None), doc="number of trees"),
        "max_samples": Param(float, 1.0, interval=(0.0, 1.0), open_low=True,
                             doc="fraction of the training samples drawn per tree"),
        **NoveltyDetector.params,
        "backend": Param(str, "numpy", choices=("numpy", "sklearn"),
                         doc="numpy: IsolationTrees (fast); sklearn: sklearn's IsolationForest"),
        "random_state": Param(int, 0, doc="seed of the forest"),
    }

    def setup(self) -> None:
        super().setup()
        self.forest_: Any = None

    def _fit_scaled(self, Z: np.ndarray, y: np.ndarray) -> None:
        if self.backend == "sklearn":
            from sklearn.ensemble import IsolationForest

            self.forest_ = IsolationForest(n_estimators=self.n_estimators,
                                           max_samples=self.max_samples,
                                           random_state=self.random_state).fit(Z)
            return
        rows = max(1, int(self.max_samples * Z.shape[0]))
        self.forest_ = IsolationTrees(self.n_estimators, rows, seed=self.random_state).fit(Z)

    def _score_scaled(self, Z: np.ndarray) -> np.ndarray:
        assert self.forest_ is not None
        return self.forest_.score_samples(Z)


class GMMNovelty(NoveltyDetector):
    """Gaussian-mixture log-likelihood threshold (Abderrahmane et al. 2020).

    Parameters
    ----------
    n_components : int or None
        Mixture components; ``None`` = one per known class.
    covariance_type : str
        ``"full"``, ``"diag"``, ``"tied"`` or ``"spherical"``.
    known_rate, random_state
        As in :class:`IsolationForestNovelty`.
    """

    params = {
        "n_components": Param(int, None, interval=(1, None), nullable=True,
                              doc="mixture components; unset: one per known class"),
        "covariance_type": Param(str, "full", choices=("full", "diag", "tied", "spherical"),
                                 doc="covariance of each component"),
        **NoveltyDetector.params,
        "random_state": Param(int, 0, doc="seed of the mixture"),
    }

    def setup(self) -> None:
        super().setup()
        self.gmm_: GaussianMixture | None = None

    def _fit_scaled(self, Z: np.ndarray, y: np.ndarray) -> None:
        k = self.n_components or len(np.unique(y))
        k = min(k, Z.shape[0])
        # initialise the means at the class means when there is one component per class:
        # deterministic and the natural reading of "a GMM of the known classes"
        means = None
        classes = np.unique(y)
        if k == len(classes):
            means = np.array([Z[y == c].mean(axis=0) for c in classes])
        self.gmm_ = GaussianMixture(n_components=k, covariance_type=self.covariance_type,
                                    means_init=means, reg_covar=1e-4, max_iter=200,
                                    random_state=self.random_state).fit(Z)

    def _score_scaled(self, Z: np.ndarray) -> np.ndarray:
        assert self.gmm_ is not None
        return self.gmm_.score_samples(Z)


class NearestNonOutlier(NoveltyDetector):
    """Nearest Non-Outlier (Bendale & Boult 2015) with an NCM metric (Mensink et al. 2013).

    A linear map ``W`` (``rank`` x D) is learned by maximising the NCM
    log-posterior ``sum_i ln p(y_i | x_i)``, ``p(c | x) propto
    exp(-||W (x - mu_c)||^2 / 2)``, with a penalty ``weight_decay ||W - I||^2``
    (L-BFGS from ``W = I``). The penalty pulls towards the identity rather than
    zero so that a feature on which the known classes do not differ keeps its
    scale: shrinking it would make novel objects that differ only there
    invisible. The score is ``-min_c ||W (x - mu_c)||``, so
    "known iff score >= threshold" is "some class is admissible: its distance
    is at most ``tau = -threshold_``". :meth:`predict` gives the nearest class
    mean in the learned metric (the NNO's own classifier).

    Parameters
    ----------
    rank : int or None
        Rows of ``W``; ``None`` = the number of features.
    weight_decay : float
        Weight of ``||W - I||^2`` (the loss is averaged over samples).
    known_rate : float
        As in :class:`IsolationForestNovelty`.
    """

    params = {
        "rank": Param(int, None, interval=(1, None), nullable=True,
                      doc="rows of W; unset: the number of features"),
        "weight_decay": Param(float, 1e-2, interval=(0.0, None), doc="weight of ||W - I||^2"),
        **NoveltyDetector.params,
    }

    def setup(self) -> None:
        super().setup()
        self.W_: np.ndarray | None = None
        self.means_: np.ndarray | None = None
        self.classes_: np.ndarray | None = None

    def _fit_scaled(self, Z: np.ndarray, y: np.ndarray) -> None:
        classes, yi = np.unique(y, return_inverse=True)
        means = np.array([Z[yi == c].mean(axis=0) for c in range(len(classes))])
        n, d = Z.shape
        r = min(self.rank or d, d)
        onehot = np.eye(len(classes))[yi]
        diffs = Z[:, None, :] - means[None, :, :]  # n x C x d
        eye = np.eye(r, d)

        def loss(w: np.ndarray) -> tuple[float, np.ndarray]:
            W = w.reshape(r, d)
            proj = diffs @ W.T  # n x C x r
            dist = 0.5 * np.sum(proj * proj, axis=2)  # n x C
            logits = -dist
            logits -= logits.max(axis=1, keepdims=True)
            logp = logits - np.log(np.exp(logits).sum(axis=1, keepdims=True))
            p = np.exp(logp)
            dev = W - eye
            value = -np.sum(logp * onehot) / n + self.weight_decay * np.sum(dev * dev)
            # d loss / d dist_ic = (onehot_ic - p_ic) / n and d dist_ic / d W = proj_ic diff_ic^T
            coef = (onehot - p) / n
            g = np.einsum("nc,ncr,ncd->rd", coef, proj, diffs) + 2 * self.weight_decay * dev
            return value, g.ravel()

        w0 = np.eye(r, d).ravel()
        res = minimize(loss, w0, jac=True, method="L-BFGS-B", options={"maxiter": 200})
        self.W_ = res.x.reshape(r, d)
        self.means_ = means
        self.classes_ = classes

    def _distances(self, Z: np.ndarray) -> np.ndarray:
        assert self.W_ is not None and self.means_ is not None
        proj = (Z[:, None, :] - self.means_[None, :, :]) @ self.W_.T
        return np.sqrt(np.sum(proj * proj, axis=2))

    def _score_scaled(self, Z: np.ndarray) -> np.ndarray:
        return -self._distances(Z).min(axis=1)

    @property
    def tau_(self) -> float:
        """The admissibility radius: a class is admissible when its distance <= ``tau_``."""
        check_fitted(self, "threshold_")
        assert self.threshold_ is not None
        return -self.threshold_

    def predict(self, X: Any) -> np.ndarray:
        """Nearest class mean in the learned metric (for samples judged known)."""
        Z = self._scaled(X)
        assert self.classes_ is not None
        return self.classes_[np.argmin(self._distances(Z), axis=1)]
