"""Each invalid-trial case is flagged with its reason and counted, never fed on silently."""

from __future__ import annotations

import json

import numpy as np
import pytest

from streamosr.message import Message
from streamosr.operator import collect
from streamosr.records import ChannelInfo, RawRecord
from streamosr.registry import resolve
from streamosr.state import dumps_state, loads_state
from streamosr_haptics.operators.messages import TOPIC


def _ends(msgs):
    return {m.payload.trial.trial_id: m.payload for m in msgs if m.topic == TOPIC["end"]}


def _samples(msgs, tid):
    return sum(len(m.payload) for m in msgs if m.topic == TOPIC["samples"] and m.payload.trial.trial_id == tid)


def _one_bad(fmt, tmp_path, bad, *, decoder=None, **kw):
    """obj0: a good trial, the bad one, another good trial."""
    trials = [fmt.Trial("obj0", "tap", 0, 800), bad, fmt.Trial("obj0", "slide", 0, 800)]
    w = fmt.write(tmp_path / "rec.mcap", trials, **kw)
    src, dec, msgs = fmt.replay([str(w.path)], decoder=decoder)
    ends = _ends(msgs)
    assert ends["test/obj0/tap/0"].valid and ends["test/obj0/slide/0"].valid
    return ends[bad.trial_id], dec, msgs


def test_nan_samples_flag_the_trial(fmt, tmp_path):
    bad = fmt.Trial("obj0", "indent", 0, 800, nan_at=[10, 11, 600])
    end, dec, msgs = _one_bad(fmt, tmp_path, bad)
    assert not end.valid
    assert any("3 force samples are NaN or infinite" in r for r in end.reasons)
    st = dec.stats()
    assert st["invalid_trials"] == 1 and st["invalid_reasons"] == {"non-finite force": 1}
    assert st["nonfinite_force_samples"] == 3
    # NaN never reaches a consumer
    for m in msgs:
        if m.topic == TOPIC["samples"]:
            assert np.isfinite(m.payload.force_n).all()


def test_invalid_samples_keep_emits_only_the_good_ones(fmt, tmp_path):
    bad = fmt.Trial("obj0", "indent", 0, 800, nan_at=[700])
    end, dec, msgs = _one_bad(fmt, tmp_path, bad, decoder={"invalid_samples": "keep"})
    assert not end.valid
    assert _samples(msgs, bad.trial_id) == 799 == end.n_samples
    assert dec.stats()["samples_withheld"] == 1


def test_time_going_backwards(fmt, tmp_path):
    bad = fmt.Trial("obj0", "indent", 0, 800, backwards_at=300)
    end, dec, _ = _one_bad(fmt, tmp_path, bad)
    assert not end.valid
    assert any("force stamps do not increase" in r for r in end.reasons)
    # the swapped sample is dropped, which also leaves a 2 ms gap
    assert dec.stats()["invalid_reasons"] == {"force time backwards": 1, "gap": 1}


def test_gap_in_the_stream(fmt, tmp_path):
    bad = fmt.Trial("obj0", "indent", 0, 800, drop=(400, 3))
    end, dec, _ = _one_bad(fmt, tmp_path, bad)
    assert not end.valid
    assert any("gap in the force stream" in r and "4.000 ms" in r for r in end.reasons)
    assert dec.stats()["gaps"] == 1


def test_gap_tolerance_is_configurable(fmt, tmp_path):
    bad = fmt.Trial("obj0", "indent", 0, 800, drop=(400, 3))
    end, _, _ = _one_bad(fmt, tmp_path, bad, decoder={"max_gap_ms": 5.0})
    assert end.valid


def test_trial_without_end_event_closed_at_next_start(fmt, tmp_path):
    bad = fmt.Trial("obj0", "indent", 0, 800, no_end=True)
    end, dec, msgs = _one_bad(fmt, tmp_path, bad)
    assert not end.valid
    assert end.reasons == ("no end event (closed at the next trial's start)",)
    # its samples ended where the next trial starts, none leaked into the next trial
    assert _samples(msgs, "test/obj0/slide/0") == 800


def test_trial_without_end_event_closed_at_end_of_stream(fmt, tmp_path):
    w = fmt.write(tmp_path / "rec.mcap", [fmt.Trial("obj0", "tap", 0, 800, no_end=True)])
    _, dec, msgs = fmt.replay([str(w.path)])
    (end,) = _ends(msgs).values()
    assert not end.valid and end.reasons == ("no end event (the recording ends inside this trial)",)
    assert end.end_ns == w.signals[end.trial.trial_id][0][-1]


def test_aborted_trial(fmt, tmp_path):
    bad = fmt.Trial("obj0", "indent", 0, 800, aborted="finger slipped")
    end, dec, _ = _one_bad(fmt, tmp_path, bad)
    assert end.reasons == ("trial aborted: finger slipped",)


def test_malformed_cdr_payload(fmt, tmp_path):
    bad = fmt.Trial("obj0", "indent", 0, 800, malformed_force_batch=1)
    end, dec, _ = _one_bad(fmt, tmp_path, bad)
    assert not end.valid
    assert any("malformed force message" in r and "needs" in r for r in end.reasons)
    assert dec.stats()["malformed_messages"] == 1


def test_missing_position_stream(fmt, tmp_path):
    w = fmt.write(tmp_path / "rec.mcap", [fmt.Trial("obj0", "tap", 0, 300)], with_position=False)
    _, dec, msgs = fmt.replay([str(w.path)])
    (end,) = _ends(msgs).values()
    assert not end.valid and any("no position within 1.5 ms for 300 force samples" in r for r in end.reasons)
    assert _samples(msgs, end.trial.trial_id) == 0


def test_without_command_stream_batches_have_no_command(fmt, tmp_path):
    w = fmt.write(tmp_path / "rec.mcap", [fmt.Trial("obj0", "tap", 0, 300)], with_command=False)
    _, _, msgs = fmt.replay([str(w.path)])
    batches = [m.payload for m in msgs if m.topic == TOPIC["samples"]]
    assert batches and all(b.command is None for b in batches)
    assert all(m.payload.valid for m in msgs if m.topic == TOPIC["end"])


def test_unknown_topics_and_schemas_are_skipped_and_counted(fmt, tmp_path):
    w = fmt.write(tmp_path / "rec.mcap", fmt.session(1, 1, 600), extra_topics=True)
    _, dec, msgs = fmt.replay([str(w.path)])
    assert all(m.payload.valid for m in msgs if m.topic == TOPIC["end"])
    sk = dec.stats()["skipped"]
    assert sk == {"/vendor/other [vendor/Other]: unknown topic": 3, "/vendor/raw [no schema]: unknown topic": 3}


# --- message-level cases (hand-built raw records) ------------------------------------
SCHEMA = {"force": "streamosr_msgs/msg/ForceBatch", "position": "streamosr_msgs/msg/PositionBatch",
          "trial": "streamosr.TrialEvent", "ground_truth": "streamosr.GroundTruth"}
TOP = {"force": "/haptics/force", "position": "/haptics/position", "trial": "/haptics/trial",
       "ground_truth": "/haptics/ground_truth"}


def _rec(kind, data, topic=None):
    enc = "json" if kind in ("trial", "ground_truth") else "cdr"
    return RawRecord(ChannelInfo(1, topic or TOP[kind], enc, 1, SCHEMA[kind]), data, 0, 0, 0)


def _event(ev, t, tid="s/o/tap/0", **extra):
    body = {"event": ev, "stamp_ns": t, "session": "s", "object": "o", "primitive": "tap",
            "repetition": 0, "trial_id": tid, **extra}
    return Message(TOP["trial"], t, _rec("trial", json.dumps(body).encode()))


def _sensor(fmt, kind, t):
    x = np.linspace(0, 1, len(t)).astype(np.float32)
    return Message(TOP[kind], int(t[-1]), _rec(kind, fmt.cdr_batch(t, [x, x])))


def _trial_msgs(fmt, t0, n=20, tid="s/o/tap/0", end=True):
    t = t0 + np.arange(n, dtype=np.int64) * fmt.PERIOD
    out = [_event("start", int(t[0]), tid), _sensor(fmt, "force", t), _sensor(fmt, "position", t)]
    if end:
        out.append(_event("end", int(t[-1]), tid))
    return out


def test_samples_outside_any_trial_are_counted(fmt):
    t = 10**9 + np.arange(50, dtype=np.int64) * fmt.PERIOD
    msgs = [_sensor(fmt, "force", t), _sensor(fmt, "position", t)] + _trial_msgs(fmt, 2 * 10**9)
    dec = resolve("sensor-decoder")()
    out = collect(dec, msgs)
    assert [m.payload.valid for m in out if m.topic == TOPIC["end"]] == [True]
    assert dec.stats()["samples_outside_trials"] == 50


def test_malformed_trial_event_flags_the_open_trial(fmt):
    msgs = _trial_msgs(fmt, 10**9, end=False)
    msgs.append(Message(TOP["trial"], 2 * 10**9, _rec("trial", b'{"event": "end", "stamp_ns": "soon"}')))
    dec = resolve("sensor-decoder")()
    out = collect(dec, msgs)
    (end,) = [m.payload for m in out if m.topic == TOPIC["end"]]
    assert not end.valid
    assert any("malformed trial event" in r and "field 'stamp_ns' must be an integer" in r for r in end.reasons)
    assert dec.stats()["malformed_events"] == 1


def test_invalid_json_event(fmt):
    msgs = _trial_msgs(fmt, 10**9, end=False) + [Message(TOP["trial"], 2 * 10**9, _rec("trial", b"{not json"))]
    out = collect(resolve("sensor-decoder")(), msgs)
    (end,) = [m.payload for m in out if m.topic == TOPIC["end"]]
    assert any("invalid JSON" in r for r in end.reasons)


def test_log_time_going_backwards_flags_the_trial(fmt):
    msgs = _trial_msgs(fmt, 10**9, end=False)
    late = msgs[1]
    msgs.insert(2, Message(TOP["position"], late.log_time - 5 * fmt.PERIOD, msgs.pop(2).payload))
    msgs.append(_event("end", int(late.log_time)))
    dec = resolve("sensor-decoder")()
    out = collect(dec, msgs)
    (end,) = [m.payload for m in out if m.topic == TOPIC["end"]]
    assert any("log time went backwards" in r for r in end.reasons)
    assert dec.stats()["log_time_regressions"] == 1


def test_ground_truth_attached_and_late_truth_counted(fmt):
    msgs = _trial_msgs(fmt, 10**9)
    truth = {"trial_id": "s/o/tap/0", "stiffness": 1.0, "viscosity": 2.0, "restitution": 0.5, "friction": 0.1}
    msgs.append(Message(TOP["ground_truth"], msgs[-1].log_time, _rec("ground_truth", json.dumps(truth).encode())))
    msgs += _trial_msgs(fmt, 3 * 10**9, tid="s/o/tap/1")
    msgs.append(Message(TOP["ground_truth"], 4 * 10**9, _rec("ground_truth", json.dumps(truth).encode())))
    dec = resolve("sensor-decoder")()
    out = collect(dec, msgs)
    ends = [m.payload for m in out if m.topic == TOPIC["end"]]
    assert ends[0].truth == {"stiffness": 1.0, "viscosity": 2.0, "restitution": 0.5, "friction": 0.1}
    assert ends[1].truth is None
    assert dec.stats()["late_ground_truth"] == 1


def test_transport_gap_from_a_live_source_flags_the_trial(fmt):
    from streamosr.message import GAP_TOPIC, StreamGap

    msgs = _trial_msgs(fmt, 10**9, end=False)
    gap = StreamGap("r1", "force", 5, 8, 3, msgs[1].log_time, "sequence jump")
    msgs.insert(2, Message(GAP_TOPIC, msgs[1].log_time, gap))
    msgs.append(_event("end", msgs[-1].log_time))
    out = collect(resolve("sensor-decoder")(), msgs)
    (end,) = [m.payload for m in out if m.topic == TOPIC["end"]]
    assert any("3 force message(s) lost in transport" in r for r in end.reasons)


def test_not_a_raw_record_is_skipped(fmt):
    dec = resolve("sensor-decoder")()
    assert collect(dec, [Message("/x", 1, {"a": 1})]) == []
    assert dec.stats()["skipped"] == {"/x [no schema]: payload dict is not a raw MCAP/zenoh record": 1}


# exact: the engine replays the same messages through the same operators; outputs are compared as bytes
@pytest.mark.exact
def test_snapshot_restore_mid_trial_gives_the_same_outputs(fmt, tmp_path):
    from streamosr.io.mcap.source import McapSource

    w = fmt.write(tmp_path / "rec.mcap", fmt.session(1, 1, 900), batch=150)
    src = McapSource(paths=[str(w.path)])
    src.open()
    raw = [m for c in src.chunks() for m in c]
    ref = collect(resolve("sensor-decoder")(), raw)
    for cut in (1, 5, len(raw) // 2, len(raw) - 2):
        a = resolve("sensor-decoder")()
        out: list = []
        a.process_batch(raw[:cut], out.append)
        b = resolve("sensor-decoder")()
        b.restore(loads_state(dumps_state(a.snapshot())))
        b.process_batch(raw[cut:], out.append)
        b.flush(out.append)
        assert [(m.topic, m.log_time) for m in out] == [(m.topic, m.log_time) for m in ref]
        for x, y in zip(out, ref):
            if x.topic == TOPIC["samples"]:
                np.testing.assert_array_equal(x.payload.pos_n, y.payload.pos_n)
            else:
                assert x.payload == y.payload


def test_bad_settings_are_clear_errors():
    from streamosr.errors import ConfigError

    with pytest.raises(ConfigError, match=r"setting 'max_gap_ms' must be a float > 0.0; got 0"):
        resolve("sensor-decoder").build("dec", {"max_gap_ms": 0})
    with pytest.raises(ConfigError, match=r"setting 'invalid_samples' must be one of 'drop', 'keep'"):
        resolve("sensor-decoder").build("dec", {"invalid_samples": "feed"})


def test_first_emission_waits_for_every_stream(fmt, tmp_path):
    # tiny emission blocks: the first block must still carry position and command
    w = fmt.write(tmp_path / "rec.mcap", fmt.session(1, 1, 400), batch=100)
    _, dec, msgs = fmt.replay([str(w.path)], decoder={"batch_samples": 50})
    batches = [m.payload for m in msgs if m.topic == TOPIC["samples"]]
    assert all(b.command is not None for b in batches)
    assert all(m.payload.valid for m in msgs if m.topic == TOPIC["end"])
    assert dec.stats()["samples_emitted"] == 3 * 400


def test_bulk_decoding_equals_codec_decode_batch():
    from streamosr_haptics.operators.codec import decode_batch, encode_batch
    from streamosr_haptics.operators.sensor_buffers import SensorStream

    rng = np.random.default_rng(3)
    for kind, nch in (("force", 2), ("command", 4)):
        st = SensorStream(kind)
        ref_t, ref_c = [], [[] for _ in range(nch)]
        t0 = 0
        for n in [1, 5, 5, 5, 2, 1, 1, 7, 7]:  # runs of equal sizes and singletons
            t = t0 + np.arange(n, dtype=np.int64) * 1000 + 1
            t0 = int(t[-1])
            chans = [rng.normal(size=n).astype(np.float32) for _ in range(nch)]
            data = encode_batch(t, chans)
            st.add_raw(memoryview(data), n, len(data), int(t[-1]))
            dt, dc = decode_batch(data, nch)
            ref_t.append(dt)
            for k in range(nch):
                ref_c[k].append(dc[k])
        assert st.pack() == []
        np.testing.assert_array_equal(st.t, np.concatenate(ref_t))
        for k in range(nch):
            np.testing.assert_array_equal(st.ch[k], np.concatenate(ref_c[k]).astype(np.float64))
        assert st.count == len(st.t) == 34


def test_channel_count_mismatch_and_single_sample_batches(fmt):
    t = 10**9 + np.arange(3, dtype=np.int64) * fmt.PERIOD
    good = fmt.cdr_batch(t, [np.ones(3), np.ones(3)])
    bad = bytearray(good)
    off = 12 + 8 * 3 + 4 + 4 * 3  # the second channel's count
    bad[off] = 2
    msgs = [_event("start", int(t[0]))]
    for i in range(3):  # one-sample batches
        one = t[i : i + 1]
        msgs.append(Message(TOP["force"], int(one[0]), _rec("force", fmt.cdr_batch(one, [np.ones(1), np.ones(1)]))))
        msgs.append(Message(TOP["position"], int(one[0]), _rec("position", fmt.cdr_batch(one, [np.ones(1), np.ones(1)]))))
    msgs.append(Message(TOP["force"], int(t[-1]), _rec("force", bytes(bad))))
    msgs.append(_event("end", int(t[-1])))
    dec = resolve("sensor-decoder")()
    out = collect(dec, msgs)
    (end,) = [m.payload for m in out if m.topic == TOPIC["end"]]
    assert any("channel 1 has 2 samples, stamp_ns has 3" in r for r in end.reasons)
    assert dec.stats()["samples_force"] == 3


def test_command_can_be_ignored(fmt, tmp_path):
    w = fmt.write(tmp_path / "rec.mcap", fmt.session(1, 1, 400))
    _, dec, msgs = fmt.replay([str(w.path)], decoder={"command": False})
    batches = [m.payload for m in msgs if m.topic == TOPIC["samples"]]
    assert batches and all(b.command is None for b in batches)
    assert all(m.payload.valid for m in msgs if m.topic == TOPIC["end"])
    st = dec.stats()
    assert st["messages_command"] == 3 and "samples_command" not in st


@pytest.mark.parametrize("bounds", [(0, 400, 700, 1000), (0, 400, 450, 1000), (0, 30, 60, 1000)])
def test_batches_spanning_trial_boundaries(fmt, bounds):
    """Back-to-back trials, sensor batches of 70 samples straddling every boundary
    (trials as short as 30 samples, shorter than a batch)."""
    per = fmt.PERIOD
    t_all = 10**9 + np.arange(bounds[-1], dtype=np.int64) * per
    events = []
    for k in range(len(bounds) - 1):
        a, b = t_all[bounds[k]], t_all[bounds[k + 1] - 1]
        events.append(_event("start", int(a), f"s/o/tap/{k}"))
        events.append(_event("end", int(b), f"s/o/tap/{k}"))
        truth = {"trial_id": f"s/o/tap/{k}", "stiffness": float(k), "viscosity": 1.0, "restitution": 0.5,
                 "friction": 0.2}
        events.append(Message(TOP["ground_truth"], int(b), _rec("ground_truth", json.dumps(truth).encode())))
    sensors = []
    for i in range(0, len(t_all), 70):
        t = t_all[i : i + 70]
        sensors += [_sensor(fmt, "force", t), _sensor(fmt, "position", t)]
    msgs = sorted(events + sensors, key=lambda m: m.log_time)  # stable: events first at equal times
    for chunking in (len(msgs), 1):
        dec = resolve("sensor-decoder")(batch_samples=100)
        out: list = []
        for i in range(0, len(msgs), chunking):
            dec.process_batch(msgs[i : i + chunking], out.append)
        dec.flush(out.append)
        ends = [m.payload for m in out if m.topic == TOPIC["end"]]
        assert [e.trial.trial_id for e in ends] == [f"s/o/tap/{k}" for k in range(len(bounds) - 1)]
        for k, e in enumerate(ends):
            assert e.valid, e.reasons
            assert e.n_samples == bounds[k + 1] - bounds[k]
            assert e.truth["stiffness"] == float(k)
            got = np.concatenate([m.payload.t_ns for m in out if m.topic == TOPIC["samples"]
                                  and m.payload.trial.trial_id == e.trial.trial_id])
            np.testing.assert_array_equal(got, t_all[bounds[k] : bounds[k + 1]])
        times = [m.log_time for m in out]
        assert times == sorted(times)
