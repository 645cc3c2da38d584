"""A :class:`~streamosr.io.zenoh.hub.ZenohHub` for ROS 2 robots running rmw_zenoh (:class:`RmwZenohHub`).

Discovery is rmw_zenoh's own: the hub subscribes to the liveliness tokens of one ROS domain
(``@ros2_lv/<domain>/**``, with history, so publishers already up are seen at once). Each
publisher token (``MP``) names a topic and its type; ``route(topic, type)`` (given by the
caller, who knows which topics matter) says which robot the topic belongs to, or ``None``.
The hub then subscribes to that topic's data (``<domain>/<topic>/*/*``: any type and hash, so
a wrong one is seen and reported, not silently missed) and queues each sample for its robot as
a hub item ``(robot, topic, payloads, attachments, "<type>;<type hash>", recv_ns)`` (the
messages of one topic that arrived together). Topics no
robot takes are never subscribed (a camera on the same domain costs nothing).

ROS 2 drivers publish one message per sample (2,000 a second for a 1 kHz wrench and pose), so
the data subscribers take no Python callback per message: each has a zenoh FIFO channel
(``zenoh.handlers.FifoChannel`` of ``queue_size`` samples, filled by zenoh's threads without
Python; full, it blocks zenoh as the hub's queues do), and one drain thread empties every
channel each ``drain_ms`` and hands each robot's messages to its queue at once. The consumer
then wakes once per drain, not per message, and a robot's pipeline takes a drain's messages as
one batch per topic; the price is at most ``drain_ms`` more latency (``bench live --ros2``).

A robot is *alive* while one of its publishers' tokens is; it *appears* with its first and
*goes* with its last (counted, and told to ``log``), which ends its pipeline as for a streamosr
robot whose token went. A topic whose last publisher's token went is unsubscribed ``retire_s``
later, after a last drain of its channel (what was sent before the token went and is still on
its way is queued first): a worker serving a fleet whose robots come and go keeps subscribers
only for the topics that have a publisher. A publisher of the topic that comes back in the
meantime keeps the subscriber; one that comes after gets a new one.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from streamosr.io.rmw_zenoh.layout import parse_token, token_subscription, topic_subscription
from streamosr.io.zenoh.hub import ZenohHub
from streamosr.io.zenoh.keys import KEY_ROOT, check_robot_expr, now_ns

__all__ = ["RmwZenohHub", "Route"]

#: the drain thread empties the data subscribers' FIFO channels this often (ms)
DRAIN_MS = 50.0

#: a topic is unsubscribed this long (s) after its last publisher's liveliness token went
RETIRE_S = 2.0

#: ``route(topic, msgtype) -> robot id | None``
Route = Callable[[str, str], "str | None"]


def _stderr(text: str) -> None:
    print(f"streamosr: {text}", file=sys.stderr, flush=True)


class RmwZenohHub(ZenohHub):
    """One ROS domain's rmw_zenoh publishers, routed to robots, one bounded queue per robot.

    ``robots`` filters the robot ids ``route`` returns (key expressions of one chunk, as for
    streamosr robots). ``log(text)`` is told when a robot appears or goes (default: stderr).
    """

    def __init__(self, session: Any, robots: Sequence[str] = ("*",), *, domain: int = 0, route: Route,
                 root: str = KEY_ROOT, queue_size: int = 4096, log: Callable[[str], None] | None = _stderr,
                 drain_ms: float = DRAIN_MS, retire_s: float = RETIRE_S):
        self.domain = int(domain)
        self._channels: list[tuple[Any, str, str]] = []  # (subscriber, robot, topic), drained together
        self.route = route
        self.log = log
        self._glock = threading.Lock()
        self._pubs: dict[str, tuple[str, Any]] = {}  # token key -> (robot, entity)
        self._topics: dict[str, dict[str, str]] = {}  # robot -> topic -> type
        self._data_subs: dict[str, Any] = {}  # topic -> its data subscriber (None while declared)
        self.retire_s = float(retire_s)
        self._retire: dict[str, float] = {}  # topic without a publisher -> when to unsubscribe (monotonic)
        self.retired_topics = 0
        self.appeared: dict[str, int] = {}
        self.disappeared: dict[str, int] = {}
        self.bad_tokens = 0
        self.unused_topics: dict[str, str] = {}
        import zenoh

        # before the subscribers are declared: tokens already up arrive at once
        self._selectors = [zenoh.KeyExpr(check_robot_expr(r)) for r in robots] or [zenoh.KeyExpr("*")]
        # the base hub's drain thread (its period, its idle back-off, its end with the session),
        # started with the first data subscriber, drains these channels (_drain_channels)
        super().__init__(session, robots, root=root, queue_size=queue_size, drain_ms=drain_ms)

    def _declare(self) -> None:
        self._live_subs = [self.session.liveliness().declare_subscriber(
            token_subscription(self.domain), self._on_rmw_token, history=True)]

    def _selected(self, robot: str) -> bool:
        import zenoh

        try:
            k = zenoh.KeyExpr(robot)
        except Exception:
            return False
        return any(s.intersects(k) for s in self._selectors)

    # -- callbacks (zenoh threads) ------------------------------------------------
    def _on_rmw_token(self, sample: Any) -> None:
        import zenoh

        key = str(sample.key_expr)
        alive = sample.kind == zenoh.SampleKind.PUT
        try:
            e = parse_token(key)
        except ValueError:
            self.bad_tokens += 1
            return
        if e.kind != "MP":  # a node's token (NN) or another entity's
            return
        if not alive:
            self._publisher_gone(key)
            return
        robot = self.route(e.topic, e.msgtype)
        if robot is None or not self._selected(robot):
            self.unused_topics[e.topic] = e.msgtype
            return
        with self._glock:
            first = not any(r == robot for r, _ in self._pubs.values())
            self._pubs[key] = (robot, e)
            self._topics.setdefault(robot, {})[e.topic] = e.msgtype
            self._retire.pop(e.topic, None)  # a publisher again: the subscriber stays
            new_topic = e.topic not in self._data_subs
            if new_topic:
                self._data_subs[e.topic] = None
        if new_topic:
            sub = self.session.declare_subscriber(topic_subscription(self.domain, e.topic),
                                                  zenoh.handlers.FifoChannel(self.queue_size))
            with self._glock:
                self._data_subs[e.topic] = sub
                self._channels = [*self._channels, (sub, robot, e.topic)]
                self._start_drain()
        if first:
            with self._lock:
                self._alive[robot] = True
                self._gone_at.pop(robot, None)
            self.appeared[robot] = self.appeared.get(robot, 0) + 1
            if self.log:
                self.log(f"rmw_zenoh domain {self.domain}: robot {robot!r} appeared (publisher of {e.topic} "
                         f"[{e.msgtype}], node {e.namespace.rstrip('/')}/{e.node})")
            self._queue_for(robot)

    def _publisher_gone(self, key: str) -> None:
        with self._glock:
            got = self._pubs.pop(key, None)
            if got is None:
                return
            robot, topic = got[0], got[1].topic
            last = not any(r == robot for r, _ in self._pubs.values())
            if not any(e.topic == topic for _, e in self._pubs.values()):
                self._retire[topic] = time.monotonic() + self.retire_s
        if last:
            with self._lock:
                self._alive[robot] = False
                self._gone_at[robot] = (time.monotonic(), now_ns())
            self.disappeared[robot] = self.disappeared.get(robot, 0) + 1
            if self.log:
                self.log(f"rmw_zenoh domain {self.domain}: robot {robot!r} gone (its last publisher's "
                         f"liveliness token, {got[1].topic}, was dropped)")

    def _drain_channels(self) -> int:
        """The drain thread's work (:meth:`~streamosr.io.zenoh.hub.ZenohHub._drain_loop`)."""
        return self.drain_once()

    def drain_once(self) -> int:
        """Take what every channel holds now and queue it, one hub item per topic and key (lists of
        payloads and attachments: :meth:`RmwZenohSource.convert
        <streamosr.io.rmw_zenoh.source.RmwZenohSource.convert>`); returns how many messages."""
        got: dict[str, list[tuple]] = {}
        recv_ns = now_ns()
        n = 0
        retiring = self._take_retiring() if self._retire else []
        for sub, robot, topic in (self._channels + retiring) if retiring else self._channels:
            by_key: dict[str, tuple[list[bytes], list[bytes | None]]] = {}
            while (sample := sub.try_recv()) is not None:
                key = str(sample.key_expr)
                lots = by_key.get(key)
                if lots is None:
                    lots = by_key[key] = ([], [])
                att = sample.attachment
                lots[0].append(sample.payload.to_bytes())
                lots[1].append(att.to_bytes() if att is not None else None)
            for key, (datas, atts) in by_key.items():
                head, _, thash = key.rpartition("/")
                typ = head.rpartition("/")[2]  # the DDS type name (the source checks it)
                got.setdefault(robot, []).append((robot, topic, datas, atts, f"{typ};{thash}", recv_ns))
                n += len(datas)
        if got:
            self._put_many(got, counts=n)
        for sub, _, _ in retiring:  # drained above; nothing reads it now (this is the drain thread)
            sub.undeclare()
        if retiring:  # counted once unsubscribed: a publisher matching from now on matches a new one
            with self._glock:
                self.retired_topics += len(retiring)
        return n

    def _take_retiring(self) -> list[tuple[Any, str, str]]:
        """The channels of the topics due to be unsubscribed, taken out of the drain's list."""
        now = time.monotonic()
        with self._glock:
            due = {t for t, at in self._retire.items() if at <= now and self._data_subs.get(t) is not None}
            if not due:
                return []
            for t in due:
                del self._retire[t], self._data_subs[t]
            retiring = [c for c in self._channels if c[2] in due]
            self._channels = [c for c in self._channels if c[2] not in due]
        return retiring

    # -- what was discovered ------------------------------------------------------------
    def topics(self, robot: str) -> dict[str, str]:
        """The topics (-> ROS message type) of ``robot``'s publishers seen so far."""
        with self._glock:
            return dict(self._topics.get(robot, {}))

    def discovery(self) -> dict[str, Any]:
        """Counters of the discovery (robots appeared / gone, topics not used, bad tokens)."""
        with self._glock:
            publishers = sorted(f"{e.topic} [{e.msgtype}]" for _, e in self._pubs.values())
            subscribed = sorted(self._data_subs)
        return {"domain": self.domain, "appeared": dict(self.appeared), "disappeared": dict(self.disappeared),
                "publishers": publishers, "unused_topics": dict(sorted(self.unused_topics.items())),
                "subscribed_topics": subscribed, "retired_topics": self.retired_topics,
                "bad_tokens": self.bad_tokens}

    def close(self) -> None:
        self._closed.set()
        for s in list(self._data_subs.values()):
            if s is not None:
                self._subs.append(s)
        self._data_subs = {}
        super().close()
