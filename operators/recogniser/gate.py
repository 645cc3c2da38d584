"""The Gaussian Naive Bayes novelty gate and known-object classifier (paper eq. 1).

One Gaussian per known class with a diagonal covariance (scikit-learn's
:class:`~sklearn.naive_bayes.GaussianNB` does the fitting). The novelty score
is the log-likelihood of a sample under the known classes,

    ln p(x | Y) = ln sum_y p(y) p(x | y)          (``score="mixture"``, default)

i.e. the log density of x under the whole known-object model (the class
mixture with the training class priors). ``score="max"`` uses the best single
class, max_y ln p(x | y), instead. We default to the mixture because it *is*
p(x|Y) as the paper writes it, it is smooth where two known classes overlap
(a sample between two similar objects is still likely under Y), and with
well-separated classes both agree to within ln p(y) (at most ln 12 here).

A sample is **known iff ln p(x|Y) >= tau_nov** (the paper prints eq. 1 with the
inequality reversed; ``../shared/paper/README.md``); known samples are classified
by the maximum posterior argmax_y p(y|x).

tau_nov is settable. When left ``None`` it is calibrated on the training data
for a target rate of known samples wrongly called novel (``target_novel_rate``,
default 0.05): the ``target_novel_rate`` quantile of **out-of-fold** scores from a
stratified ``cv_folds``-fold cross-validation (each training sample scored by a
model that did not see it). In-sample scores are optimistic — every training
point sits in the density it helped fit — so their quantile puts tau_nov too
high, and more than the target share of *unseen* known samples would be called
novel; out-of-fold scores behave like the scores of unseen known samples, which
is what the rate is about. ``calibration="train"``
uses the in-sample quantile instead (for comparison).

``threshold="conformal"`` replaces the quantile by the split-conformal rank for
``epsilon`` (:mod:`~streamosr_haptics.operators.recogniser.conformal`), exact with
``calibration="split"`` (a held-out share of each class the model does not see);
``per_class=True`` calibrates one threshold per class (Mondrian). Classes can be
added later by sums (:meth:`GaussianClasses.add_samples`, :meth:`NoveltyGate.promote`;
:mod:`~streamosr_haptics.operators.recogniser.promotion`).

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> X = np.vstack([rng.normal(0, 1, (40, 4)), rng.normal(6, 1, (40, 4))])
>>> y = np.array(["a"] * 40 + ["b"] * 40)
>>> gate = NoveltyGate(seed=0).fit(X, y)
>>> gate.is_known(np.array([[0.0, 0, 0, 0], [30.0, 30, 30, 30]])).tolist()
[True, False]
>>> NaiveBayesClassifier().fit(X, y).predict(np.array([[6.0, 6, 6, 6]])).tolist()
['b']
"""
from __future__ import annotations

import math
import warnings
import zlib
from typing import Any

import numpy as np

from streamosr.params import Configurable, Param
from streamosr_haptics.operators.recogniser.bayes import (
    CLASSIFIER_PARAMS,
    PROMOTION_PRIOR,
    PROMOTION_WEIGHT,
    VAR_SMOOTHING,
    GaussianClasses,
    NaiveBayesClassifier,
    check_samples,
    check_xy,
)
from streamosr_haptics.operators.recogniser.checks import check_fitted
from streamosr_haptics.operators.recogniser.conformal import conformal_threshold

__all__ = ["CLASSIFIER_PARAMS", "GATE_PARAMS", "GaussianClasses", "NaiveBayesClassifier",
           "NoveltyGate", "check_samples"]


#: the novelty gate's settings (:class:`NoveltyGate`)
GATE_PARAMS: dict[str, Param] = {
    "score": Param(str, "mixture", choices=("mixture", "max"),
                   doc="ln sum_y p(y)p(x|y) or max_y ln p(x|y)"),
    "tau_nov": Param(float, None, nullable=True, doc="threshold; unset: calibrated"),
    "threshold": Param(str, "quantile", choices=("quantile", "conformal"),
                       doc="tau_nov rule: target_novel_rate quantile (the paper's tables) or "
                           "split conformal at epsilon"),
    "target_novel_rate": Param(float, 0.05, interval=(0.0, 1.0), open_high=True,
                               doc="quantile rule: fraction of known samples called novel"),
    "epsilon": Param(float, 0.05, interval=(0.0, 1.0), open_low=True, open_high=True,
                     doc="conformal rule: bound on the expected false-novel rate"),
    "per_class": Param(bool, False, doc="class-conditional (Mondrian) thresholds tau_y"),
    "calibration": Param(str, "cv", choices=("cv", "train", "split"),
                         doc="held-out scores: out-of-fold (cv), in-sample, or a held-out "
                             "split the gate's model does not see"),
    "calibration_fraction": Param(float, 0.25, interval=(0.0, 1.0), open_low=True,
                                  open_high=True, doc="share of each class held out (split)"),
    "cv_folds": Param(int, 5, interval=(2, None), doc="folds of the calibration"),
    "var_smoothing": VAR_SMOOTHING,
    "promotion_prior": PROMOTION_PRIOR,
    "promotion_weight": PROMOTION_WEIGHT,
    "seed": Param(int, 0, interval=(0, None), doc="seed of the calibration folds"),
}


class NoveltyGate(Configurable):
    """Known iff ln p(x | Y) >= tau_nov (paper eq. 1, inequality as corrected).

    Parameters
    ----------
    score : {"mixture", "max"}
        ln sum_y p(y) p(x|y) (default) or max_y ln p(x|y).
    tau_nov : float or None
        The threshold; ``None`` calibrates it in :meth:`fit` (``tau_nov_``).
    threshold : {"quantile", "conformal"}
        How tau_nov is calibrated from held-out scores: their ``target_novel_rate``
        quantile (the paper's tables) or the split-conformal rank for ``epsilon``
        (:mod:`~streamosr_haptics.operators.recogniser.conformal`).
    target_novel_rate : float
        Quantile rule: the fraction of known samples the gate may call novel.
    epsilon : float in (0, 1)
        Conformal rule: the promised bound on the expected false-novel rate.
    per_class : bool
        Class-conditional (Mondrian) thresholds tau_y on ln p(x|y): known iff
        ln p(x|y) >= tau_y for some class y.
    calibration : {"cv", "train", "split"}
        Held-out scores: out-of-fold (default), in-sample, or a held-out split of
        ``calibration_fraction`` of each class that the gate's model does not see
        (exact split conformal; the model is fitted on the rest).
    calibration_fraction : float in (0, 1)
        Share of each class held out with ``calibration="split"``.
    cv_folds : int
        Folds of the stratified cross-validation (reduced to the smallest class size).
    var_smoothing : float
        Passed to GaussianNB.
    promotion_prior : float
        Pseudo-samples of the widest known spread a promoted class's variance is shrunk
        with (:meth:`GaussianClasses.add_samples`).
    promotion_weight : {"mean", "count"}
        A promoted class's prior p(y): the mean of the known classes' (default), or
        its sample count (what a refit would give; :meth:`GaussianClasses.add_samples`).
    seed : int
        Seeds the fold assignment and the split.

    The training samples are kept (``train_X_``, ``train_y_``) so that tau_nov can
    be re-derived when :meth:`promote` adds a class.
    """

    params = GATE_PARAMS

    def setup(self) -> None:
        self.model_: GaussianClasses | None = None

    def _scores(self, model: GaussianClasses, X: np.ndarray) -> np.ndarray:
        if self.score == "mixture":
            jll = model.joint_log_likelihood(X)
            top = jll.max(axis=1, keepdims=True)  # logsumexp without scipy's per-call overhead
            return (top + np.log(np.exp(jll - top).sum(axis=1, keepdims=True)))[:, 0]
        return model.class_log_likelihood(X).max(axis=1)

    # -- fitting and calibration -------------------------------------------------------
    def fit(self, X: np.ndarray, y: np.ndarray) -> NoveltyGate:
        X, y = check_xy(X, y)
        self.train_X_, self.train_y_ = X.copy(), np.asarray(y).astype(str)
        self.promoted_: list[str] = []  # classes added by promote(), in order
        _, counts = np.unique(self.train_y_, return_counts=True)
        self.folds_ = min(self.cv_folds, int(counts.min()))
        held = self._held_out_mask()
        fit_X, fit_y = (X[~held], self.train_y_[~held]) if held.any() else (X, self.train_y_)
        self.model_ = GaussianClasses(var_smoothing=self.var_smoothing).fit(fit_X, fit_y)
        self.classes_ = self.model_.classes_
        self._calibrate()
        return self

    def _held_out_mask(self) -> np.ndarray:
        """``calibration="split"``: the held-out rows, per class, stable when classes are added.

        Class c's rows are permuted by a generator seeded with (seed, crc32(c)) and the
        first round(fraction * n_c) held out (at least one, at most n_c - 1).
        """
        y = self.train_y_
        held = np.zeros(len(y), bool)
        if self.calibration != "split":
            return held
        for c in np.unique(y):
            rows = np.flatnonzero(y == c)
            if len(rows) < 2:
                continue
            rng = np.random.default_rng([int(self.seed), zlib.crc32(str(c).encode())])
            k = int(np.clip(round(self.calibration_fraction * len(rows)), 1, len(rows) - 1))
            held[rows[rng.permutation(len(rows))[:k]]] = True
        return held

    def _held_out_scores(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(score, own-class score ln p(x_i|y_i), y_i) of every held-out training sample."""
        X, y = self.train_X_, self.train_y_
        if self.calibration == "train" or (self.calibration == "cv" and self.folds_ < 2):
            return self._score_own(self.model_, X, y) + (y,)
        if self.calibration == "split":
            held = self._held_out_mask()
            return self._score_own(self.model_, X[held], y[held]) + (y[held],)
        score, own = np.empty(len(X)), np.empty(len(X))
        # imported here: scikit-learn costs seconds of a live worker's start, which never fits
        from sklearn.model_selection import StratifiedKFold

        cv = StratifiedKFold(n_splits=self.folds_, shuffle=True, random_state=self.seed)
        with warnings.catch_warnings():  # a promoted class may have fewer members than folds
            warnings.filterwarnings("ignore", message="The least populated class")
            for tr, te in cv.split(X, y):
                m = self._fold_model(X[tr], y[tr])
                score[te], own[te] = self._score_own(m, X[te], y[te])
        return score, own, y

    def _fold_model(self, X: np.ndarray, y: np.ndarray) -> GaussianClasses:
        """A calibration fold's model, built as the gate's own: fitted on the classes of the
        first fit, promoted classes added by :meth:`GaussianClasses.add_samples` (with the
        same variance prior; a fold model fitted on 4 samples of a promoted class would
        score its held-out sample far too low and drag tau_nov down)."""
        late = np.isin(y, list(self.promoted_))
        m = GaussianClasses(var_smoothing=self.var_smoothing).fit(X[~late], y[~late])
        for c in self.promoted_:
            rows = y == c
            if rows.any():
                m.add_samples(X[rows], c, prior_count=self.promotion_prior,
                              weight=self.promotion_weight)
        return m

    def _score_own(self, model: GaussianClasses, X: np.ndarray, y: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        ll = model.class_log_likelihood(X)
        col = np.searchsorted(model.classes_, y)
        ok = (col < len(model.classes_)) & (model.classes_[np.minimum(col, len(model.classes_) - 1)] == y)
        own = np.where(ok, ll[np.arange(len(X)), np.minimum(col, len(model.classes_) - 1)], -np.inf)
        return self._scores(model, X), own

    def _rule(self, scores: np.ndarray) -> tuple[float, bool]:
        """(tau, promise kept) from held-out scores by the chosen rule."""
        scores = scores[np.isfinite(scores)]
        if not len(scores):
            return -math.inf, False
        if self.threshold == "conformal":
            t = conformal_threshold(scores, self.epsilon)
            return t.tau, t.feasible
        if self.target_novel_rate > 0:
            return float(np.quantile(scores, self.target_novel_rate)), True
        return float(scores.min()), True

    def _calibrate(self) -> None:
        """Set ``tau_nov_`` (and ``class_tau_`` if per_class) from the training samples."""
        self.class_tau_ = np.full(len(self.classes_), -math.inf)
        self.feasible_ = True
        if self.tau_nov is not None:
            self.tau_nov_ = float(self.tau_nov)
            self.calibration_scores_ = np.zeros(0)
            return
        score, own, y = self._held_out_scores()
        self.calibration_scores_ = score
        self.tau_nov_, self.feasible_ = self._rule(score)
        if self.per_class:
            ok = []
            for k, c in enumerate(self.classes_):
                self.class_tau_[k], feasible = self._rule(own[y == c])
                ok.append(feasible)
            self.feasible_ = all(ok)

    def promote(self, X: np.ndarray, name: str) -> NoveltyGate:
        """Add samples of class ``name`` (new or known) and re-derive tau_nov.

        The class statistics are updated by sums (:meth:`GaussianClasses.add_samples`);
        with ``calibration="split"`` the samples' held-out share goes to calibration
        only. Then the threshold is re-derived from the enlarged training set by the
        same rule as in :meth:`fit`.
        """
        check_fitted(self, "model_")
        X = check_samples(X, self.train_X_.shape[1], "promote")
        if self.model_.class_count_ is None or (not len(self.train_X_) and self.tau_nov is None):
            raise ValueError("promote: this gate was saved without its class counts or training "
                             "rows (a state from before promotion existed); refit it to promote")
        if str(name) not in set(self.classes_.tolist()):
            self.promoted_.append(str(name))
        start = len(self.train_X_)
        self.train_X_ = np.vstack([self.train_X_, X])
        self.train_y_ = np.concatenate([self.train_y_, np.full(len(X), str(name))])
        new = np.zeros(len(self.train_X_), bool)
        new[start:] = True
        to_model = new & ~self._held_out_mask()
        if not to_model.any():
            to_model = new
        self.model_.add_samples(self.train_X_[to_model], str(name), prior_count=self.promotion_prior,
                                weight=self.promotion_weight)
        self.classes_ = self.model_.classes_
        self._calibrate()
        return self

    # -- deciding ------------------------------------------------------------------------
    def score_samples(self, X: np.ndarray) -> np.ndarray:
        """The novelty score ln p(x | Y) of each row (higher: more like a known object)."""
        check_fitted(self, "model_")
        return self._scores(self.model_, X)

    def is_known(self, X: np.ndarray) -> np.ndarray:
        """``score_samples(X) >= tau_nov_`` (per_class: ln p(x|y) >= tau_y for some y)."""
        return self.decide(X)[0]

    def decide(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(is_known, score)`` computed once."""
        s = self.score_samples(X)
        if self.per_class and self.tau_nov is None:
            ll = self.model_.class_log_likelihood(X)
            return (ll >= self.class_tau_[None]).any(axis=1), s
        return s >= self.tau_nov_, s

    # -- state ---------------------------------------------------------------------------
    def to_state(self) -> dict[str, Any]:
        check_fitted(self, "model_")
        return {**self.get_params(), "tau_nov_": self.tau_nov_, "class_tau": self.class_tau_,
                "feasible": self.feasible_, "folds": self.folds_, "train_X": self.train_X_,
                "train_y": self.train_y_.tolist(), "promoted": list(self.promoted_),
                "model": self.model_.to_state()}

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> NoveltyGate:
        g = cls(**{k: s[k] for k in cls.params if k in s})  # older states: defaults
        g.model_ = GaussianClasses.from_state(s["model"])
        g.classes_ = g.model_.classes_
        g.tau_nov_ = float(s["tau_nov_"])
        g.class_tau_ = np.asarray(s.get("class_tau", np.full(len(g.classes_), -math.inf)), float)
        g.feasible_ = bool(s.get("feasible", True))
        g.folds_ = int(s.get("folds", g.cv_folds))
        d = g.model_.theta_.shape[1]
        g.train_X_ = np.asarray(s.get("train_X", np.zeros((0, d))), float).reshape(-1, d)
        g.train_y_ = np.array(s.get("train_y", []), dtype=str)
        g.promoted_ = [str(c) for c in s.get("promoted", [])]
        return g
