"""Sensor batches as a real ROS 2 CDR library writes them (rosbags' serializer).

The typestore is built from the message definitions of recordings/FORMAT.md
(copied in tests/mcap/conftest.py), so these bytes owe nothing to our writer.
Empty batches come in two forms: the standard one (no padding before the empty
int64 array, 16 bytes for a ForceBatch: rosbags, Foxglove, Fast-CDR) and the
padded one streamosr used to write (20 bytes); both are accepted.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from streamosr.message import Message
from streamosr.operator import collect
from streamosr.records import ChannelInfo, RawRecord
from streamosr.registry import resolve
from streamosr_haptics.operators.codec import CdrError, decode_batch, encode_batch
from streamosr_haptics.operators.messages import TOPIC

from .conftest import COMMAND_SCHEMA, FORCE_SCHEMA, POSITION_SCHEMA

NAMES = {"force": "streamosr_msgs/msg/ForceBatch", "position": "streamosr_msgs/msg/PositionBatch",
         "command": "streamosr_msgs/msg/CommandBatch"}
FIELDS = {"force": ("normal", "tangential"), "position": ("normal", "tangential"),
          "command": ("ref_normal", "ref_tangential", "force_normal", "force_tangential")}


@functools.lru_cache(maxsize=1)
def _typestore():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.EMPTY)
    types: dict = {}
    for kind, text in (("force", FORCE_SCHEMA), ("position", POSITION_SCHEMA), ("command", COMMAND_SCHEMA)):
        types.update(get_types_from_msg(text, NAMES[kind]))
    ts.register(types)
    return ts


def rosbags_cdr(kind: str, t: np.ndarray, chans: list[np.ndarray]) -> bytes:
    ts = _typestore()
    cls = ts.types[NAMES[kind]]
    msg = cls(stamp_ns=np.asarray(t, np.int64),
              **{f: np.asarray(c, np.float32) for f, c in zip(FIELDS[kind], chans)})
    return bytes(ts.serialize_cdr(msg, NAMES[kind]))


@pytest.mark.parametrize("kind", ["force", "command"])
@pytest.mark.parametrize("n", [0, 1, 2, 7])
def test_codec_and_rosbags_agree_byte_for_byte(kind, n):
    t = 10**18 + np.arange(n, dtype=np.int64) * 10**6
    chans = [np.linspace(-1, 1, n).astype(np.float32) + k for k in range(len(FIELDS[kind]))]
    theirs = rosbags_cdr(kind, t, chans)
    assert encode_batch(t, chans) == theirs
    stamps, got = decode_batch(theirs, len(chans))
    np.testing.assert_array_equal(stamps, t)
    for a, b in zip(got, chans):
        np.testing.assert_array_equal(a, b)
    back = _typestore().deserialize_cdr(encode_batch(t, chans), NAMES[kind])
    np.testing.assert_array_equal(back.stamp_ns, t)


def test_empty_batch_layouts():
    empty = rosbags_cdr("force", np.zeros(0, np.int64), [np.zeros(0), np.zeros(0)])
    assert len(empty) == 16  # no padding before the empty int64 array
    padded = empty[:8] + b"\x00" * 4 + empty[8:]
    for data in (empty, padded):
        stamps, chans = decode_batch(data, 2)
        assert len(stamps) == 0 and [len(c) for c in chans] == [0, 0]
    with pytest.raises(CdrError, match="batch of 0 samples needs 16 bytes, got 12"):
        decode_batch(empty[:12], 2)
    bad = bytearray(empty)
    bad[12] = 3  # the tangential count
    with pytest.raises(CdrError, match="channel 1 has 3 samples, stamp_ns has 0"):
        decode_batch(bytes(bad), 2)


def _rec(kind: str, data: bytes) -> RawRecord:
    enc = "json" if kind == "trial" else "cdr"
    name = NAMES.get(kind, "streamosr.TrialEvent")
    return RawRecord(ChannelInfo(1, f"/haptics/{kind}", enc, 1, name), data, 0, 0, 0)


def _trial_with(extra: dict[str, bytes], n: int = 40) -> tuple[list[Message], int]:
    """A trial of ``n`` samples in 10-sample rosbags batches, ``extra`` (kind -> bytes)
    messages inserted after the second batch."""
    import json

    t = 10**18 + np.arange(n, dtype=np.int64) * 10**6
    ev = {"event": "start", "stamp_ns": int(t[0]), "session": "s", "object": "o", "primitive": "tap",
          "repetition": 0, "trial_id": "s/o/tap/0"}
    msgs = [Message("/haptics/trial", int(t[0]), _rec("trial", json.dumps(ev).encode()))]
    for b, a in enumerate(range(0, n, 10)):
        tt = t[a : a + 10]
        x = np.linspace(0, 1, len(tt))
        for kind in ("force", "position"):
            msgs.append(Message(f"/haptics/{kind}", int(tt[-1]), _rec(kind, rosbags_cdr(kind, tt, [x, x]))))
        if b == 1:
            for kind, data in extra.items():
                msgs.append(Message(f"/haptics/{kind}", int(tt[-1]), _rec(kind, data)))
    msgs.append(Message("/haptics/trial", int(t[-1]),
                        _rec("trial", json.dumps({**ev, "event": "end", "stamp_ns": int(t[-1])}).encode())))
    return msgs, n


def test_decoder_accepts_empty_batches_in_either_form():
    z = [np.zeros(0), np.zeros(0)]
    std = rosbags_cdr("force", np.zeros(0, np.int64), z)
    pos = rosbags_cdr("position", np.zeros(0, np.int64), z)
    msgs, n = _trial_with({"force": std, "position": pos[:8] + b"\x00" * 4 + pos[8:]})
    dec = resolve("sensor-decoder")()
    out = collect(dec, msgs)
    (end,) = [m.payload for m in out if m.topic == TOPIC["end"]]
    assert end.valid, end.reasons
    assert end.n_samples == n
    st = dec.stats()
    assert st["empty_batches"] == 2 and st.get("malformed_messages", 0) == 0


def test_decoder_flags_a_malformed_empty_batch():
    std = bytearray(rosbags_cdr("force", np.zeros(0, np.int64), [np.zeros(0), np.zeros(0)]))
    std[8] = 5
    msgs, _ = _trial_with({"force": bytes(std)})
    dec = resolve("sensor-decoder")()
    (end,) = [m.payload for m in collect(dec, msgs) if m.topic == TOPIC["end"]]
    assert not end.valid
    assert any("channel 0 has 5 samples, stamp_ns has 0" in r for r in end.reasons)
