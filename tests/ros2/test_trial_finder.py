"""trial-finder: the rule, labels, and outputs independent of how the input is batched."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from streamosr.errors import ConfigError
from streamosr.io.rosbag.source import resolve
from streamosr_haptics.operators.ros2_haptics import Ros2HapticsOperator
from streamosr_haptics.operators.trial_finder import TrialFinderOperator
from tests.contract.equality import deep_equal
from tests.ros2.bagmaker import T0, bag_messages, tiny_bag


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    bag = tiny_bag(tmp_path_factory.mktemp("tiny") / "bag", events=False)
    op = Ros2HapticsOperator(topics=resolve(str(bag)).topics)
    out = []
    op.process_batch(bag_messages(bag), out.append)
    op.flush(out.append)
    return out


def _run(msgs, cuts=(), **kw):
    op = TrialFinderOperator(session="s", **kw)
    out = []
    edges = [0, *sorted(set(cuts)), len(msgs)]
    for a, b in zip(edges, edges[1:]):
        op.process_batch(msgs[a:b], out.append)
    op.flush(out.append)
    return op, out


def _events(out):
    return [json.loads(bytes(m.payload.data)) for m in out if m.topic == "/haptics/trial"]


def test_a_short_impact_is_a_tap_and_a_long_press_without_travel_an_indent(records):
    op, out = _run(records, object="cup")
    ev = _events(out)
    assert [(e["event"], e["primitive"]) for e in ev] == [("start", "tap"), ("end", "tap"),
                                                          ("start", "indent"), ("end", "indent")]
    # the tap's window: 600 ms before the first contact sample to 600 ms after the last
    assert ev[0]["stamp_ns"] == T0 + 400 * 1_000_000 and ev[1]["stamp_ns"] == T0 + 1659 * 1_000_000
    assert ev[0]["object"] == "cup" and ev[0]["trial_id"] == "s/cup/tap/0"
    # samples go out in stamp order with the events between them, none lost
    stamps = []
    for m in out:
        if m.topic == "/haptics/force":
            from streamosr_haptics.operators.codec import decode_batch

            stamps.extend(decode_batch(m.payload.data, 2)[0].tolist())
    assert stamps == sorted(stamps) and len(stamps) == 2500


@settings(max_examples=15, derandomize=True, deadline=None)
@given(st.lists(st.integers(1, 40), max_size=6))
def test_outputs_do_not_depend_on_the_batching(records, cuts):
    ref = _run(records)[1]
    assert deep_equal(_run(records, [c % len(records) for c in cuts])[1], ref)


def test_labels_from_intervals(records):
    iv = [{"start_s": 0.5, "end_s": 1.5, "object": "mug", "repetition": 4}]
    ev = _events(_run(records, intervals=iv)[1])
    assert (ev[0]["object"], ev[0]["repetition"]) == ("mug", 4)
    assert (ev[2]["object"], ev[2]["repetition"]) == ("", 0)  # outside every interval


def test_bad_intervals_are_rejected_naming_the_setting():
    with pytest.raises(ConfigError, match=r"setting 'intervals' must be a list of tables with start_ns/end_ns"):
        TrialFinderOperator(intervals=[{"start": 1}])


def test_no_contact_no_trial(records):
    op, out = _run(records, force_on_n=50.0)
    assert _events(out) == [] and sum(1 for m in out if m.topic == "/haptics/force") > 0
    assert np.isfinite(op.stats().get("short_contacts", 0))
