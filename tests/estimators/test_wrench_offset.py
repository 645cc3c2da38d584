"""wrench-offset: an estimated wrench's offset (+-5 N) drifting 1 N over a trial, compensated
from the free space before contact and after release (seeded; figures measured, asserted)."""

from __future__ import annotations

import numpy as np
import pytest

from streamosr.errors import ConfigError
from streamosr.operator import collect
from streamosr_haptics.operators.wrench_offset import WrenchOffsetOperator, free_space_offset
from tests.estimators.offsets import errors, estimate_rows, session

OBJECTS = tuple(range(6))  # the simulator's first six objects, one exploration each, seed 0


@pytest.fixture(scope="module")
def trials():
    return session(OBJECTS, seed=0), session(OBJECTS, seed=0, positive=True)[1]


def test_compensated_errors_are_within_twice_the_offset_free_ones(trials):
    (clean, biased), _ = trials
    base = errors(estimate_rows(clean, compensate=False), clean)
    comp = errors(estimate_rows(biased, compensate=True), biased)
    raw = errors(estimate_rows(biased, compensate=False), biased)
    # measured (seed 0, six objects): offset-free 0.764 % stiffness, 0.0060 friction, every row
    # valid; with offsets and compensation 0.764 %, 0.0059, every row valid; without compensation
    # no row is valid (taps hit at once or never, indentations lose or never find contact)
    assert base["invalid"] == 0 and base["stiffness"] == pytest.approx(0.00764, abs=5e-4)
    assert base["friction"] == pytest.approx(0.0060, abs=5e-4)
    assert comp["invalid"] == 0
    assert comp["stiffness"] <= 2 * base["stiffness"] and comp["friction"] <= 2 * base["friction"]
    assert raw["invalid"] >= 5 and raw["stiffness"] > 3 * base["stiffness"] and raw["friction"] > 3 * base["friction"]


def test_without_compensation_even_the_estimates_made_are_clearly_worse(trials):
    """Offsets of +5 N only (every trial 'in contact' from its first sample): the estimates
    exist, and are far off without compensation."""
    (clean, _), positive = trials
    base = errors(estimate_rows(clean, compensate=False), clean)
    raw = errors(estimate_rows(positive, compensate=False), positive, valid_only=False)
    comp = errors(estimate_rows(positive, compensate=True), positive)
    # measured: 3.03 % stiffness and 0.238 friction uncompensated (every row invalid); 0.764 % and
    # 0.0060 compensated
    assert raw["stiffness"] > 3 * base["stiffness"] and raw["friction"] > 10 * base["friction"]
    assert comp["invalid"] == 0
    assert comp["stiffness"] <= 2 * base["stiffness"] and comp["friction"] <= 2 * base["friction"]


def test_offset_free_trials_are_left_as_they_are(trials):
    (clean, _), _ = trials
    a = errors(estimate_rows(clean, compensate=False), clean)
    b = errors(estimate_rows(clean, compensate=True), clean)
    assert b["invalid"] == 0
    assert b["stiffness"] == pytest.approx(a["stiffness"], rel=0.05)
    assert b["friction"] == pytest.approx(a["friction"], abs=5e-4)


def test_disabled_passes_every_message_on_unchanged():
    case = WrenchOffsetOperator.contract_case(None)
    out = collect(WrenchOffsetOperator(enabled=False), case.messages)
    assert len(out) == len(case.messages) and all(a is b for a, b in zip(out, case.messages))


def test_the_line_through_the_windows_removes_a_linear_drift():
    t = np.arange(3000, dtype=np.int64) * 1_000_000
    contact = (t > 500e6) & (t < 2500e6)
    f = np.where(contact, 8.0, 0.0) - 5.0 + 1.0 * t / t[-1]
    line = free_space_offset(t, f, window_s=0.2, min_window_s=0.02, contact_jump=1.0)
    assert np.allclose(f - line(t), np.where(contact, 8.0, 0.0), atol=1e-9)
    # a steady contact until the end: the windows disagree by more than max_drift, the first
    # (the approach) alone gives a constant offset
    head = free_space_offset(t, np.where(t > 500e6, 8.0, 0.0) - 5.0, window_s=0.2, min_window_s=0.02,
                             contact_jump=1.0, max_drift=2.0)
    assert np.allclose(head(t), -5.0)
    # shorter than min_window_s: nothing to estimate from
    assert free_space_offset(t[:5], f[:5], window_s=0.2, min_window_s=0.02, contact_jump=1.0) is None


def test_a_trial_without_free_space_is_passed_on_and_counted():
    from streamosr_haptics.operators.example_inputs import trial_info, trial_messages

    t = np.arange(1, 2001, dtype=np.int64) * 1_000_000
    f = 2.0 + np.sin(t / 1e8) * 3.0  # in contact throughout, never still
    tr = {"t_ns": t, "force_n": f, "force_t": 0.1 * f, "pos_n": np.zeros(t.size), "pos_t": np.zeros(t.size)}
    msgs = trial_messages(tr, trial_info("indent"), batch=500)
    op = WrenchOffsetOperator(window_s=0.2, min_window_s=0.05, contact_jump=0.1)
    out = collect(op, msgs)
    assert [m.payload for m in out] == [m.payload for m in msgs]
    assert op.stats()["uncompensated"] == 1


def test_settings_are_checked():
    with pytest.raises(ConfigError, match=r"setting 'min_window_s' must be at most window_s \(0.1\); got 0.2"):
        WrenchOffsetOperator(window_s=0.1, min_window_s=0.2)
