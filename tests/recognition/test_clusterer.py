import numpy as np
import pytest
from scipy.special import softmax

from streamosr.state import dumps_state, loads_state
from streamosr_haptics.operators.recogniser.clusterer import OnlineClusterer, mahalanobis_sq


def _train(seed=0):
    rng = np.random.default_rng(seed)
    X = np.vstack([rng.normal(m, 0.2, (20, 4)) for m in (-2.0, 0.0, 2.0)])
    return X, np.repeat(["a", "b", "c"], 20)


def _hand(**kw):
    """A clusterer whose regression is set by hand: W_mu a = 2 x, W_sigma2 a = x_1^2 (all d)."""
    cl = OnlineClusterer(**kw).fit(*_train())
    W_mu = np.zeros((4, 14))
    W_mu[:, :4] = 2 * np.eye(4)
    W_s = np.zeros((4, 14))
    W_s[:, 4] = 1.0  # the x_1^2 product
    cl.regression_.W_mu_, cl.regression_.W_sigma2_ = W_mu, W_s
    cl.var_floor_ = np.full(4, 1e-3)
    return cl


def test_mahalanobis_eq3():
    x = np.array([[1.0, 2.0, 3.0, 4.0]])
    assert mahalanobis_sq(x, np.zeros(4), np.array([1.0, 4.0, 9.0, 16.0]))[0] == pytest.approx(4.0)


def test_new_cluster_eqs_10_11_and_boundary_from_generated_points():
    cl = _hand(alpha=0.4, beta=1.5, n_gen=40, seed=7)
    x = np.array([2.0, 1.0, -1.0, 0.5])
    mean, var = cl.new_cluster_parameters(x)
    np.testing.assert_allclose(mean, 0.6 * 2 * x + 0.4 * x)  # (1-alpha) W_mu a + alpha x
    np.testing.assert_allclose(var, 1.5 * 4.0)  # beta W_sigma2 a, a_5 = x_1^2 = 4
    assert cl.learn_one(x) == 0
    c = cl.clusters_[0]
    gen = np.random.default_rng(7).normal(mean, np.sqrt(var), size=(40, 4))
    np.testing.assert_allclose(c.points[:40], gen)
    np.testing.assert_allclose(c.points[40], x)
    assert c.eta == pytest.approx(mahalanobis_sq(gen, mean, var).max())
    assert c.n_real == 1


def test_variance_kept_positive():
    cl = _hand()
    cl.regression_.W_sigma2_ = -cl.regression_.W_sigma2_
    _, var = cl.new_cluster_parameters(np.array([2.0, 1.0, 1.0, 1.0]))
    np.testing.assert_array_equal(var, cl.var_floor_)


def test_assignment_eqs_2_to_5():
    cl = _hand(seed=1)
    a = cl.learn_one(np.array([1.0, 1.0, 1.0, 1.0]))
    b = cl.learn_one(np.array([0.1, 50.0, 50.0, 50.0]))  # a tight cluster far away
    assert (a, b) == (0, 1)
    x = cl.clusters_[0].mean + 0.01
    d = np.array([mahalanobis_sq(x, c.mean, c.var)[0] for c in cl.clusters_])
    p = cl.probabilities(x)
    np.testing.assert_allclose([p[0], p[1]], softmax(-0.5 * d))
    assert d[0] <= cl.clusters_[0].eta
    assert cl.predict_one(x) == 0
    n_before = len(cl.clusters_)
    assert cl.learn_one(x) == 0 and len(cl.clusters_) == n_before
    # nearest cluster but beyond its boundary: a new cluster (label N+L+1)
    c0 = cl.clusters_[0]
    far = c0.mean - np.sqrt(c0.var) * np.sqrt(c0.eta) * 1.5  # d_M = 9 eta
    assert cl.predict_one(far) == -1
    assert cl.learn_one(far) == 2


def test_predict_one_has_no_side_effects():
    cl = _hand(seed=1)
    cl.learn_one(np.ones(4))
    before = dumps_state(cl.to_state())
    cl.predict_one(np.ones(4) * 1.01)
    cl.probabilities(np.ones(4) * 50)
    assert dumps_state(cl.to_state()) == before


def test_refit_every_tau_update_points_including_generated():
    cl = _hand(tau_update=3, n_gen=10, seed=2)
    x0 = np.array([1.0, 1.0, 1.0, 1.0])
    cl.learn_one(x0)
    c = cl.clusters_[0]
    mean0, var0 = c.mean.copy(), c.var.copy()
    x1 = mean0 + 0.01
    cl.learn_one(x1)
    np.testing.assert_array_equal(c.mean, mean0)  # no refit before tau_update points
    x2 = mean0 - 0.01
    cl.learn_one(x2)
    assert c.refits == 1 and c.since_update == 0 and len(c.points) == 13
    np.testing.assert_allclose(c.mean, c.points.mean(axis=0))
    np.testing.assert_allclose(c.var, np.maximum(c.points.var(axis=0), cl.var_floor_))
    assert c.eta == pytest.approx(mahalanobis_sq(c.points, c.mean, c.var).max())
    assert not np.allclose(c.var, var0)


def test_outliers_removed_below_tau_out():
    cl = _hand(tau_out=2, seed=3)
    labels = [cl.learn_one(x) for x in (np.ones(4), np.ones(4) * 1.001, np.ones(4) * 40)]
    assert labels == [0, 0, 1]
    assert cl.remove_outliers() == [2]
    assert cl.labels_ == [0, 0, -1]
    assert [c.id for c in cl.clusters_] == [0]


def _stream(seed=5):
    rng = np.random.default_rng(seed)
    return np.vstack([rng.normal(m, 0.15, (15, 4)) for m in (-3.0, 3.0, 5.0)])[rng.permutation(45)]


# exact: the restored run repeats the same element-wise operations in the same order on the bits the state kept (no BLAS in this code: operators/recogniser/exact_linalg.py)
@pytest.mark.exact
def test_snapshot_restore_after_any_sample_gives_the_same_decisions():
    X, y = _train()
    S = _stream()
    ref = OnlineClusterer(tau_update=4, seed=11).fit(X, y)
    want = [ref.learn_one(s) for s in S]
    want_removed = ref.remove_outliers()
    assert len(set(want)) > 1
    for cut in range(len(S) + 1):
        a = OnlineClusterer(tau_update=4, seed=11).fit(X, y)
        got = [a.learn_one(s) for s in S[:cut]]
        b = OnlineClusterer.from_state(loads_state(dumps_state(a.to_state())))
        got += [b.learn_one(s) for s in S[cut:]]
        assert got == want, f"cut {cut}"
        assert b.remove_outliers() == want_removed


def test_seeded():
    X, y = _train()
    S = _stream()
    runs = [[OnlineClusterer(seed=s).fit(X, y).learn_one(x) for x in S] for s in (1, 1)]
    assert runs[0] == runs[1]


@pytest.mark.parametrize("kw,match", [
    ({"alpha": 1.5}, r"setting 'alpha' must be a float in \[0.0, 1.0\]; got 1.5"),
    ({"beta": 0}, "setting 'beta' must be a float > 0.0; got 0"),
    ({"n_gen": 0}, "setting 'n_gen' must be an integer >= 1; got 0"),
    ({"tau_update": 2.5}, "setting 'tau_update' must be an integer >= 1; got 2.5"),
    ({"tau_out": -1}, "setting 'tau_out' must be an integer >= 0; got -1"),
])
def test_bad_settings(kw, match):
    with pytest.raises(ValueError, match=match):
        OnlineClusterer(**kw)
