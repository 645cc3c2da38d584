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

__all__ = ["BAYES_PARAMS", "BayesOpenSet", "ClassBank", "MixtureBank", "Prior", "fit_prior", "fit_shapes"]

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
    "cluster_prior": Param(str, "shapes", choices=("shapes", "single"),
                           doc="a new class's covariance prior: a mixture over the known classes' "
                               "covariances (shapes; full only) or the single empirical-Bayes NIW"),
    "vague_weight": Param(float, 0.0, interval=(0.0, None),
                          doc="shapes: weight of the single empirical-Bayes IW as one more component "
                              "(each known shape weighs 1; 0: none)"),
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


def _cholesky(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower Cholesky factor ``L`` of SPD matrices ``A`` (..., D, D) and ``L^-1``, elementwise.

    The loops run over the D x D entries; every step is an IEEE basic operation (and
    ``sqrt``) on arrays over the leading axes, so a batch and a single matrix give the
    same bits, on any CPU (no LAPACK). A non-positive pivot is clipped to 1e-300.
    """
    d = A.shape[-1]
    L = np.zeros_like(A)
    for i in range(d):
        for j in range(i + 1):
            s = A[..., i, j].copy()
            for k in range(j):
                s = s - L[..., i, k] * L[..., j, k]
            if i == j:
                L[..., i, i] = np.sqrt(np.maximum(s, 1e-300))
            else:
                L[..., i, j] = s / L[..., j, j]
    inv = np.zeros_like(A)
    for i in range(d):
        inv[..., i, i] = 1.0 / L[..., i, i]
        for j in range(i):
            s = L[..., i, j] * inv[..., j, j]
            for k in range(j + 1, i):
                s = s + L[..., i, k] * inv[..., k, j]
            inv[..., i, j] = -s / L[..., i, i]
    return L, inv


def _half_logdet(L: np.ndarray) -> np.ndarray:
    """sum_i log L_ii over the leading axes (half the log determinant of L L^T)."""
    diag = np.stack([L[..., i, i] for i in range(L.shape[-1])], axis=-1)
    return _sum_last(portable.log(diag))


def _predictive_full(p: Prior, n: float, mean: np.ndarray, scatter: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(loc, W, half, const) of the multivariate-t predictive: log t(z) = const - half log(1 + |W (z - loc)|^2)."""
    d = len(p.m0)
    k0 = float(p.k0)
    kn = k0 + n
    nun = p.nu0 + n
    loc = (k0 * p.m0 + n * mean) / kn
    dm = mean - p.m0
    psi = p.psi0 + scatter + (k0 * n / kn) * (dm[:, None] * dm[None, :])
    v = nun - d + 1.0
    L, inv = _cholesky(psi * ((kn + 1.0) / (kn * v)))
    W = inv * (1.0 / math.sqrt(v))
    const = (_gammaln((v + d) / 2.0) - _gammaln(v / 2.0) - d / 2.0 * (_plog(v) + _LOG_PI)
             - float(_half_logdet(L)))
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
        self._stack: tuple[np.ndarray, ...] | None = None
        self.version = 0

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
        self._stack = None
        self.version += 1
        return len(self.n) - 1

    def _refresh(self, i: int) -> None:
        loc, W, half, const = self._predictive(float(self.n[i]), self.mean[i], self.scatter[i])
        self.loc[i], self.W[i], self.half[i], self.const[i] = loc, W, half, const
        self._stack = None
        self.version += 1

    def observe(self, i: int, z: np.ndarray) -> None:
        """Row ``i`` learns sample ``z`` (Welford: count, mean, scatter), predictive refreshed."""
        n = self.n[i] + 1.0
        delta = z - self.mean[i]
        self.mean[i] = self.mean[i] + delta / n
        self.scatter[i] = self.scatter[i] + (delta[:, None] * delta[None, :]) * ((n - 1.0) / n)
        self.n[i] = n
        self._refresh(i)

    def merge_stats(self, i: int, n: float, mean: np.ndarray, scatter: np.ndarray) -> None:
        """Row ``i`` pooled with another sample's statistics."""
        self.n[i], self.mean[i], self.scatter[i] = _pool(float(self.n[i]), self.mean[i],
                                                         self.scatter[i], n, mean, scatter)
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
        self._stack = None
        self.version += 1

    def _stacked(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The rows' predictive arrays with the prior's appended (cached until a row changes)."""
        if self._stack is None:
            loc, W, half, const = self.prior_row
            self._stack = (np.ascontiguousarray(np.concatenate([self.loc, loc[None]])),
                           np.ascontiguousarray(np.concatenate([self.W, W[None]])),
                           np.ascontiguousarray(np.concatenate([self.half, np.asarray(half, float)[None]])),
                           np.ascontiguousarray(np.append(self.const, const)))
        return self._stack

    def quad(self, z: np.ndarray) -> np.ndarray:
        """Scaled squared distances of ``z`` to every row and the prior (the last): log t = const - half log(1 + q)."""
        loc, W, _, _ = self._stacked()
        diff = z[None, :] - loc
        if self.full:
            y = (W * diff[:, None, :]).sum(axis=-1)  # W (z - loc), W lower triangular
            return (y * y).sum(axis=-1)
        return diff * diff * W

    def from_log1p(self, lq: np.ndarray) -> np.ndarray:
        """log p(z | row) for every row and the prior (the last), from ``log(1 + quad(z))``."""
        _, _, half, const = self._stacked()
        if self.full:
            return const - half * lq
        return const - (half * lq).sum(axis=-1)

    def log_predictive(self, z: np.ndarray) -> np.ndarray:
        """log p(z | class) for every row (K,), elementwise only."""
        return self.from_log1p(portable.log(1.0 + self.quad(z)))[:-1]

    def prior_log_predictive(self, z: np.ndarray) -> float:
        """log p(z | a new class), the prior predictive."""
        return float(self.from_log1p(portable.log(1.0 + self.quad(z)))[-1])

    def to_state(self) -> dict[str, Any]:
        return {"type": "single", "prior": self.prior.to_state(), "n": self.n, "mean": self.mean,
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
        b._stack = None
        b.version = 0
        return b


def _pool(na: float, ma: np.ndarray, sa: np.ndarray, nb: float, mb: np.ndarray, sb: np.ndarray
          ) -> tuple[float, np.ndarray, np.ndarray]:
    """Count, mean and scatter of two samples pooled."""
    n = na + nb
    delta = mb - ma
    return n, ma + delta * (nb / n), sa + sb + (delta[:, None] * delta[None, :]) * (na * nb / n)


def fit_shapes(Z: np.ndarray, y: np.ndarray, grid: np.ndarray | None = None
               ) -> tuple[np.ndarray, float, np.ndarray]:
    """The known classes' covariances as a mixture prior for a new class's covariance.

    Component j is ``IW(nu, (nu - D - 1) C_j)``, ``C_j`` known class j's sample covariance:
    a new object's covariance is "like one of the known objects'", ``nu`` saying how
    alike. ``nu`` is chosen by leave-one-class-out marginal likelihood (each known class's
    scatter under the mixture of the others' components, the mean integrated out under a
    flat prior) over a log grid. Returns ``(psi (J, D, D), nu, leave-one-out score per nu)``.
    Fit time only (numpy's slogdet).

    >>> rng = np.random.default_rng(0)
    >>> Z = np.vstack([rng.normal(k, 0.1 * (1 + k % 3), (20, 2)) for k in range(9)])
    >>> psi, nu, _ = fit_shapes(Z, np.repeat(np.arange(9), 20))
    >>> psi.shape, nu > 4
    ((9, 2, 2), True)
    """
    from scipy.special import gammaln

    Z = np.asarray(Z, float)
    y = np.asarray(y).astype(str)
    _, n, _, scatter = _class_stats(Z, y)
    k, d = len(n), Z.shape[1]
    cov = scatter / np.maximum(n - 1.0, 1.0)[:, None, None]
    cov = cov + np.eye(d) * 1e-9 * np.maximum(np.trace(cov, axis1=1, axis2=2) / d, 1e-12)[:, None, None]
    grid = np.geomspace(d + 1.5, 400.0, 40) if grid is None else np.asarray(grid, float)

    def mgl(a: float) -> float:
        return d * (d - 1) / 4.0 * _LOG_PI + float(sum(gammaln(a + (1.0 - j) / 2.0) for j in range(1, d + 1)))

    scores = np.full(len(grid), -np.inf)
    if k >= 2:
        ld_c = np.linalg.slogdet(cov)[1]
        for g, nu in enumerate(grid):
            psi = (nu - d - 1.0) * cov
            ld_psi = ld_c + d * np.log(nu - d - 1.0)
            total = 0.0
            for i in range(k):
                a = nu + n[i] - 1.0
                ld = np.linalg.slogdet(psi + scatter[i][None])[1]
                ll = nu / 2.0 * ld_psi - a / 2.0 * ld + mgl(a / 2.0) - mgl(nu / 2.0)
                ll = np.delete(ll, i)
                top = ll.max()
                total += top + np.log(np.exp(ll - top).sum()) - np.log(k - 1.0)
            scores[g] = total
    nu = float(grid[int(np.argmax(scores))]) if np.isfinite(scores).any() else float(grid[-1])
    return np.ascontiguousarray((nu - d - 1.0) * cov), nu, scores


class MixtureBank:
    """Novel (and promoted) classes whose covariance prior is the known classes' shapes.

    Each class's posterior is a mixture over the J components of :func:`fit_shapes`:
    with a flat prior on the mean, after n samples (mean ``xbar``, scatter ``S``) component
    j's posterior is ``IW(nu + n - 1, Psi_j + S)`` and its predictive a multivariate t
    with ``v = nu + n - D`` degrees of freedom, centre ``xbar`` and scale
    ``(Psi_j + S) (n + 1) / (n v)``; the component's weight is its marginal likelihood,
    ``|Psi_j|^(nu/2) / |Psi_j + S|^((nu + n - 1)/2)`` (one sample: all equal). The class's
    predictive is the weighted mixture. Same row interface as :class:`ClassBank`.
    """

    def __init__(self, psi: np.ndarray, nu: float | np.ndarray, log_pi: np.ndarray | None = None
                 ) -> None:
        self.psi = np.ascontiguousarray(np.asarray(psi, float))
        self.J, self.d = self.psi.shape[0], self.psi.shape[1]
        self.nu = np.ascontiguousarray(np.broadcast_to(np.asarray(nu, float), (self.J,)))
        L, _ = _cholesky(self.psi)
        self.half_logdet_psi = np.ascontiguousarray(_half_logdet(L))
        self.log_pi = (np.full(self.J, -_plog(float(self.J))) if log_pi is None
                       else np.ascontiguousarray(np.asarray(log_pi, float)))
        self._empty()

    def _empty(self) -> None:
        d, J = self.d, self.J
        self.n = np.zeros(0)
        self.mean = np.zeros((0, d))
        self.scatter = np.zeros((0, d, d))
        self.W = np.zeros((0, J, d, d))
        self.const = np.zeros((0, J))
        self.half = np.zeros((0, J))
        self.kind = np.zeros(0, dtype=np.int64)
        self.cid = np.zeros(0, dtype=np.int64)
        self.names: list[str] = []
        self.members: list[list[int]] = []
        self.version = 0

    def __len__(self) -> int:
        return len(self.n)

    def _predictive(self, n: float, scatter: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = self.d
        post = self.psi + scatter[None]
        L, inv = _cholesky(post)
        hld = _half_logdet(L)  # (J,) half log|Psi_j + S|
        v = self.nu + n - d  # (J,)
        lw = self.log_pi + self.nu * self.half_logdet_psi - (self.nu + n - 1.0) * hld
        top = lw.max()
        lw = lw - (top + float(portable.log(np.array([_sum_last(portable.exp(lw - top))]))[0]))
        r = (n + 1.0) / (n * v)  # scale = post * r
        W = inv * (1.0 / np.sqrt(r * v))[:, None, None]
        lg = np.array([_gammaln(float(a)) for a in (v + d) / 2.0]) - np.array([_gammaln(float(a)) for a in v / 2.0])
        const = lg - d / 2.0 * (portable.log(v) + _LOG_PI) - (hld + d / 2.0 * portable.log(r)) + lw
        return np.ascontiguousarray(W), np.ascontiguousarray(const), np.ascontiguousarray((v + d) / 2.0)

    def add(self, n: float, mean: np.ndarray, scatter: np.ndarray, kind: int, name: str, cid: int,
            members: list[int]) -> int:
        W, const, half = self._predictive(n, scatter)
        self.n = np.append(self.n, n)
        self.mean = np.ascontiguousarray(np.vstack([self.mean, mean[None]]))
        self.scatter = np.ascontiguousarray(np.concatenate([self.scatter, scatter[None]]))
        self.W = np.ascontiguousarray(np.concatenate([self.W, W[None]]))
        self.const = np.ascontiguousarray(np.vstack([self.const, const[None]]))
        self.half = np.ascontiguousarray(np.vstack([self.half, half[None]]))
        self.kind = np.append(self.kind, kind)
        self.cid = np.append(self.cid, cid)
        self.names.append(name)
        self.members.append(list(members))
        self.version += 1
        return len(self.n) - 1

    def _refresh(self, i: int) -> None:
        self.W[i], self.const[i], self.half[i] = self._predictive(float(self.n[i]), self.scatter[i])
        self.version += 1

    def observe(self, i: int, z: np.ndarray) -> None:
        n = self.n[i] + 1.0
        delta = z - self.mean[i]
        self.mean[i] = self.mean[i] + delta / n
        self.scatter[i] = self.scatter[i] + (delta[:, None] * delta[None, :]) * ((n - 1.0) / n)
        self.n[i] = n
        self._refresh(i)

    def merge_stats(self, i: int, n: float, mean: np.ndarray, scatter: np.ndarray) -> None:
        self.n[i], self.mean[i], self.scatter[i] = _pool(float(self.n[i]), self.mean[i],
                                                         self.scatter[i], n, mean, scatter)
        self._refresh(i)

    def delete(self, rows: list[int]) -> None:
        keep = np.ones(len(self.n), bool)
        keep[rows] = False
        for attr in ("n", "mean", "scatter", "W", "const", "half", "kind", "cid"):
            setattr(self, attr, np.ascontiguousarray(getattr(self, attr)[keep]))
        self.names = [v for v, k in zip(self.names, keep) if k]
        self.members = [v for v, k in zip(self.members, keep) if k]
        self.version += 1

    def quad(self, z: np.ndarray) -> np.ndarray:
        """(L, J) scaled squared distances of ``z`` under every class's components."""
        diff = z[None, :] - self.mean  # (L, D)
        y = (self.W * diff[:, None, None, :]).sum(axis=-1)  # (L, J, D)
        return (y * y).sum(axis=-1)

    def from_log1p(self, lq: np.ndarray) -> np.ndarray:
        """log p(z | class) (L,) from ``log(1 + quad(z))``: the log of the weighted mixture."""
        if not len(self.n):
            return np.zeros(0)
        t = self.const - self.half * lq  # (L, J), weights included
        top = t.max(axis=1)
        return top + portable.log(portable.exp(t - top[:, None]).sum(axis=1))

    def log_predictive(self, z: np.ndarray) -> np.ndarray:
        """log p(z | class) for every row (L,), elementwise only."""
        return self.from_log1p(portable.log(1.0 + self.quad(z)))

    def to_state(self) -> dict[str, Any]:
        return {"type": "mixture", "psi": self.psi, "nu": self.nu,
                "half_logdet_psi": self.half_logdet_psi, "log_pi": self.log_pi, "n": self.n,
                "mean": self.mean, "scatter": self.scatter, "W": self.W, "const": self.const,
                "half": self.half, "kind": self.kind, "cid": self.cid, "names": list(self.names),
                "members": [list(m) for m in self.members]}

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> MixtureBank:
        b = cls.__new__(cls)
        f = lambda v: np.ascontiguousarray(np.asarray(v, float))  # noqa: E731
        b.psi, b.nu = f(s["psi"]), f(s["nu"])
        b.J, b.d = b.psi.shape[0], b.psi.shape[1]
        b.half_logdet_psi, b.log_pi = f(s["half_logdet_psi"]), f(s["log_pi"])
        d, J = b.d, b.J
        b.n = f(s["n"])
        b.mean = f(s["mean"]).reshape(-1, d)
        b.scatter = f(s["scatter"]).reshape(-1, d, d)
        b.W = f(s["W"]).reshape(-1, J, d, d)
        b.const = f(s["const"]).reshape(-1, J)
        b.half = f(s["half"]).reshape(-1, J)
        b.kind = np.ascontiguousarray(np.asarray(s["kind"], np.int64))
        b.cid = np.ascontiguousarray(np.asarray(s["cid"], np.int64))
        b.names = [str(v) for v in s["names"]]
        b.members = [[int(i) for i in m] for m in s["members"]]
        b.version = 0
        return b


# -- the recogniser ------------------------------------------------------------------------------
def _bank_from_state(s: dict[str, Any]) -> ClassBank | MixtureBank:
    return MixtureBank.from_state(s) if s.get("type") == "mixture" else ClassBank.from_state(s)


class BayesOpenSet(Configurable):
    """Hierarchical Bayesian open-set recogniser (a river-style plain model).

    Verbs: :meth:`fit` (raw features (n, 4), labels), :meth:`predict_one` (no state
    change), :meth:`learn_one` (decide and update), :meth:`promote`, :meth:`finish`
    (outlier removal: the removed stream positions), :meth:`to_state` / :meth:`from_state`.
    The settings are :data:`BAYES_PARAMS`; the module docstring says what each does.

    Two banks of classes: ``known_`` (the training classes, NIW posteriors under the
    empirical-Bayes prior) and ``clusters_`` (novel clusters, promoted clusters and classes
    first met through a label; ``cluster_prior="shapes"``: a :class:`MixtureBank` over the
    known classes' covariances, ``"single"``: a :class:`ClassBank` under the same prior
    as the known classes). A new class's predictive is the empirical-Bayes prior's.
    """

    params = BAYES_PARAMS

    def setup(self) -> None:
        self.known_: ClassBank | None = None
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
        self._scaling()
        Z = self._scale(X)
        self.fitted_prior_ = fit_prior(Z, y, self.covariance)
        self.known_ = self._known_bank(Z, y, self.fitted_prior_)
        if self.cluster_prior == "shapes" and self.covariance == "full":
            psi, nu, _ = fit_shapes(Z, y)
            nus = np.full(len(psi), nu)
            if self.vague_weight > 0:  # the single empirical-Bayes IW as one more component
                p = self.fitted_prior_
                psi, nus = np.concatenate([psi, p.psi0[None]]), np.append(nus, p.nu0)
            w = np.append(np.full(len(psi) - (self.vague_weight > 0), 1.0), [self.vague_weight] if self.vague_weight > 0 else [])
            self.clusters_: ClassBank | MixtureBank = MixtureBank(psi, nus, portable.log(w / w.sum()))
        else:
            self.clusters_ = ClassBank(self.fitted_prior_.scaled(self.prior_strength))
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

    def _known_score(self, n: np.ndarray, lp: np.ndarray) -> float:
        """The threshold score over known classes with counts ``n`` and log predictives ``lp``."""
        if not len(lp):
            return -math.inf
        if self.score == "max":
            return float(lp.max())
        w = portable.log(n / _sum_last(n[None])[0]) + lp
        top = w.max()
        return float(top + portable.log(np.array([_sum_last(portable.exp(w - top)[None])[0]]))[0])

    def _calibrate(self, Z: np.ndarray, y: np.ndarray) -> float:
        """The target_novel_rate quantile of out-of-fold known scores (prior refitted per fold)."""
        from sklearn.model_selection import StratifiedKFold

        _, counts = np.unique(y, return_counts=True)
        folds = min(self.cv_folds, int(counts.min()))
        scores = np.empty(len(Z))
        if folds < 2:
            for i, z in enumerate(Z):
                scores[i] = self._known_score(self.known_.n, self.known_.log_predictive(z))
        else:
            cv = StratifiedKFold(n_splits=folds, shuffle=True, random_state=self.seed % 2**31)
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="The least populated class")
                for tr, te in cv.split(Z, y):
                    bank = self._known_bank(Z[tr], y[tr], fit_prior(Z[tr], y[tr], self.covariance))
                    for i in te:
                        scores[i] = self._known_score(bank.n, bank.log_predictive(Z[i]))
        self.calibration_scores_ = scores
        return float(np.quantile(scores, self.target_novel_rate))

    # -- deciding ---------------------------------------------------------------------------------
    def _decide(self, z: np.ndarray) -> tuple[bool, int, float]:
        """(known, row, score): a row of ``known_`` (r < len(known_)), of ``clusters_``
        (r - len(known_)), or -1 for a new cluster."""
        kb, cb = self.known_, self.clusters_
        qk, qc = kb.quad(z), cb.quad(z)
        lq = portable.log(1.0 + np.concatenate([qk.ravel(), qc.ravel()]))
        lpk = kb.from_log1p(lq[:qk.size].reshape(qk.shape))
        lp = np.concatenate([lpk[:-1], cb.from_log1p(lq[qk.size:].reshape(qc.shape))])
        n, logn, known = self._counts()
        score = self._known_score(n[known], lp[known])
        post = logn + lp
        best_known = int(np.flatnonzero(known)[np.argmax(post[known])])
        new_score = self._log_alpha + float(lpk[-1])
        best_novel, best_novel_score = -1, new_score
        novel = ~known
        if novel.any():
            rows = np.flatnonzero(novel)
            j = int(rows[np.argmax(post[novel])])
            if post[j] >= new_score:
                best_novel, best_novel_score = j, float(post[j])
        by_threshold = score >= self.tau_nov_
        by_posterior = float(post[best_known]) > best_novel_score
        is_known = {"threshold": by_threshold, "posterior": by_posterior,
                    "either": by_threshold and by_posterior}[self.novelty]
        return (True, best_known, score) if is_known else (False, best_novel, score)

    def _counts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(n, log n, known mask) over both banks' rows, cached until a bank changes."""
        kb, cb = self.known_, self.clusters_
        key = (id(kb), kb.version, id(cb), cb.version)
        if getattr(self, "_counts_key", None) != key:
            n = np.concatenate([kb.n, cb.n])
            self._counts_cache = (n, portable.log(n), np.concatenate([np.ones(len(kb), bool), cb.kind != NOVEL]))
            self._counts_key = key
        return self._counts_cache

    def _bank_row(self, row: int) -> tuple[ClassBank | MixtureBank, int]:
        k = len(self.known_)
        return (self.known_, row) if row < k else (self.clusters_, row - k)

    def _step(self, z: np.ndarray) -> tuple[Step, int]:
        known, row, score = self._decide(z)
        if known:
            bank, i = self._bank_row(row)
            return Step(True, bank.names[i], score, -1), row
        cid = int(self.clusters_.cid[row - len(self.known_)]) if row >= 0 else self.next_id_
        return Step(False, novel_label(cid), score, cid), row

    def _scaling(self) -> None:
        sc = self.scaler_
        self._log_cols = np.array([p in sc.log_columns for p in PROPERTIES])
        self._log_idx = np.flatnonzero(self._log_cols).tolist()
        self._shift, self._inv_scale = sc.mean_.copy(), 1.0 / sc.scale_

    def _scale(self, X: np.ndarray) -> np.ndarray:
        """The scaler's transform (its training mean and scale) with the portable log."""
        Z = np.array(X, dtype=float, ndmin=2)
        if self._log_cols.any():
            Z[:, self._log_cols] = portable.log(Z[:, self._log_cols])
        return np.ascontiguousarray((Z - self._shift) * self._inv_scale)

    def _z(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, float)
        if x.shape != (len(PROPERTIES),):
            raise ValueError(f"a sample has {len(PROPERTIES)} features ({', '.join(PROPERTIES)}); "
                             f"got shape {np.shape(x)}")
        v = x.tolist()
        for j in self._log_idx:
            if not v[j] > 0 or v[j] == math.inf:
                raise ValueError(f"a sample must be finite and positive in "
                                 f"{', '.join(self.log_columns)}; got {v}")
            v[j] = portable.log_scalar(v[j])
        z = (np.array(v) - self._shift) * self._inv_scale
        if not np.isfinite(z).all():
            raise ValueError(f"a sample must be finite; got {x.tolist()}")
        return z

    def predict_one(self, x: np.ndarray) -> Step:
        """The decision for raw sample ``x`` (no state change; a new cluster gets the next id)."""
        check_fitted(self, "known_")
        return self._step(self._z(x))[0]

    def _new_row(self, z: np.ndarray, kind: int, name: str, cid: int, members: list[int]) -> int:
        d = len(z)
        return self.clusters_.add(1.0, z.copy(), np.zeros((d, d)), kind, name, cid, members)

    def learn_one(self, x: np.ndarray, label: str | None = None) -> Step:
        """Decide raw sample ``x`` and update; ``label`` (if given) is the truth to learn from.

        Returns the decision made before updating. Unlabelled: a novel sample joins (or
        founds) its cluster; a known one updates its class if ``learn_known`` allows.
        Labelled: the class ``label`` learns ``x`` (created as a known class if new).
        """
        check_fitted(self, "known_")
        step = self._learn(self._z(x), label)
        self._counts()  # update-time work: the next decision finds the counts ready
        return step

    def _learn(self, z: np.ndarray, label: str | None) -> Step:
        step, row = self._step(z)
        pos = self.n_seen_
        self.n_seen_ += 1
        if label is not None:
            label = str(label)
            for bank in (self.known_, self.clusters_):
                hit = [i for i, v in enumerate(bank.names) if v == label and bank.kind[i] != NOVEL]
                if hit:
                    bank.observe(hit[0], z)
                    return step
            self._new_row(z, PROMOTED, label, -1, [])
            return step
        if step.known:
            bank, i = self._bank_row(row)
            if self.learn_known == "all" or (self.learn_known == "promoted" and bank.kind[i] == PROMOTED):
                bank.observe(i, z)
            return step
        self.routed_.append(pos)
        if row >= 0:
            i = row - len(self.known_)
            self.clusters_.observe(i, z)
            self.clusters_.members[i].append(pos)
        else:
            self._new_row(z, NOVEL, novel_label(self.next_id_), self.next_id_, [pos])
            self.next_id_ += 1
        return step

    # -- clusters -------------------------------------------------------------------------------
    def _row_of(self, cluster_id: int) -> int:
        """The row of live novel cluster ``cluster_id`` in ``clusters_``; KeyError names the live ones."""
        cb = self.clusters_
        rows = np.flatnonzero((cb.kind == NOVEL) & (cb.cid == int(cluster_id)))
        if not len(rows):
            gone = ("promoted" if any(p == cluster_id for p, _ in self.promoted_) else
                    "removed as an outlier or never created")
            raise KeyError(f"no cluster {cluster_id} ({gone}); live clusters: {self.cluster_ids()}")
        return int(rows[0])

    def cluster_ids(self) -> list[int]:
        """Ids of the live novel clusters."""
        check_fitted(self, "known_")
        return self.clusters_.cid[self.clusters_.kind == NOVEL].tolist()

    def cluster_members(self, cluster_id: int) -> list[int]:
        """Stream positions (learn_one calls, from 0) of the samples in cluster ``cluster_id``."""
        check_fitted(self, "known_")
        return list(self.clusters_.members[self._row_of(cluster_id)])

    def cluster_size(self, cluster_id: int) -> int:
        """Samples in live cluster ``cluster_id``."""
        return int(self.clusters_.n[self._row_of(cluster_id)])

    def hindsight_cluster(self, x: np.ndarray) -> int:
        """The live cluster the final model gives raw sample ``x`` (highest CRP posterior), or -1."""
        check_fitted(self, "known_")
        cb = self.clusters_
        novel = cb.kind == NOVEL
        if not novel.any():
            return -1
        post = portable.log(cb.n) + cb.log_predictive(self._z(x))
        rows = np.flatnonzero(novel)
        return int(cb.cid[rows[int(np.argmax(post[novel]))]])

    def finish(self) -> list[int]:
        """End of stream: remove clusters with fewer than ``tau_out`` samples; their stream positions."""
        check_fitted(self, "known_")
        cb = self.clusters_
        rows = [i for i in range(len(cb)) if cb.kind[i] == NOVEL and cb.n[i] < self.tau_out]
        removed = sorted(p for i in rows for p in cb.members[i])
        cb.delete(rows)
        self.removed_.extend(removed)
        self._counts()
        return removed

    def promotion_candidates(self, min_samples: int, max_spread: float) -> list[int]:
        """Ids of the live clusters with at least ``min_samples`` samples whose variance is, in
        every feature, at most ``max_spread`` times the widest known class's (the rule of
        :class:`~streamosr_haptics.operators.recognition.promotion.AutoPromotion`)."""
        check_fitted(self, "known_")
        kb, cb = self.known_, self.clusters_
        if min_samples <= 0:
            return []
        diag = lambda b: np.array([np.diag(s) for s in b.scatter]).reshape(-1, b.d)  # noqa: E731
        widest = (diag(kb) / kb.n[:, None]).max(axis=0)
        out = []
        for i in range(len(cb)):
            if cb.kind[i] == NOVEL and cb.n[i] >= min_samples:
                if np.all(diag(cb)[i] / cb.n[i] <= max_spread * widest):
                    out.append(int(cb.cid[i]))
        return out

    def add_class(self, X: np.ndarray, name: str) -> None:
        """Known class ``name`` learnt from raw samples ``X`` (a new class, or more samples of one)."""
        check_fitted(self, "known_")
        for x in np.atleast_2d(np.asarray(X, float)):
            z = self._z(x)
            hit = [(b, i) for b in (self.known_, self.clusters_) for i, v in enumerate(b.names)
                   if v == str(name) and b.kind[i] != NOVEL]
            if hit:
                hit[0][0].observe(hit[0][1], z)
            else:
                self._new_row(z, PROMOTED, str(name), -1, [])
        self._counts()

    def promote(self, cluster_id: int, name: str) -> Promotion:
        """Cluster ``cluster_id`` becomes known class ``name``, carrying its posterior.

        If ``name`` is already a known class, the cluster's statistics join it. The
        class then learns from the samples it recognises (``learn_known``). tau_nov is
        kept (the calibration is the original known classes').
        """
        check_fitted(self, "known_")
        name = str(name)
        if not name.strip() or name.startswith("novel-") or name == "outlier":
            raise ValueError(f"promote: name {name!r} must be a class name (not 'outlier' or novel-*)")
        cb = self.clusters_
        i = self._row_of(cluster_id)
        n, members = int(cb.n[i]), list(cb.members[i])
        target = None
        for bank in (self.known_, cb):
            hit = [j for j, v in enumerate(bank.names) if v == name and bank.kind[j] != NOVEL]
            if hit:
                target = (bank, hit[0])
                break
        if target is not None:
            bank, j = target
            bank.merge_stats(j, float(cb.n[i]), cb.mean[i].copy(), cb.scatter[i].copy())
            bank.members[j] = sorted(bank.members[j] + members)
            cb.delete([i])
        else:
            cb.kind[i] = PROMOTED
            cb.version += 1
            cb.names[i] = name
        self.promoted_.append((int(cluster_id), name))
        self._counts()
        return Promotion(int(cluster_id), name, n, target is None, self.tau_nov_, self.tau_nov_,
                         tuple(members))

    # -- state ------------------------------------------------------------------------------------
    def to_state(self) -> dict[str, Any]:
        """Everything the model decides with (dicts, lists, floats and C-contiguous arrays)."""
        check_fitted(self, "known_")
        return {"settings": self.get_params(), "scaler": self.scaler_.snapshot(),
                "fitted_prior": self.fitted_prior_.to_state(), "known": self.known_.to_state(),
                "clusters": self.clusters_.to_state(), "tau_nov": float(self.tau_nov_),
                "calibration_scores": self.calibration_scores_, "next_id": self.next_id_,
                "n_seen": self.n_seen_, "routed": list(self.routed_),
                "removed": list(self.removed_), "promoted": [[c, n] for c, n in self.promoted_]}

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> BayesOpenSet:
        """A model restored from :meth:`to_state` (also after ``dumps_state``/``loads_state``)."""
        m = cls(**s["settings"])
        m.scaler_ = FeatureScaler.from_snapshot(s["scaler"])
        m._scaling()
        m.fitted_prior_ = Prior.from_state(s["fitted_prior"])
        m.known_ = ClassBank.from_state(s["known"])
        m.clusters_ = _bank_from_state(s["clusters"])
        m.tau_nov_ = float(s["tau_nov"])
        m.calibration_scores_ = np.asarray(s["calibration_scores"], float)
        m.next_id_ = int(s["next_id"])
        m.n_seen_ = int(s["n_seen"])
        m.routed_ = [int(v) for v in s["routed"]]
        m.removed_ = [int(v) for v in s["removed"]]
        m.promoted_ = [(int(c), str(n)) for c, n in s["promoted"]]
        return m
