"""The zenoh transport: lossless delivery, sequence gaps, silences, sink, config."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from streamosr.errors import ConfigError, UserError
from streamosr.io.zenoh.config import open_session, session_config
from streamosr.io.zenoh.streams import (
    GAP_TOPIC,
    SILENCE_TOPIC,
    RobotPublisher,
    StreamGap,
    StreamSilence,
    ZenohHub,
    ZenohSink,
    ZenohSource,
    decode_attachment,
    encode_attachment,
)
from streamosr.message import Message
from streamosr.records import RawRecord

from .conftest import wait_for

FORCE = "streamosr_msgs/msg/ForceBatch"
TRIAL = "streamosr.TrialEvent"


def cdr_batch(t0: int, n: int = 10) -> bytes:
    """A ForceBatch in the recording format's CDR layout (recordings/FORMAT.md)."""
    stamps = np.arange(t0, t0 + n * 1_000_000, 1_000_000, dtype="<i8")
    parts = [b"\x00\x01\x00\x00", np.uint32(n).tobytes(), b"\x00" * 4, stamps.tobytes()]
    for k in range(2):
        parts += [np.uint32(n).tobytes(), np.full(n, k + 0.5, "<f4").tobytes()]
    return b"".join(parts)


def collect(src: ZenohSource, limit_s: float = 20.0) -> list[Message]:
    out: list[Message] = []
    end = time.monotonic() + limit_s
    for chunk in src.chunks():
        out.extend(chunk)
        if time.monotonic() > end:
            src.stop()
    return out


def client(router: list[str]):
    return open_session(mode="client", connect=router)


def make_source(router: list[str], **kw) -> ZenohSource:
    settings = dict(robots=["*"], mode="client", connect=router, end_when_done=True, linger_s=0.2)
    settings.update(kw)
    src = ZenohSource(**settings)
    src.open()
    return src


def wait_subscribed(pub: RobotPublisher, kind: str = "force") -> None:
    p = pub._publisher(kind)
    assert wait_for(lambda: p.matching_status.matching, 10.0), "no subscriber matched"


def test_attachment_round_trip_and_errors():
    att = decode_attachment(encode_attachment(2**62, 5, -3, 9))
    assert att == (2**62, 5, -3, 9)
    with pytest.raises(ValueError, match="no attachment"):
        decode_attachment(None)
    bad = bytearray(encode_attachment(1, 1, 1, 1))
    bad[0] = 9
    with pytest.raises(ValueError, match="attachment version 9"):
        decode_attachment(bytes(bad))


def test_lossless_under_backpressure_with_tiny_queue(router):
    """A publisher at full speed into a 16-sample queue: everything arrives, in order."""
    src = make_source(router, robots=["lossless-$*"], queue_size=16)
    session = client(router)
    pub = RobotPublisher(session, "lossless-a")
    wait_subscribed(pub)
    n = 5000
    payloads = [cdr_batch(i * 10_000_000) for i in range(n)]

    def run() -> None:
        for i, data in enumerate(payloads):
            pub.put("force", data, (i + 1) * 10_000_000, schema=FORCE)
        pub.close()

    t = threading.Thread(target=run)
    t.start()
    msgs = collect(src)
    t.join(10)
    data = [m for m in msgs if m.topic == "/force"]
    assert len(data) == n
    assert [bytes(m.payload.data) for m in data] == payloads
    assert [m.log_time for m in data] == [(i + 1) * 10_000_000 for i in range(n)]
    st = src.stats()
    assert st["gaps"] == 0 and st["missing"] == 0
    assert not [m for m in msgs if m.topic == GAP_TOPIC]
    src.close()
    session.close()


def test_payload_is_the_mcap_sources_raw_record(router):
    src = make_source(router, robots=["rec-1"], topic_format="/{robot}/haptics/{kind}")
    session = client(router)
    pub = RobotPublisher(session, "rec-1")
    wait_subscribed(pub)
    data = cdr_batch(0)
    pub.put("force", data, 9_000_000, schema=FORCE)
    pub.put("trial", b'{"event":"start"}', 10, schema=TRIAL, encoding="json")
    pub.close()
    msgs = [m for m in collect(src) if not m.topic.startswith("/streamosr")]
    rec = msgs[0].payload
    assert isinstance(rec, RawRecord)
    assert msgs[0].topic == "/rec-1/haptics/force" and msgs[0].log_time == 9_000_000
    assert bytes(rec.data) == data
    assert (rec.schema_name, rec.message_encoding, rec.schema_encoding) == (FORCE, "cdr", "ros2msg")
    assert rec.channel.metadata["robot"] == "rec-1"
    assert (msgs[1].payload.schema_name, msgs[1].payload.message_encoding) == (TRIAL, "json")
    src.close()
    session.close()


def test_gap_detected_counted_and_announced(router):
    src = make_source(router, robots=["gap-1"])
    session = client(router)
    pub = RobotPublisher(session, "gap-1")
    wait_subscribed(pub)
    for i in range(5):
        pub.put("force", cdr_batch(i), i + 1, schema=FORCE)
    pub.put("force", cdr_batch(9), 10, schema=FORCE, seq=8)  # 5, 6, 7 never sent
    pub.put("force", cdr_batch(10), 11, schema=FORCE)
    pub.close()
    msgs = collect(src)
    gaps = [m.payload for m in msgs if m.topic == GAP_TOPIC]
    assert len(gaps) == 1
    g = gaps[0]
    assert isinstance(g, StreamGap)
    assert (g.robot, g.kind, g.expected, g.got, g.missing, g.log_time) == ("gap-1", "force", 5, 8, 3, 10)
    assert "lost in transit" in g.reason
    st = src.stats()
    assert st["keys"]["gap-1/force"] == {"received": 7, "gaps": 1, "missing": 3, "restarts": 0, "stale": 0}
    src.close()
    session.close()


def test_malformed_attachment_counted_never_a_crash(router):
    src = make_source(router, robots=["bad-1"])
    session = client(router)
    pub = RobotPublisher(session, "bad-1")
    wait_subscribed(pub)
    pub.put("force", cdr_batch(0), 1, schema=FORCE)
    session.put("streamosr/bad-1/force", b"garbage")  # no attachment
    session.put("streamosr/bad-1/force", b"garbage", attachment=b"short")
    session.put("streamosr/bad-1/out/decisions", b"{}")  # an output key: not an input
    pub.put("force", cdr_batch(1), 2, schema=FORCE)
    pub.close()
    msgs = collect(src)
    assert [m.log_time for m in msgs if m.topic == "/force"] == [1, 2]
    gaps = [m.payload for m in msgs if m.topic == GAP_TOPIC]
    assert len(gaps) == 2 and all("unusable sample dropped" in g.reason for g in gaps)
    assert "no attachment" in gaps[0].reason and "has 5 bytes" in gaps[1].reason
    assert src.stats()["bad_attachment"] == 2
    src.close()
    session.close()


def test_publisher_restart_is_not_a_gap_and_silence_is_announced(router):
    src = make_source(router, robots=["restart-1"], end_when_done=False)
    s1 = client(router)
    pub = RobotPublisher(s1, "restart-1")
    wait_subscribed(pub)
    pub.put("force", cdr_batch(0), 1, schema=FORCE)
    pub.put("force", cdr_batch(1), 2, schema=FORCE)
    pub.close()
    s1.close()
    got: list[Message] = []
    it = src.chunks()
    assert wait_for(lambda: bool(got.extend(next(it))) or any(m.topic == SILENCE_TOPIC for m in got), 10, 0)
    silence = [m.payload for m in got if m.topic == SILENCE_TOPIC][0]
    assert isinstance(silence, StreamSilence)
    assert silence.robot == "restart-1" and silence.log_time == 2 and "publisher gone" in silence.reason
    s2 = client(router)
    pub2 = RobotPublisher(s2, "restart-1")
    wait_subscribed(pub2)
    pub2.put("force", cdr_batch(2), 3, schema=FORCE)
    assert wait_for(lambda: bool(got.extend(next(it))) or any(m.log_time == 3 for m in got), 10, 0)
    st = src.stats()["keys"]["restart-1/force"]
    assert st["restarts"] == 1 and st["gaps"] == 0 and st["received"] == 3
    pub2.close()
    s2.close()
    src.close()


def test_silence_after_timeout_while_publisher_alive(router):
    src = make_source(router, robots=["quiet-1"], end_when_done=False, silence_s=0.3)
    session = client(router)
    pub = RobotPublisher(session, "quiet-1")
    wait_subscribed(pub)
    pub.put("force", cdr_batch(0), 7, schema=FORCE)
    got: list[Message] = []
    it = src.chunks()
    assert wait_for(lambda: bool(got.extend(next(it))) or any(m.topic == SILENCE_TOPIC for m in got), 10, 0)
    s = [m.payload for m in got if m.topic == SILENCE_TOPIC][0]
    assert s.reason == "no data for 0.3 s" and s.log_time == 7
    pub.close()
    session.close()
    src.close()


def test_hub_keeps_a_new_robots_first_messages_until_claimed(router):
    session = client(router)
    hub = ZenohHub(session, ["hub-$*"])
    hub.register("test-hub")
    seen: list[str] = []
    hub.on_robot(seen.append)
    rs = client(router)
    pub = RobotPublisher(rs, "hub-7")
    wait_subscribed(pub)
    for i in range(3):
        pub.put("force", cdr_batch(i), i + 1, schema=FORCE)
    # live samples only: the robot's cache may answer the hub's history query with the same three
    # (its token can reach the hub before or after the puts; the source drops such duplicates)
    assert wait_for(lambda: hub.received - hub.history_replies == 3)
    assert seen == ["hub-7"]
    src = ZenohSource(robots=["hub-7"], hub="test-hub", end_when_done=True, linger_s=0.2)
    src.open()
    pub.put("force", cdr_batch(3), 4, schema=FORCE)
    pub.close()
    msgs = collect(src)
    assert [m.log_time for m in msgs if m.topic == "/force"] == [1, 2, 3, 4]
    with pytest.raises(ConfigError, match="no other source of this hub has claimed"):
        hub.claim("hub-7")
    src.close()
    hub.close()
    with pytest.raises(ConfigError, match="name of a hub"):
        ZenohHub.named("test-hub")
    rs.close()
    session.close()


def test_merged_queue_has_each_robots_room_and_still_blocks_when_full(router):
    """``claim(None)`` (a worker's dispatcher): ``queue_size`` items of room per robot seen, not
    for all of them together; a full queue blocks the callback until the consumer takes one."""
    session = client(router)
    hub = ZenohHub(session, ["room-$*"], queue_size=3)
    try:
        hub._queue_for("room-0")  # seen before the claim: its room moves into the merged queue
        q = hub.claim(None)
        assert q.maxsize == 3
        item = lambda robot, i: (robot, "force", b"", None, "application/cdr", i)  # noqa: E731
        for i in range(3):
            hub._put("room-0", item("room-0", i))
        for i in range(3):  # a second robot has room of its own: no wait
            t = threading.Thread(target=hub._put, args=("room-1", item("room-1", i)), daemon=True)
            t.start()
            t.join(5.0)
            assert not t.is_alive(), "a robot's first samples waited for another robot's"
        assert q.maxsize == 6 and q.qsize() == 6
        blocked = threading.Thread(target=hub._put, args=("room-1", item("room-1", 9)), daemon=True)
        blocked.start()
        blocked.join(0.3)
        assert blocked.is_alive(), "a full merged queue must block (back-pressure), not drop"
        assert q.get_nowait()[0] == "room-0"  # in arrival order
        blocked.join(5.0)
        assert not blocked.is_alive() and q.qsize() == 6
        assert [q.get_nowait()[5] for _ in range(6)] == [1, 2, 0, 1, 2, 9]
    finally:
        hub.close()
        session.close()


def test_a_drains_hand_off_is_one_lot_per_queue_and_blocks_while_full(router):
    """``_put_many`` (the rmw hub's drain): every robot's items of one merged queue in one hand-off,
    in order, counted once each; a full queue blocks it (back-pressure) until the consumer takes
    some, and a closing hub ends the wait."""
    session = client(router)
    hub = ZenohHub(session, ["lot-$*"], queue_size=3)
    try:
        q = hub.claim(None)
        item = lambda robot, i: (robot, "/ft", [b""], [None], "t;h", i)  # noqa: E731
        hub._put_many({"lot-0": [item("lot-0", 0), item("lot-0", 1)], "lot-1": [item("lot-1", 2)]}, counts=7)
        assert hub.received == 7 and q.qsize() == 3 and q.maxsize == 6
        assert [q.get_nowait()[5] for _ in range(3)] == [0, 1, 2]
        lot = {"lot-0": [item("lot-0", i) for i in range(10, 18)]}  # 8 items, room for 6
        t = threading.Thread(target=hub._put_many, args=(lot,), daemon=True)
        t.start()
        t.join(0.3)
        assert t.is_alive() and q.qsize() == 6, "a full queue must block the hand-off, not drop"
        assert [q.get_nowait()[5] for _ in range(3)] == [10, 11, 12]
        t.join(5.0)
        assert not t.is_alive() and [q.get_nowait()[5] for _ in range(5)] == [13, 14, 15, 16, 17]
        assert hub.received == 15 and hub.blocked_s > 0
        stuck = threading.Thread(target=hub._put_many, args=({"lot-0": [item("lot-0", i) for i in range(9)]},),
                                 daemon=True)
        stuck.start()
        stuck.join(0.3)
        assert stuck.is_alive()
        hub.close()  # a closing hub ends the wait
        stuck.join(5.0)
        assert not stuck.is_alive()
    finally:
        hub.close()
        session.close()


class _Channel:
    """A stand-in for a subscriber's FIFO channel: ``try_recv`` pops what was pushed."""

    def __init__(self) -> None:
        self.held: list = []

    def try_recv(self):
        return self.held.pop(0) if self.held else None


def _sample(robot: str, kind: str, payload: bytes):
    from types import SimpleNamespace

    return SimpleNamespace(key_expr=f"streamosr/{robot}/{kind}", attachment=None, source_info=None,
                           payload=SimpleNamespace(to_bytes=lambda: payload), encoding="application/cdr")


def test_a_miss_and_a_history_reply_come_after_what_the_channel_held(router):
    """The hub's samples wait in a zenoh channel until its drain thread takes them; a miss (the
    miss listener's callback) and a history reply (a query's callback) do not: each is queued
    after what the channel holds at that moment, where a per-sample callback's item would have
    been, so the source's gap accounting sees the miss after the samples before it."""
    from types import SimpleNamespace

    from streamosr.io.zenoh.hub import MISS

    session = client(router)
    hub = ZenohHub(session, ["ord-$*"], drain_ms=60_000.0)  # its thread drains once, at start
    try:
        q = hub.claim(None)
        time.sleep(0.2)  # (the thread's first drain is over)
        ch = _Channel()
        hub._subs = [ch]
        hub._sources[(1, "z")] = ("ord-0", "force")
        ch.held += [_sample("ord-0", "force", b"a"), _sample("ord-0", "force", b"b")]
        hub._on_miss(SimpleNamespace(source=SimpleNamespace(eid=1, zid="z"), nb=3))
        ch.held += [_sample("ord-0", "force", b"c")]
        hub._on_sample(_sample("ord-0", "force", b"old"), history=True)
        got = [q.get_nowait() for _ in range(q.qsize())]
        assert [(it[2], it[4], bool(it[6]) if len(it) > 6 else None) for it in got] == [
            (b"a", "application/cdr", False), (b"b", "application/cdr", False), (3, MISS, None),
            (b"c", "application/cdr", False), (b"old", "application/cdr", True)]
        assert hub.received == 5
    finally:
        hub.close()
        session.close()


def test_the_drain_thread_ends_quietly_with_its_session(router):
    """A session closed under a hub closes its channel (zenoh: "channel is empty and closed"):
    the drain thread ends without an exception, and the hub still closes."""
    errors: list = []
    old = threading.excepthook
    threading.excepthook = lambda a: errors.append(a)
    try:
        session = client(router)
        hub = ZenohHub(session, ["end-$*"])
        thread = hub._drain_thread
        assert thread is not None and thread.is_alive()
        session.close()
        thread.join(5.0)
        assert not thread.is_alive() and errors == []
        hub.close()
    finally:
        threading.excepthook = old


def test_snapshot_restore_recovers_what_was_published_while_down(router):
    src = make_source(router, robots=["snap-1"], end_when_done=False)
    session = client(router)
    pub = RobotPublisher(session, "snap-1")
    wait_subscribed(pub)
    pub.put("force", cdr_batch(0), 1, schema=FORCE)
    it = src.chunks()
    got: list[Message] = []
    assert wait_for(lambda: bool(got.extend(next(it))) or len(got) >= 1, 10, 0)
    state = src.snapshot()
    src.close()
    pub.put("force", cdr_batch(1), 2, schema=FORCE)  # nobody listening
    src2 = make_source(router, robots=["snap-1"], end_when_done=True)
    src2.restore(state)
    wait_for(lambda: pub._publisher("force").matching_status.matching)
    pub.put("force", cdr_batch(2), 3, schema=FORCE)
    msgs: list[Message] = []
    it2 = src2.chunks()  # the source asks the history when it takes the robot's appearance from the hub
    assert wait_for(lambda: bool(msgs.extend(next(it2))) or 2 in [m.log_time for m in msgs], 10, 0)
    pub.close()  # the cache answered while the robot was up
    msgs += collect(src2)
    # the put nobody heard comes back from the publisher's cache (history); the one before the
    # snapshot is not asked for (the cache is asked from the restored position on: seq 1, maybe 2)
    hub = src2._hub
    assert (hub.history_queries, hub.history_full) == (1, 0) and 1 <= hub.history_replies <= 2
    assert not [m for m in msgs if m.topic == GAP_TOPIC]
    assert [m.log_time for m in msgs if m.topic == "/force"] == [2, 3]
    src2.close()
    session.close()


def test_sink_publishes_json_with_attachment(router):
    session = client(router)
    got: list = []
    sub = session.declare_subscriber("streamosr/sink-1/out/**", lambda s: got.append(
        (str(s.key_expr), json.loads(s.payload.to_bytes()), decode_attachment(s.attachment.to_bytes()),
         s.congestion_control)))
    sink = ZenohSink(robot="sink-1", mode="client", connect=router)
    assert wait_for(lambda: True)
    sink.process(Message("/decisions", 5, {"label": "sponge", "x": np.float32(0.5)}), lambda m: None)
    sink.process(Message("/estimate/tap", 6, {"restitution": float("nan")}), lambda m: None)
    assert wait_for(lambda: len(got) == 2)
    got.sort()
    assert got[0][0] == "streamosr/sink-1/out/decisions"
    assert got[0][1] == {"label": "sponge", "x": 0.5} and got[0][2].seq == 0 and got[0][2].log_time == 5
    assert got[1][0] == "streamosr/sink-1/out/estimate/tap" and got[1][1] == {"restitution": None}
    assert sink.stats()["published"] == 2
    sink.close()
    sub.undeclare()
    session.close()


def test_sink_takes_the_robot_from_the_topic_when_not_set(router):
    session = client(router)
    got: list = []
    sub = session.declare_subscriber("streamosr/*/out/**", lambda s: got.append(str(s.key_expr)))
    sink = ZenohSink(mode="client", connect=router)
    sink.process(Message("/arm-2/decisions", 1, {}), lambda m: None)
    sink.process(Message("/decisions", 1, {}), lambda m: None)
    assert wait_for(lambda: len(got) == 1)
    assert got == ["streamosr/arm-2/out/decisions"] and sink.stats()["no_robot"] == 1
    sink.close()
    sub.undeclare()
    session.close()


def test_pipeline_liveliness_token_while_source_open(router):
    session = client(router)
    src = make_source(router, robots=["tok-1"], pipeline_id="w1")
    key = "streamosr/tok-1/pipeline/w1"

    def alive() -> bool:
        return any(r.ok is not None for r in session.liveliness().get(key, timeout=1.0))

    assert wait_for(alive, 5.0)
    src.close()
    assert wait_for(lambda: not alive(), 5.0)
    session.close()


def test_settings_are_checked():
    with pytest.raises(ConfigError, match="setting 'robots' must be robot-id key expressions"):
        ZenohSource(robots=["a/b"])
    with pytest.raises(ConfigError, match="topic_format"):
        ZenohSource(topic_format="/{oops}")
    with pytest.raises(ConfigError, match="setting 'robot' must be one key chunk"):
        ZenohSink(robot="_workers")


def test_config_defaults_file_and_errors(tmp_path):
    cfg = session_config()
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    f = tmp_path / "z.json5"
    f.write_text('{ // a comment\n mode: "client", connect: { endpoints: ["tcp/127.0.0.1:9"] } }')
    cfg = session_config(f)
    assert json.loads(cfg.get_json("mode")) == "client"
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:9"]
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    cfg = session_config(f, connect=["tcp/127.0.0.1:10"], mode="peer")
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:10"]
    f2 = tmp_path / "multicast.json5"
    f2.write_text('{ scouting: { multicast: { enabled: true } } }')
    assert json.loads(session_config(f2).get_json("scouting/multicast/enabled")) is True
    with pytest.raises(UserError, match="zenoh config file not found"):
        session_config(tmp_path / "missing.json5")
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(UserError, match="invalid zenoh config"):
        session_config(bad)
