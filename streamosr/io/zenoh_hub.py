"""One zenoh subscriber for many robots, feeding one bounded queue per robot (:class:`ZenohHub`)."""

from __future__ import annotations

import atexit
import queue
import threading
import time
import weakref
from collections.abc import Callable, Sequence
from typing import Any

from streamosr.errors import ConfigError
from streamosr.io.zenoh_config import open_session
from streamosr.io.zenoh_keys import (
    _RESERVED_KINDS,
    KEY_ROOT,
    _now_ns,
    check_robot_expr,
)

__all__ = ["HubItem", "ZenohHub", "open_hub"]


HubItem = tuple  # (robot, kind, data, attachment bytes | None, encoding str, recv_ns)
_LIVE_HUBS: weakref.WeakSet = weakref.WeakSet()


@atexit.register
def _release_callbacks() -> None:
    """At exit, unblock zenoh callbacks waiting on a full queue (else the exit hangs)."""
    for hub in list(_LIVE_HUBS):
        hub._closed.set()


class ZenohHub:
    """One zenoh subscriber for many robots, feeding one bounded queue per robot.

    A consumer *claims* a robot (its queue) or claims every robot (one merged
    queue). Samples of a robot nobody has claimed yet wait in that robot's own
    queue and ``on_robot`` listeners are told, so a worker can start a pipeline
    for it without losing its first messages. When a queue is full the zenoh
    callback blocks (backpressure to the publisher), in slices of 0.1 s so a
    closing hub never hangs.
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
    ):
        self.session = session
        self.root = root
        self.robots = [check_robot_expr(r) for r in robots] or ["*"]
        self.queue_size = queue_size
        self._lock = threading.Lock()
        self._queues: dict[str, queue.Queue] = {}
        self._claimed: set[str] = set()
        self._all: queue.Queue | None = None
        self._listeners: list[Callable[[str], None]] = []
        self._alive: dict[str, bool] = {}
        self._gone_at: dict[str, float] = {}
        self._closed = threading.Event()
        _LIVE_HUBS.add(self)
        self.received = 0
        self.foreign = 0
        self.blocked_s = 0.0
        self._subs: list[Any] = []
        self._live_subs: list[Any] = []
        self._declare()

    def _declare(self) -> None:
        """Declare the subscribers (a hub of another key layout declares its own)."""
        self._subs = [
            self.session.declare_subscriber(f"{self.root}/{r}/*", self._on_sample) for r in self.robots
        ]
        self._live_subs = [
            self.session.liveliness().declare_subscriber(f"{self.root}/{r}/robot", self._on_token, history=True)
            for r in self.robots
        ]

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
    def _on_sample(self, sample: Any) -> None:
        key = str(sample.key_expr)
        rest = key[len(self.root) + 1:]
        robot, _, kind = rest.partition("/")
        if not robot or not kind or "/" in kind or kind in _RESERVED_KINDS:
            self.foreign += 1
            return
        att = sample.attachment
        item = (robot, kind, sample.payload.to_bytes(), att.to_bytes() if att is not None else None,
                str(sample.encoding), _now_ns())
        self._put(robot, item)

    def _put(self, robot: str, item: HubItem) -> None:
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
        self.received += 1

    def _on_token(self, sample: Any) -> None:
        key = str(sample.key_expr)
        robot = key[len(self.root) + 1:].partition("/")[0]
        import zenoh

        alive = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            self._alive[robot] = alive
            if alive:
                self._gone_at.pop(robot, None)
            else:
                self._gone_at[robot] = (time.monotonic(), _now_ns())
        if alive:
            self._queue_for(robot)

    def _queue_for(self, robot: str) -> queue.Queue:
        q = self._queues.get(robot)
        if q is not None:
            return q
        new = False
        with self._lock:
            q = self._queues.get(robot)
            if q is None:
                q = self._all if self._all is not None else queue.Queue(self.queue_size)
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
                    merged: queue.Queue = queue.Queue(self.queue_size)
                    # robots seen before the claim: move what waits into the merged queue
                    for q in self._queues.values():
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

    def robots_seen(self) -> list[str]:
        with self._lock:
            return sorted(self._queues)

    def close(self) -> None:
        self._closed.set()
        for s in self._subs + self._live_subs:
            try:
                s.undeclare()
            except Exception:
                pass
        self._subs, self._live_subs = [], []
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
) -> tuple[ZenohHub, Any]:
    """Open a session and a :class:`ZenohHub` on it (registered as ``name``).

    Returns ``(hub, session)``; close the hub, then the session.
    """
    session = open_session(zenoh_config, mode=mode, connect=connect, listen=listen)
    hub = ZenohHub(session, robots, root=root, queue_size=queue_size)
    if name:
        hub.register(name)
    return hub, session
