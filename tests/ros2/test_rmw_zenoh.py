"""rmw_zenoh's wire layout (keys, liveliness tokens, attachments) and rmw-zenoh-source's accounting,
against ros2/rmw_zenoh docs/design.md's own examples and bytes made by zenoh-ext and rosbags."""

from __future__ import annotations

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
    assert (ft.payload.watermark, trial.payload.watermark) == (-(2**63), 3_000)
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
