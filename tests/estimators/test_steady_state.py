"""The steady-state extractor: joins, flags, flushes, round-trips its state."""

from __future__ import annotations

import math

import numpy as np
import pytest

from streamosr import ConfigError, Message
from streamosr.state import dumps_state, loads_state
from streamosr_haptics.operators.estimators import SteadyState
from streamosr_haptics.operators.estimators.operators import SteadyStateOperator
from streamosr_haptics.operators.messages import TOPIC, EstimateBatch, FeatureRow, TrialEnd
from tests.estimators.helpers import info

T = np.arange(4000, dtype=np.int64) * 1_000_000
NAMES = {"tap": ("restitution",), "indent": ("stiffness", "viscosity"), "slide": ("friction",)}
VALUES = {"restitution": 0.6, "stiffness": 900.0, "viscosity": 5.0, "friction": 0.4}


def _feed(ss, prim, rep=0, obj="cup", *, values=None, n=4000, valid=True, reasons=(), truth=None, var=1e-6):
    ti = info(prim, obj=obj, rep=rep)
    vals = values or {k: np.full(n, VALUES[k]) for k in NAMES[prim]}
    for a in range(0, n, 1000):
        ss.add(EstimateBatch(ti, T[a:min(n, a + 1000)], {k: v[a:a + 1000] for k, v in vals.items()},
                             {k: np.full(min(1000, n - a), var) for k in vals}))
    return ss.end_trial(TrialEnd(ti, int(T[n - 1]), n, valid=valid, reasons=reasons, truth=truth))


def test_mean_of_the_last_two_seconds():
    ss = SteadyState()
    ramp = np.linspace(0.0, 2000.0, 4000)  # the last 2 s (2000 samples) average to ~1500
    _feed(ss, "tap")
    _feed(ss, "slide")
    (row,) = _feed(ss, "indent", values={"stiffness": ramp, "viscosity": np.full(4000, 5.0)})
    assert row.stiffness == pytest.approx(ramp[T >= T[-1] - 2_000_000_000].mean())
    assert not row.valid and "indent: stiffness unconverged: drifted" in row.reason


def test_restitution_is_taken_as_is():
    ss = SteadyState()
    e = np.full(4000, np.nan)
    e[1500:] = 0.42
    _feed(ss, "tap", values={"restitution": e})
    _feed(ss, "indent")
    (row,) = _feed(ss, "slide")
    assert row.restitution == 0.42 and row.valid and row.reason == ""


def test_truth_comes_from_each_primitives_trial():
    ss = SteadyState()
    _feed(ss, "tap", truth={"restitution": 0.5, "stiffness": 1.0, "viscosity": 1.0, "friction": 1.0})
    _feed(ss, "indent", truth={"stiffness": 800.0, "viscosity": 4.0, "restitution": 9.0, "friction": 9.0})
    (row,) = _feed(ss, "slide", truth={"friction": 0.3, "stiffness": 7.0, "viscosity": 7.0, "restitution": 7.0})
    assert row.truth == {"stiffness": 800.0, "viscosity": 4.0, "restitution": 0.5, "friction": 0.3}
    assert row.to_json()["true_friction"] == 0.3


def test_invalid_trial_gives_a_flagged_row_with_the_reason():
    ss = SteadyState()
    _feed(ss, "tap", valid=False, reasons=("no impact (normal force never above 0.5 N)",))
    _feed(ss, "indent")
    (row,) = _feed(ss, "slide")
    assert not row.valid
    assert row.reason == "tap: no impact (normal force never above 0.5 N)"


def test_missing_primitive_rows_are_flushed_flagged_in_order():
    ss = SteadyState()
    _feed(ss, "tap", rep=0)
    _feed(ss, "indent", rep=1)
    _feed(ss, "slide", rep=1)
    rows = ss.flush()
    assert [(r.repetition, r.valid) for r in rows] == [(0, False), (1, False)]
    assert rows[0].reason == "indent: no trial; slide: no trial"
    assert rows[1].reason == "tap: no trial"
    assert math.isnan(rows[1].restitution)
    assert ss.flush() == []


def test_unconverged_and_nonphysical_are_flagged():
    ss = SteadyState(max_rel_sd=0.1)
    _feed(ss, "tap")
    _feed(ss, "indent", values={"stiffness": np.full(4000, -5.0), "viscosity": np.full(4000, 5.0)})
    (row,) = _feed(ss, "slide", var=0.04)  # sd 0.2 on 0.4: 50 %
    assert "indent: non-physical stiffness -5" in row.reason
    assert "slide: friction unconverged: sd 50% of the estimate (limit 10%)" in row.reason


def test_coverage_of_the_window():
    ss = SteadyState()
    f = np.full(4000, 0.4)
    f[-1500:] = np.nan  # estimate lost for the last 1.5 s
    _feed(ss, "tap")
    _feed(ss, "indent")
    (row,) = _feed(ss, "slide", values={"friction": f})
    assert "slide: friction estimated on 25% of the last 2 s (need 90%)" in row.reason


def test_an_exploration_of_only_the_configured_primitives():
    ss = SteadyState(primitives=["indent"])
    (row,) = _feed(ss, "indent")
    assert row.valid and math.isnan(row.friction)


def test_settings_are_checked():
    with pytest.raises(ConfigError, match="setting 'window_s' must be a float > 0.0; got 0"):
        SteadyState(window_s=0)
    with pytest.raises(ConfigError, match="setting 'primitives' must be a non-empty list of distinct"):
        SteadyState(primitives=["tap", "poke"])
    with pytest.raises(ConfigError, match="setting 'windw_s' must be one of the known settings"):
        SteadyState(windw_s=2.0)


# exact: the estimators' numba kernels are scalar loops in a fixed order, whatever the batching or the restore point
@pytest.mark.exact
def test_operator_snapshot_mid_exploration_round_trips():
    msgs = []
    for prim in ("tap", "indent", "slide"):
        ti = info(prim)
        for a in range(0, 4000, 1000):
            vals = {k: np.full(1000, VALUES[k]) for k in NAMES[prim]}
            msgs.append(Message(f"{TOPIC['estimate']}/{prim}", int(T[a + 999]), EstimateBatch(ti, T[a:a + 1000], vals)))
        msgs.append(Message(TOPIC["end"], int(T[-1]), TrialEnd(ti, int(T[-1]), 4000)))
    whole: list[Message] = []
    op = SteadyStateOperator()
    op.process_batch(msgs, whole.append)
    for cut in (3, 7, 12):
        first = SteadyStateOperator()
        out: list[Message] = []
        first.process_batch(msgs[:cut], out.append)
        second = SteadyStateOperator()
        second.restore(loads_state(dumps_state(first.snapshot())))
        second.process_batch(msgs[cut:], out.append)
        second.flush(out.append)
        assert [m.payload.to_json() for m in out] == [m.payload.to_json() for m in whole]
    assert isinstance(whole[0].payload, FeatureRow) and whole[0].topic == TOPIC["features"]
