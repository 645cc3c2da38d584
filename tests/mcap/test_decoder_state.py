"""The sensor decoder's state dataclass: every field is checkpointed, nothing is forgotten."""

from __future__ import annotations

import dataclasses
from collections import Counter

import numpy as np
import pytest

from streamosr.state import dumps_state, loads_state
from streamosr.testing import deep_equal
from streamosr_haptics.operators.messages import TrialInfo
from streamosr_haptics.operators.sensor import SensorDecoderOperator
from streamosr_haptics.operators.sensor_buffers import OpenTrial, SensorStream
from streamosr_haptics.operators.sensor_state import DecoderState


def _plain(x):
    """Comparable values: a SensorStream as its attributes (``layouts`` is a cache)."""
    if isinstance(x, SensorStream):
        return {k: _plain(getattr(x, k)) for k in SensorStream.__slots__ if k != "layouts"}
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return x


def _populated() -> DecoderState:
    """A state whose every field differs from a fresh one's."""
    st = DecoderState()
    for k, s in st.streams.items():
        t = np.array([10, 20, 30], np.int64) + len(k)
        s.add_arrays(t, [np.arange(3.0) + i for i in range(s.n_ch)])
        st.pack(s)
        s.span = [10, 30 + len(k), 2, 20]
    info = TrialInfo("s/cup/tap/0", "s", "cup", "tap", 0, 5)
    st.trial = OpenTrial(info, end_ns=40, reasons={"gap": "a gap"}, emitted=2, first_t=10, last_t=20)
    st.queue = [OpenTrial(TrialInfo("s/cup/tap/1", "s", "cup", "tap", 1, 50))]
    st.truth = {"s/cup/tap/0": {"stiffness": 1.5}}
    st.finished = {"s/old/tap/0": None}
    st.max_lt = 35
    st.counts["trials"] = 2
    st.skipped["/x [y]: unknown topic"] = 3
    st.invalid["gap"] = 1
    st.invalid_detail = [{"trial_id": "s/old/tap/0", "reasons": ["a gap"]}]
    st.outside["force"] = 4
    st.hints = {"force": "set topics.force"}
    st.pending_flags = [(45, "force time backwards", "stamps do not increase")]
    st.started = True
    return st


def test_every_field_round_trips_through_a_checkpoint():
    st = _populated()
    fresh = DecoderState()
    names = [f.name for f in dataclasses.fields(DecoderState)]
    unchanged = [n for n in names if deep_equal(_plain(getattr(st, n)), _plain(getattr(fresh, n)))]
    assert unchanged == []  # a new field must be set in _populated, so its round trip is tested
    state = st.to_state()
    assert list(state) == names
    back = DecoderState.from_state(loads_state(dumps_state(state)))
    differ = [n for n in names if not deep_equal(_plain(getattr(back, n)), _plain(getattr(st, n)))]
    assert differ == []
    assert type(back.counts) is Counter and back.pending_flags[0] == (45, "force time backwards",
                                                                       "stamps do not increase")


def test_a_state_missing_a_field_is_an_error():
    state = DecoderState().to_state()
    del state["pending_flags"]
    with pytest.raises(ValueError, match="sensor-decoder state without pending_flags"):
        DecoderState.from_state(state)
    trial = OpenTrial(TrialInfo("a", "s", "o", "tap", 0, 1)).to_state()
    del trial["emitted"]
    with pytest.raises(ValueError, match="trial state without emitted"):
        OpenTrial.from_state(trial)


def test_restore_replaces_the_whole_state():
    a, b = SensorDecoderOperator(), SensorDecoderOperator()
    a._st = _populated()
    b.restore(loads_state(dumps_state(a.snapshot())))
    assert b.counters == a.counters and b.stats() == a.stats()
    b.restore(SensorDecoderOperator().snapshot())  # a fresh state: nothing carried over
    assert b.counters == {} and b.stats() == SensorDecoderOperator().stats()
