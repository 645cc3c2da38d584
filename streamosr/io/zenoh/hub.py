"""One zenoh subscriber for many robots, feeding one bounded queue per robot (:class:`ZenohHub`).

The subscriber is zenoh's ``AdvancedSubscriber``: it recovers samples missed in transit from
the publisher's cache (heartbeats tell it a key's last sequence number), and its sample-miss
listener reports what could not be recovered (older than the cache). A miss becomes a hub item
of its own (:data:`MISS`) in the robot's queue, in order with its samples, for the source's gap
accounting.

History (what a robot published before this hub subscribed: a restarted worker) is asked of the
publishers' caches by the hub itself, for what the robot's consumer lacks: each time a robot's
liveliness token appears, the hub queues a :data:`HISTORY` item for the robot; its consumer (the
source, restored from a snapshot or not) answers with :meth:`ZenohHub.request_history` and its
positions, and the hub asks each key's cache (``<root>/<robot>/<kind>/@adv/**``, the queryable
zenoh's ``AdvancedPublisher`` cache declares; the keys are listed from the caches' liveliness
tokens) for the samples from the key's next sequence number on (``?_sn=<next>..``, zenoh's
sample number, which a :class:`~streamosr.io.zenoh.publisher.RobotPublisher` key shares with
ours), or for all it holds when the consumer has no position of that key. A reply that shows the
key's publisher is not the one of the position (another epoch), or that the numbers differ, asks
that key's whole cache; a key whose query got no reply is asked again :data:`HISTORY_RETRY_S`
later (the query may have reached the robot before its cache's queryable was known here).
Samples are not handed to Python one callback at a time: the subscriber fills a zenoh
``FifoChannel`` (``queue_size`` samples, filled by zenoh's threads without Python; full, it
blocks zenoh as a full queue does) and one drain thread empties it every ``drain_ms`` (1 ms),
queueing each robot's samples in one hand-off (:meth:`ZenohHub._put_many`): at 20 robots the GIL
is taken about a thousand times a second instead of six thousand, and the consumer wakes once per
drain. A sample then waits at most ``drain_ms`` more; with nothing received for
:data:`IDLE_AFTER_DRAINS` drains the thread drains every :data:`IDLE_DRAIN_MS` instead (an idle
worker does not wake a thousand times a second). A miss and a history reply are queued under the
drain's lock after what the channel holds, so each keeps its place among the samples as a
callback's item did (``drain_ms = 0``: the callback, as before).

zenoh's own ``HistoryConfig`` is not used: zenoh-ext 1.10.2 drops a key's history when a live
sample of it arrives first (measured: a subscriber joining three keys publishing at 100 Hz got
the history of one key and only live samples of the other two), and a restarted worker needs all
of it; the source orders and deduplicates the replies (:mod:`streamosr.io.zenoh.order`).
"""

from __future__ import annotations

import atexit
import queue
import threading
import time
import weakref
from collections.abc import Callable, Sequence
from typing import Any

from streamosr.errors import ConfigError
from streamosr.io.zenoh.config import open_session
from streamosr.io.zenoh.keys import (
    KEY_ROOT,
    RESERVED_KINDS,
    check_robot_expr,
    now_ns,
)

__all__ = ["HISTORY", "MISS", "HubItem", "MergedQueue", "ZenohHub", "open_hub"]


HubItem = tuple  # (robot, kind, data, attachment bytes | None, encoding str, recv_ns[, from history])
#: the ``encoding`` of a hub item that reports samples zenoh could not recover; ``data`` is their count
MISS = "zenoh/sample-miss"
#: the ``encoding`` of a hub item telling a robot's consumer that the robot appeared: its history
#: can be asked (:meth:`ZenohHub.request_history`, with what the consumer already has)
HISTORY = "zenoh/history"
#: a key whose history query got no reply is asked again this many seconds later (the first
#: query can reach the robot before its cache's queryable is known here; replies twice are
#: dropped as duplicates by the source)
HISTORY_RETRY_S = 1.0
#: the drain thread empties the subscribers' channels this often (ms) while samples come
DRAIN_MS = 1.0
#: ... and this often once :data:`IDLE_AFTER_DRAINS` drains in a row found nothing
IDLE_DRAIN_MS = 20.0
IDLE_AFTER_DRAINS = 200

_LIVE_HUBS: weakref.WeakSet = weakref.WeakSet()


class _HistoryQuery:
    """One key's history query: the position it asked from, the replies it got."""

    __slots__ = ("pos", "full", "replies")

    def __init__(self, pos: tuple[int, int] | None):
        self.pos = pos
        self.full = pos is None
        self.replies = 0

    def matches(self, sample: Any) -> bool:
        """Whether the first reply is of the position's publisher session and numbering (its
        attachment's epoch, and a sequence number not past the position's)."""
        att = sample.attachment
        if att is None or self.pos is None:
            return False
        b = att.to_bytes()
        if len(b) < 17:
            return False
        epoch, seq = int.from_bytes(b[1:9], "little"), int.from_bytes(b[9:17], "little")
        return epoch == int(self.pos[0]) and seq <= int(self.pos[1])


@atexit.register
def _release_callbacks() -> None:
    """At exit, unblock zenoh callbacks waiting on a full queue (else the exit hangs)."""
    for hub in list(_LIVE_HUBS):
        hub._closed.set()


class MergedQueue(queue.Queue):
    """The queue of a hub claimed for every robot (``claim(None)``): its robots' samples in the
    order they came, with room for ``per_robot`` of them for each robot seen.

    A merged queue the size of one robot's filled in 0.7 s of a 20-robot worker's data: a
    dispatcher held up longer blocked zenoh's receive thread for every robot, and the router
    closes a link blocked for ``wait_before_close`` (5 s). Each robot has the room a queue of
    its own would have; a full queue still blocks the callback (back-pressure, nothing dropped).

    >>> q = MergedQueue(2)
    >>> q.maxsize, q.add_robot(), q.add_robot(), q.maxsize
    (2, None, None, 4)
    """

    def __init__(self, per_robot: int):
        super().__init__(per_robot)
        self.per_robot = per_robot
        self.robots = 0

    def add_robot(self) -> None:
        """One more robot's room (a robot's first sample, or a robot seen before the claim)."""
        with self.mutex:
            self.robots += 1
            self.maxsize = self.per_robot * max(1, self.robots)
            self.not_full.notify_all()


class ZenohHub:
    """One zenoh subscriber for many robots, feeding one bounded queue per robot.

    A consumer *claims* a robot (its queue) or claims every robot (one merged
    queue). Samples of a robot nobody has claimed yet wait in that robot's own
    queue and ``on_robot`` listeners are told, so a worker can start a pipeline
    for it without losing its first messages. When a queue is full the drain
    thread blocks (in slices of 0.1 s, so a closing hub never hangs), the channel
    fills and then zenoh blocks: backpressure to the publisher, nothing dropped.
    ``drain_ms = 0``: a Python callback per sample instead of the channel.
    """

    _registry: dict[str, ZenohHub] = {}
    _registry_lock = threading.Lock()

    def __init__(
        self,
        session: Any,
        robots: Sequence[str] = ("*",),
        *,
        root: str = KEY_ROOT,
        queue_size: int = 4096,
        history: bool = True,
        drain_ms: float = DRAIN_MS,
    ):
        self.session = session
        self.drain_ms = float(drain_ms)  # 0: one Python callback per sample
        self._drain_lock = threading.Lock()  # a drain, and a miss or reply queued after what it held
        self._drain_thread: threading.Thread | None = None
        self.root = root
        self.robots = [check_robot_expr(r) for r in robots] or ["*"]
        self.queue_size = queue_size
        self._lock = threading.Lock()
        self._queues: dict[str, queue.Queue] = {}
        self._claimed: set[str] = set()
        self._all: MergedQueue | None = None
        self._listeners: list[Callable[[str], None]] = []
        self._alive: dict[str, bool] = {}
        self._gone_at: dict[str, float] = {}
        self._closed = threading.Event()
        _LIVE_HUBS.add(self)
        self.received = 0
        self.foreign = 0
        self.blocked_s = 0.0
        self._sources: dict[tuple[int, str], tuple[str, str]] = {}  # zenoh source id -> (robot, kind)
        self.history = history
        self.history_replies = 0
        self.history_queries = 0  # key caches asked
        self.history_full = 0  # of which asked again for all they hold (a position of another publisher)
        self._queried: set[str] = set()
        self._subs: list[Any] = []
        self._miss_listeners: list[Any] = []
        self._live_subs: list[Any] = []
        self._declare()

    def _declare(self) -> None:
        """Declare the subscribers (a hub of another key layout declares its own): an
        ``AdvancedSubscriber`` per robot expression (recovery, sample-miss listener) into a FIFO
        channel the drain thread empties, and the robots' liveliness tokens (whose appearance
        asks the publishers' caches for history)."""
        import zenoh
        from zenoh import ext

        for r in self.robots:
            handler = zenoh.handlers.FifoChannel(self.queue_size) if self.drain_ms > 0 else self._on_sample
            sub = ext.declare_advanced_subscriber(
                self.session, f"{self.root}/{r}/*", handler,
                recovery=ext.RecoveryConfig(heartbeat=True),
                subscriber_detection=True,
            )
            self._subs.append(sub)
            self._miss_listeners.append(sub.sample_miss_listener(self._on_miss))
        self._live_subs = [
            self.session.liveliness().declare_subscriber(f"{self.root}/{r}/robot", self._on_token, history=True)
            for r in self.robots
        ]
        if self.drain_ms > 0:
            self._start_drain()

    # -- the drain thread ------------------------------------------------------------
    def _start_drain(self) -> None:
        """Start the drain thread, once (a hub of another key layout: when its first channel exists)."""
        if self._drain_thread is None:
            self._drain_thread = threading.Thread(target=self._drain_loop, name=f"{type(self).__name__}-drain",
                                                  daemon=True)
            self._drain_thread.start()

    def _drain_loop(self) -> None:
        """Every ``drain_ms`` (:data:`IDLE_DRAIN_MS` when idle), what the channels hold, queued."""
        import zenoh

        busy, idle = self.drain_ms / 1e3, max(self.drain_ms, IDLE_DRAIN_MS) / 1e3
        empty = 0
        while not self._closed.is_set():
            t0 = time.monotonic()
            try:
                with self._drain_lock:
                    n = self._drain_channels()
            except zenoh.ZError:  # "channel is empty and closed": the session closed, nothing more comes
                return
            empty = 0 if n else empty + 1
            period = idle if empty >= IDLE_AFTER_DRAINS else busy
            self._closed.wait(max(0.0, period - (time.monotonic() - t0)))

    def _drain_channels(self) -> int:
        """Queue what every channel holds now, each robot's samples in one hand-off (hold
        ``_drain_lock``); returns how many samples were taken (a hub of another key layout
        drains its own channels)."""
        got: dict[str, list[HubItem]] = {}
        n = 0
        for sub in self._subs:
            while (sample := sub.try_recv()) is not None:
                n += 1
                item = self._item(sample)
                if item is not None:
                    its = got.get(item[0])
                    if its is None:
                        got[item[0]] = [item]
                    else:
                        its.append(item)
        if got:
            self._put_many(got)
        return n

    def _drain_before(self) -> None:
        """What the channels hold, queued before an item a callback queues (hold ``_drain_lock``;
        a closed channel holds nothing more)."""
        import zenoh

        try:
            self._drain_channels()
        except zenoh.ZError:
            pass

    # -- registry of named hubs (a worker shares one hub between its pipelines) --
    def register(self, name: str) -> None:
        with ZenohHub._registry_lock:
            ZenohHub._registry[name] = self

    @classmethod
    def named(cls, name: str) -> ZenohHub:
        with cls._registry_lock:
            hub = cls._registry.get(name)
        if hub is None:
            raise ConfigError("hub", "the name of a hub opened in this process", name)
        return hub

    # -- callbacks (zenoh threads) ------------------------------------------------
    def _on_sample(self, sample: Any, history: bool = False) -> None:
        """A sample from a callback: a history reply (or every sample, with ``drain_ms = 0``),
        queued after what the channels hold."""
        item = self._item(sample, history)
        if item is None:
            return
        if self._drain_thread is None:
            self._put(item[0], item)
            return
        with self._drain_lock:
            self._drain_before()
            self._put(item[0], item)

    def _item(self, sample: Any, history: bool = False) -> HubItem | None:
        """The hub item of a sample (``None``, counted as foreign: not a robot's input key)."""
        key = str(sample.key_expr)
        rest = key[len(self.root) + 1:]
        robot, _, kind = rest.partition("/")
        if not robot or not kind or "/" in kind or kind in RESERVED_KINDS:
            self.foreign += 1
            return None
        att = sample.attachment
        si = sample.source_info
        if si is not None:  # who published it: a miss names its source only
            sid = si.source_id
            src = (sid.eid, str(sid.zid))
            if src not in self._sources:
                self._sources[src] = (robot, kind)
        return (robot, kind, sample.payload.to_bytes(), att.to_bytes() if att is not None else None,
                str(sample.encoding), now_ns(), history)

    def request_history(self, robot: str, since: dict[str, tuple[int, int]] | None = None) -> None:
        """Ask ``robot``'s publisher caches for what a consumer lacks (replies come as samples).

        ``since`` maps a kind to the consumer's position in it, ``(epoch, next seq)``: that key's
        cache is asked from ``next seq`` on; every other key of the robot (listed from its caches'
        liveliness tokens) for all it holds. Returns at once (the queries run in a thread)."""
        if self._closed.is_set() or not self.history:
            return
        t = threading.Thread(target=self._history, args=(robot, dict(since or {})),
                             name=f"history-{robot}", daemon=True)
        t.start()

    def _cached_kinds(self, robot: str) -> set[str]:
        """The kinds of ``robot`` whose publisher has a cache (its liveliness token ``<key>/@adv/...``)."""
        kinds: set[str] = set()
        try:
            for reply in self.session.liveliness().get(f"{self.root}/{robot}/*/@adv/**", timeout=2.0):
                try:
                    key = str(reply.ok.key_expr)
                except Exception:
                    continue
                parts = key[len(self.root) + 1:].split("/")  # robot, kind, @adv, pub, zid, eid, ...
                if (len(parts) > 3 and parts[2] == "@adv" and parts[3] == "pub"
                        and parts[1] not in RESERVED_KINDS and "*" not in parts[1] and "$" not in parts[1]):
                    kinds.add(parts[1])  # (not a subscriber's token, "@adv/sub")
        except Exception:
            pass  # a closing session: nothing to ask
        return kinds

    def _history(self, robot: str, since: dict[str, tuple[int, int]]) -> None:
        queries = {kind: self._query_history(robot, kind, since.get(kind))
                   for kind in sorted(self._cached_kinds(robot) | set(since))}
        if self._closed.wait(HISTORY_RETRY_S):
            return
        for kind in sorted(self._cached_kinds(robot) - set(queries)):  # a key that appeared since
            queries[kind] = self._query_history(robot, kind, None)
        for kind, q in list(queries.items()):
            if q is not None and not q.replies and not q.full:  # nothing came: ask again
                self._query_history(robot, kind, since.get(kind))

    def _query_history(self, robot: str, kind: str, pos: tuple[int, int] | None) -> _HistoryQuery | None:
        """Ask ``robot``/``kind``'s cache for the samples from ``pos`` = (epoch, next seq) on
        (``None``: all it holds)."""
        import zenoh

        if self._closed.is_set():
            return None
        if pos is not None and not 0 <= int(pos[1]) <= 0xFFFFFFFF:
            pos = None  # past zenoh's 32-bit sample numbers: all the cache holds
        q = _HistoryQuery(pos)
        sel = f"{self.root}/{robot}/{kind}/@adv/**" + ("" if pos is None else f"?_sn={int(pos[1])}..")

        def on_reply(reply: Any) -> None:
            try:
                sample = reply.ok
            except Exception:
                return  # an error reply: nothing to recover from it
            if sample is None:
                return
            q.replies += 1
            self.history_replies += 1
            if q.replies == 1 and not q.full and not q.matches(sample):
                # another publisher session than the position's, or other numbers: all it holds
                self.history_full += 1
                self._query_history(robot, kind, None)
            self._on_sample(sample, history=True)

        try:
            self.session.get(sel, on_reply, target=zenoh.QueryTarget.ALL,
                             consolidation=zenoh.ConsolidationMode.NONE, accept_replies=zenoh.ReplyKeyExpr.ANY)
        except Exception:
            return None  # a closing session: the robot's next appearance asks again
        self.history_queries += 1
        return q

    def _on_miss(self, miss: Any) -> None:
        """zenoh could not recover ``miss.nb`` samples of one publisher (older than its cache)."""
        sid = miss.source
        where = self._sources.get((sid.eid, str(sid.zid)))
        if where is None:
            return  # a source the hub never had a sample of
        robot, kind = where
        item = (robot, kind, int(miss.nb), None, MISS, now_ns())
        if self._drain_thread is None:
            self._put(robot, item)
            return
        with self._drain_lock:  # the samples the channel holds came before the miss
            self._drain_before()
            self._put(robot, item)


    def _put(self, robot: str, item: HubItem, count: bool = True) -> None:
        """Queue ``item`` for ``robot``, blocking (in slices, so a closing hub never hangs) when full."""
        q = self._queue_for(robot)
        try:
            q.put_nowait(item)
        except queue.Full:
            t0 = time.monotonic()
            while not self._closed.is_set():
                try:
                    q.put(item, timeout=0.1)
                    break
                except queue.Full:
                    continue
            self.blocked_s += time.monotonic() - t0
        if count:
            self.received += 1

    def _put_many(self, items: dict[str, list[HubItem]], counts: int | None = None) -> None:
        """Queue each robot's ``items`` as :meth:`_put` does, in one hand-off per queue (robots of a
        merged queue share one): one lock and one wake-up of the consumer for the lot, blocking
        in slices while the queue is full. ``counts``: the messages they hold (``received``;
        default one per item)."""
        by_queue: dict[int, tuple[queue.Queue, list[HubItem]]] = {}
        for robot, its in items.items():
            q = self._queue_for(robot)
            by_queue.setdefault(id(q), (q, []))[1].extend(its)
        for q, lot in by_queue.values():
            self._hand_off(q, lot)
        self.received += sum(len(v) for v in items.values()) if counts is None else counts

    def _hand_off(self, q: queue.Queue, items: list[HubItem]) -> None:
        k = 0
        while k < len(items):
            with q.not_full:
                t0 = None
                while 0 < q.maxsize <= q._qsize() and not self._closed.is_set():
                    t0 = time.monotonic() if t0 is None else t0
                    q.not_full.wait(0.1)
                if t0 is not None:
                    self.blocked_s += time.monotonic() - t0
                if self._closed.is_set():
                    return
                room = q.maxsize - q._qsize() if q.maxsize > 0 else len(items) - k
                chunk = items[k:k + room]
                for item in chunk:
                    q._put(item)  # queue.Queue's subclass hook (what put() calls under the same lock)
                q.unfinished_tasks += len(chunk)
                q.not_empty.notify()
                k += len(chunk)

    def _on_token(self, sample: Any) -> None:
        key = str(sample.key_expr)
        robot = key[len(self.root) + 1:].partition("/")[0]
        import zenoh

        alive = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            self._alive[robot] = alive
            if alive:
                self._gone_at.pop(robot, None)
                ask = self.history and robot not in self._queried
                self._queried.add(robot)
            else:
                self._gone_at[robot] = (time.monotonic(), now_ns())
                self._queried.discard(robot)
                ask = False
        if alive:
            self._queue_for(robot)
            if ask:  # the robot's consumer asks its history, with what it has (request_history)
                self._put(robot, (robot, "", None, None, HISTORY, now_ns()), count=False)

    def _queue_for(self, robot: str) -> queue.Queue:
        q = self._queues.get(robot)
        if q is not None:
            return q
        new = False
        with self._lock:
            q = self._queues.get(robot)
            if q is None:
                if self._all is not None:
                    q = self._all
                    self._all.add_robot()
                else:
                    q = queue.Queue(self.queue_size)
                self._queues[robot] = q
                new = True
        if new:
            for fn in list(self._listeners):
                try:
                    fn(robot)
                except Exception:
                    pass
        return q

    # -- consumers ------------------------------------------------------------------
    def on_robot(self, fn: Callable[[str], None]) -> None:
        """Call ``fn(robot)`` (from a zenoh thread) for each robot seen from now on, and
        at once for those already seen."""
        with self._lock:
            self._listeners.append(fn)
            seen = list(self._queues)
        for r in seen:
            fn(r)

    def claim(self, robot: str | None) -> queue.Queue:
        """The queue of ``robot`` (``None``: every robot, merged); a robot is claimed once."""
        with self._lock:
            if robot is None:
                if self._all is None:
                    if self._claimed:
                        raise ConfigError("robots", "robots not already claimed by another source", sorted(self._claimed))
                    merged = MergedQueue(self.queue_size)
                    # robots seen before the claim: move what waits into the merged queue
                    for q in self._queues.values():
                        merged.add_robot()
                        while True:
                            try:
                                merged.put_nowait(q.get_nowait())
                            except (queue.Empty, queue.Full):
                                break
                    for r in self._queues:
                        self._queues[r] = merged
                    self._all = merged
                return self._all
            if robot in self._claimed or self._all is not None:
                raise ConfigError("robot", "a robot no other source of this hub has claimed", robot)
            self._claimed.add(robot)
            q = self._queues.get(robot)
            if q is None:
                q = queue.Queue(self.queue_size)
                self._queues[robot] = q
            return q

    def release(self, robot: str | None) -> None:
        """Give a claimed robot back.

        An empty queue is dropped (the robot's next sample makes a new one and
        tells the ``on_robot`` listeners again); a queue still holding samples
        that came after its consumer stopped stays, unclaimed, and the listeners
        are told at once, so nothing that arrived is lost.
        """
        pending: list[str] = []
        with self._lock:
            if robot is None:
                merged, self._all = self._all, None
                self._queues.clear()
                if merged is not None and not merged.empty():
                    while True:  # hand waiting samples back to per-robot queues
                        try:
                            item = merged.get_nowait()
                        except queue.Empty:
                            break
                        self._queues.setdefault(item[0], queue.Queue()).put_nowait(item)
                    pending = list(self._queues)
            else:
                self._claimed.discard(robot)
                q = self._queues.get(robot)
                if q is not None and q.empty():
                    del self._queues[robot]
                elif q is not None:
                    pending = [robot]
            listeners = list(self._listeners)
        for r in pending:
            for fn in listeners:
                try:
                    fn(r)
                except Exception:
                    pass

    def robot_state(self, robot: str) -> tuple[bool | None, tuple[float, int] | None]:
        """(alive per liveliness or ``None`` if never seen, (monotonic, wall ns) time it went away)."""
        with self._lock:
            return self._alive.get(robot), self._gone_at.get(robot)

    def close(self) -> None:
        self._closed.set()
        if self._drain_thread is not None and self._drain_thread is not threading.current_thread():
            self._drain_thread.join(5.0)  # (a channel cannot be undeclared while it is being read)
        for s in self._miss_listeners + self._subs + self._live_subs:
            try:
                s.undeclare()
            except Exception:
                pass
        self._subs, self._live_subs, self._miss_listeners = [], [], []
        with ZenohHub._registry_lock:
            for k in [k for k, v in ZenohHub._registry.items() if v is self]:
                del ZenohHub._registry[k]


def open_hub(
    robots: Sequence[str] = ("*",),
    *,
    name: str | None = None,
    zenoh_config: str | None = None,
    mode: str | None = None,
    connect: Sequence[str] | None = None,
    listen: Sequence[str] | None = None,
    root: str = KEY_ROOT,
    queue_size: int = 4096,
    history: bool = True,
) -> tuple[ZenohHub, Any]:
    """Open a session and a :class:`ZenohHub` on it (registered as ``name``).

    Returns ``(hub, session)``; close the hub, then the session.
    """
    session = open_session(zenoh_config, mode=mode, connect=connect, listen=listen)
    hub = ZenohHub(session, robots, root=root, queue_size=queue_size, history=history)
    if name:
        hub.register(name)
    return hub, session
