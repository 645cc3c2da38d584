import numpy as np
import pytest

from streamosr.state import dumps_state, loads_state
from streamosr_haptics.operators.recogniser.exact_linalg import matmul, solve
from streamosr_haptics.operators.recogniser.regression import (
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


# exact: the restored run repeats the same element-wise operations in the same order on the bits the state kept (no BLAS in this code: operators/recogniser/exact_linalg.py)
@pytest.mark.exact
def test_state_round_trip():
    rng = np.random.default_rng(2)
    X = rng.normal(size=(30, 4))
    y = np.repeat(["a", "b", "c"], 10)
    r = ClusterRegression().fit(X, y)
    # through the bytes of a state file: its arrays come back C-ordered, at other addresses
    s = ClusterRegression.from_state(loads_state(dumps_state(r.to_state())))
    np.testing.assert_array_equal(s.predict_var(X), r.predict_var(X))
    np.testing.assert_array_equal(s.predict_mean(X), r.predict_mean(X))
    Z = rng.normal(size=(7, 4))
    r.add_class(Z, "d"), s.add_class(Z, "d")
    np.testing.assert_array_equal(s.W_mu_, r.W_mu_)
    np.testing.assert_array_equal(s.predict_mean(X), r.predict_mean(X))


def _shifted(a: np.ndarray, offset: int) -> np.ndarray:
    """A copy of ``a`` starting ``offset`` float64s into a fresh buffer (another alignment)."""
    buf = np.empty(a.size + 8)
    out = buf[offset:offset + a.size].reshape(a.shape)
    out[:] = a
    return out


# exact: the restored run repeats the same element-wise operations in the same order on the bits the state kept (no BLAS in this code: operators/recogniser/exact_linalg.py)
@pytest.mark.exact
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


# exact: matmul and solve use only element-wise ufuncs and fixed-order reductions
@pytest.mark.exact
def test_matmul_and_solve_do_not_depend_on_memory_order_or_alignment():
    # numpy's a @ W.T with an F-ordered W and with its C-ordered copy (what a state restores)
    # differed in the last bit for most random 1 x 14 by 14 x 4 products, under every OpenBLAS kernel
    rng = np.random.default_rng(3)
    for _ in range(50):
        a, W = rng.normal(size=(3, 14)), np.asfortranarray(rng.normal(size=(4, 14)))
        ref = matmul(a, W.T)
        np.testing.assert_allclose(ref, a @ W.T, rtol=1e-12, atol=1e-12)
        assert np.array_equal(matmul(a, np.ascontiguousarray(W).T), ref)
        assert all(np.array_equal(matmul(_shifted(a, k), W.T), ref) for k in range(1, 8))
        G = gram(rng.normal(size=(30, 14))) + np.eye(14)
        B = rng.normal(size=(14, 4))
        x = solve(G, B)
        np.testing.assert_allclose(x, np.linalg.solve(G, B), rtol=1e-10, atol=1e-12)
        assert np.array_equal(solve(np.asfortranarray(G), _shifted(B, 3)), x)


def test_solve_names_a_singular_matrix_and_bad_shapes():
    with pytest.raises(np.linalg.LinAlgError, match="singular matrix"):
        solve(np.ones((3, 3)), np.ones((3, 1)))
    with pytest.raises(ValueError, match=r"expected \(k, k\) and \(k, m\) arrays; got \(2, 3\)"):
        solve(np.ones((2, 3)), np.ones((2, 1)))
    with pytest.raises(ValueError, match="matmul: expected"):
        matmul(np.ones((2, 3)), np.ones((2, 3)))
