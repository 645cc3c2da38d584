"""A hierarchical Bayesian open-set recogniser ("bayes"): one model for known classes and novel clusters.

Every class -- a known object, a novel cluster, a promoted cluster -- is a Gaussian with
unknown mean and covariance under a conjugate prior, and every decision uses its
**posterior predictive** (a Student-t): a cluster of two samples is wide and
heavy-tailed, one of fifty sharp. Features are the recogniser's
:class:`~streamosr_haptics.operators.recognition.scaling.FeatureScaler` output (log stiffness
and viscosity, standardised on the training rows).

* ``covariance="full"``: Normal-Inverse-Wishart, ``mu | S ~ N(m0, S / k0)``, ``S ~ IW(nu0, Psi0)``
  (``Psi0`` diagonal); the predictive is a multivariate t with ``nu_n - D + 1`` degrees of
  freedom. ``"diag"``: a Normal-Inverse-Gamma per feature (the predictive a product of t's).
* **The prior of a new class is learnt from the known ones** (empirical Bayes): ``m0`` is
  the mean of the known class centres and ``(k0, nu0, Psi0)`` (diag: ``k0, a0, b0`` per
  feature) maximise the known classes' marginal likelihood (type-II maximum likelihood):
  the spread of their centres and of their covariances. ``prior_strength`` scales the
  prior's pseudo-counts (``nu0 - D - 1`` and ``k0``; same mean covariance).
* **Novelty** (``novelty``): ``"threshold"``: known iff the calibrated score -- the log
  predictive of the best known class (``score="max"``) or of their mixture -- is at least
  ``tau_nov_``, the ``target_novel_rate`` quantile of out-of-fold training scores (as
  :class:`~streamosr_haptics.operators.recognition.gate.NoveltyGate`); ``"posterior"``: the
  open-set posterior of a Dirichlet-process mixture, known iff the best known class
  ``n_k p(x | k)`` beats both every novel cluster ``n_c p(x | c)`` and a new class
  ``crp_alpha p(x | prior)``; ``"either"``: novel when either says so.
* **Known samples** get ``argmax_k pi_k p(x | k)`` over the known classes.
* **Novel samples** join the cluster of highest CRP posterior ``n_c p(x | c)`` or found
  one (``crp_alpha p(x | prior)``); the label is fixed at arrival, and the cluster's
  posterior is updated at once.
* ``finish()`` removes clusters of fewer than ``tau_out`` samples (returns their
  stream positions); ``promote(c, name)`` turns cluster ``c`` into known class ``name``
  with its posterior, which keeps learning from the samples it recognises
  (``learn_known="promoted"``; ``"all"`` lets every known class learn, ``"none"`` none).

**Exactness.** Decisions and updates use only IEEE-754 basic operations (``+ - * /``,
``sqrt``, :mod:`~streamosr_haptics.operators.recognition.portable`'s ``log``/``exp``),
elementwise: no BLAS, no ``np.linalg`` and no CPU-dispatched transcendental after
:meth:`fit`; the log-gamma terms (scipy, at update time) and every derived array are
part of :meth:`to_state`, so a restored model decides as the uninterrupted one, bit for bit.

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> X = np.vstack([rng.normal(m, 0.05 * m, (20, 4)) for m in (1.0, 2.0, 4.0)])
>>> y = np.repeat(["a", "b", "c"], 20)
>>> rec = BayesOpenSet(seed=0).fit(X, y)
>>> step = rec.learn_one(np.array([2.0, 2.0, 2.0, 2.0]))
>>> step.known, step.label
(True, 'b')
>>> [rec.learn_one(np.full(4, v)).label for v in (9.0, 9.1, 0.3)]
['novel-0', 'novel-0', 'novel-1']
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from streamosr.params import Configurable, Param
from streamosr_haptics.operators.baselines._checks import check_fitted
from streamosr_haptics.operators.messages import PROPERTIES
from streamosr_haptics.operators.recognition import portable
from streamosr_haptics.operators.recognition.promotion import Promotion
from streamosr_haptics.operators.recognition.recogniser import Step
from streamosr_haptics.operators.recognition.rows import novel_label
from streamosr_haptics.operators.recognition.scaling import LOG_COLUMNS, FeatureScaler

__all__ = ["BAYES_PARAMS", "BayesOpenSet", "ClassBank", "Prior", "fit_prior"]

KNOWN, NOVEL, PROMOTED = 0, 1, 2
_LOG_PI = 1.1447298858494002  # log(pi)

#: the method's settings (:class:`BayesOpenSet`)
BAYES_PARAMS: dict[str, Param] = {
    "covariance": Param(str, "full", choices=("full", "diag"),
                        doc="Normal-Inverse-Wishart (full) or Normal-Inverse-Gamma per feature (diag)"),
    "prior_strength": Param(float, 1.0, interval=(0.0, None), open_low=True,
                            doc="multiplies the empirical-Bayes prior's pseudo-counts (k0, nu0 - D + 1; diag k0, a0)"),
    "novelty": Param(str, "threshold", choices=("threshold", "posterior", "either"),
                     doc="known iff the calibrated score >= tau_nov (threshold), by the open-set "
                         "posterior (posterior), or both (either: novel when one says so)"),
    "score": Param(str, "max", choices=("max", "mixture"),
                   doc="threshold score: log predictive of the best known class, or of their mixture"),
    "target_novel_rate": Param(float, 0.05, interval=(0.0, 1.0), open_high=True,
                               doc="threshold: share of held-out known samples called novel"),
    "cv_folds": Param(int, 5, interval=(2, None), doc="folds of the out-of-fold calibration"),
    "crp_alpha": Param(float, 1.0, interval=(0.0, None), open_low=True,
                       doc="CRP concentration: weight of a new class against n_c of a cluster"),
    "tau_out": Param(int, 3, interval=(0, None), doc="clusters with fewer samples are outliers at finish()"),
    "learn_known": Param(str, "promoted", choices=("promoted", "all", "none"),
                         doc="which known classes learn from the samples they recognise"),
    "log_columns": LOG_COLUMNS,
    "seed": Param(int, 0, interval=(0, None), doc="seed of the calibration folds"),
}


# -- the prior ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Prior:
    """Conjugate prior of a class's mean and covariance in the scaled feature space.

    ``full``: NIW(m0, k0, nu0, psi0) with ``psi0`` a (D, D) matrix (diagonal here).
    ``diag``: per feature NIG(m0, k0, a0, b0); ``k0``, ``a0``, ``b0`` are (D,) arrays.
    """

    covariance: str
    m0: np.ndarray
    k0: np.ndarray  # () full, (D,) diag
    nu0: float = 0.0  # full
    psi0: np.ndarray | None = None  # full (D, D)
    a0: np.ndarray | None = None  # diag (D,)
    b0: np.ndarray | None = None  # diag (D,)

    def scaled(self, strength: float) -> Prior:
        """The prior with its pseudo-counts multiplied by ``strength`` (``k0``, and ``nu0 - D + 1``
        (diag: ``a0``)), its mean precision kept (``psi0 / nu0``; diag ``b0 / a0``)."""
        if strength == 1.0:
            return self
        d = len(self.m0)
        if self.covariance == "full":
            nu = d - 1.0 + strength * (self.nu0 - d + 1.0)
            return Prior("full", self.m0, self.k0 * strength, nu, self.psi0 * (nu / self.nu0))
        assert self.a0 is not None and self.b0 is not None
        a = self.a0 * strength
        return Prior("diag", self.m0, self.k0 * strength, a0=a, b0=self.b0 * strength)

    def to_state(self) -> dict[str, Any]:
        out: dict[str, Any] = {"covariance": self.covariance, "m0": self.m0, "k0": np.asarray(self.k0)}
        if self.covariance == "full":
            out.update(nu0=float(self.nu0), psi0=self.psi0)
        else:
            out.update(a0=self.a0, b0=self.b0)
        return out

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> Prior:
        f = lambda v: np.ascontiguousarray(np.asarray(v, float))  # noqa: E731
        if s["covariance"] == "full":
            return cls("full", f(s["m0"]), f(s["k0"]), float(s["nu0"]), f(s["psi0"]))
        return cls("diag", f(s["m0"]), f(s["k0"]), a0=f(s["a0"]), b0=f(s["b0"]))


def _class_stats(Z: np.ndarray, y: np.ndarray) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """Classes (sorted), counts (K,), means (K, D) and scatter matrices (K, D, D) -- no BLAS."""
    classes = sorted(set(y.tolist()))
    n, mean, scatter = [], [], []
    for c in classes:
        Zc = Z[y == c]
        m = Zc.mean(axis=0)
        d = Zc - m
        n.append(float(len(Zc)))
        mean.append(m)
        scatter.append((d[:, :, None] * d[:, None, :]).sum(axis=0))
    return classes, np.array(n), np.array(mean), np.array(scatter)


def _multigammaln(a: np.ndarray, d: int) -> np.ndarray:
    from scipy.special import gammaln

    return d * (d - 1) / 4.0 * _LOG_PI + sum(gammaln(a + (1.0 - j) / 2.0) for j in range(1, d + 1))


def fit_prior(Z: np.ndarray, y: np.ndarray, covariance: str = "full") -> Prior:
    """Empirical-Bayes prior from labelled rows: type-II maximum likelihood over the classes.

    ``m0`` is the mean of the class means; the rest maximise the sum over classes of the
    log marginal likelihood of their rows (fit time only: scipy's optimiser, numpy).

    >>> rng = np.random.default_rng(3)
    >>> Z = np.vstack([rng.normal(rng.normal(0, 2, 2), 0.5, (30, 2)) for _ in range(8)])
    >>> p = fit_prior(Z, np.repeat(np.arange(8), 30), "full")
    >>> np.round(np.diag(p.psi0) / (p.nu0 - 3), 1).tolist()  # prior mean covariance ~ 0.25 I
    [0.3, 0.2]
    """
    from scipy.optimize import minimize
    from scipy.special import gammaln

    Z = np.asarray(Z, float)
    y = np.asarray(y).astype(str)
    _, n, mean, scatter = _class_stats(Z, y)
    k, d = mean.shape
    m0 = mean.mean(axis=0)
    dm = mean - m0
    if covariance == "full":
        pooled = np.maximum(np.array([np.diag(s) for s in scatter]).sum(axis=0) / n.sum(), 1e-12)

        def nll(theta: np.ndarray) -> float:
            psi = np.exp(theta[:d])
            nu0 = d - 1.0 + np.exp(theta[d])
            k0 = np.exp(theta[d + 1])
            kn = k0 + n
            nun = nu0 + n
            total = 0.0
            for i in range(k):
                P = np.diag(psi) + scatter[i] + (k0 * n[i] / kn[i]) * np.outer(dm[i], dm[i])
                sign, logdet = np.linalg.slogdet(P)
                if sign <= 0:
                    return 1e300
                total += (_multigammaln(nun[i] / 2.0, d) - _multigammaln(nu0 / 2.0, d)
                          + nu0 / 2.0 * np.log(psi).sum() - nun[i] / 2.0 * logdet
                          + d / 2.0 * np.log(k0 / kn[i]))
            return -float(total)

        start = np.concatenate([np.log(pooled * 3.0), [np.log(4.0), np.log(0.1)]])
        res = minimize(nll, start, method="Nelder-Mead",
                       options={"maxiter": 4000, "xatol": 1e-6, "fatol": 1e-8})
        th = res.x
        nu0 = d - 1.0 + float(np.exp(th[d]))
        return Prior("full", np.ascontiguousarray(m0), np.asarray(float(np.exp(th[d + 1]))), nu0,
                     np.ascontiguousarray(np.diag(np.exp(th[:d]))))
    ss = np.array([np.diag(s) for s in scatter])  # (K, D)
    a0, b0, k0 = np.empty(d), np.empty(d), np.empty(d)
    for j in range(d):
        def nll1(theta: np.ndarray, j: int = j) -> float:
            a, b, kk = np.exp(theta)
            kn = kk + n
            an = a + n / 2.0
            bn = b + 0.5 * ss[:, j] + kk * n * dm[:, j] ** 2 / (2.0 * kn)
            return -float((gammaln(an) - gammaln(a) + a * np.log(b) - an * np.log(bn)
                           + 0.5 * np.log(kk / kn)).sum())

        v = max(float(ss[:, j].sum() / n.sum()), 1e-12)
        res = minimize(nll1, np.log([2.0, 2.0 * v, 0.1]), method="Nelder-Mead",
                       options={"maxiter": 4000, "xatol": 1e-7, "fatol": 1e-9})
        a0[j], b0[j], k0[j] = np.exp(res.x)
    return Prior("diag", np.ascontiguousarray(m0), k0, a0=a0, b0=b0)


# -- posterior predictives -----------------------------------------------------------------------
@lru_cache(maxsize=4096)
def _gammaln(a: float) -> float:
    from scipy.special import gammaln

    return float(gammaln(a))


def _plog(v: float) -> float:
    return float(portable.log(np.array([v]))[0])


def _predictive_full(p: Prior, n: float, mean: np.ndarray, scatter: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(loc, W, half, const) of the multivariate-t predictive: log t(z) = const - half log(1 + |W (z - loc)|^2).

    Python floats and ``math.sqrt`` (IEEE, exact) for the D x D Cholesky factor; no BLAS.
    """
    d = len(p.m0)
    k0 = float(p.k0)
    kn = k0 + n
    nun = p.nu0 + n
    loc = (k0 * p.m0 + n * mean) / kn
    dm = mean - p.m0
    psi = p.psi0 + scatter + (k0 * n / kn) * (dm[:, None] * dm[None, :])
    v = nun - d + 1.0
    sigma = psi * ((kn + 1.0) / (kn * v))
    L = [[0.0] * d for _ in range(d)]
    for i in range(d):
        for j in range(i + 1):
            s = float(sigma[i, j])
            for k in range(j):
                s -= L[i][k] * L[j][k]
            if i == j:
                L[i][i] = math.sqrt(s) if s > 0 else 1e-150
            else:
                L[i][j] = s / L[j][j]
    inv = [[0.0] * d for _ in range(d)]  # L^-1, lower triangular
    for i in range(d):
        inv[i][i] = 1.0 / L[i][i]
        for j in range(i):
            s = 0.0
            for k in range(j, i):
                s += L[i][k] * inv[k][j]
            inv[i][j] = -s / L[i][i]
    rv = 1.0 / math.sqrt(v)
    W = np.array(inv) * rv
    logdet_half = float(portable.log(np.array([L[i][i] for i in range(d)])).sum())
    const = (_gammaln((v + d) / 2.0) - _gammaln(v / 2.0) - d / 2.0 * (_plog(v) + _LOG_PI)
             - logdet_half)
    return np.ascontiguousarray(loc), np.ascontiguousarray(W), (v + d) / 2.0, const


def _predictive_diag(p: Prior, n: float, mean: np.ndarray, scatter: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(loc, w, half, const): log t(z) = const - sum_d half_d log(1 + w_d (z_d - loc_d)^2)."""
    assert p.a0 is not None and p.b0 is not None
    ss = np.diag(scatter).copy() if scatter.ndim == 2 else scatter
    kn = p.k0 + n
    an = p.a0 + n / 2.0
    loc = (p.k0 * p.m0 + n * mean) / kn
    bn = p.b0 + 0.5 * ss + p.k0 * n * (mean - p.m0) ** 2 / (2.0 * kn)
    v = 2.0 * an
    scale2 = bn * (kn + 1.0) / (an * kn)
    w = 1.0 / (v * scale2)
    const = sum(_gammaln(float(a) + 0.5) - _gammaln(float(a)) for a in an) \
        - 0.5 * float(portable.log(np.pi * v * scale2).sum())
    return np.ascontiguousarray(loc), np.ascontiguousarray(w), np.ascontiguousarray(an + 0.5), const


def _sum_last(a: np.ndarray) -> np.ndarray:
    """Sum over the last axis, left to right (a fixed order, whatever numpy's reductions do)."""
    out = a[..., 0].copy()
    for j in range(1, a.shape[-1]):
        out = out + a[..., j]
    return out


class ClassBank:
    """The classes' sufficient statistics and posterior predictives, one row per class.

    Rows hold ``n`` (K,), ``mean`` (K, D), ``scatter`` (K, D, D), the predictive
    (``loc``, ``W``, ``half``, ``const``) and what the row is (``kind``: known, novel
    cluster or promoted; ``name``; ``cid``, the cluster id or -1). :meth:`log_predictive`
    evaluates every row at once with elementwise numpy.
    """

    def __init__(self, prior: Prior) -> None:
        self.prior = prior
        d = len(prior.m0)
        self.d = d
        self.full = prior.covariance == "full"
        self.n = np.zeros(0)
        self.mean = np.zeros((0, d))
        self.scatter = np.zeros((0, d, d))
        self.loc = np.zeros((0, d))
        self.W = np.zeros((0, d, d)) if self.full else np.zeros((0, d))
        self.half = np.zeros(0) if self.full else np.zeros((0, d))
        self.const = np.zeros(0)
        self.kind = np.zeros(0, dtype=np.int64)
        self.cid = np.zeros(0, dtype=np.int64)
        self.names: list[str] = []
        self.members: list[list[int]] = []
        self.prior_row = self._predictive(0.0, prior.m0.copy(), np.zeros((d, d)))

    def __len__(self) -> int:
        return len(self.n)

    def _predictive(self, n: float, mean: np.ndarray, scatter: np.ndarray) -> tuple[Any, ...]:
        if self.full:
            return _predictive_full(self.prior, n, mean, scatter)
        return _predictive_diag(self.prior, n, mean, scatter)

    def add(self, n: float, mean: np.ndarray, scatter: np.ndarray, kind: int, name: str, cid: int,
            members: list[int]) -> int:
        """Append a class; returns its row."""
        loc, W, half, const = self._predictive(n, mean, scatter)
        self.n = np.append(self.n, n)
        self.mean = np.ascontiguousarray(np.vstack([self.mean, mean[None]]))
        self.scatter = np.ascontiguousarray(np.concatenate([self.scatter, scatter[None]]))
        self.loc = np.ascontiguousarray(np.vstack([self.loc, loc[None]]))
        self.W = np.ascontiguousarray(np.concatenate([self.W, W[None]]))
        self.half = np.ascontiguousarray(np.concatenate([self.half, np.atleast_1d(half)[None]
                                                         if not self.full else [half]]))
        self.const = np.append(self.const, const)
        self.kind = np.append(self.kind, kind)
        self.cid = np.append(self.cid, cid)
        self.names.append(name)
        self.members.append(list(members))
        return len(self.n) - 1

    def _refresh(self, i: int) -> None:
        loc, W, half, const = self._predictive(float(self.n[i]), self.mean[i], self.scatter[i])
        self.loc[i], self.W[i], self.half[i], self.const[i] = loc, W, half, const

    def observe(self, i: int, z: np.ndarray) -> None:
        """Row ``i`` learns sample ``z`` (Welford: count, mean, scatter), predictive refreshed."""
        n = self.n[i] + 1.0
        delta = z - self.mean[i]
        self.mean[i] = self.mean[i] + delta / n
        self.scatter[i] = self.scatter[i] + (delta[:, None] * delta[None, :]) * ((n - 1.0) / n)
        self.n[i] = n
        self._refresh(i)

    def absorb(self, into: int, other: int) -> None:
        """Row ``into`` takes row ``other``'s statistics (pooled; ``other`` is left as it is)."""
        na, nb = self.n[into], self.n[other]
        n = na + nb
        delta = self.mean[other] - self.mean[into]
        self.mean[into] = self.mean[into] + delta * (nb / n)
        self.scatter[into] = (self.scatter[into] + self.scatter[other]
                              + (delta[:, None] * delta[None, :]) * (na * nb / n))
        self.n[into] = n
        self.members[into] = sorted(self.members[into] + self.members[other])
        self._refresh(into)

    def delete(self, rows: list[int]) -> None:
        keep = np.ones(len(self.n), bool)
        keep[rows] = False
        for attr in ("n", "mean", "scatter", "loc", "W", "half", "const", "kind", "cid"):
            setattr(self, attr, np.ascontiguousarray(getattr(self, attr)[keep]))
        self.names = [v for v, k in zip(self.names, keep) if k]
        self.members = [v for v, k in zip(self.members, keep) if k]

    def log_predictive(self, z: np.ndarray) -> np.ndarray:
        """log p(z | class) for every row (K,), elementwise only."""
        if not len(self.n):
            return np.zeros(0)
        diff = z[None, :] - self.loc
        if self.full:
            y = _sum_last(self.W * diff[:, None, :])  # (K, D): W (z - loc), lower triangular W
            q = _sum_last(y * y)
            return self.const - self.half * portable.log(1.0 + q)
        q = diff * diff * self.W
        return self.const - _sum_last(self.half * portable.log(1.0 + q))

    def prior_log_predictive(self, z: np.ndarray) -> float:
        """log p(z | a new class), the prior predictive."""
        loc, W, half, const = self.prior_row
        diff = z - loc
        if self.full:
            y = _sum_last(W * diff[None, :])
            return float(const - half * portable.log(np.array([1.0 + _sum_last(y * y)]))[0])
        return float(const - _sum_last(half * portable.log(1.0 + diff * diff * W)))

    def to_state(self) -> dict[str, Any]:
        return {"prior": self.prior.to_state(), "n": self.n, "mean": self.mean,
                "scatter": self.scatter, "loc": self.loc, "W": self.W, "half": self.half,
                "const": self.const, "kind": self.kind, "cid": self.cid, "names": list(self.names),
                "members": [list(m) for m in self.members],
                "prior_row": [self.prior_row[0], self.prior_row[1],
                              np.asarray(self.prior_row[2], float), float(self.prior_row[3])]}

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> ClassBank:
        b = cls.__new__(cls)
        b.prior = Prior.from_state(s["prior"])
        b.d = len(b.prior.m0)
        b.full = b.prior.covariance == "full"
        f = lambda v: np.ascontiguousarray(np.asarray(v, float))  # noqa: E731
        b.n, b.mean, b.scatter, b.loc = f(s["n"]), f(s["mean"]), f(s["scatter"]), f(s["loc"])
        b.W, b.half, b.const = f(s["W"]), f(s["half"]), f(s["const"])
        d = b.d
        b.mean = b.mean.reshape(-1, d)
        b.loc = b.loc.reshape(-1, d)
        b.scatter = b.scatter.reshape(-1, d, d)
        b.W = b.W.reshape((-1, d, d) if b.full else (-1, d))
        b.half = b.half.reshape(-1) if b.full else b.half.reshape(-1, d)
        b.kind = np.ascontiguousarray(np.asarray(s["kind"], np.int64))
        b.cid = np.ascontiguousarray(np.asarray(s["cid"], np.int64))
        b.names = [str(v) for v in s["names"]]
        b.members = [[int(i) for i in m] for m in s["members"]]
        pr = s["prior_row"]
        half = float(pr[2]) if b.full else f(pr[2])
        b.prior_row = (f(pr[0]), f(pr[1]), half, float(pr[3]))
        return b


# -- the recogniser ------------------------------------------------------------------------------
class BayesOpenSet(Configurable):
    """Hierarchical Bayesian open-set recogniser (a river-style plain model).

    Verbs: :meth:`fit` (raw features (n, 4), labels), :meth:`predict_one` (no state
    change), :meth:`learn_one` (decide and update), :meth:`promote`, :meth:`finish`
    (outlier removal: the removed stream positions), :meth:`to_state` / :meth:`from_state`.
    The settings are :data:`BAYES_PARAMS`; the module docstring says what each does.
    """

    params = BAYES_PARAMS

    def setup(self) -> None:
        self.bank_: ClassBank | None = None
        self._log_alpha = _plog(self.crp_alpha)

    # -- fitting ---------------------------------------------------------------------------------
    def fit(self, X: np.ndarray, y: np.ndarray) -> BayesOpenSet:
        """Scaler, empirical-Bayes prior, the known classes' posteriors and tau_nov, from training rows."""
        X = np.asarray(X, float)
        y = np.asarray(y).astype(str)
        if X.ndim != 2 or X.shape[1] != len(PROPERTIES) or len(y) != len(X):
            raise ValueError(f"fit needs X of shape (n, {len(PROPERTIES)}) ({', '.join(PROPERTIES)}) "
                             f"and one label per row; got X {X.shape}, y {y.shape}")
        if len(set(y.tolist())) < 2:
            raise ValueError("fit needs at least 2 known classes (the prior is learnt from them)")
        self.scaler_ = FeatureScaler(log_columns=list(self.log_columns)).fit(X)
        Z = self.scaler_.transform(X)
        self.fitted_prior_ = fit_prior(Z, y, self.covariance)
        self.bank_ = self._known_bank(Z, y, self.fitted_prior_)
        self.tau_nov_ = self._calibrate(Z, y)
        self.next_id_ = 0
        self.n_seen_ = 0
        self.routed_: list[int] = []
        self.removed_: list[int] = []
        self.promoted_: list[tuple[int, str]] = []
        return self

    def _known_bank(self, Z: np.ndarray, y: np.ndarray, prior: Prior) -> ClassBank:
        bank = ClassBank(prior.scaled(self.prior_strength))
        classes, n, mean, scatter = _class_stats(Z, y)
        for k, c in enumerate(classes):
            bank.add(float(n[k]), mean[k], scatter[k], KNOWN, c, -1, [])
        return bank

    def _known_score(self, bank: ClassBank, lp: np.ndarray, known: np.ndarray) -> float:
        if not known.any():
            return -math.inf
        if self.score == "max":
            return float(lp[known].max())
        w = portable.log(bank.n[known] / bank.n[known].sum()) + lp[known]
        top = w.max()
        return float(top + portable.log(np.array([portable.exp(w - top).sum()]))[0])

    def _calibrate(self, Z: np.ndarray, y: np.ndarray) -> float:
        """The target_novel_rate quantile of out-of-fold known scores (prior refitted per fold)."""
        from sklearn.model_selection import StratifiedKFold

        _, counts = np.unique(y, return_counts=True)
        folds = min(self.cv_folds, int(counts.min()))
        if folds < 2:
            scores = [self._known_score(self.bank_, self.bank_.log_predictive(z),
                                        self.bank_.kind != NOVEL) for z in Z]
        else:
            scores = np.empty(len(Z))
            cv = StratifiedKFold(n_splits=folds, shuffle=True, random_state=self.seed % 2**31)
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="The least populated class")
                for tr, te in cv.split(Z, y):
                    bank = self._known_bank(Z[tr], y[tr], fit_prior(Z[tr], y[tr], self.covariance))
                    known = np.ones(len(bank), bool)
                    for i in te:
                        scores[i] = self._known_score(bank, bank.log_predictive(Z[i]), known)
        self.calibration_scores_ = np.asarray(scores, float)
        return float(np.quantile(self.calibration_scores_, self.target_novel_rate))

    # -- deciding ---------------------------------------------------------------------------------
    def _decide(self, z: np.ndarray) -> tuple[bool, int, float, np.ndarray]:
        """(known, row or -1 for a new cluster, score, log predictives)."""
        bank = self.bank_
        lp = bank.log_predictive(z)
        known = bank.kind != NOVEL
        score = self._known_score(bank, lp, known)
        logn = portable.log(np.maximum(bank.n, 1e-300)) if len(bank) else np.zeros(0)
        post = logn + lp
        novel = ~known
        best_known = int(np.flatnonzero(known)[np.argmax(post[known])]) if known.any() else -1
        new_score = self._log_alpha + bank.prior_log_predictive(z)
        if novel.any():
            rows = np.flatnonzero(novel)
            j = int(rows[np.argmax(post[novel])])
            best_novel, best_novel_score = (j, float(post[j])) if post[j] >= new_score else (-1, new_score)
        else:
            best_novel, best_novel_score = -1, new_score
        by_threshold = score >= self.tau_nov_
        by_posterior = best_known >= 0 and float(post[best_known]) > best_novel_score
        is_known = {"threshold": by_threshold, "posterior": by_posterior,
                    "either": by_threshold and by_posterior}[self.novelty]
        if is_known:
            return True, best_known, score, lp
        return False, best_novel, score, lp

    def _step(self, z: np.ndarray) -> tuple[Step, int]:
        known, row, score, _ = self._decide(z)
        bank = self.bank_
        if known:
            return Step(True, bank.names[row], score, -1), row
        cid = int(bank.cid[row]) if row >= 0 else self.next_id_
        return Step(False, novel_label(cid), score, cid), row

    def _z(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, float).reshape(-1)
        if x.shape != (len(PROPERTIES),):
            raise ValueError(f"a sample has {len(PROPERTIES)} features ({', '.join(PROPERTIES)}); "
                             f"got shape {np.shape(x)}")
        return np.ascontiguousarray(self.scaler_.transform(x))

    def predict_one(self, x: np.ndarray) -> Step:
        """The decision for raw sample ``x`` (no state change; a new cluster gets the next id)."""
        check_fitted(self, "bank_")
        return self._step(self._z(x))[0]

    def learn_one(self, x: np.ndarray, label: str | None = None) -> Step:
        """Decide raw sample ``x`` and update; ``label`` (if given) is the truth to learn from.

        Returns the decision made before updating. Unlabelled: a novel sample joins (or
        founds) its cluster; a known one updates its class if ``learn_known`` allows.
        Labelled: the class ``label`` learns ``x`` (created as a known class if new).
        """
        check_fitted(self, "bank_")
        z = self._z(x)
        step, row = self._step(z)
        pos = self.n_seen_
        self.n_seen_ += 1
        bank = self.bank_
        if label is not None:
            label = str(label)
            if label in bank.names:
                i = bank.names.index(label)
                if bank.kind[i] == NOVEL:
                    raise ValueError(f"learn_one: label {label!r} is a novel cluster's name")
                bank.observe(i, z)
            else:
                bank.add(1.0, z.copy(), np.zeros((len(z), len(z))), PROMOTED, label, -1, [])
            return step
        if step.known:
            if self.learn_known == "all" or (self.learn_known == "promoted" and bank.kind[row] == PROMOTED):
                bank.observe(row, z)
            return step
        self.routed_.append(pos)
        if row >= 0:
            bank.observe(row, z)
            bank.members[row].append(pos)
        else:
            bank.add(1.0, z.copy(), np.zeros((len(z), len(z))), NOVEL, novel_label(self.next_id_),
                     self.next_id_, [pos])
            self.next_id_ += 1
        return step

    # -- clusters -------------------------------------------------------------------------------
    def _row_of(self, cluster_id: int) -> int:
        bank = self.bank_
        rows = np.flatnonzero((bank.kind == NOVEL) & (bank.cid == int(cluster_id)))
        if not len(rows):
            gone = ("promoted" if any(p == cluster_id for p, _ in self.promoted_) else
                    "removed as an outlier or never created")
            live = bank.cid[bank.kind == NOVEL].tolist()
            raise KeyError(f"no cluster {cluster_id} ({gone}); live clusters: {live}")
        return int(rows[0])

    def cluster_ids(self) -> list[int]:
        """Ids of the live novel clusters."""
        check_fitted(self, "bank_")
        return self.bank_.cid[self.bank_.kind == NOVEL].tolist()

    def cluster_members(self, cluster_id: int) -> list[int]:
        """Stream positions (learn_one calls, from 0) of the samples in cluster ``cluster_id``."""
        check_fitted(self, "bank_")
        return list(self.bank_.members[self._row_of(cluster_id)])

    def cluster_size(self, cluster_id: int) -> int:
        return int(self.bank_.n[self._row_of(cluster_id)])

    def hindsight_cluster(self, x: np.ndarray) -> int:
        """The live cluster the final model gives raw sample ``x`` (highest CRP posterior), or -1."""
        check_fitted(self, "bank_")
        bank = self.bank_
        novel = bank.kind == NOVEL
        if not novel.any():
            return -1
        z = self._z(x)
        post = portable.log(bank.n[novel]) + bank.log_predictive(z)[novel]
        return int(bank.cid[novel][int(np.argmax(post))])

    def finish(self) -> list[int]:
        """End of stream: remove clusters with fewer than ``tau_out`` samples; their stream positions."""
        check_fitted(self, "bank_")
        bank = self.bank_
        rows = [i for i in range(len(bank)) if bank.kind[i] == NOVEL and bank.n[i] < self.tau_out]
        removed = sorted(p for i in rows for p in bank.members[i])
        bank.delete(rows)
        self.removed_.extend(removed)
        return removed

    def promote(self, cluster_id: int, name: str) -> Promotion:
        """Cluster ``cluster_id`` becomes known class ``name``, carrying its posterior.

        If ``name`` is already a known class, the cluster's statistics join it. The
        class then learns from the samples it recognises (``learn_known``). tau_nov is
        kept (the calibration is the original known classes').
        """
        check_fitted(self, "bank_")
        name = str(name)
        if not name.strip() or name.startswith("novel-") or name == "outlier":
            raise ValueError(f"promote: name {name!r} must be a class name (not 'outlier' or novel-*)")
        bank = self.bank_
        i = self._row_of(cluster_id)
        n, members = int(bank.n[i]), list(bank.members[i])
        existing = [j for j, v in enumerate(bank.names) if v == name and bank.kind[j] != NOVEL]
        if existing:
            bank.absorb(existing[0], i)
            bank.delete([i])
        else:
            bank.kind[i] = PROMOTED
            bank.names[i] = name
        self.promoted_.append((int(cluster_id), name))
        return Promotion(int(cluster_id), name, n, not existing, self.tau_nov_, self.tau_nov_,
                         tuple(members))

    # -- state ------------------------------------------------------------------------------------
    def to_state(self) -> dict[str, Any]:
        """Everything the model decides with (dicts, lists, floats and C-contiguous arrays)."""
        check_fitted(self, "bank_")
        return {"settings": self.get_params(), "scaler": self.scaler_.snapshot(),
                "fitted_prior": self.fitted_prior_.to_state(), "bank": self.bank_.to_state(),
                "tau_nov": float(self.tau_nov_), "calibration_scores": self.calibration_scores_,
                "next_id": self.next_id_, "n_seen": self.n_seen_, "routed": list(self.routed_),
                "removed": list(self.removed_), "promoted": [[c, n] for c, n in self.promoted_]}

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> BayesOpenSet:
        m = cls(**s["settings"])
        m.scaler_ = FeatureScaler.from_snapshot(s["scaler"])
        m.fitted_prior_ = Prior.from_state(s["fitted_prior"])
        m.bank_ = ClassBank.from_state(s["bank"])
        m.tau_nov_ = float(s["tau_nov"])
        m.calibration_scores_ = np.asarray(s["calibration_scores"], float)
        m.next_id_ = int(s["next_id"])
        m.n_seen_ = int(s["n_seen"])
        m.routed_ = [int(v) for v in s["routed"]]
        m.removed_ = [int(v) for v in s["removed"]]
        m.promoted_ = [(int(c), str(n)) for c, n in s["promoted"]]
        return m
