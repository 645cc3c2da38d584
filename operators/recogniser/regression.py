"""Cluster-parameter regression (paper eqs. 6-9).

Each training sample x (a point of known class y) gets the feature vector

    a = [x_1, x_2, x_3, x_4,  x_1^2, x_1 x_2, x_1 x_3, x_1 x_4, x_2^2, x_2 x_3,
         x_2 x_4, x_3^2, x_3 x_4, x_4^2]                                (K = 14)

(linear part then the upper-triangular quadratic products, in the paper's
order with x = [kappa, nu, psi, upsilon] after :mod:`scaling`). Its targets are
the mean mu_y and the diagonal variance sigma_y^2 of its class. With the
columns stacked over all M = N * TN training samples, A (K x M), M_ (D x M),
R (D x M), Tikhonov-regularised least squares gives

    W_mu      = M_ A^T (A A^T + lambda_mu I)^-1                       (eq. 8)
    W_sigma2  = R  A^T (A A^T + lambda_sigma2 I)^-1                   (eq. 9)

and mu = W_mu a, sigma^2 = W_sigma2 a (eqs. 6-7). Class variances use ddof=0
(the maximum-likelihood variance, as GaussianNB and the cluster refit do).

>>> import numpy as np
>>> quadratic_features(np.array([[1.0, 2.0, 3.0, 4.0]])).tolist()
[[1.0, 2.0, 3.0, 4.0, 1.0, 2.0, 3.0, 4.0, 4.0, 6.0, 8.0, 9.0, 12.0, 16.0]]
"""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr.params import Configurable, Param
from streamosr_haptics.operators.recogniser.checks import check_fitted
from streamosr_haptics.operators.recogniser.exact_linalg import gram, matmul, solve
from streamosr_haptics.operators.recogniser.gate import check_samples

__all__ = ["LAMBDAS", "REGRESSION_PARAMS", "ClusterRegression", "gram", "quadratic_features",
           "select_lambda"]

#: the Tikhonov regularisation of eqs. 8-9 (:class:`ClusterRegression`)
REGRESSION_PARAMS: dict[str, Param] = {
    "lambda_mu": Param(float, 1.0, interval=(0.0, None), doc="Tikhonov lambda of W_mu (eq. 8)"),
    "lambda_sigma2": Param(float, 1.0, interval=(0.0, None),
                           doc="Tikhonov lambda of W_sigma2 (eq. 9)"),
}

_IU = np.triu_indices(4)


def quadratic_features(X: np.ndarray) -> np.ndarray:
    """a = x (+) the 10 quadratic products x_i x_j (i <= j): shape (n, 14) for x in R^4."""
    X = np.atleast_2d(np.asarray(X, float))
    d = X.shape[1]
    iu = _IU if d == 4 else np.triu_indices(d)
    quad = X[:, iu[0]] * X[:, iu[1]]
    return np.hstack([X, quad])


def class_moments(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Classes, per-class means (C, D) and variances (C, D; ddof=0)."""
    classes, inv = np.unique(np.asarray(y), return_inverse=True)
    mu = np.array([X[inv == k].mean(axis=0) for k in range(len(classes))])
    var = np.array([X[inv == k].var(axis=0) for k in range(len(classes))])
    return classes, mu, var


class ClusterRegression(Configurable):
    """Map a sample to the mean and variance of the cluster it would belong to.

    Parameters
    ----------
    lambda_mu, lambda_sigma2 : float
        Tikhonov regularisation of eqs. 8 and 9 (>= 0). With standardised
        features A A^T is of order M (a few hundred); the default 1.0 only
        stabilises the solve when products are nearly collinear.
    """

    params = REGRESSION_PARAMS

    def fit(self, X: np.ndarray, y: np.ndarray) -> ClusterRegression:
        X = np.asarray(X, float)
        y = np.asarray(y)
        if X.ndim != 2 or len(X) != len(y) or len(X) == 0:
            raise ValueError(f"expected X (n, d) and y (n,) with n > 0; got {X.shape}, {y.shape}")
        classes, mu, var = class_moments(X, y)
        inv = np.searchsorted(classes, y)
        A = quadratic_features(X)  # (M, K)
        self.gram_ = gram(A)
        self.a_sum_ = np.array([A[inv == k].sum(axis=0) for k in range(len(classes))])
        self.class_count_ = np.bincount(inv, minlength=len(classes)).astype(float)
        self.classes_ = classes.astype(str)
        self.class_mean_ = mu
        self.class_var_ = var
        self._solve()
        return self

    def _solve(self) -> None:
        # A T^T = sum_i a_i t_{y_i}^T = sum_y (sum_{i in y} a_i) t_y^T: the fit needs only sums
        eye = np.eye(self.gram_.shape[0])
        # W = T A^T (G + lam I)^-1  <=>  (G + lam I) W^T = A T^T  (G symmetric). Solved without
        # BLAS or LAPACK and stored C-ordered, as a restored state holds it (exact_linalg says why)
        self.W_mu_ = np.ascontiguousarray(
            solve(self.gram_ + self.lambda_mu * eye, matmul(self.a_sum_.T, self.class_mean_)).T)
        self.W_sigma2_ = np.ascontiguousarray(
            solve(self.gram_ + self.lambda_sigma2 * eye, matmul(self.a_sum_.T, self.class_var_)).T)

    def add_class(self, X: np.ndarray, name: str) -> ClusterRegression:
        """Refit with samples of class ``name`` added (new or known), from the kept sums.

        The solve of eqs. 8-9 needs A A^T and, per class, the sum of its feature
        vectors and its moments, so adding a class costs one 14 x 14 solve and gives
        what :meth:`fit` on all the samples would (up to rounding).

        >>> rng = np.random.default_rng(0)
        >>> X = rng.normal(size=(30, 4)); y = np.repeat(["a", "b", "c"], 10)
        >>> inc = ClusterRegression().fit(X[:20], y[:20]).add_class(X[20:], "c")
        >>> bool(np.allclose(inc.W_mu_, ClusterRegression().fit(X, y).W_mu_))
        True
        """
        check_fitted(self, "W_mu_")
        if not hasattr(self, "gram_"):
            raise ValueError("add_class: this regression was saved without its sums (a state from "
                             "before promotion existed); refit it to promote")
        X = check_samples(X, self.class_mean_.shape[1], "add_class")
        A = quadratic_features(X)
        m, mu, var = float(len(X)), X.mean(axis=0), X.var(axis=0)
        hit = np.flatnonzero(self.classes_ == name)
        if len(hit):
            k = int(hit[0])
            n = self.class_count_[k]
            tot = n + m
            d = self.class_mean_[k] - mu
            self.class_var_[k] = (n * self.class_var_[k] + m * var + n * m / tot * d * d) / tot
            self.class_mean_[k] = (n * self.class_mean_[k] + m * mu) / tot
            self.class_count_[k] = tot
            self.a_sum_[k] += A.sum(axis=0)
        else:
            k = int(np.searchsorted(self.classes_, name))
            self.classes_ = np.array([*self.classes_[:k].tolist(), name, *self.classes_[k:].tolist()])
            self.class_mean_ = np.insert(self.class_mean_, k, mu, axis=0)
            self.class_var_ = np.insert(self.class_var_, k, var, axis=0)
            self.class_count_ = np.insert(self.class_count_, k, m)
            self.a_sum_ = np.insert(self.a_sum_, k, A.sum(axis=0), axis=0)
        self.gram_ = self.gram_ + gram(A)
        self._solve()
        return self

    def predict_mean(self, X: np.ndarray) -> np.ndarray:
        """W_mu a for each row (eq. 6)."""
        check_fitted(self, "W_mu_")
        return matmul(quadratic_features(X), self.W_mu_.T)

    def predict_var(self, X: np.ndarray) -> np.ndarray:
        """W_sigma2 a for each row (eq. 7); may be <= 0, callers keep it positive."""
        check_fitted(self, "W_sigma2_")
        return matmul(quadratic_features(X), self.W_sigma2_.T)

    def to_state(self) -> dict[str, Any]:
        check_fitted(self, "W_mu_")
        return {**self.get_params(), "W_mu": self.W_mu_, "W_sigma2": self.W_sigma2_, "classes": self.classes_.tolist(),
                "class_mean": self.class_mean_, "class_var": self.class_var_,
                "gram": self.gram_, "a_sum": self.a_sum_, "class_count": self.class_count_}

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> ClusterRegression:
        r = cls(**{k: s[k] for k in cls.params})
        r.W_mu_ = np.asarray(s["W_mu"], float)
        r.W_sigma2_ = np.asarray(s["W_sigma2"], float)
        r.classes_ = np.array(s["classes"], dtype=str)
        r.class_mean_ = np.asarray(s["class_mean"], float)
        r.class_var_ = np.asarray(s["class_var"], float)
        if "gram" in s:  # absent in states from before promotion existed (add_class then fails)
            r.gram_ = np.asarray(s["gram"], float)
            r.a_sum_ = np.asarray(s["a_sum"], float)
            r.class_count_ = np.asarray(s["class_count"], float)
        return r


#: the lambda values :func:`select_lambda` chooses from
LAMBDAS = tuple(float(v) for v in np.logspace(-3, 3, 13))


def select_lambda(X: np.ndarray, y: np.ndarray,
                  lambdas: tuple[float, ...] = LAMBDAS) -> tuple[float, float]:
    """``(lambda_mu, lambda_sigma2)`` by leave-one-class-out error on the training rows.

    The regression exists to predict an *unseen* class's mean and variance from
    one of its samples, so each training class is held out in turn, the
    regression is fitted on the others, and every held-out sample's predicted
    mean (variance) is compared with its class's true mean (variance): the
    lambda with the smallest mean squared error wins (ties: the smaller).
    Needs at least 3 classes.

    >>> rng = np.random.default_rng(0)
    >>> centres = rng.normal(0, 2, (6, 4))
    >>> X = np.vstack([rng.normal(c, 0.3, (15, 4)) for c in centres])
    >>> y = np.repeat(list("abcdef"), 15)
    >>> lam_mu, lam_var = select_lambda(X, y)
    >>> lam_mu in LAMBDAS and lam_var in LAMBDAS
    True
    """
    X = np.asarray(X, float)
    y = np.asarray(y)
    classes, mu, var = class_moments(X, y)
    if len(classes) < 3:
        raise ValueError(f"select_lambda needs at least 3 classes; got {len(classes)}")
    inv = np.searchsorted(classes, y)
    A = quadratic_features(X)  # (M, K)
    err = np.zeros((2, len(lambdas)))
    eye = np.eye(A.shape[1])
    for k in range(len(classes)):
        tr, te = inv != k, inv == k
        G = A[tr].T @ A[tr]
        rhs = np.hstack([A[tr].T @ mu[inv[tr]], A[tr].T @ var[inv[tr]]])
        d = X.shape[1]
        for j, lam in enumerate(lambdas):
            W = np.linalg.solve(G + lam * eye, rhs)  # (K, 2D)
            pred = A[te] @ W
            err[0, j] += ((pred[:, :d] - mu[k]) ** 2).sum()
            err[1, j] += ((pred[:, d:] - var[k]) ** 2).sum()
    return float(lambdas[int(np.argmin(err[0]))]), float(lambdas[int(np.argmin(err[1]))])
