import numpy as np
import pytest

from streamosr_haptics.operators.recognition.regression import (
    ClusterRegression,
    class_moments,
    gram,
    quadratic_features,
)


def test_quadratic_features_order_k14():
    a = quadratic_features(np.array([[2.0, 3.0, 5.0, 7.0]]))[0]
    k, n, p, u = 2.0, 3.0, 5.0, 7.0  # kappa, nu, psi, upsilon
    assert a.tolist() == [k, n, p, u, k * k, k * n, k * p, k * u, n * n, n * p, n * u, p * p, p * u, u * u]
    assert a.shape == (14,)


def test_eqs_8_9_closed_form():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(30, 4))
    y = np.repeat(["a", "b", "c"], 10)
    lam_mu, lam_s = 0.7, 3.0
    r = ClusterRegression(lambda_mu=lam_mu, lambda_sigma2=lam_s).fit(X, y)
    classes, mu, var = class_moments(X, y)
    inv = np.searchsorted(classes, y)
    A = quadratic_features(X).T
    M, R = mu[inv].T, var[inv].T
    W_mu = M @ A.T @ np.linalg.inv(A @ A.T + lam_mu * np.eye(14))
    W_s = R @ A.T @ np.linalg.inv(A @ A.T + lam_s * np.eye(14))
    np.testing.assert_allclose(r.W_mu_, W_mu, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(r.W_sigma2_, W_s, rtol=1e-9, atol=1e-12)
    assert r.W_mu_.shape == (4, 14)
    np.testing.assert_allclose(r.predict_mean(X[:2]), (W_mu @ A[:, :2]).T, rtol=1e-9)
    np.testing.assert_allclose(r.predict_var(X[:2]), (W_s @ A[:, :2]).T, rtol=1e-9)


def test_exact_relation_recovered_without_regularisation():
    # classes whose mean equals 2 * their points' centre: a point-wise exact linear map needs
    # every point of a class to share one target, so use one point per class
    rng = np.random.default_rng(1)
    X = rng.normal(size=(40, 4))
    y = np.array([f"c{i}" for i in range(40)])
    r = ClusterRegression(lambda_mu=0.0, lambda_sigma2=0.0).fit(X, y)
    np.testing.assert_allclose(r.predict_mean(X), X, atol=1e-9)  # mean of a 1-point class = itself
    np.testing.assert_allclose(r.predict_var(X), 0.0, atol=1e-9)


def test_regularisation_shrinks_weights():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(30, 4))
    y = np.repeat(["a", "b", "c"], 10)
    small = ClusterRegression(lambda_mu=0.01).fit(X, y)
    big = ClusterRegression(lambda_mu=1e4).fit(X, y)
    assert np.linalg.norm(big.W_mu_) < np.linalg.norm(small.W_mu_)


def test_bad_lambda():
    with pytest.raises(ValueError, match="setting 'lambda_mu' must be a float >= 0.0; got -1"):
        ClusterRegression(lambda_mu=-1)


def test_snapshot():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(30, 4))
    y = np.repeat(["a", "b", "c"], 10)
    r = ClusterRegression().fit(X, y)
    s = ClusterRegression.from_snapshot(r.snapshot())
    np.testing.assert_array_equal(s.predict_var(X), r.predict_var(X))


def _shifted(a: np.ndarray, offset: int) -> np.ndarray:
    """A copy of ``a`` starting ``offset`` float64s into a fresh buffer (another alignment)."""
    buf = np.empty(a.size + 8)
    out = buf[offset:offset + a.size].reshape(a.shape)
    out[:] = a
    return out


def test_gram_is_bitwise_the_same_at_every_alignment():
    # A.T @ A (BLAS syrk) differed in the last bits with the alignment on an AVX-512 machine: a
    # restored recogniser drifted from the uninterrupted one after a promotion
    rng = np.random.default_rng(7)
    for m in (1, 5, 30, 125):
        A = quadratic_features(rng.normal(size=(m, 4)))
        ref = gram(A)
        np.testing.assert_allclose(ref, A.T @ A, rtol=1e-12, atol=1e-12)
        for offset in range(1, 8):
            assert np.array_equal(gram(_shifted(A, offset)), ref), (m, offset)
