"""Known-object classifiers that replace the Naive Bayes classifier (paper Table II).

All standardise the features with the training mean / standard deviation
(inside a scikit-learn pipeline) and expose ``fit(X, y)`` / ``predict(X)``.

* :class:`MLPKnownClassifier` -- "ours, but NN": a fully connected network
  (scikit-learn ``MLPClassifier``, Adam with step 0.01: on a few hundred
  samples it reaches the accuracy of L-BFGS in a tenth of the time).
* :class:`PolySVMClassifier` -- "ours, but SVM": a polynomial-kernel SVM.
* :class:`NCMClassifier` -- nearest class mean in Euclidean space of the
  standardised features (the metric-learning NCM lives in
  :class:`streamosr_haptics.operators.baselines.novelty.NearestNonOutlier`).

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> X = np.vstack([rng.normal(0, 1, (30, 2)), rng.normal(8, 1, (30, 2))])
>>> y = np.repeat(["a", "b"], 30)
>>> NCMClassifier().fit(X, y).predict([[0, 0], [8, 8]]).tolist()
['a', 'b']
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.neural_network import MLPClassifier
from sklearn.pipeline import Pipeline, make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC

from streamosr.params import Configurable, Param
from streamosr_haptics.operators.recogniser.checks import check_fitted, check_labels, check_matrix

__all__ = ["MLPKnownClassifier", "NCMClassifier", "PolySVMClassifier"]


class _Wrapped(Configurable):
    def setup(self) -> None:
        self.model_: Pipeline | None = None
        self.n_features_: int | None = None

    def _build(self) -> Pipeline:
        raise NotImplementedError  # pragma: no cover - abstract

    def fit(self, X: Any, y: Any) -> Any:
        """Fit on the known training samples."""
        X = check_matrix(X, min_rows=2)
        y = check_labels(y, X.shape[0], min_classes=2)
        self.n_features_ = X.shape[1]
        self.model_ = self._build().fit(X, y)
        return self

    def predict(self, X: Any) -> np.ndarray:
        """The predicted known class of each row."""
        check_fitted(self, "model_")
        assert self.model_ is not None
        return self.model_.predict(check_matrix(X, n_features=self.n_features_))


class MLPKnownClassifier(_Wrapped):
    """A fully connected network on the standardised features.

    Parameters
    ----------
    hidden : list of int
        Units per hidden layer (a tuple is accepted).
    alpha : float
        L2 penalty.
    max_iter : int
        Adam epochs (stops earlier when the loss stalls for 10 epochs).
    random_state : int
        Seed of the weight initialisation.
    """

    params = {
        "hidden": Param(list, [32], items=int, doc="units per hidden layer",
                        check_fn=lambda v: None if v and min(v) >= 1
                        else "a non-empty list of integers >= 1"),
        "alpha": Param(float, 1e-3, interval=(0.0, None), doc="L2 penalty"),
        "max_iter": Param(int, 300, interval=(1, None), doc="Adam epochs"),
        "random_state": Param(int, 0, doc="seed of the weight initialisation"),
    }

    def fit(self, X: Any, y: Any) -> MLPKnownClassifier:
        """Fit; ``converged_`` says whether Adam met its tolerance within ``max_iter``."""
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            super().fit(X, y)
        self.converged_ = not any(issubclass(w.category, ConvergenceWarning) for w in caught)
        return self

    def _build(self) -> Pipeline:
        return make_pipeline(StandardScaler(), MLPClassifier(
            hidden_layer_sizes=tuple(self.hidden), alpha=self.alpha, learning_rate_init=0.01,
            max_iter=self.max_iter, random_state=self.random_state))


class PolySVMClassifier(_Wrapped):
    """A polynomial-kernel SVM (one-vs-one) on the standardised features.

    Parameters
    ----------
    C : float
        Soft-margin penalty.
    degree : int
        Polynomial degree.
    coef0 : float
        Independent term of the kernel ``(gamma <x, x'> + coef0)^degree``.
    """

    params = {
        "C": Param(float, 10.0, interval=(0.0, None), open_low=True, doc="soft-margin penalty"),
        "degree": Param(int, 3, interval=(1, None), doc="polynomial degree"),
        "coef0": Param(float, 1.0, doc="independent term of the kernel"),
    }

    def _build(self) -> Pipeline:
        return make_pipeline(StandardScaler(), SVC(kernel="poly", C=self.C, degree=self.degree,
                                                   coef0=self.coef0, gamma="scale"))


class NCMClassifier(Configurable):
    """Nearest class mean on the standardised features (Euclidean); no settings."""

    def setup(self) -> None:
        self.means_: np.ndarray | None = None
        self.classes_: np.ndarray | None = None
        self.scaler_: StandardScaler | None = None

    def fit(self, X: Any, y: Any) -> NCMClassifier:
        """Fit the class means."""
        X = check_matrix(X, min_rows=2)
        y = check_labels(y, X.shape[0])
        self.scaler_ = StandardScaler().fit(X)
        Z = self.scaler_.transform(X)
        self.classes_ = np.unique(y)
        self.means_ = np.array([Z[y == c].mean(axis=0) for c in self.classes_])
        return self

    def predict(self, X: Any) -> np.ndarray:
        """The class whose mean is nearest."""
        check_fitted(self, "means_")
        assert self.scaler_ is not None and self.means_ is not None and self.classes_ is not None
        Z = self.scaler_.transform(check_matrix(X, n_features=self.means_.shape[1]))
        d = ((Z[:, None, :] - self.means_[None]) ** 2).sum(axis=2)
        return self.classes_[np.argmin(d, axis=1)]
