"""Conjugate Gaussian classes for :mod:`~streamosr_haptics.operators.recogniser.hierarchical`.

* :class:`Prior` / :func:`fit_prior`: the Normal-Inverse-Wishart (or per-feature
  Normal-Inverse-Gamma) prior of a class's mean and covariance, learnt from the known
  classes by type-II maximum likelihood (empirical Bayes);
* :func:`fit_shapes`: the known classes' covariances as a mixture prior for a new class's
  covariance (its degrees of freedom by leave-one-class-out marginal likelihood);
* :class:`ClassBank`: one NIW (NIG) posterior per row, its Student-t predictive;
* :class:`MixtureBank`: one posterior per row under the shapes mixture (flat mean prior),
  its predictive a mixture of multivariate t's.

After fitting, everything a decision or an update computes uses IEEE-754 basic
operations only (``+ - * /``, ``sqrt``, :mod:`~streamosr_haptics.operators.recogniser.portable`'s
``log``/``exp``), elementwise -- no BLAS or LAPACK (the Cholesky factors are computed
entry by entry: :func:`cholesky`) -- and the banks keep every derived array, so a bank
restored from its state evaluates to the same bits on any CPU. ``scipy.special.gammaln``
is called at update time only, on Python floats (cached).

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> Z = np.vstack([rng.normal(k, 0.2, (20, 2)) for k in range(4)])
>>> y = np.repeat(["a", "b", "c", "d"], 20)
>>> prior = fit_prior(Z, y, "full")
>>> bank = ClassBank(prior)
>>> for c in "abcd":
...     _ = bank.add(20.0, Z[y == c].mean(axis=0), np.cov(Z[y == c].T, bias=True) * 20, 0, c, -1, [])
>>> int(np.argmax(bank.log_predictive(np.array([2.0, 2.0]))))
2
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from streamosr_haptics.operators.recogniser import portable

__all__ = ["ClassBank", "MixtureBank", "Prior", "class_stats", "cholesky", "fit_prior", "fit_shapes",
           "cholesky_reference", "gammaln_cached", "half_logdet", "plog", "pool", "row_logsumexp", "sum_last"]

_LOG_PI = 1.1447298858494002  # log(pi)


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
            k0 = np.asarray(float(np.ravel(np.asarray(s["k0"], float))[0]))  # a 0-d array, as fitted
            return cls("full", f(s["m0"]), k0, float(s["nu0"]), f(s["psi0"]))
        return cls("diag", f(s["m0"]), f(s["k0"]), a0=f(s["a0"]), b0=f(s["b0"]))


def class_stats(Z: np.ndarray, y: np.ndarray) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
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


#: ``k0`` of the prior fitted from one known class: a class centre ``N(m0, S / k0)`` spreads ten
#: within-class variances around the known class's (the spread of centres needs two classes)
ONE_CLASS_K0 = 0.1


#: the full prior's ``nu0 - D + 1`` at most: where every known class has the same spread the
#: marginal likelihood rises without bound along ``nu0`` (``psi0 / nu0`` fixed, a Student-t of
#: ten thousand degrees of freedom is a Gaussian), and the optimiser would follow that ridge to its
#: iteration cap (28,000 evaluations instead of about 700)
NU0_CAP = 1e4
_LOG_NU0_CAP = math.log(NU0_CAP)

#: the least within-class variance a fitted prior or shape states (scaled units, where the
#: features' spread is about 1): known classes of one row each (no scatter) teach no spread, and
#: a zero one made a new class's predictive singular (its distances inf, its decisions NaN)
VAR_FLOOR = 1e-9


def fit_prior(Z: np.ndarray, y: np.ndarray, covariance: str = "full") -> Prior:
    """Empirical-Bayes prior from labelled rows: type-II maximum likelihood over the classes.

    ``m0`` is the mean of the class means; the rest maximise the sum over classes of the
    log marginal likelihood of their rows (fit time only: scipy's optimiser, numpy). With one
    class the spread of class centres cannot be learnt (the likelihood grows without bound in
    ``k0``): ``k0`` is then fixed at :data:`ONE_CLASS_K0`, the rest fitted as usual. Classes
    that all have the same spread put ``nu0`` at :data:`NU0_CAP` (the rest fitted there).

    >>> rng = np.random.default_rng(3)
    >>> Z = np.vstack([rng.normal(rng.normal(0, 2, 2), 0.5, (30, 2)) for _ in range(8)])
    >>> p = fit_prior(Z, np.repeat(np.arange(8), 30), "full")
    >>> np.round(np.diag(p.psi0) / (p.nu0 - 3), 1).tolist()  # prior mean covariance ~ 0.25 I
    [0.3, 0.2]
    >>> float(fit_prior(Z[:30], np.zeros(30, int), "full").k0) == ONE_CLASS_K0
    True
    """
    from scipy.optimize import minimize
    from scipy.special import gammaln

    Z = np.asarray(Z, float)
    y = np.asarray(y).astype(str)
    _, n, mean, scatter = class_stats(Z, y)
    k, d = mean.shape
    m0 = mean.mean(axis=0)
    dm = mean - m0
    fixed_k0 = k < 2
    if covariance == "full":
        pooled = np.maximum(np.array([np.diag(s) for s in scatter]).sum(axis=0) / n.sum(), 1e-12)

        outer = dm[:, :, None] * dm[:, None, :]

        def nll(theta: np.ndarray) -> float:
            psi = np.exp(theta[:d])
            nu0 = d - 1.0 + np.exp(theta[d])
            k0 = ONE_CLASS_K0 if fixed_k0 else np.exp(theta[d + 1])
            kn = k0 + n
            nun = nu0 + n
            P = np.diag(psi)[None] + scatter + (k0 * n / kn)[:, None, None] * outer
            sign, logdet = np.linalg.slogdet(P)
            if np.any(sign <= 0):
                return 1e300
            total = (float(_multigammaln(nun / 2.0, d).sum())
                     - k * float(_multigammaln(np.array(nu0 / 2.0), d))
                     + k * nu0 / 2.0 * float(np.log(psi).sum()) - float((nun / 2.0 * logdet).sum())
                     + d / 2.0 * float(np.log(k0 / kn).sum()))
            return -total

        def capped(intermediate_result: Any) -> None:  # (scipy's name) the classes share one spread
            if intermediate_result.x[d] > _LOG_NU0_CAP:
                raise StopIteration

        start = np.concatenate([np.log(pooled * 3.0), [np.log(4.0)], [] if fixed_k0 else [np.log(0.1)]])
        opts = {"maxiter": 4000, "xatol": 1e-6, "fatol": 1e-8}
        res = minimize(nll, start, method="Nelder-Mead", options=opts, callback=capped)
        th = res.x
        if th[d] > _LOG_NU0_CAP:  # nu0 at its cap, the scale and k0 fitted there
            rest = minimize(lambda t: nll(np.insert(t, d, _LOG_NU0_CAP)), np.delete(th, d),
                            method="Nelder-Mead", options=opts)
            th = np.insert(rest.x, d, _LOG_NU0_CAP)
        nu0 = d - 1.0 + float(np.exp(th[d]))
        k0 = ONE_CLASS_K0 if fixed_k0 else float(np.exp(th[d + 1]))
        return Prior("full", np.ascontiguousarray(m0), np.asarray(k0), nu0,
                     np.ascontiguousarray(np.diag(np.maximum(np.exp(th[:d]), VAR_FLOOR * nu0))))
    ss = np.array([np.diag(s) for s in scatter])  # (K, D)
    a0, b0, k0 = np.empty(d), np.empty(d), np.empty(d)
    for j in range(d):
        def nll1(theta: np.ndarray, j: int = j) -> float:
            a, b = np.exp(theta[:2])
            kk = ONE_CLASS_K0 if fixed_k0 else np.exp(theta[2])
            kn = kk + n
            an = a + n / 2.0
            bn = b + 0.5 * ss[:, j] + kk * n * dm[:, j] ** 2 / (2.0 * kn)
            return -float((gammaln(an) - gammaln(a) + a * np.log(b) - an * np.log(bn)
                           + 0.5 * np.log(kk / kn)).sum())

        v = max(float(ss[:, j].sum() / n.sum()), 1e-12)
        res = minimize(nll1, np.log([2.0, 2.0 * v] + ([] if fixed_k0 else [0.1])), method="Nelder-Mead",
                       options={"maxiter": 4000, "xatol": 1e-7, "fatol": 1e-9})
        a0[j], b0[j] = np.exp(res.x[:2])
        b0[j] = max(b0[j], VAR_FLOOR * a0[j])
        k0[j] = ONE_CLASS_K0 if fixed_k0 else float(np.exp(res.x[2]))
    return Prior("diag", np.ascontiguousarray(m0), k0, a0=a0, b0=b0)


# -- posterior predictives -----------------------------------------------------------------------
@lru_cache(maxsize=4096)
def gammaln_cached(a: float) -> float:
    from scipy.special import gammaln

    return float(gammaln(a))


@lru_cache(maxsize=4096)
def _mgl_scalar(d: int, x: float) -> float:
    """log Gamma_D(x), the multivariate log gamma function, from cached scalar gammaln."""
    return d * (d - 1) / 4.0 * _LOG_PI + sum(gammaln_cached(x + (1.0 - j) / 2.0) for j in range(1, d + 1))


def plog(v: float) -> float:
    return float(portable.log(np.array([v]))[0])


def cholesky(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower Cholesky factor ``L`` of SPD matrices ``A`` (..., D, D) and ``L^-1``, elementwise:
    :func:`cholesky_reference`'s operations in the same order, as a compiled loop
    (:func:`~streamosr_haptics.operators.recogniser.portable.cholesky_stack`; the same bits,
    tested)."""
    A = np.asarray(A, dtype=float)
    d = A.shape[-1]
    L, inv = portable.cholesky_stack(np.ascontiguousarray(A.reshape(-1, d, d)))
    return L.reshape(A.shape), inv.reshape(A.shape)


def cholesky_reference(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def half_logdet(L: np.ndarray) -> np.ndarray:
    """sum_i log L_ii over the leading axes (half the log determinant of L L^T)."""
    diag = np.stack([L[..., i, i] for i in range(L.shape[-1])], axis=-1)
    return sum_last(portable.log(diag))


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
    L, inv = cholesky(psi * ((kn + 1.0) / (kn * v)))
    W = inv * (1.0 / math.sqrt(v))
    const = (gammaln_cached((v + d) / 2.0) - gammaln_cached(v / 2.0) - d / 2.0 * (plog(v) + _LOG_PI)
             - float(half_logdet(L)))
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
    const = sum(gammaln_cached(float(a) + 0.5) - gammaln_cached(float(a)) for a in an) \
        - 0.5 * float(portable.log(np.pi * v * scale2).sum())
    return np.ascontiguousarray(loc), np.ascontiguousarray(w), np.ascontiguousarray(an + 0.5), const


def row_logsumexp(blocks: list[np.ndarray]) -> list[np.ndarray]:
    """log sum exp over the last axis of each 2-D block, with one portable exp and one log
    for all blocks together (numpy's per-call cost dominates at these sizes)."""
    tops = [b.max(axis=1) if b.shape[1] else np.full(len(b), -np.inf) for b in blocks]
    flat = np.concatenate([(b - t[:, None]).ravel() for b, t in zip(blocks, tops)])
    e = portable.exp(flat)
    sums, at = [], 0
    for b in blocks:
        sums.append(e[at:at + b.size].reshape(b.shape).sum(axis=1))
        at += b.size
    logs = portable.log(np.concatenate(sums)) if sums else np.zeros(0)
    out, at = [], 0
    for t, sm in zip(tops, sums):
        out.append(t + logs[at:at + len(sm)])
        at += len(sm)
    return out


def sum_last(a: np.ndarray) -> np.ndarray:
    """Sum over the last axis, left to right (a fixed order, whatever numpy's reductions do)."""
    out = a[..., 0].copy()
    for j in range(1, a.shape[-1]):
        out = out + a[..., j]
    return out


class _Stats:
    """What both banks do to a row's sufficient statistics (count ``n``, ``mean``, ``scatter``);
    each bank's ``_refresh(i)`` then recomputes that row's predictive."""

    n: np.ndarray
    mean: np.ndarray
    scatter: np.ndarray

    def _refresh(self, i: int) -> None:
        raise NotImplementedError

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
        self.n[i], self.mean[i], self.scatter[i] = pool(float(self.n[i]), self.mean[i],
                                                         self.scatter[i], n, mean, scatter)
        self._refresh(i)


class ClassBank(_Stats):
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
        self.aux = np.zeros(0)  # one float per row for the caller (the recogniser's latent sums)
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
        self.aux = np.append(self.aux, 0.0)
        self._stack = None
        self.version += 1
        return len(self.n) - 1

    def _refresh(self, i: int) -> None:
        loc, W, half, const = self._predictive(float(self.n[i]), self.mean[i], self.scatter[i])
        self.loc[i], self.W[i], self.half[i], self.const[i] = loc, W, half, const
        self._stack = None
        self.version += 1

    def delete(self, rows: list[int]) -> None:
        keep = np.ones(len(self.n), bool)
        keep[rows] = False
        for attr in ("n", "mean", "scatter", "loc", "W", "half", "const", "kind", "cid", "aux"):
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
                "const": self.const, "kind": self.kind, "cid": self.cid, "aux": self.aux, "names": list(self.names),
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
        b.aux = np.ascontiguousarray(np.asarray(s.get("aux", np.zeros(len(b.cid))), float))
        b.names = [str(v) for v in s["names"]]
        b.members = [[int(i) for i in m] for m in s["members"]]
        pr = s["prior_row"]
        half = float(pr[2]) if b.full else f(pr[2])
        b.prior_row = (f(pr[0]), f(pr[1]), half, float(pr[3]))
        b._stack = None
        b.version = 0
        return b


def pool(na: float, ma: np.ndarray, sa: np.ndarray, nb: float, mb: np.ndarray, sb: np.ndarray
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
    _, n, _, scatter = class_stats(Z, y)
    k, d = len(n), Z.shape[1]
    cov = scatter / np.maximum(n - 1.0, 1.0)[:, None, None]
    scale = np.trace(cov, axis1=1, axis2=2) / d
    cov = cov + np.eye(d) * np.where(scale > 0, 1e-9 * np.maximum(scale, 1e-12), VAR_FLOOR)[:, None, None]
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


class MixtureBank(_Stats):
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
        L, _ = cholesky(self.psi)
        self.half_logdet_psi = np.ascontiguousarray(half_logdet(L))
        self.log_pi = (np.full(self.J, -plog(float(self.J))) if log_pi is None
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
        self.aux = np.zeros(0)  # one float per row for the caller (the recogniser's latent sums)
        self.version = 0

    def __len__(self) -> int:
        return len(self.n)

    def _mgl(self, a: np.ndarray) -> np.ndarray:
        """log Gamma_D(a) per component (cached)."""
        return np.array([_mgl_scalar(self.d, float(x)) for x in a])

    def _log_evidence(self, n: float, hld: np.ndarray) -> np.ndarray:
        """log pi_j + log p(S | component j) up to terms common to every component: the
        component weights' numerators (``hld``: half log|Psi_j + S|)."""
        return (self.log_pi + self.nu * self.half_logdet_psi - (self.nu + n - 1.0) * hld
                + self._mgl((self.nu + n - 1.0) / 2.0) - self._mgl(self.nu / 2.0))

    def log_marginal(self, n: float, scatter: np.ndarray) -> float:
        """log p(rows | mixture prior) with a flat (Lebesgue) prior on the mean: the rows'
        marginal likelihood for n >= 1 samples with scatter S, up to the flat prior's constant.

        ``-(n-1) D/2 log pi - D/2 log n + log sum_j pi_j p_j(S)``; one sample: 0.
        """
        L, _ = cholesky(self.psi + scatter[None])
        ev = self._log_evidence(n, half_logdet(L))
        d = self.d
        lse = float(row_logsumexp([ev[None]])[0][0])
        return -(n - 1.0) * d / 2.0 * _LOG_PI - d / 2.0 * plog(n) + lse

    def _predictive(self, n: float, scatter: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = self.d
        post = self.psi + scatter[None]
        L, inv = cholesky(post)
        hld = half_logdet(L)  # (J,) half log|Psi_j + S|
        v = self.nu + n - d  # (J,)
        lw = self._log_evidence(n, hld)
        lw = lw - float(row_logsumexp([lw[None]])[0][0])
        r = (n + 1.0) / (n * v)  # scale = post * r
        W = inv * (1.0 / np.sqrt(r * v))[:, None, None]
        lg = (np.array([gammaln_cached(float(a)) for a in (v + d) / 2.0])
              - np.array([gammaln_cached(float(a)) for a in v / 2.0]))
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
        self.aux = np.append(self.aux, 0.0)
        self.version += 1
        return len(self.n) - 1

    def _refresh(self, i: int) -> None:
        self.W[i], self.const[i], self.half[i] = self._predictive(float(self.n[i]), self.scatter[i])
        self.version += 1

    def delete(self, rows: list[int]) -> None:
        keep = np.ones(len(self.n), bool)
        keep[rows] = False
        for attr in ("n", "mean", "scatter", "W", "const", "half", "kind", "cid", "aux"):
            setattr(self, attr, np.ascontiguousarray(getattr(self, attr)[keep]))
        self.names = [v for v, k in zip(self.names, keep) if k]
        self.members = [v for v, k in zip(self.members, keep) if k]
        self.version += 1

    def quad(self, z: np.ndarray) -> np.ndarray:
        """(L, J) scaled squared distances of ``z`` under every class's components."""
        diff = z[None, :] - self.mean  # (L, D)
        y = (self.W * diff[:, None, None, :]).sum(axis=-1)  # (L, J, D)
        return (y * y).sum(axis=-1)

    def terms(self, lq: np.ndarray) -> np.ndarray:
        """(L, J) log weight + log t of every component, from ``log(1 + quad(z))``."""
        return self.const - self.half * lq

    def from_log1p(self, lq: np.ndarray) -> np.ndarray:
        """log p(z | class) (L,) from ``log(1 + quad(z))``: the log of the weighted mixture."""
        if not len(self.n):
            return np.zeros(0)
        return row_logsumexp([self.terms(lq)])[0]

    def log_predictive(self, z: np.ndarray) -> np.ndarray:
        """log p(z | class) for every row (L,), elementwise only."""
        return self.from_log1p(portable.log(1.0 + self.quad(z)))

    def to_state(self) -> dict[str, Any]:
        return {"type": "mixture", "psi": self.psi, "nu": self.nu,
                "half_logdet_psi": self.half_logdet_psi, "log_pi": self.log_pi, "n": self.n,
                "mean": self.mean, "scatter": self.scatter, "W": self.W, "const": self.const,
                "half": self.half, "kind": self.kind, "cid": self.cid, "aux": self.aux, "names": list(self.names),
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
        b.aux = np.ascontiguousarray(np.asarray(s.get("aux", np.zeros(len(b.cid))), float))
        b.names = [str(v) for v in s["names"]]
        b.members = [[int(i) for i in m] for m in s["members"]]
        b.version = 0
        return b
