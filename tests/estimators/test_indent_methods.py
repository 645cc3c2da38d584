"""The indentation's three filter structures: the dual filter (default), the cascade and the projection."""

from __future__ import annotations

import numpy as np
import pytest

from streamosr import ConfigError
from streamosr_haptics.operators.estimators import IndentEstimator
from streamosr_haptics.operators.estimators import layout as L
from streamosr_haptics.operators.estimators.operators import IndentEstimatorOperator
from streamosr_haptics.operators.estimators.testsignals import indent_trial

KINEMATIC = slice(L.X0, L.P11 + 1)  # the state filter's mean and covariance


def _trial(seed: int = 0, duration: float = 4.0) -> dict:
    return indent_trial(np.random.default_rng(seed), stiffness=2000.0, viscosity=8.0, duration=duration)


def _fit(est: IndentEstimator, tr: dict, a: int = 0, b: int | None = None):
    sl = slice(a, b)
    return est.update(tr["t_ns"][sl], tr["force_n"][sl], tr["force_t"][sl], tr["pos_n"][sl], tr["pos_t"][sl])


def test_the_method_is_a_validated_setting_with_its_own_state_filter_default():
    assert IndentEstimator().method == "dual"
    assert IndentEstimator().accel_noise_ == 1e-3
    assert IndentEstimator(method="cascade").accel_noise_ == 4e-5
    est = IndentEstimator(method="cascade", accel_noise=2e-4)
    assert est.accel_noise_ == 2e-4 and est.cfg_[L.C_QACC] == 2e-4**2 and est.cfg_[L.C_METHOD] == 0.0
    assert IndentEstimator().cfg_[L.C_METHOD] == 1.0
    proj = IndentEstimator(method="projection")
    assert proj.accel_noise_ == 1e-3 and proj.cfg_[L.C_METHOD] == 2.0 and proj.cfg_[L.C_LAG] == 20
    with pytest.raises(ConfigError, match=r"setting 'method' must be one of 'dual', 'cascade', 'projection'; "
                                          r"got 'joint'"):
        IndentEstimator(method="joint")
    with pytest.raises(ConfigError, match=r"step 'indent': setting 'method' must be one of 'dual', 'cascade'"):
        IndentEstimatorOperator.build("indent", {"method": "ukf"})
    with pytest.raises(ConfigError, match=r"setting 'accel_noise' must be a float > 0.0 or null; got 0"):
        IndentEstimator(accel_noise=0)


def test_only_the_dual_state_filter_uses_the_parameter_estimate():
    """Each filter of the dual uses the other's estimate: starting the parameters elsewhere
    changes the dual's state trajectory; the cascade's state filter never sees them."""
    tr = _trial()
    for method, coupled in (("dual", True), ("cascade", False), ("projection", False)):
        a, b = IndentEstimator(method=method), IndentEstimator(method=method, stiffness0=5000.0, viscosity0=1.0)
        _fit(a, tr)
        _fit(b, tr)
        same = np.array_equal(a.state_[KINEMATIC], b.state_[KINEMATIC])
        assert same is not coupled, method
        assert a.state_[L.N_UPDATES] == b.state_[L.N_UPDATES] > 0


@pytest.mark.parametrize("method", ["dual", "cascade", "projection"])
def test_every_method_estimates_a_kelvin_voigt_trial(method):
    tr = _trial(duration=10.0)
    est = IndentEstimator(method=method)
    out = _fit(est, tr)
    assert est.reasons() == []
    assert abs(np.mean(out.values["stiffness"][-2000:]) / 2000.0 - 1) < 0.02
    assert abs(np.mean(out.values["viscosity"][-2000:]) / 8.0 - 1) < 0.05


# exact: the estimators' numba kernels are scalar loops in a fixed order, whatever the batching or the restore point
@pytest.mark.exact
@pytest.mark.parametrize("backend", ["fast", "filterpy"])
@pytest.mark.parametrize("method", ["dual", "cascade", "projection"])
def test_snapshot_mid_trial_continues_exactly(method, backend):
    tr = _trial(duration=1.5)
    whole = IndentEstimator(method=method, backend=backend)
    ref = _fit(whole, tr)
    for cut in (1, 499, 700, 1200):
        a = IndentEstimator(method=method, backend=backend)
        first = _fit(a, tr, 0, cut)
        b = IndentEstimator.from_state(a.to_state(), method=method, backend=backend)
        rest = _fit(b, tr, cut)
        for k in ref.values:
            _same(np.concatenate([first.values[k], rest.values[k]]), ref.values[k], backend)
            _same(np.concatenate([first.variances[k], rest.variances[k]]), ref.variances[k], backend)
        _same(b.state_, whole.state_, backend)


def _same(a: np.ndarray, b: np.ndarray, backend: str) -> None:
    """Bit-exact for the fast backend (the one that runs); the filterpy reference multiplies
    its 40-odd-wide augmented matrices with numpy's BLAS, whose rounding can depend on the
    arrays' memory alignment, which a restore changes (seen: 3e-15 relative at one cut)."""
    if backend == "fast":
        assert np.array_equal(a, b, equal_nan=True)
    else:
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=0.0, equal_nan=True)


def _hunt_crossley_trial(seed: int, *, k: float, n: float, lam: float, k_m: float, tau: float, amp: float,
                         duration: float = 12.0) -> tuple[dict, tuple[float, float]]:
    """An indentation on ``F = k_h d^n (1 + lam d') + f_m`` (Hunt-Crossley with one Maxwell branch,
    ``f_m' = k_m d' - f_m / tau``; ``k_h`` so that the secant stiffness at 1 N is ``k``), the
    encoder quantised to 10 um, and the world's truth of it: the least-squares Kelvin-Voigt
    ``(k, b)`` of the noise-free signals from 2 s on (``simulator.primitives.indent_truth``)."""
    rng = np.random.default_rng(seed)
    rate = 1000.0
    t = np.arange(int(duration * rate)) / rate
    d = 0.5 / k + amp * (1.0 - np.cos(8.0 * t))  # from the preload's depth, 2 amp down and back
    v = np.gradient(d, 1.0 / rate)
    fm = np.zeros_like(t)
    for i in range(1, len(t)):
        fm[i] = fm[i - 1] + (k_m * v[i] - fm[i - 1] / tau) / rate
    f = (d * k) ** n * (1.0 + lam * v) + fm  # F_r (d / x_r)^n with F_r = 1 N, x_r = 1 / k
    a = int(2.0 * rate)
    kv, bv, _ = np.linalg.lstsq(np.c_[d[a:], v[a:], np.ones(len(t) - a)], f[a:], rcond=None)[0]
    pos = 0.02 + np.floor(d / 1e-5 + 0.5) * 1e-5
    tr = {"t_ns": (np.round(t * 1e9)).astype(np.int64) + 1_700_000_000_000_000_000,
          "force_n": f + rng.normal(0.0, 0.02, len(t)), "force_t": np.zeros_like(t),
          "pos_n": pos, "pos_t": np.zeros_like(t)}
    return tr, (float(kv), float(bv))


@pytest.mark.parametrize("seed,k,n,lam,k_m,tau,amp", [(0, 600.0, 1.15, 0.3, 150.0, 2.0, 0.004),
                                                       (1, 1500.0, 1.4, 0.5, 75.0, 3.0, 0.0025),
                                                       (2, 300.0, 1.35, 0.8, 90.0, 3.0, 0.005)])
def test_the_projection_reads_the_worlds_truth_on_a_hunt_crossley_contact_with_relaxation(seed, k, n, lam, k_m, tau,
                                                                                          amp):
    """On a contact that is not Kelvin-Voigt the projection converges to the least-squares
    Kelvin-Voigt fit the world calls the truth, within 1 % (stiffness) and 10 % (viscosity: the
    parameters' random walks forget the first seconds the truth's fit keeps)."""
    tr, (k_true, b_true) = _hunt_crossley_trial(seed, k=k, n=n, lam=lam, k_m=k_m, tau=tau, amp=amp)
    est = IndentEstimator(method="projection")
    out = _fit(est, tr)
    assert est.reasons() == []
    k_err = np.mean(out.values["stiffness"][-2000:]) / k_true - 1
    b_err = np.mean(out.values["viscosity"][-2000:]) / b_true - 1
    assert abs(k_err) < 0.01 and abs(b_err) < 0.10, (k_err, b_err)


def test_the_projections_validity_reasons_name_what_is_missing():
    tr = _trial(duration=0.6)  # 0.1 s after the 0.5 s settle, the last 20 not yet out of the smoother's lag
    est = IndentEstimator(method="projection")
    _fit(est, tr)
    assert est.reasons() == ["only 80 samples from settle_s after the first contact at 1000 Hz (need 200)"]
    lifted = {**tr, "force_n": np.zeros_like(tr["force_n"])}
    est = IndentEstimator(method="projection")
    out = _fit(est, lifted)
    assert est.reasons() == ["no contact (normal force never above 0.15 N)"]
    assert np.isnan(out.values["stiffness"]).all()
