"""A real robot's mishaps: NaN/inf, force saturation, loss of contact, dropped samples,
a trial shorter than its steady state. Each is estimated through or flagged, never fed
on silently."""

from __future__ import annotations

import numpy as np
import pytest

from streamosr.errors import ConfigError
from streamosr_haptics.operators.estimators import (
    IndentEstimator,
    SlideEstimator,
    SteadyState,
    TapEstimator,
)
from streamosr_haptics.operators.estimators.operators import (
    IndentEstimatorOperator,
    SlideEstimatorOperator,
    TapEstimatorOperator,
)
from streamosr_haptics.operators.estimators.testsignals import indent_trial, slide_trial, tap_trial
from streamosr_haptics.operators.messages import EstimateBatch, TrialEnd
from tests.estimators.helpers import as_messages, info, run_estimator


def _fit(est, tr):
    return est.update(tr["t_ns"], tr["force_n"], tr["force_t"], tr["pos_n"], tr["pos_t"])


def _indent(seed=0, **kw):
    return indent_trial(np.random.default_rng(seed), stiffness=2000.0, viscosity=8.0, duration=6.0, **kw)


def _drop(tr, keep):
    return {k: (v[keep] if isinstance(v, np.ndarray) else v) for k, v in tr.items()}


# -- NaN / inf ------------------------------------------------------------------------------
@pytest.mark.parametrize("cls,make", [(IndentEstimator, _indent),
                                      (SlideEstimator, lambda: slide_trial(np.random.default_rng(0), duration=4.0)),
                                      (TapEstimator, lambda: tap_trial(np.random.default_rng(0)))])
def test_a_few_nonfinite_samples_are_skipped_and_the_estimate_holds(cls, make):
    tr = make()
    clean = _fit(cls(), tr)
    bad = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in tr.items()}
    idx = np.random.default_rng(1).choice(len(bad["t_ns"]) - 1, 5, replace=False)
    bad["force_n"][idx[:3]] = np.nan
    bad["pos_t" if cls is SlideEstimator else "pos_n"][idx[3:]] = np.inf  # the position it uses
    est = cls()
    out = _fit(est, bad)
    assert est.counters()["n_nonfinite"] == 5
    assert est.reasons() == []  # 5 of thousands: under max_nonfinite_fraction
    for k in out.values:
        assert np.isfinite(out.values[k][-1])
        assert abs(out.values[k][-1] / clean.values[k][-1] - 1) < 0.02


def test_many_nonfinite_samples_invalidate_the_trial():
    tr = _indent()
    tr["force_n"][::50] = np.nan  # 2 %
    est = IndentEstimator()
    _fit(est, tr)
    assert any("non-finite" in r and "2.0%" in r for r in est.reasons()), est.reasons()


# -- saturation -------------------------------------------------------------------------------
def test_force_saturation_is_excluded_and_flagged():
    tr = _indent()
    f = tr["force_n"]
    sat = 0.6 * f.max()
    clipped = {**tr, "force_n": np.minimum(f, sat)}
    est = IndentEstimator(saturation_force=sat)
    _fit(est, clipped)
    reasons = est.reasons()
    assert est.counters()["n_saturated"] > 0
    assert any(r.startswith("force saturated") for r in reasons), reasons


def test_saturation_does_not_invalidate_a_tap():
    tr = tap_trial(np.random.default_rng(3), restitution=0.5)
    est = TapEstimator(saturation_force=0.5 * tr["force_n"].max())
    out = _fit(est, tr)
    assert est.counters()["n_saturated"] > 0
    assert est.reasons() == []
    assert abs(out.values["restitution"][-1] - tr["truth"]["restitution"]) < 0.05


# -- loss of contact --------------------------------------------------------------------------
def test_indent_loss_of_contact_mid_trial_is_flagged():
    tr = _indent()
    tr["force_n"][2500:3200] = np.random.default_rng(2).normal(0, 0.02, 700)  # 0.7 s off the surface
    est = IndentEstimator()
    out = _fit(est, tr)
    reasons = est.reasons()
    assert any("contact lost for 0.70 s mid-trial" in r for r in reasons), reasons
    assert np.isfinite(out.values["stiffness"][-1])


def test_slide_loss_of_contact_at_the_end_is_flagged():
    tr = slide_trial(np.random.default_rng(4), duration=5.0)
    tr["force_n"][-1500:] = 0.0
    tr["force_t"][-1500:] = 0.0
    est = SlideEstimator()
    _fit(est, tr)
    assert any("no contact in the last 1.50 s" in r for r in est.reasons()), est.reasons()


def test_no_contact_and_no_impact_are_reasons():
    quiet = slide_trial(np.random.default_rng(5), duration=1.0)
    quiet["force_n"][:] = 0.0
    for cls, word in [(IndentEstimator, "no contact"), (SlideEstimator, "no contact"), (TapEstimator, "no impact")]:
        est = cls()
        _fit(est, quiet)
        assert est.reasons() and est.reasons()[0].startswith(word)


def test_tap_second_contact_right_after_release_fails():
    tr = tap_trial(np.random.default_rng(6), restitution=0.5)
    f = tr["force_n"]
    i0 = int(np.argmax(f > 0.5))
    i1 = i0 + int(np.argmax(f[i0:] < 0.2))
    f[i1 + 2 : i1 + 6] = 3.0
    est = TapEstimator()
    out = _fit(est, tr)
    assert any("new contact" in r for r in est.reasons()), est.reasons()
    assert np.isnan(out.values["restitution"]).all()


# -- dropped samples --------------------------------------------------------------------------
def test_dropped_samples_are_bridged_with_the_stamps():
    tr = _indent()
    clean = _fit(IndentEstimator(), tr)
    keep = np.ones(len(tr["t_ns"]), dtype=bool)
    rng = np.random.default_rng(8)
    for start in rng.choice(len(keep) - 20, 10, replace=False):
        keep[start : start + rng.integers(1, 15)] = False  # gaps of 1 to 14 samples
    est = IndentEstimator()
    out = _fit(est, _drop(tr, keep))
    c = est.counters()
    assert c["n_gaps"] >= 8 and c["n_missing"] == (~keep).sum()
    assert est.reasons() == []
    assert abs(out.values["stiffness"][-1] / clean.values["stiffness"][-1] - 1) < 0.01


def test_a_long_gap_invalidates_the_trial():
    tr = _indent()
    keep = np.ones(len(tr["t_ns"]), dtype=bool)
    keep[3000:3120] = False
    est = IndentEstimator()
    _fit(est, _drop(tr, keep))
    assert any(r.startswith("gap of 121 ms") for r in est.reasons()), est.reasons()


def test_repeated_stamps_are_skipped_and_reported():
    tr = _indent()
    tr["t_ns"][1000] = tr["t_ns"][999]
    est = IndentEstimator()
    _fit(est, tr)
    assert est.counters()["n_nonmonotonic"] == 1
    assert "1 samples with a stamp not after the previous one" in est.reasons()


# -- short trials ------------------------------------------------------------------------------
def test_a_trial_shorter_than_the_steady_state_window_gives_a_flagged_row():
    ss = SteadyState()
    rows = []
    for prim, make in [("tap", lambda: tap_trial(np.random.default_rng(0))),
                       ("indent", lambda: indent_trial(np.random.default_rng(1), duration=1.5)),
                       ("slide", lambda: slide_trial(np.random.default_rng(2), duration=4.0))]:
        op = {"tap": TapEstimatorOperator, "indent": IndentEstimatorOperator, "slide": SlideEstimatorOperator}[prim](min_updates=1) \
            if prim != "tap" else TapEstimatorOperator()
        ests, end = run_estimator(op, as_messages(make(), info(prim)))
        for e in ests:
            ss.add(e)
        rows += ss.end_trial(end)
    (row,) = rows
    assert not row.valid
    assert "indent: only" in row.reason and "the steady state is the last 2 s" in row.reason
    assert np.isfinite(row.stiffness)  # the value is kept, flagged


def test_the_operator_flags_and_forwards_with_the_decoder_reasons():
    tr = _indent()
    tr["force_n"][:] = 0.0
    ests, end = run_estimator(IndentEstimatorOperator(), as_messages(tr, info("indent"), valid=False,
                                                                reasons=("aborted: operator stop",)))
    assert isinstance(end, TrialEnd) and not end.valid
    assert end.reasons[0] == "aborted: operator stop" and end.reasons[1].startswith("no contact")
    assert all(isinstance(e, EstimateBatch) for e in ests)


# -- where the trial starts -------------------------------------------------------------------
@pytest.mark.parametrize("backend", ["fast", "filterpy"])
def test_tap_restitution_does_not_depend_on_where_the_trial_starts(backend):
    """A trial found from the signals starts elsewhere than the marked one: with a drifting
    sensor offset, the offset (the last ``offset_window_s`` before the impact) and the rebound
    window (ended on a sample count, not on the stamps' rounding) are the same."""
    tr = tap_trial(np.random.default_rng(0), restitution=0.3, k=3e3, duration=1.2)  # soft: a slow release
    drift = np.linspace(-0.05, 0.05, len(tr["t_ns"]))  # 0.1 N over the trial: a whole-trial mean misses
    tr["force_n"] = tr["force_n"] + drift
    impact = int(np.argmax(tr["force_n"] - drift > 0.5))
    got = []
    for start in (0, impact // 3, impact - 200, impact - 103):
        est = TapEstimator(backend=backend)
        out = _fit(est, _drop(tr, slice(start, None)))
        got.append((out.values["restitution"][-1], *est.velocities_))
    assert np.isfinite(got[0]).all()
    np.testing.assert_allclose(got[1:], [got[0]] * 3, rtol=1e-12)


def test_tap_offset_window_longer_than_its_ring_is_a_config_error():
    with pytest.raises(ConfigError, match="offset_window_s"):
        TapEstimator(offset_window_s=0.3)
