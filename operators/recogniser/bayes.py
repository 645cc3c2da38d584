"""Per-class diagonal Gaussians, and the known-object classifier built on them.

:class:`GaussianClasses` is fitted by scikit-learn's GaussianNB and evaluated in numpy
(one row per call is the live path; sklearn's per-call checks would dominate); classes can
be added later by sums (:meth:`GaussianClasses.add_samples`). :class:`NaiveBayesClassifier`
is argmax_y p(y | x) over them. The novelty gate (:mod:`~streamosr_haptics.operators.recogniser.gate`)
scores samples under the same model.

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> X = np.vstack([rng.normal(0, 1, (40, 4)), rng.normal(6, 1, (40, 4))])
>>> NaiveBayesClassifier().fit(X, np.array(["a"] * 40 + ["b"] * 40)).predict(np.array([[6.0, 6, 6, 6]])).tolist()
['b']
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.special import logsumexp

from streamosr.params import Configurable, Param
from streamosr_haptics.operators.recogniser.checks import check_fitted

__all__ = ["CLASSIFIER_PARAMS", "EPSILON_FLOOR", "PROMOTION_PRIOR", "PROMOTION_WEIGHT", "VAR_SMOOTHING", "GaussianClasses",
           "NaiveBayesClassifier", "check_samples", "check_xy"]


VAR_SMOOTHING = Param(float, 1e-9, interval=(0.0, None), doc="GaussianNB var_smoothing")
#: the least smoothing added to every variance: GaussianNB's ``var_smoothing`` times the largest
#: feature variance is 0 when every training row is alike (one row: a calibration fold of a tiny
#: table), and its zero variances gave NaN scores; it binds only then (scaled features: the
#: smoothing is otherwise about ``var_smoothing``, 1e-9)
EPSILON_FLOOR = 1e-12
PROMOTION_PRIOR = Param(float, 10.0, interval=(0.0, None),
                         doc="pseudo-samples of the widest known spread in a promoted class's variance")
PROMOTION_WEIGHT = Param(str, "mean", choices=("mean", "count"),
                         doc="a promoted class's prior p(y): the mean of the known classes' (mean), "
                             "or its sample count as GaussianNB refitted would give (count)")

#: the known-object classifier's settings (:class:`NaiveBayesClassifier`)
CLASSIFIER_PARAMS: dict[str, Param] = {"var_smoothing": VAR_SMOOTHING,
                                       "promotion_prior": PROMOTION_PRIOR,
                                       "promotion_weight": PROMOTION_WEIGHT}


class GaussianClasses(Configurable):
    """Per-class diagonal Gaussians fitted by scikit-learn's GaussianNB, evaluated in numpy.

    Holds ``classes_``, ``theta_`` (means), ``var_`` (variances incl. smoothing) and
    ``log_prior_``; :meth:`class_log_likelihood` is ln p(x | y) for every class.
    """

    params = {"var_smoothing": VAR_SMOOTHING}

    def setup(self) -> None:
        self.theta_: np.ndarray | None = None

    def fit(self, X: np.ndarray, y: np.ndarray) -> GaussianClasses:
        # imported here: a worker restored from its state never fits (scikit-learn costs seconds to import)
        from sklearn.naive_bayes import GaussianNB

        X, y = check_xy(X, y)
        nb = GaussianNB(var_smoothing=self.var_smoothing).fit(X, y)
        self.classes_ = np.asarray(nb.classes_).astype(str)
        self.theta_ = np.asarray(nb.theta_, float)
        self.var_ = np.asarray(nb.var_, float)
        self.class_count_ = np.asarray(nb.class_count_, float)
        self.epsilon_ = float(nb.epsilon_)
        if not self.epsilon_ >= EPSILON_FLOOR:  # every training row alike: GaussianNB's epsilon is 0
            self.var_ = self.var_ + (EPSILON_FLOOR - self.epsilon_)
            self.epsilon_ = EPSILON_FLOOR
        self.log_prior_ = np.log(np.asarray(nb.class_prior_, float))
        self.weight_ = self.class_count_.copy()
        return self

    def add_samples(self, X: np.ndarray, name: str, *, prior_count: float = 0.0,
                    weight: str = "count") -> GaussianClasses:
        """Add samples of class ``name`` (new or known) by updating the class sums, no refit.

        A class is its count n, mean and variance (sums of x and x^2): a new class gets
        the samples' mean and ddof=0 variance; a known class merges them (Chan et al.'s
        pooled update, as GaussianNB.partial_fit). The smoothing ``epsilon_`` of the
        first fit is kept (as partial_fit does). A new class is inserted in sorted order,
        where a refit would put it.

        Class priors are weights / total. ``weight="count"``: a class's weight is its
        sample count, so the priors are what a refit gives. ``weight="mean"``: a new
        class gets the mean weight of the classes it joins, and merged samples leave
        weights unchanged. A training set's class counts say how many samples were
        collected, not how often an object turns up; a class promoted from 5 samples
        would otherwise start with 1/4 of a 20-sample class's prior. That costs its
        mixture score ln 4 = 1.4 nats at the gate, and its posterior at the classifier.

        ``prior_count`` k0 > 0 shrinks a *new* class's variance towards the widest
        variance of the other classes (per feature), v = (m v_samples + k0 v_widest) /
        (m + k0): the posterior variance with k0 pseudo-samples of the widest known
        object's spread. A class promoted from a handful of samples otherwise gets a
        variance far too small (5 samples: ddof=0 variance 0.8x the true one on
        average; and a cluster's members were chosen for being close to each other),
        and the gate rejects the object's next samples (``docs/RECOGNISER.md``,
        "Promotion", for the measured effect of the prior).

        >>> g = GaussianClasses().fit(np.array([[0.0], [2.0], [10.0], [12.0]]), np.array(list("aabb")))
        >>> g = g.add_samples(np.array([[20.0], [24.0]]), "c")
        >>> g.classes_.tolist(), g.theta_[:, 0].tolist(), g.class_count_.tolist()
        (['a', 'b', 'c'], [1.0, 11.0, 22.0], [2.0, 2.0, 2.0])
        >>> g = g.add_samples(np.array([[30.0]]), "d", weight="mean")
        >>> np.exp(g.log_prior_).round(2).tolist()
        [0.25, 0.25, 0.25, 0.25]
        """
        if weight not in ("count", "mean"):
            raise ValueError(f"add_samples: weight must be 'count' or 'mean'; got {weight!r}")
        check_fitted(self, "theta_")
        if self.class_count_ is None:
            raise ValueError("add_samples: this model was saved without class counts (a state from "
                             "before promotion existed); refit it to promote")
        X = check_samples(X, self.theta_.shape[1], "add_samples")
        m = float(len(X))
        mu, var = X.mean(axis=0), X.var(axis=0)
        hit = np.flatnonzero(self.classes_ == name)
        if len(hit):
            k = int(hit[0])
            n = self.class_count_[k]
            old_mu, old_var = self.theta_[k], self.var_[k] - self.epsilon_
            tot = n + m
            ssd = n * old_var + m * var + (n * m / tot) * (old_mu - mu) ** 2
            self.theta_[k] = (n * old_mu + m * mu) / tot
            self.var_[k] = ssd / tot + self.epsilon_
            self.class_count_[k] = tot
            if weight == "count":
                self.weight_[k] = tot
        else:
            if prior_count > 0 and len(self.classes_):
                widest = (self.var_ - self.epsilon_).max(axis=0)
                var = (m * var + prior_count * widest) / (m + prior_count)
            k = int(np.searchsorted(self.classes_, name))
            self.classes_ = np.array([*self.classes_[:k].tolist(), name, *self.classes_[k:].tolist()])
            self.theta_ = np.insert(self.theta_, k, mu, axis=0)
            self.var_ = np.insert(self.var_, k, var + self.epsilon_, axis=0)
            self.class_count_ = np.insert(self.class_count_, k, m)
            self.weight_ = np.insert(self.weight_, k, m if weight == "count" else self.weight_.mean())
        self.log_prior_ = np.log(self.weight_ / self.weight_.sum())
        return self

    def class_log_likelihood(self, X: np.ndarray) -> np.ndarray:
        """ln p(x | y), shape (n, classes): the same terms GaussianNB uses."""
        check_fitted(self, "theta_")
        X = np.atleast_2d(np.asarray(X, float))
        norm = -0.5 * np.sum(np.log(2.0 * np.pi * self.var_), axis=1)
        d2 = ((X[:, None, :] - self.theta_[None]) ** 2 / self.var_[None]).sum(axis=2)
        return norm[None] - 0.5 * d2

    def joint_log_likelihood(self, X: np.ndarray) -> np.ndarray:
        """ln p(y) + ln p(x | y) (equals ``GaussianNB.predict_joint_log_proba``)."""
        return self.class_log_likelihood(X) + self.log_prior_[None]

    def to_state(self) -> dict[str, Any]:
        return {"var_smoothing": self.var_smoothing, "classes": self.classes_.tolist(),
                "theta": self.theta_, "var": self.var_, "log_prior": self.log_prior_,
                "class_count": self.class_count_, "weight": self.weight_, "epsilon": self.epsilon_}

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> GaussianClasses:
        g = cls(var_smoothing=s["var_smoothing"])
        g.classes_ = np.array(s["classes"], dtype=str)
        g.theta_ = np.asarray(s["theta"], float)
        g.var_ = np.asarray(s["var"], float)
        g.log_prior_ = np.asarray(s["log_prior"], float)
        # states written before promotion existed have no counts: they cannot take new samples
        g.class_count_ = np.asarray(s["class_count"], float) if "class_count" in s else None
        # states from before class weights: the weights were the counts
        g.weight_ = (np.asarray(s["weight"], float) if "weight" in s else
                     None if g.class_count_ is None else g.class_count_.copy())
        g.epsilon_ = float(s.get("epsilon", 0.0))
        return g


def check_samples(X: np.ndarray, d: int, what: str) -> np.ndarray:
    """``X`` as a finite (m >= 1, d) float array, else ``ValueError`` naming ``what``."""
    X = np.atleast_2d(np.asarray(X, float))
    if len(X) == 0 or X.shape[1] != d or not np.isfinite(X).all():
        raise ValueError(f"{what}: expected finite samples of shape (m >= 1, {d}); got {X.shape}")
    return X


def check_xy(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    X = np.asarray(X, float)
    y = np.asarray(y)
    if X.ndim != 2 or len(X) != len(y):
        raise ValueError(f"expected X of shape (n, d) and y of length n; got {X.shape} and {y.shape}")
    if len(X) == 0:
        raise ValueError("no training samples")
    if not np.isfinite(X).all():
        raise ValueError("training samples must be finite")
    return X, y


class NaiveBayesClassifier(Configurable):
    """Known-object classifier: maximum posterior argmax_y p(y | x) of a Gaussian NB.

    Parameters
    ----------
    var_smoothing : float
        As in scikit-learn's GaussianNB (fraction of the largest feature variance
        added to every variance).
    promotion_prior, promotion_weight
        As :class:`NoveltyGate`'s (for :meth:`promote`).
    """

    params = CLASSIFIER_PARAMS

    def setup(self) -> None:
        self.model_: GaussianClasses | None = None

    def fit(self, X: np.ndarray, y: np.ndarray) -> NaiveBayesClassifier:
        self.model_ = GaussianClasses(var_smoothing=self.var_smoothing).fit(X, y)
        self.classes_ = self.model_.classes_
        return self

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """p(y | x) for every known class (columns in ``classes_`` order)."""
        check_fitted(self, "model_")
        jll = self.model_.joint_log_likelihood(X)
        return np.exp(jll - logsumexp(jll, axis=1, keepdims=True))

    def predict(self, X: np.ndarray) -> np.ndarray:
        """The most probable known class of each row."""
        check_fitted(self, "model_")
        return self.classes_[np.argmax(self.model_.joint_log_likelihood(X), axis=1)]

    def predict_one(self, x: np.ndarray) -> str:
        return str(self.predict(np.asarray(x, float)[None])[0])

    def classify_one(self, x: np.ndarray) -> tuple[str, float]:
        """(argmax_y p(y|x), that posterior) of one row, from one joint log-likelihood (what
        :meth:`predict_proba` gives, without its logsumexp: the per-row hot path).

        >>> X = np.array([[0.0], [0.2], [5.0], [5.2]])
        >>> label, p = NaiveBayesClassifier().fit(X, np.array(list("aabb"))).classify_one(np.array([0.1]))
        >>> label, round(p, 6)
        ('a', 1.0)
        """
        check_fitted(self, "model_")
        jll = self.model_.joint_log_likelihood(np.asarray(x, float)[None])[0]
        k = int(np.argmax(jll))
        return str(self.classes_[k]), float(1.0 / np.exp(jll - jll[k]).sum())

    def promote(self, X: np.ndarray, name: str) -> NaiveBayesClassifier:
        """Add samples of class ``name`` (new or known) by sums (:meth:`GaussianClasses.add_samples`,
        a new class's variance shrunk with ``promotion_prior`` pseudo-samples, its prior
        set by ``promotion_weight``)."""
        check_fitted(self, "model_")
        self.model_.add_samples(X, str(name), prior_count=self.promotion_prior,
                                weight=self.promotion_weight)
        self.classes_ = self.model_.classes_
        return self

    def to_state(self) -> dict[str, Any]:
        check_fitted(self, "model_")
        return {**self.get_params(), "model": self.model_.to_state()}

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> NaiveBayesClassifier:
        c = cls(**{k: s[k] for k in cls.params if k in s})  # older states: defaults
        c.model_ = GaussianClasses.from_state(s["model"])
        c.classes_ = c.model_.classes_
        return c
