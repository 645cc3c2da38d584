"""The cache window at the source: recovered inside it, counted exactly beyond it; the robot's
order restored across keys."""

from __future__ import annotations

from streamosr.io.zenoh.order import Resequencer
from streamosr.io.zenoh.streams import GAP_TOPIC, RobotPublisher
from streamosr.message import Message

from .conftest import wait_for
from .test_transport import FORCE, cdr_batch, client, collect, make_source, wait_subscribed


def test_beyond_the_cache_window_the_loss_is_counted_exactly(router):
    src = make_source(router, robots=["win-1"], end_when_done=False)
    session = client(router)
    pub = RobotPublisher(session, "win-1", cache_s=2, puts_per_s=1)  # a cache of 2 puts per key
    wait_subscribed(pub)
    pub.put("force", cdr_batch(0), 1, schema=FORCE)
    it = src.chunks()
    got: list[Message] = []
    assert wait_for(lambda: bool(got.extend(next(it))) or len(got) >= 1, 10, 0)
    state = src.snapshot()
    src.close()
    for t in range(2, 7):  # seq 1..5 while nobody listens: the cache keeps the last 2 (4, 5)
        pub.put("force", cdr_batch(t), t, schema=FORCE)
    src2 = make_source(router, robots=["win-1"], end_when_done=True)
    src2.restore(state)
    msgs = collect(src2) if wait_for(lambda: pub._publisher("force").matching_status.matching, 10) else []
    pub.close()
    gaps = [m.payload for m in msgs if m.topic == GAP_TOPIC]
    assert [(g.expected, g.got, g.missing) for g in gaps] == [(1, 4, 3)]  # seq 1, 2, 3: gone
    assert "not in the publisher's cache" in gaps[0].reason
    assert [m.log_time for m in msgs if m.topic == "/force"] == [5, 6]
    st = src2.stats()
    assert (st["gaps"], st["missing"]) == (1, 3)  # (4 and 5 may come twice: history and recovery)
    src2.close()
    session.close()


def test_resequencer_restores_the_robot_order_and_drops_what_a_snapshot_covers():
    rs = Resequencer.from_state([9, 3], hold_s=5.0)  # a snapshot: orders 0..2 of epoch 9 were processed
    out = []
    for order in (4, 0, 1, 5, 3, 2, 6):  # history of two keys, key by key
        out += rs.push(9, order, order, now=0.0)
    assert out == [3, 4, 5, 6] and rs.duplicates == 3 and rs.skipped == 0
    assert rs.push(10, 0, "new session", now=1.0) == ["new session"]  # the robot restarted
    assert rs.push(10, 2, "x", now=1.0) == [] and rs.expire(now=5.9) == [] and rs.expire(now=6.0) == ["x"]
    assert rs.skipped == 1


def test_history_from_a_position_of_another_publisher_session_asks_the_whole_cache(router):
    session = client(router)
    pub = RobotPublisher(session, "hist-1", cache_s=10, puts_per_s=1)
    for t in range(3):
        pub.put("force", cdr_batch(t), t + 1, schema=FORCE)
    src = make_source(router, robots=["hist-1"], end_when_done=True)
    other = pub.epoch ^ 1  # a snapshot of the robot's previous session, two puts in
    src.restore({"keys": {"hist-1/force": [other, 2, 2]}, "order": {"hist-1": [other, 2]}})
    it = src.chunks()
    msgs: list[Message] = []
    assert wait_for(lambda: bool(msgs.extend(next(it))) or len([m for m in msgs if m.topic == "/force"]) >= 3, 10, 0)
    pub.close()
    msgs += collect(src)
    hub = src._hub
    # asked from seq 2; the reply is of another session: the whole cache is asked, nothing is lost
    assert hub.history_full == 1 and hub.history_queries == 2
    assert [m.log_time for m in msgs if m.topic == "/force"] == [1, 2, 3]
    assert not [m for m in msgs if m.topic == GAP_TOPIC]
    src.close()
    session.close()
