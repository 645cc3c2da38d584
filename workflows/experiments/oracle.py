"""Where ours wins and loses: the oracle experiment and the estimator diagnostics.

Per repetition, on the samples our default gate routes (paper values, as
``ours (paper values)`` in Table III), the clusterer runs with the regression's
estimate in eqs. 10-11 replaced by the truth of the founding sample's class
(its mean / variance over every row of that class, in the repetition's scaled
space), alpha and beta unchanged:

* ``true mean``: ``W_mu a_x`` -> the class mean;
* ``true variance``: ``W_sigma2 a_x`` -> the class variance;
* ``true mean and variance``: both; and both used directly (alpha 0, beta 1).

Beside them, the founding sample as centre (alpha = 1), "ours, improved" at
its defaults (:class:`~streamosr_haptics.operators.recogniser.cluster_estimators.BayesianClusterer`),
the hierarchical Bayes method's clustering at its defaults, and the same with every new
cluster founded with its class's true statistics (count, mean, scatter of all its rows:
its ceiling when the estimate is perfect; it still decides join or found by its rule).
The diagnostics measure the estimate directly, for every routed sample of a
novel class taken as a founder: the distance of the regression's centre
``W_mu a_x``, of the paper's mixed centre (alpha = 0.4) and of the sample itself
from the class mean, in class standard deviations (``sqrt(sum_d (c_d -
mu_d)^2 / sigma_d^2)``; a sample of the class is sqrt(chi^2_4) away, median
1.83), and the ratio of the predicted variance ``W_sigma2 a_x`` to the class
variance (median over features). The lambda check runs ours (paper values)
with the ridge lambda of eqs. 8-9 at each of :data:`LAMBDA_CHECK` on the
training split's inner folds (validation ARI) and on the test stream, and the
lambda that leave-one-class-out regression error picks
(:func:`~streamosr_haptics.operators.recogniser.regression.select_lambda`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr_haptics.operators.recogniser.cluster_estimators import BayesianClusterer
from streamosr_haptics.operators.recogniser.clusterer import OnlineClusterer
from streamosr_haptics.operators.recogniser.hierarchical import BayesOpenSet
from streamosr_haptics.operators.recogniser.open_set import OpenSetRecogniser, novel_label
from streamosr_haptics.operators.recogniser.protocol import Split, run_stream
from streamosr_haptics.operators.recogniser.regression import class_moments, select_lambda
from streamosr_haptics.workflows.experiments.methods import (
    BAYES,
    PAPER_DEFAULTS,
    BayesClusterer,
    ours_gate,
)
from streamosr_haptics.workflows.experiments.tuning import ari_all, inner_splits, scale

__all__ = ["LAMBDA_CHECK", "ORACLE_ROWS", "BayesOracleClusterer", "OracleClusterer", "oracle_task"]

#: the ridge lambdas checked (both eqs. 8 and 9)
LAMBDA_CHECK = (0.01, 0.1, 1.0, 10.0, 100.0)
ORACLE_ROWS = ("ours (regression centre and spread)", "true mean", "true variance",
               "true mean and variance", "true mean and variance, used directly (alpha 0, beta 1)",
               "founding sample as centre (alpha = 1)", "ours, improved (defaults)",
               f"{BAYES} (defaults)",
               f"{BAYES}, a new cluster founded with its class's true statistics")


class _TruthFounder(BayesOpenSet):
    """The hierarchical Bayes model whose new cluster starts from the founder's class's true
    statistics (every row of that class): count, mean and scatter in its scaled space."""

    truth: dict[str, np.ndarray] = {}
    label_: str | None = None

    def _found(self, z: np.ndarray, pos: int) -> int:
        rows = self._scale(self.truth[str(self.label_)])
        m = rows.mean(axis=0)
        dev = rows - m
        r = self.clusters_.add(float(len(rows)), m, (dev[:, :, None] * dev[:, None, :]).sum(axis=0),
                               1, novel_label(self.next_id_), self.next_id_, [pos])
        self.next_id_ += 1
        return r


class BayesOracleClusterer(BayesClusterer):
    """:class:`BayesClusterer` founding each new cluster with its class's true statistics
    (``truth``: class -> its rows in the oracle's scaled space; set ``label_`` per sample)."""

    def __init__(self, *, truth: dict[str, np.ndarray], seed: int = 0) -> None:
        self.model = _TruthFounder(seed=seed, log_columns=[])
        self.model.truth = truth

    @property
    def label_(self) -> str | None:
        return self.model.label_

    @label_.setter
    def label_(self, v: str | None) -> None:
        self.model.label_ = v


class OracleClusterer(OnlineClusterer):
    """Ours with the true mean and/or variance of the founder's class (set ``label_`` first)."""

    def __init__(self, *, truth: dict[str, tuple[np.ndarray, np.ndarray]], mean: bool,
                 var: bool, **kw: Any) -> None:
        super().__init__(**kw)
        self.truth, self.use_mean, self.use_var = truth, mean, var
        self.label_: str | None = None

    def new_cluster_parameters(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eqs. 10-11 with ``W_mu a_x`` / ``W_sigma2 a_x`` replaced by the class's truth."""
        x = np.asarray(x, float)
        mu, v = self.truth[str(self.label_)]
        m_est = mu if self.use_mean else self.regression_.predict_mean(x[None])[0]
        v_est = v if self.use_var else self.regression_.predict_var(x[None])[0]
        mean = (1.0 - self.alpha) * m_est + self.alpha * x
        return mean, np.maximum(self.beta * v_est, self.var_floor_)


def _run(cl: Any, Zf: np.ndarray, yf: np.ndarray, Zr: np.ndarray, yr: np.ndarray) -> np.ndarray:
    cl.fit(Zf, yf)
    lab = []
    for z, t in zip(Zr, yr):
        if isinstance(cl, (OracleClusterer, BayesOracleClusterer)):
            cl.label_ = str(t)
        lab.append(cl.learn_one(z))
    out = np.array(lab, dtype=np.int64)
    out[cl.remove_outliers()] = -1
    return out


def _scores(Zf: np.ndarray, yf: np.ndarray, Zr: np.ndarray, yr: np.ndarray,
            seed: int, **kw: Any) -> float:
    return ari_all(yr, _run(OnlineClusterer(seed=seed, **dict(PAPER_DEFAULTS, **kw)), Zf, yf, Zr, yr))


def oracle_task(X: np.ndarray, labels: np.ndarray, split: Split, *, folds: int = 3
                ) -> dict[str, Any]:
    """The oracle rows, the estimator diagnostics and the lambda check for one repetition."""
    seed = split.seed
    rec = OpenSetRecogniser(seed=seed)
    res = run_stream(X, labels, split, rec)
    Zf, yf = rec.scaler.transform(X[split.train]), labels[split.train]
    routed = split.test[~res.known]
    Zr, yr = rec.scaler.transform(X[routed]), labels[routed]
    classes, mu, var = class_moments(rec.scaler.transform(X), labels)
    truth = {str(c): (mu[i], var[i]) for i, c in enumerate(classes)}
    Zall = rec.scaler.transform(X)
    rows_of = {str(c): Zall[labels == c] for c in classes}
    base = dict(PAPER_DEFAULTS, seed=seed)
    makers = {
        ORACLE_ROWS[0]: lambda: OnlineClusterer(**base),
        ORACLE_ROWS[1]: lambda: OracleClusterer(truth=truth, mean=True, var=False, **base),
        ORACLE_ROWS[2]: lambda: OracleClusterer(truth=truth, mean=False, var=True, **base),
        ORACLE_ROWS[3]: lambda: OracleClusterer(truth=truth, mean=True, var=True, **base),
        ORACLE_ROWS[4]: lambda: OracleClusterer(truth=truth, mean=True, var=True,
                                                **dict(base, alpha=0.0, beta=1.0)),
        ORACLE_ROWS[5]: lambda: OnlineClusterer(**dict(base, alpha=1.0)),
        ORACLE_ROWS[6]: lambda: BayesianClusterer(seed=seed),
        ORACLE_ROWS[7]: lambda: BayesClusterer(seed=seed),
        ORACLE_ROWS[8]: lambda: BayesOracleClusterer(truth=rows_of, seed=seed),
    }
    out: dict[str, Any] = {"rows": {name: {"ari_all": ari_all(yr, _run(make(), Zf, yf, Zr, yr))}
                                    for name, make in makers.items()}}
    # the estimate itself, each routed novel sample as a founder
    novel = ~np.isin(yr, split.known)
    reg = OnlineClusterer(**base).fit(Zf, yf).regression_
    Zn, yn = Zr[novel], yr[novel]
    if len(Zn):
        m_true = np.array([truth[str(t)][0] for t in yn])
        sd_true = np.sqrt(np.array([truth[str(t)][1] for t in yn]))
        pred = reg.predict_mean(Zn)
        alpha = PAPER_DEFAULTS["alpha"]

        def dist(c: np.ndarray) -> float:
            return float(np.median(np.sqrt((((c - m_true) / sd_true) ** 2).sum(axis=1))))

        ratio = reg.predict_var(Zn) / sd_true ** 2
        out["diagnostics"] = {"centre_regression": dist(pred),
                              "centre_paper": dist((1 - alpha) * pred + alpha * Zn),
                              "centre_sample": dist(Zn),
                              "var_ratio": float(np.median(np.median(ratio, axis=1))),
                              "n": int(len(Zn))}
    # lambda: validation (inner folds of the training split) and test
    Xtr, ytr = X[split.train], labels[split.train]
    share = 1.0 - len(split.known) / len(np.unique(labels))
    inner = []
    for s in inner_splits(ytr, seed=seed, folds=folds, novel_share=share):
        Zif, Ziv = scale(Xtr[s.train], Xtr[s.test])
        r = ~ours_gate(seed).fit(Zif, ytr[s.train]).is_known(Ziv)
        inner.append((Zif, ytr[s.train], Ziv[r], ytr[s.test][r]))
    lam: dict[str, Any] = {}
    for v in LAMBDA_CHECK:
        kw = {"lambda_mu": v, "lambda_sigma2": v}
        lam[str(v)] = {"validation": float(np.nanmean([_scores(*f, seed, **kw) for f in inner])),
                       "test": _scores(Zf, yf, Zr, yr, seed, **kw)}
    lmu, lvar = select_lambda(Zf, yf)
    lam["loco"] = {"lambda_mu": lmu, "lambda_sigma2": lvar,
                   "test": _scores(Zf, yf, Zr, yr, seed, lambda_mu=lmu, lambda_sigma2=lvar)}
    out["lambda"] = lam
    out["n_routed"] = int(len(yr))
    return out
