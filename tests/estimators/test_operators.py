"""The estimator operators on streams, and the estimators on the simulator's trials."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from streamosr import ConfigError
from streamosr_haptics.operators.estimators import IndentEstimator, SlideEstimator, TapEstimator
from streamosr_haptics.operators.estimators.operators import (
    IndentEstimatorOperator,
    SlideEstimatorOperator,
    TapEstimatorOperator,
)
from streamosr_haptics.operators.messages import TOPIC, EstimateBatch, TrialEnd, TrialInfo
from tests.estimators.helpers import as_messages, info, make_trial, run_estimator

#: per-trial bounds where a method misses the mismatched world's bar (5 % stiffness, 15 % viscosity),
#: as measured in docs/ESTIMATOR_ACCURACY.md: the dual's viscosity on hard objects
KNOWN_MISSES = {("dual", "glass_jar", "viscosity"): 0.6, ("dual", "rubber_ball", "viscosity"): 0.25}


@pytest.mark.parametrize("method", ["dual", "cascade"])
@pytest.mark.parametrize("obj", ["sponge", "glass_jar", "rubber_ball"])
def test_accuracy_on_simulated_trials(obj, method):
    from streamosr_haptics.simulator.session import simulate_trial

    for prim, cls in [("tap", TapEstimator), ("indent", IndentEstimator), ("slide", SlideEstimator)]:
        tr = simulate_trial(obj, prim, 3, seed=0)
        est = cls(method=method) if prim == "indent" else cls()
        out = est.update(tr["t_ns"], tr["force_n"], tr["force_t"], tr["pos_n"], tr["pos_t"])
        assert est.reasons() == []
        for k, v in out.values.items():
            got = v[-1] if prim == "tap" else float(np.mean(v[-2000:]))
            true = tr["truth"][k]
            if k in ("stiffness", "viscosity"):
                limit = KNOWN_MISSES.get((method, obj, k), 0.05 if k == "stiffness" else 0.15)
                assert abs(got / true - 1) < limit, (obj, method, k, got, true)
            else:
                assert abs(got - true) < 0.03, (obj, k, got, true)


# exact: the estimators' numba kernels are scalar loops in a fixed order, whatever the batching or the restore point
@pytest.mark.exact
def test_batching_does_not_change_a_single_bit():
    tr = make_trial("indent", duration=3.0)
    whole = IndentEstimator().update(tr["t_ns"], tr["force_n"], tr["force_t"], tr["pos_n"], tr["pos_t"])
    est = IndentEstimator()
    parts = [est.update(tr["t_ns"][a:b], tr["force_n"][a:b], tr["force_t"][a:b], tr["pos_n"][a:b], tr["pos_t"][a:b])
             for a, b in [(0, 1), (1, 777), (777, 778), (778, 3000)]]
    for k in whole.values:
        assert np.array_equal(np.concatenate([p.values[k] for p in parts]), whole.values[k], equal_nan=True)


def test_each_trial_gets_a_fresh_estimator_and_other_primitives_are_ignored():
    a = make_trial("slide", seed=1, friction=0.3, duration=3.0)
    b = make_trial("slide", seed=2, friction=0.8, duration=3.0)
    other = make_trial("indent", seed=3, duration=1.0)
    op = SlideEstimatorOperator()
    msgs = as_messages(a, info("slide", rep=0)) + as_messages(other, info("indent")) + \
        as_messages(b, info("slide", rep=1))
    out = []
    op.process_batch(msgs, out.append)
    alone_b, _ = run_estimator(SlideEstimatorOperator(), as_messages(b, info("slide", rep=1)))
    ests = [m.payload for m in out if isinstance(m.payload, EstimateBatch)]
    ends = [m.payload for m in out if isinstance(m.payload, TrialEnd)]
    assert [e.trial.repetition for e in ends] == [0, 1] and all(e.valid for e in ends)
    assert {m.topic for m in out} == {f"{TOPIC['estimate']}/slide", TOPIC["end"]}
    mine = [e for e in ests if e.trial.repetition == 1]
    assert np.array_equal(np.concatenate([e.values["friction"] for e in mine]),
                          np.concatenate([e.values["friction"] for e in alone_b]), equal_nan=True)
    assert op.stats()["trials"] == 2 and op.stats()["other_primitive_messages"] == 3


def test_an_end_without_samples_is_flagged():
    ti = info("tap")
    _, end = run_estimator(TapEstimatorOperator(), as_messages({"t_ns": np.zeros(0, dtype=np.int64)}, ti))
    assert not end.valid and end.reasons == ("no samples reached the estimator",)


def test_settings_are_checked_with_the_step_named():
    with pytest.raises(ConfigError, match=r"step 'tap': setting 'release_force' must be <= contact_force"):
        TapEstimatorOperator.build("tap", {"contact_force": 0.2, "release_force": 0.3})
    with pytest.raises(ConfigError, match=r"setting 'approach_window_s' must be at most 128 samples"):
        TapEstimator(approach_window_s=0.1, sample_rate_hz=2000.0)
    with pytest.raises(ConfigError, match=r"setting 'backend' must be one of 'fast', 'filterpy'"):
        IndentEstimatorOperator(backend="cuda")
    with pytest.raises(ConfigError, match=r"setting 'sigma_force' must be a float > 0.0; got -1"):
        IndentEstimator(sigma_force=-1)


# exact: the estimators' numba kernels are scalar loops in a fixed order, whatever the batching or the restore point
@pytest.mark.exact
def test_estimator_snapshot_mid_trial_continues_exactly():
    tr = make_trial("tap", seed=4)
    ref = TapEstimator().update(tr["t_ns"], tr["force_n"], tr["force_t"], tr["pos_n"], tr["pos_t"])
    for cut in (100, 560, 580, 900):
        a = TapEstimator()
        first = a.update(tr["t_ns"][:cut], tr["force_n"][:cut], tr["force_t"][:cut], tr["pos_n"][:cut], tr["pos_t"][:cut])
        b = TapEstimator.from_state(a.to_state())
        rest = b.update(tr["t_ns"][cut:], tr["force_n"][cut:], tr["force_t"][cut:], tr["pos_n"][cut:], tr["pos_t"][cut:])
        got = np.concatenate([first.values["restitution"], rest.values["restitution"]])
        assert np.array_equal(got, ref.values["restitution"], equal_nan=True)
    with pytest.raises(ValueError, match="tap estimator state has 3 values"):
        TapEstimator.from_state({"state": np.zeros(3), "origin_ns": None})


def test_bench_reports_rates_and_the_reference_ratio():
    from streamosr_haptics.workflows.bench.estimators import bench_estimators

    r = bench_estimators(objects=1, repetitions=1, ref_samples=200, repeats=1)
    assert r["samples"] == 27_000 and r["feature_rows"] == 1
    assert r["engine_samples_per_s"] > 0 and r["real_time_factor"] == r["engine_samples_per_s"] / 1000
    assert set(r["reference_us_per_sample"]) == {"tap", "indent", "slide"}
    assert r["ratio_reference_to_engine"] == r["reference_workload_s"] / r["engine_s"]


_TEXT = st.text(max_size=12)  # any characters: quotes, backslashes, control and non-ASCII ones
_VALUES = st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(trial_id=_TEXT, obj=_TEXT, primitive=_TEXT, n=st.integers(0, 3),
       values=st.dictionaries(_TEXT, _VALUES, max_size=3), variances=st.dictionaries(_TEXT, _VALUES, max_size=3))
def test_an_estimates_json_bytes_are_what_the_generic_encoding_gives(trial_id, obj, primitive, n, values, variances):
    """EstimateBatch.to_json_bytes (the live sinks' shortcut) equals the generic path's bytes."""
    import json

    from streamosr.io.payload import to_jsonable

    info = TrialInfo(trial_id, "s", obj, primitive, 0, 0)
    b = EstimateBatch(info, np.arange(n, dtype=np.int64) + 10**18,
                      {k: np.array(v) for k, v in values.items()}, {k: np.array(v) for k, v in variances.items()})
    generic = json.JSONEncoder(separators=(",", ":")).encode(to_jsonable(b)).encode()
    assert b.to_json_bytes() == generic
    assert b.to_json_bytes() == generic  # the trial's cached part gives the same
