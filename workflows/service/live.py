"""The recogniser service's live side: zenoh subscribers, the active / standby roles, publishing.

The rules are in :mod:`streamosr_haptics.workflows.service.command` (the command) and
docs/LIVE.md; the order in :mod:`~streamosr_haptics.workflows.service.order`; the pipeline in
:mod:`~streamosr_haptics.workflows.service.core`. Zenoh callbacks only queue what came; one thread
(the caller of :meth:`RecogniserService.run`) applies it, decides and publishes.
"""

from __future__ import annotations

import json
import os
import queue
import re
import secrets
import socket
import threading
import time
from pathlib import Path
from typing import Any

from streamosr.errors import DataError, UserError
from streamosr.io.zenoh.config import in_arrival_order, session_args, shared_session
from streamosr.io.zenoh.keys import KEY_ROOT, check_robot_expr, check_robot_id, decode_attachment
from streamosr.io.zenoh.publisher import undeclare_all
from streamosr.message import Message
from streamosr.registry import resolve
from streamosr.state import load_state
from streamosr_haptics.workflows.commands.label import LiveLabels
from streamosr_haptics.workflows.service.core import RESULT_TOPICS, SERVICE_SPEC, ServiceCore
from streamosr_haptics.workflows.service.rows import row_from_json

__all__ = ["RecogniserService"]


def _default_id() -> str:
    host = re.sub(r"[^A-Za-z0-9_.-]", "-", socket.gethostname()) or "host"
    return f"{host}-{os.getpid()}-{secrets.token_hex(2)}"


class RecogniserService:
    """The lab-wide recogniser (see :mod:`streamosr_haptics.workflows.service.command`).

    Parameters
    ----------
    train_features
        Features CSV the recogniser starts from (when there is no saved state).
    robots
        Robot-id key expressions whose rows this service takes (``'*'``: all).
    session
        ``config_file``, ``mode``, ``connect``, ``listen`` of the zenoh session.
    state_dir
        Where the state is saved (``recogniser-<group>.npz``) and resumed from.
    group
        Services of one group share one active role: the first is active, the others standbys.
    progress
        Output topics (under ``<root>/<robot>/out/``) whose log times advance a robot's
        watermark, besides its feature rows: ``trial/end`` (default; one per trial) or
        ``estimate/**`` too (one per 10 ms: lower latency, more messages).
    settle_s
        At start, how long to listen for an active service of the group before taking the role.
    """

    def __init__(self, *, train_features: str | None, spec: str = SERVICE_SPEC, robots: list[str] | None = None,
                 session: dict[str, Any] | None = None, overrides: list[str] | None = None,
                 state_dir: str | None = None, group: str = "lab", service_id: str | None = None,
                 root: str = KEY_ROOT, progress: list[str] | None = None, exit_when_done: bool = False,
                 expect_robots: int = 1, exit_grace_s: float = 1.0, max_wait_s: float = 0.0,
                 settle_s: float = 1.0):
        if train_features and not Path(train_features).is_file():
            raise UserError(f"--train-features {train_features}: no such file")
        self.robots = [check_robot_expr(r) for r in (robots or ["*"])]
        self.group = check_robot_id(group, "--group")
        self.service_id = check_robot_id(service_id or _default_id(), "--service-id")
        self.session_kw = dict(session or {})
        self.root = root
        self.progress = list(progress if progress is not None else ["trial/end"])
        self.state_dir = state_dir
        state_path = str(Path(state_dir) / f"recogniser-{self.group}.npz") if state_dir else None
        self.core = ServiceCore(spec, train_features=train_features, overrides=overrides, state_path=state_path)
        self.exit_when_done = exit_when_done
        self.expect_robots = expect_robots
        self.exit_grace_s = exit_grace_s
        self.max_wait_s = max_wait_s
        self.settle_s = settle_s
        self.role = "starting"
        self.takeovers = 0
        self.published = 0
        self.published_index = -1  # the largest decision / rejected-row index seen on the results topics
        self.seen: set[str] = set()
        self._q: queue.Queue = queue.Queue(maxsize=65536)
        self._stop = threading.Event()
        self.stopped_by_user = 0
        self._sink: Any = None

    # -- zenoh callbacks (zenoh threads): only queue what came ------------------------------
    def _robot_of(self, key: str) -> str:
        return key.split("/")[len(self.root.split("/"))]

    def _put(self, item: tuple) -> None:
        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=0.1)
                return
            except queue.Full:
                continue

    def _on_row(self, sample: Any) -> None:
        self._put(("row", str(sample.key_expr), sample.payload.to_bytes(), _att_bytes(sample)))

    def _on_progress(self, sample: Any) -> None:
        self._put(("mark", str(sample.key_expr), b"", _att_bytes(sample)))

    def _on_result(self, sample: Any) -> None:
        self._put(("result", str(sample.key_expr), sample.payload.to_bytes(), b""))

    def _on_pipeline(self, sample: Any) -> None:
        import zenoh

        self._put(("alive", str(sample.key_expr), b"", sample.kind == zenoh.SampleKind.PUT))

    def _on_active(self, sample: Any) -> None:
        import zenoh

        self._put(("active", str(sample.key_expr), b"", sample.kind == zenoh.SampleKind.PUT))

    # -- what came, in the service's thread ----------------------------------------------
    def _apply(self, item: tuple, now: float) -> None:
        kind, key, data, extra = item
        order = self.core.feed.order
        if kind == "alive":
            robot = self._robot_of(key)
            self.seen.add(robot)
            order.set_alive(robot, bool(extra), now)
        elif kind == "active":
            self._actives[key] = bool(extra)
        elif kind == "result":
            try:
                index = int(json.loads(data).get("index", -1))
            except (ValueError, AttributeError, TypeError):
                return
            self.published_index = max(self.published_index, index)
        else:
            robot = self._robot_of(key)
            try:
                log_time = decode_attachment(extra).log_time
            except ValueError as exc:
                self.core.bad_rows += kind == "row"
                self.core.errors = (self.core.errors + [f"{key}: {exc}"])[-5:]
                return
            if kind == "mark":
                order.mark(robot, log_time, now)
                return
            try:
                row = json.loads(data)
                row_from_json(row, log_time=log_time, where=key)  # checked on arrival: never ordered if bad
            except (ValueError, DataError) as exc:
                self.core.bad_rows += 1
                self.core.errors = (self.core.errors + [f"{key}: {exc}"])[-5:]
                return
            self.seen.add(robot)
            if order.add(robot, log_time, row, now) != "duplicate":
                self._dirty = True

    def _publish(self, robot: str, m: Message) -> None:
        if not m.topic.startswith(RESULT_TOPICS):
            return
        self._sink.process(Message(f"/{robot}{m.topic}", m.log_time, m.payload), lambda _m: None)
        self.published += 1

    def _apply_labels(self) -> None:
        """Label commands (``<root>/<robot>/cmd/label``, as the per-robot worker takes them) applied
        to the shared recogniser between rows; the outcome is published under that robot."""
        if self._labels is None:
            self._labels = LiveLabels(self._session, self.robots, self.root)
        for robot in sorted(self.seen):
            if self._labels.apply(robot, self.core.runner):
                outs, self.core.collect.messages = self.core.collect.messages, []
                for m in outs:
                    self._publish(robot, m)
                self._dirty = True

    def _decide(self, now: float) -> None:
        self._apply_labels()
        order = self.core.feed.order
        rows = order.take_late() + order.release(now, expect=self.expect_robots)
        if rows:
            self.core.decide(rows, self._publish, silent_upto=self.published_index)
            self._dirty = True
        if self._dirty:
            self.core.save()
            self._dirty = False

    # -- roles -------------------------------------------------------------------------------
    def _role_key(self, role: str, sid: str | None = None) -> str:
        return f"{self.root}/_recogniser/{self.group}/{role}/{sid or self.service_id}"

    def _others_active(self) -> bool:
        return any(alive and not k.endswith("/" + self.service_id) for k, alive in self._actives.items())

    def _elected(self, session: Any) -> bool:
        """Whether this standby is the one to take over: the smallest standby id alive."""
        ids = [str(r.ok.key_expr).rsplit("/", 1)[-1] for r in
               session.liveliness().get(self._role_key("standby", "*"), timeout=1.0) if r.ok is not None]
        return not ids or min(ids) >= self.service_id

    def _take_over(self) -> None:
        """Become active: the saved state (if any) plus what this standby saw since."""
        view = self.core.feed.order
        path = self.core.state_path
        if path and Path(path).exists():
            self.core.restore(load_state(path))
            self.core.feed.order.merge(view)
        self.role = "active"
        self.takeovers += 1
        self._dirty = True

    # -- run -----------------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop.set()

    def _done(self, now: float, since: list[float | None]) -> bool:
        order = self.core.feed.order
        idle = (len(self.seen) >= self.expect_robots and not order.alive() and not order.pending
                and not order.lingering(now) and self._q.empty())
        if not idle:
            since[0] = None
            return False
        since[0] = now if since[0] is None else since[0]
        return now - since[0] >= self.exit_grace_s

    def run(self, ready: threading.Event | None = None) -> dict[str, Any]:
        """Serve until stopped (or done, with ``exit_when_done``); returns a summary."""
        kw = self.session_kw
        self._sink = resolve("zenoh-sink").build("publish", {
            "root": self.root, "zenoh_config": kw.get("config_file") or "",
            "mode": kw.get("mode") or "", "connect": list(kw.get("connect") or []),
            "listen": list(kw.get("listen") or [])})
        ref = shared_session(self._sink.zenoh_config or None, **session_args(self._sink))
        session = self._session = ref.session
        self._labels: Any = None  # label commands: taken only while active (a standby would replay stale ones)
        self._actives: dict[str, bool] = {}
        self._dirty = False
        t0 = time.monotonic()
        entities: list[Any] = []
        token: Any = None
        try:
            self.core.start()
            out = f"{self.root}/{{}}/out"
            # every callback on zenoh's receive thread, in arrival order: a worker's progress marks
            # (trial ends) follow its feature rows on the wire, and RowOrder's watermark needs them
            # to reach the queue in that order (zenoh-python's default runs each subscriber's
            # callback in a thread of its own, which lets a mark overtake the row before it)
            sub = session.declare_subscriber
            for expr in self.robots:
                entities.append(sub(f"{out.format(expr)}/features", in_arrival_order(self._on_row)))
                for p in self.progress:
                    entities.append(sub(f"{out.format(expr)}/{p}", in_arrival_order(self._on_progress)))
                for topic in ("decisions", "recognition/rejected"):
                    entities.append(sub(f"{out.format(expr)}/{topic}", in_arrival_order(self._on_result)))
                entities.append(session.liveliness().declare_subscriber(
                    f"{self.root}/{expr}/pipeline/*", in_arrival_order(self._on_pipeline), history=True))
            entities.append(session.liveliness().declare_subscriber(
                self._role_key("active", "*"), in_arrival_order(self._on_active), history=True))
            for r in session.liveliness().get(self._role_key("active", "*"), timeout=1.0):
                if r.ok is not None:
                    self._actives[str(r.ok.key_expr)] = True
            settle = time.monotonic() + self.settle_s  # the subscriber's history may come later than the get
            while not self._others_active() and time.monotonic() < settle:
                try:
                    self._apply(self._q.get(timeout=0.05), time.monotonic())
                except queue.Empty:
                    pass
            self.role = "standby" if self._others_active() else "active"
            token = session.liveliness().declare_token(self._role_key(self.role))
            if ready is not None:
                ready.set()
            since: list[float | None] = [None]
            next_forget = time.monotonic()
            while not self._stop.is_set():
                try:
                    items = [self._q.get(timeout=0.05)]
                except queue.Empty:
                    items = []
                while len(items) < 4096:
                    try:
                        items.append(self._q.get_nowait())
                    except queue.Empty:
                        break
                now = time.monotonic()
                for item in items:
                    self._apply(item, now)
                if self.role == "standby" and not self._others_active() and self._elected(session):
                    self._take_over()
                    token.undeclare()
                    token = session.liveliness().declare_token(self._role_key("active"))
                if self.role == "active":
                    self._decide(now)
                elif now >= next_forget:  # a standby releases nothing: its view is cut to the horizon here
                    next_forget = now + 1.0
                    self.core.feed.order.forget()
                if self.exit_when_done and self._done(now, since):
                    break
                if self.max_wait_s and not self.seen and now - t0 > self.max_wait_s:
                    break
        finally:
            self._stop.set()
            undeclare_all(entities + ([token] if token is not None else []))
            if self._labels is not None:
                self._labels.close()
            self.core.close()
            self._sink.close()
            ref.close()
        return self.summary(time.monotonic() - t0)

    def summary(self, wall_s: float) -> dict[str, Any]:
        return {"service": self.service_id, "group": self.group, "role": self.role, "takeovers": self.takeovers,
                "robots": sorted(self.seen), "published": self.published, "wall_s": wall_s,
                "resumed": self.core.resumed, "nice": os.getpriority(os.PRIO_PROCESS, 0), **self.core.stats()}


def _att_bytes(sample: Any) -> bytes | None:
    att = sample.attachment
    return None if att is None else att.to_bytes()
