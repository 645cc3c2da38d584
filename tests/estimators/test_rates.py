"""Estimating at any rate, from the stamps (issue #33 item 3): short seeded sessions end to end.

Each session is 3 objects (sponge, wooden block, rubber ball) explored once, simulated at the
rate and estimated by ``streamosr estimate``'s function; errors are relative, per row, against
the recording's ground truth. A 1 kHz error under 0.5 % is taken as 0.5 % before multiplying
(the ratio of two near-zero errors says nothing).
"""

from __future__ import annotations

import functools
import importlib.util
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from streamosr_haptics.operators.estimators.indent import IndentEstimator
from streamosr_haptics.operators.estimators.tap import TapEstimator
from streamosr_haptics.simulator.session import session_plan, simulate_trial
from streamosr_haptics.simulator.writer import RecordingWriter, write_session
from streamosr_haptics.workflows.commands.estimate import estimate
from streamosr_haptics.workflows.experiments.rates import PROPERTIES, rate_rows, row_errors

FLOOR = 0.005


@functools.lru_cache(maxsize=8)
def _rows(rate: int, jitter: float = 0.0) -> tuple[dict, ...]:
    return tuple(rate_rows(rate, objects=3, trials=1, seed=1, jitter=jitter))


def _by_object(rows):
    return {r["object"]: r for r in rows}


def test_at_250_hz_every_row_is_valid_and_stiffness_friction_within_2x_of_1_khz():
    ref, low = _by_object(_rows(1000)), _by_object(_rows(250))
    assert set(ref) == set(low) and len(ref) == 3
    for obj, row in low.items():
        assert row["valid"] == "True", (obj, row["reason"])
        e, e1 = row_errors(row), row_errors(ref[obj])
        for k in ("stiffness", "friction"):
            assert e[k] <= 2 * max(e1[k], FLOOR), (obj, k, e[k], e1[k])


def test_at_100_hz_every_row_is_within_3x_or_flagged_naming_the_rate():
    ref, low = _by_object(_rows(1000)), _by_object(_rows(100))
    flagged = 0
    for obj, row in low.items():
        if row["valid"] == "True":
            e, e1 = row_errors(row), row_errors(ref[obj])
            for k in ("stiffness", "friction"):
                assert e[k] <= 3 * max(e1[k], FLOOR), (obj, k, e[k], e1[k])
        else:
            flagged += 1
            assert "at 100 Hz" in row["reason"], row["reason"]
    # the wooden block's impact (about 15 ms) spans 2 samples at 100 Hz: flagged, with the rate
    assert low["wooden_block"]["valid"] == "False"
    assert "spans 2 sample(s) at 100 Hz" in low["wooden_block"]["reason"]
    assert flagged == 1


def test_jittered_sampling_gives_valid_finite_rows_or_flagged_ones():
    for rate in (100, 250):
        for row in _rows(rate, 0.1):
            if row["valid"] == "True":
                assert all(math.isfinite(float(row[k])) for k in PROPERTIES), row
                assert row["reason"] == ""
            else:
                assert row["reason"], row


def test_a_gap_in_a_recording_at_250_hz_flags_the_trial_never_a_silent_nan(tmp_path):
    plan = session_plan(1, 1, seed=0, rate_hz=250)
    rec = os.fspath(tmp_path / "gap.mcap")
    with open(rec, "wb") as f, RecordingWriter(f, session=plan[0].session, sample_rate_hz=250) as w:
        for p in plan:
            tr = simulate_trial(p.obj_index, p.primitive, p.repetition, seed=0, t0_ns=p.start_ns, rate_hz=250,
                                jitter=0.1)
            if p.primitive == "indent":  # 40 ms (10 samples) lost in mid-indentation
                keep = np.ones(tr["t_ns"].size, bool)
                keep[2000:2010] = False
                tr = {k: v[keep] if isinstance(v, np.ndarray) and v.shape == keep.shape else v
                      for k, v in tr.items()}
            w.write_trial(p, tr)
    out = os.fspath(tmp_path / "f.csv")
    estimate([rec], out, quiet=True)
    with open(out) as f:
        head, row = f.read().splitlines()[:2]
    assert ",False," in row and "indent: gap in the force stream: 1 step(s) > 6 ms" in row


def test_the_estimators_take_the_rate_from_the_first_batch_of_stamps():
    tr = simulate_trial("wooden_block", "indent", 0, seed=0, rate_hz=250)
    est = IndentEstimator()
    est.update(tr["t_ns"][:3], tr["force_n"][:3], tr["force_t"][:3], tr["pos_n"][:3], tr["pos_t"][:3])
    assert est.rate_ == 250.0 and est.lag_ == 5 and est.cfg_[0] != 0
    state = est.to_state()
    back = IndentEstimator.from_state(state)
    assert back.rate_ == 250.0 and back.state_.shape == est.state_.shape


@pytest.mark.parametrize("rate", [100, 5000])
def test_tap_windows_fit_the_rate(rate):
    tr = simulate_trial("rubber_ball", "tap", 0, seed=0, rate_hz=rate)
    est = TapEstimator()
    out = est.update(tr["t_ns"], tr["force_n"], tr["force_t"], tr["pos_n"], tr["pos_t"])
    assert est.reasons() == []
    assert abs(out.values["restitution"][-1] - tr["truth"]["restitution"]) < 0.03


def test_the_rate_accuracy_record_is_the_generated_one_and_meets_the_issue():
    root = Path(__file__).resolve().parents[2]
    spec = importlib.util.spec_from_file_location("rate_accuracy", root / "scripts" / "rate_accuracy.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    rec = json.loads((root / "docs" / "results" / "rate-accuracy.json").read_text())
    assert mod._markdown(rec) == (root / "docs" / "results" / "rate-accuracy.md").read_text()
    for run in rec["runs"]:
        by_rate = {r["rate_hz"]: r for r in run["rates"]}
        ref = by_rate[1000]
        for rate, r in by_rate.items():
            if rate >= 250:
                assert r["valid"] >= ref["valid"], (run["jitter"], rate)
            bound = 3 if rate < 250 else 2
            for k in ("stiffness", "friction"):
                assert r["median_relative_error"][k] <= bound * ref["median_relative_error"][k], (rate, k)


def test_the_trial_finder_finds_the_trials_of_a_100_hz_recording(tmp_path):
    rec, out = os.fspath(tmp_path / "s.mcap"), os.fspath(tmp_path / "f.csv")
    write_session(rec, objects=1, trials=1, seed=1, rate_hz=100)
    estimate([rec], out, quiet=True, trials="auto")
    with open(out) as f:
        rows = f.read().splitlines()[1:]
    assert len(rows) == 1 and ",True,," in rows[0], rows


@pytest.mark.parametrize("cuts", [(1, 2), (2, 3), (1, 1, 3)])
def test_a_first_batch_too_short_for_a_rate_gives_what_one_batch_gives(cuts):
    tr = simulate_trial("sponge", "indent", 0, seed=0, rate_hz=100)
    chans = [tr[k] for k in ("t_ns", "force_n", "force_t", "pos_n", "pos_t")]
    whole = IndentEstimator()
    whole.update(*chans)
    parts = IndentEstimator()
    a = 0
    for b in cuts:
        parts.update(*(c[a:b] for c in chans))
        parts = IndentEstimator.from_state(parts.to_state())  # a checkpoint while the rate is unknown
        a = b
    parts.update(*(c[a:] for c in chans))
    assert parts.rate_ == whole.rate_ == 100.0
    np.testing.assert_array_equal(parts.state_, whole.state_)
    assert parts.reasons() == whole.reasons() == []
