"""RmwZenohHub's subscribers over a fleet whose ROS 2 robots come and go (loopback, plain zenoh)."""

from __future__ import annotations

import queue
import time

import pytest

from streamosr.io.rmw_zenoh.hub import RmwZenohHub
from streamosr.io.zenoh.config import listening_locators, open_session
from tests.ros2.bagmaker import STRING, string
from tests.ros2.rmw_robot import FakeRmwRobot


def _cdr(text: str) -> bytes:
    return bytes(string(text))


def _until(cond, what: str, timeout_s: float = 20.0) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def _payloads(q: queue.Queue, n: int, timeout_s: float = 20.0) -> list[bytes]:
    got: list[bytes] = []
    end = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < end:
        try:
            item = q.get(timeout=0.1)
        except queue.Empty:
            continue
        got.extend(item[2])
    return got


@pytest.fixture
def sessions():
    robots = open_session(mode="peer", listen=["tcp/127.0.0.1:0"], adminspace=True)
    worker = open_session(mode="peer", connect=listening_locators(robots), listen=[])
    yield robots, worker
    worker.close()
    robots.close()


def test_a_departed_robots_topics_are_unsubscribed_after_their_last_samples_and_again_on_return(sessions):
    robots, worker = sessions
    hub = RmwZenohHub(worker, domain=21, route=lambda topic, _t: topic.split("/")[1], log=None, drain_ms=10,
                      retire_s=0.3)
    try:
        first = FakeRmwRobot(robots, [("/arm1/events", STRING)], domain=21)
        first.wait_matched()
        q = hub.claim("arm1")
        for k in range(5):
            first.put("/arm1/events", _cdr(f"a{k}"))
        first.close()  # its token goes right after its last put
        got = _payloads(q, 5)
        assert got == [_cdr(f"a{k}") for k in range(5)]  # nothing sent before the token went is lost
        _until(lambda: hub.discovery()["retired_topics"] == 1, "the departed robot's topic to be unsubscribed")
        d = hub.discovery()
        assert d["subscribed_topics"] == [] and d["disappeared"] == {"arm1": 1} and hub._channels == []

        again = FakeRmwRobot(robots, [("/arm1/events", STRING)], domain=21)  # the same robot comes back
        _until(lambda: hub.discovery()["subscribed_topics"] == ["/arm1/events"],
               "the returning robot's topic to be subscribed again")
        again.wait_matched()  # a new subscriber: the publisher matches again
        # zenoh tells the robot's session of the old subscriber's end and of the new one
        # asynchronously: put until one arrives (bounded); from then on its data flows
        got: list[bytes] = []
        for k in range(40):
            again.put("/arm1/events", _cdr(f"b{k}"))
            got = _payloads(q, 1, timeout_s=0.5)
            if got:
                break
        assert got and set(got) <= {_cdr(f"b{j}") for j in range(k + 1)}
        again.put("/arm1/events", _cdr("c0"))
        rest: list[bytes] = []
        _until(lambda: rest.extend(_payloads(q, 1, timeout_s=0.1)) or _cdr("c0") in rest,
               "the returning robot's next message")
        again.close()
    finally:
        hub.close()


def test_a_topic_keeps_its_subscriber_while_another_publisher_of_it_is_up(sessions):
    robots, worker = sessions
    hub = RmwZenohHub(worker, domain=22, route=lambda topic, _t: "cell", log=None, drain_ms=10, retire_s=0.3)
    try:
        one = FakeRmwRobot(robots, [("/cell/events", STRING)], domain=22, node="one")
        two = FakeRmwRobot(robots, [("/cell/events", STRING)], domain=22, node="two")
        one.wait_matched()
        two.wait_matched()
        q = hub.claim("cell")
        one.close()
        time.sleep(0.6)  # past retire_s: the topic still has a publisher
        d = hub.discovery()
        assert d["subscribed_topics"] == ["/cell/events"] and d["retired_topics"] == 0
        two.put("/cell/events", _cdr("still here"))
        assert _payloads(q, 1) == [_cdr("still here")]
        two.close()
        _until(lambda: hub.discovery()["retired_topics"] == 1, "the topic to be unsubscribed once both went")
    finally:
        hub.close()
