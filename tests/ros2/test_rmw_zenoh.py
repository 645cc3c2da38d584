"""rmw_zenoh's wire layout (keys, liveliness tokens, attachments) and rmw-zenoh-source's accounting,
against ros2/rmw_zenoh docs/design.md's own examples and bytes made by zenoh-ext and rosbags."""

from __future__ import annotations

import functools
import json
import struct

import numpy as np
import pytest
from zenoh.ext import Int64, z_serialize

from streamosr.io.rmw_zenoh.layout import (
    decode_attachment,
    expected_type_hash,
    parse_token,
    parse_topic_key,
    publisher_token,
    topic_key,
)
from streamosr.io.rmw_zenoh.source import RmwZenohSource
from streamosr.io.zenoh.keys import encode_attachment as streamosr_attachment
from streamosr.message import StreamGap
from tests.ros2.bagmaker import STRING, TS, WRENCH, string, wrench

STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"  # design.md's
GID = bytes(range(16))


def test_data_keys_as_design_md_shows_them():
    assert topic_key(0, "/chatter", STRING, STRING_HASH) == f"0/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    assert topic_key(0, "/robot1/chatter", STRING, STRING_HASH).startswith("0/robot1/chatter/std_msgs::msg::dds_::")
    k = parse_topic_key(f"2/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}")
    assert (k.domain, k.topic, k.msgtype, k.type_hash) == (2, "/robot1/chatter", STRING, STRING_HASH)
    assert expected_type_hash(STRING) == STRING_HASH  # rosbags' REP-2016 hash is rmw_zenoh's
    assert expected_type_hash("my_pkg/msg/Unknown") == ""
    with pytest.raises(ValueError, match="expected 'package::msg::dds_::Name_'"):
        parse_topic_key("0/chatter/String/RIHS01_x")
    with pytest.raises(ValueError, match="expected a fully qualified ROS name"):
        topic_key(0, "/", STRING, STRING_HASH)


def test_liveliness_tokens_as_design_md_shows_them():
    talker = ("@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/"
              f"{STRING_HASH}/::,7:,:,:,,")
    e = parse_token(talker)
    assert (e.domain, e.zid, e.kind, e.namespace, e.node, e.topic, e.msgtype, e.type_hash, e.qos) == (
        2, "8b20917502ee955ac4476e0266340d5c", "MP", "/", "talker", "/chatter", STRING, STRING_HASH, "::,7:,:,:,,")
    assert publisher_token(2, e.zid, 0, 10, "/", "talker", "/chatter", STRING, STRING_HASH, qos="::,7:,:,:,,") == talker
    node = parse_token("@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener")
    assert (node.kind, node.node, node.topic) == ("NN", "listener", "")
    with pytest.raises(ValueError, match="entity kind 'XX'"):
        parse_token("@ros2_lv/0/z/0/1/XX/%/%/n")
    with pytest.raises(ValueError, match="a publisher token has 13 chunks; got 10"):
        parse_token("@ros2_lv/0/z/0/1/MP/%/%/n/%t")


def test_attachment_is_zenoh_ext_serialised_and_foreign_ones_are_refused():
    att = z_serialize((Int64(42), Int64(1_700_000_000_123_456_789), GID)).to_bytes()  # what rmw_zenoh 0.2.4+ puts
    assert len(att) == 33 and att[16] == 16
    a = decode_attachment(att)
    assert (a.seq, a.source_ts, a.gid) == (42, 1_700_000_000_123_456_789, GID)
    # rmw_zenoh 0.2.0-0.2.3 labelled each field
    old = z_serialize(("sequence_number", Int64(7), "source_timestamp", Int64(9), "source_gid", GID)).to_bytes()
    assert decode_attachment(old) == (7, 9, GID)
    with pytest.raises(ValueError, match="no attachment"):
        decode_attachment(None)
    with pytest.raises(ValueError, match="attachment of 33 bytes is not rmw_zenoh's"):
        decode_attachment(streamosr_attachment(1, 2, 3, 4))  # ours is 33 bytes too: told apart
    with pytest.raises(ValueError, match="attachment of 5 bytes is not rmw_zenoh's"):
        decode_attachment(b"hello")
    bad_gid = z_serialize(("sequence_number", Int64(7), "source_timestamp", Int64(9), "source_gid", b"x")).to_bytes()
    with pytest.raises(ValueError, match="gid has 1 bytes; expected 16"):
        decode_attachment(bad_gid)


def _att(seq: int, ts: int, gid: bytes = GID) -> bytes:
    return z_serialize((Int64(seq), Int64(ts), gid)).to_bytes()


def _item(topic: str, seq: int, stamp: int, *, msgtype: str = WRENCH, thash: str | None = None, gid: bytes = GID,
          att: bytes | None = b"", data: bytes | None = None):
    dds = {WRENCH: "geometry_msgs::msg::dds_::WrenchStamped_", STRING: "std_msgs::msg::dds_::String_"}[msgtype]
    payload = data if data is not None else bytes(wrench(stamp, 0.5, 2.0))
    return ("r1", topic, payload, _att(seq, stamp, gid) if att == b"" else att,
            f"{dds};{thash or TS.hash_rihs01(msgtype)}", stamp)


def _source() -> RmwZenohSource:
    return RmwZenohSource(robots=["r1"], reorder_ms=0.0)


def test_source_batches_per_topic_decoded_as_a_bag_with_a_watermark():
    src = _source()
    items = [_item("/ft", 1, 1_000), _item("/ft", 2, 2_000),
             _item("/trial", 1, 2_500, msgtype=STRING, data=bytes(string(json.dumps({"event": "start"})))),
             _item("/ft", 3, 3_000)]
    out = src.convert(items)
    assert [(m.topic, len(m.payload)) for m in out] == [("/ft", 3), ("/trial", 1)]
    ft, trial = out
    assert ft.payload.msgtype == WRENCH and ft.payload.log_time.tolist() == [1_000, 2_000, 3_000]
    cols = ft.payload.columns()  # the bag's fast path
    assert cols["header.stamp"].tolist() == [1_000, 2_000, 3_000] and np.allclose(cols["wrench.force.z"], 2.0)
    assert trial.payload.columns()["data"] == ['{"event": "start"}']
    # only the last batch of a call may say everything up to the newest log time has come
    # (0 before anything: "nothing delivered yet"; a negative watermark would tell the adapter "none, a bag")
    assert (ft.payload.watermark, trial.payload.watermark) == (0, 3_000)
    st = src.stats()
    assert (st["messages"], st["gaps"], st["bad_attachment"], st["bad_type_hash"]) == (4, 0, 0, 0)


def test_missed_sequence_numbers_are_a_counted_gap_and_a_new_gid_a_restart():
    src = _source()
    out = src.convert([_item("/ft", 1, 1_000), _item("/ft", 2, 2_000), _item("/ft", 6, 6_000)])
    gaps = [m.payload for m in out if isinstance(m.payload, StreamGap)]
    assert len(gaps) == 1 and (gaps[0].kind, gaps[0].expected, gaps[0].got, gaps[0].missing) == ("/ft", 3, 6, 3)
    assert "3 message(s) of /ft lost in transit (seq 3..5)" in gaps[0].reason
    # the publisher restarted (new gid): numbering from 1 again, no false gap; a duplicate is stale
    src.convert([_item("/ft", 1, 7_000, gid=b"\x09" * 16), _item("/ft", 1, 7_000, gid=b"\x09" * 16)])
    st = src.stats()["keys"]["r1//ft"]
    assert (st["gaps"], st["missing"], st["restarts"], st["stale"], st["received"]) == (1, 3, 1, 1, 4)
    # joining a publisher that has been running: what came before is a gap "before this source subscribed"
    late = _source().convert([_item("/ft", 50, 1_000)])
    assert "49 message(s) of /ft before this source subscribed" in late[0].payload.reason


def _lots(items: list[tuple], size: int) -> list[tuple]:
    """``items`` as the rmw hub's drain hands them over: lists of ``size`` messages of one topic and key."""
    out = []
    for k in range(0, len(items), size):
        part = items[k:k + size]
        out.append((part[0][0], part[0][1], [i[2] for i in part], [i[3] for i in part], part[0][4], part[-1][5]))
    return out


def _outcome(src: RmwZenohSource, calls: list[list[tuple]]) -> tuple:
    got = []
    for items in calls:
        for m in src.convert(items):
            p = m.payload
            got.append((m.topic, m.log_time, repr(p) if isinstance(p, StreamGap) else
                        (p.log_time.tolist(), bytes(p.messages.buf), p.watermark)))
    st = src.stats()
    return got, st["keys"], st["messages"], st["gaps"], st["missing"], st["bad_attachment"], st["late"]


@pytest.mark.parametrize("case", ["clean", "gap", "restart", "new-gid", "foreign", "stale"])
def test_the_drains_lists_of_messages_are_taken_as_the_same_messages_one_by_one(case):
    """The hub's drain hands a topic's messages over as lists (the vectorised path takes a run of
    rmw_zenoh attachments numbered on at once); every outcome equals the one-message items'."""
    seqs = list(range(1, 41))
    gids = [GID] * 40
    atts: dict[int, bytes | None] = {}
    if case == "gap":
        seqs = seqs[:17] + seqs[20:]  # 3 lost in the middle of a lot
    elif case == "restart":
        seqs = seqs[:25] + list(range(1, 16))
        gids = [GID] * 25 + [b"\x07" * 16] * 15
    elif case == "new-gid":  # another publisher whose numbers happen to follow on
        gids = [GID] * 25 + [b"\x07" * 16] * 15
    elif case == "foreign":
        atts[30] = b"\x01" * 12
    elif case == "stale":
        seqs = seqs[:12] + [5] + seqs[12:]
        gids = [GID] * len(seqs)
    items = [_item("/ft", q, 1_000 * (k + 1), gid=g) for k, (q, g) in enumerate(zip(seqs, gids))]
    for k, a in atts.items():
        items[k] = items[k][:3] + (a,) + items[k][4:]
    calls = [items[:7], items[7:23], items[23:]]  # three dispatcher passes
    one_by_one = _outcome(_source(), calls)
    for size in (1, 4, 16):
        assert _outcome(_source(), [_lots(c, size) for c in calls]) == one_by_one, size
    if case == "gap":
        assert one_by_one[3:5] == (1, 3)


def test_wrong_type_hash_and_foreign_attachment_are_dropped_counted_and_said():
    src = _source()
    out = src.convert([_item("/ft", 1, 1_000, thash="RIHS01_" + "0" * 64),
                       _item("/ft", 1, 1_000, att=streamosr_attachment(1, 0, 1_000, 1_000)),
                       _item("/ft", 1, 1_000, att=None),
                       _item("/ft", 1, 1_000)])
    assert [type(m.payload).__name__ for m in out] == ["StreamGap", "StreamGap", "StreamGap", "Ros2Batch"]
    assert "type hash RIHS01_000" in out[0].payload.reason and "message definition differs" in out[0].payload.reason
    st = src.stats()
    assert (st["bad_type_hash"], st["bad_attachment"], st["messages"]) == (1, 2, 1)
    hints = " | ".join(st["hints"])
    assert "topic /ft: type hash RIHS01_0000" in hints and "its messages are dropped" in hints
    assert "attachment of 33 bytes is not rmw_zenoh's" in hints
    # rmw_zenoh for Humble puts no hash: accepted as it comes
    ok = _source().convert([_item("/ft", 1, 1_000, thash="TypeHashNotSupported")])
    assert type(ok[0].payload).__name__ == "Ros2Batch"


def test_attachment_struct_fast_path_equals_zenoh_ext():
    from hypothesis import given, settings
    from hypothesis import strategies as st
    from zenoh import ZBytes
    from zenoh.ext import z_deserialize

    @settings(derandomize=True, max_examples=50)
    @given(st.integers(-(2**63), 2**63 - 1), st.integers(-(2**63), 2**63 - 1), st.binary(min_size=16, max_size=16))
    def check(seq, ts, gid):
        att = _att(seq, ts, gid)
        assert tuple(decode_attachment(att)) == z_deserialize(tuple[Int64, Int64, bytes], ZBytes(att))
        assert att == struct.pack("<qqB16s", seq, ts, 16, gid)

    check()


def test_source_settings_are_checked():
    from streamosr.errors import ConfigError

    with pytest.raises(ConfigError, match="topics.*fully qualified ROS topic names"):
        RmwZenohSource(topics=["ft_sensor/wrench"])
    with pytest.raises(ConfigError, match="domain"):
        RmwZenohSource(domain=300)


@functools.cache
def _sim_items() -> tuple[dict[str, str], list[tuple]]:
    """A simulated exploration (tap, indent, slide) as hub items of a live rmw_zenoh robot, and its topics."""
    from streamosr.io.rmw_zenoh.layout import dds_type_name, encode_attachment
    from tests.ros2.rmw_robot import sim_messages

    msgs = sim_messages("r1", 0, "")
    types = dict(msgs.conns)
    seq: dict[str, int] = {}
    items = []
    for topic, lt, data in msgs.messages:
        seq[topic] = seq.get(topic, 0) + 1
        enc = f"{dds_type_name(types[topic])};{TS.hash_rihs01(types[topic])}"
        items.append(("r1", topic, data, encode_attachment(seq[topic], lt, GID), enc, lt))
    return types, items


def _adapted(chunk: int, block_ms: float) -> list[tuple]:
    """The simulated exploration converted by the source in dispatcher passes of ``chunk`` messages,
    then through ``ros2-haptics`` (``block_ms``)."""
    from streamosr.operator import collect
    from streamosr_haptics.operators.ros2_haptics import Ros2HapticsOperator

    types, items = _sim_items()
    src = RmwZenohSource(robots=["r1"])
    batches = [m for k in range(0, len(items), chunk) for m in src.convert(items[k:k + chunk])]
    op = Ros2HapticsOperator(topics=types, block_ms=block_ms)
    return [(m.topic, m.log_time, bytes(m.payload.data)) for m in collect(op, batches)]


def test_the_adapters_blocks_make_its_output_independent_of_the_input_batching():
    """Live (``LIVE_BLOCK_MS``) as for a bag: what ``ros2-haptics`` emits depends on the samples,
    not on how the source batched them; smaller blocks are more batches of the same samples."""
    from streamosr_haptics.operators.codec import decode_batch
    from streamosr_haptics.workflows.ros2_input import LIVE_BLOCK_MS

    def per_topic(out: list[tuple]) -> dict[str, list[tuple]]:
        # each stream's payloads (the order between streams, and so the log times the merger gives, may
        # differ with the batching: the decoder keeps one buffer per stream and reads the samples' stamps)
        return {t: [x[2] for x in out if x[0] == t] for t in sorted({x[0] for x in out})}

    live = _adapted(37, LIVE_BLOCK_MS)
    assert per_topic(_adapted(501, LIVE_BLOCK_MS)) == per_topic(live)
    bag = _adapted(501, 500.0)

    def samples(out: list[tuple]) -> dict[str, np.ndarray]:
        return {t: np.concatenate([decode_batch(d, 2)[0] for tt, _, d in out if tt == t])
                for t in ("/haptics/force", "/haptics/position")}

    assert len(live) > 2 * len(bag)
    assert all(np.array_equal(a, samples(bag)[t]) for t, a in samples(live).items())
    assert [x for x in live if x[0] == "/haptics/trial"] == [x for x in bag if x[0] == "/haptics/trial"]


def test_a_quiet_robots_watermark_moves_so_its_last_samples_go_on():
    """A robot that pauses (between trials) has its watermark moved to the newest log time once
    nothing has come for ``reorder_ms``: the end of its trial goes on without waiting for its next
    message, and the same samples come out as when the next message moves the watermark."""
    from streamosr.operator import collect
    from streamosr_haptics.operators.ros2_haptics import Ros2HapticsOperator

    types, items = _sim_items()
    ends = [k for k, i in enumerate(items) if i[1].endswith("trial_events") and b'"end"' in i[2]]
    first_trial, rest = items[:ends[0] + 1], items[ends[0] + 1:]

    def events(out: list) -> list[str]:
        return [json.loads(bytes(m.payload.data))["event"] for m in out if m.topic == "/haptics/trial"]

    class Hub:  # what the source's timers and stats ask of its hub
        def robot_state(self, robot):
            return True, None

    src = RmwZenohSource(robots=["r1"], reorder_ms=100.0)
    src._hub = Hub()
    op = Ros2HapticsOperator(topics=types, block_ms=100.0)
    out = collect(op, src.convert(first_trial), flush=False)
    assert events(out) == ["start"]  # the end waits for the watermark
    assert src.tick()[0] == []  # not quiet yet
    src._robots["r1"]["last_rx"] -= 0.2  # 200 ms without a message
    marks, _ = src.tick()
    assert len(marks) == 1 and len(marks[0].payload) == 0 and marks[0].payload.watermark == first_trial[-1][5]
    out += collect(op, marks, flush=False)
    assert events(out) == ["start", "end"]
    assert src.tick()[0] == []  # once
    src._hub = None
    assert src.stats()["quiet_watermarks"] == 1
    # the same samples as a run whose next message moved the watermark
    ref_src = RmwZenohSource(robots=["r1"], reorder_ms=100.0)
    ref_op = Ros2HapticsOperator(topics=types, block_ms=100.0)
    ref = collect(ref_op, ref_src.convert(first_trial) + ref_src.convert(rest[:50]), flush=False)
    upto = len(out)
    assert [bytes(m.payload.data) for m in ref[:upto]] == [bytes(m.payload.data) for m in out]
