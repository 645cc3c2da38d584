"""``zenoh-sink``: pipeline results back on ``<root>/<robot>/out/<topic>`` as JSON."""

from __future__ import annotations

import json
import os
import secrets
from typing import Any

from streamosr.io.payload import to_jsonable
from streamosr.io.zenoh.config import ZENOH_SETTINGS, session_args, shared_session
from streamosr.io.zenoh.hub import ZenohHub
from streamosr.io.zenoh.keys import (
    ROBOT_RE,
    check_robot_id,
    encode_attachment,
    now_ns,
    output_key,
)
from streamosr.io.zenoh.publisher import undeclare_all
from streamosr.message import Message
from streamosr.operator import Emit, Param, Sink

#: ``json.dumps(obj, separators=(",", ":"))`` without building an encoder at every call
_to_json = json.JSONEncoder(separators=(",", ":")).encode

__all__ = ["ZenohSink"]


class ZenohSink(Sink):
    """Publish messages as JSON under ``<root>/<robot>/out/<topic>``.

    The payload is the message payload as JSON (``to_json()`` when it has
    one; a payload with a ``to_json_bytes()`` method gives those bytes itself, which must be
    what the generic encoding of ``to_json()`` gives: a hot path's shortcut); the attachment is the streamosr attachment (sequence per key, the
    message's log time, the publication time). Topics in ``lossless`` (by
    prefix) are published reliable and blocking; the rest (running estimates)
    drop under congestion rather than stall the pipeline. With ``robot``
    empty, the robot is the first chunk of each topic (``/arm-3/decisions``).

    Exactly once across crashes: with ``ledger`` set, every lossless message
    is appended (topic, log time) to that file right after its put (one
    unbuffered write: a killed process loses none), and the sink's snapshot
    holds the ledger's length. A pipeline restored from that snapshot
    regenerates what came after it; the sink skips (and counts as
    ``deduplicated``) each message the ledger says was already published
    after the snapshot. A message is published twice only if the process dies
    between the put and the ledger write; it then carries the same topic and
    log time (the consumer's idempotency key, with the robot and trial id).
    """

    name = "zenoh-sink"
    params = {
        "robot": Param(str, "", doc="the robot these results are about; empty: first topic chunk"),
        "topics": Param(list, [], items=str, doc="only these topics, by prefix (empty: all)"),
        "lossless": Param(list, ["/decisions", "/metrics", "/trial", "/features"], items=str,
                          doc="topic prefixes published reliable + blocking; others may drop under congestion"),
        "hub": Param(str, "", doc="name of a ZenohHub of this process whose session to use"),
        "ledger": Param(str, "", path=True, doc="file of what was published (lossless topics), so a pipeline "
                        "restored from a snapshot does not publish it again; empty: none"),
        **ZENOH_SETTINGS,
    }

    def validate(self) -> None:
        if self.robot:
            check_robot_id(self.robot)

    def setup(self) -> None:
        self._session_ref: Any = None
        self._session: Any = None
        self._pubs: dict[str, Any] = {}
        self._seq: dict[str, int] = {}
        self._epoch = secrets.randbits(63)
        self._published = 0
        self._skipped = 0
        self._no_robot = 0
        self._ledger_fd: int | None = None
        self._ledger_bytes = 0
        self._ledger_from: int | None = None  # restored: continue the file from here
        self._already: dict[tuple[str, int], int] = {}  # published after the snapshot, before the crash
        self._deduplicated = 0
        self._routes: dict[str, tuple[int, str, str, bool]] = {}

    def _ledger_write(self, line: bytes) -> None:
        if self._ledger_fd is None:
            os.makedirs(os.path.dirname(os.path.abspath(self.ledger)), exist_ok=True)
            self._ledger_fd = os.open(self.ledger, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
            if self._ledger_from is None:  # a fresh pipeline: nothing of an older ledger applies
                os.ftruncate(self._ledger_fd, 0)
                self._ledger_bytes = 0
        os.write(self._ledger_fd, line)
        self._ledger_bytes += len(line)

    def _open(self) -> Any:
        if self._session is None:
            if self.hub:
                self._session = ZenohHub.named(self.hub).session
            else:
                self._session_ref = shared_session(self.zenoh_config or None, **session_args(self))
                self._session = self._session_ref.session
        return self._session

    def _publisher(self, key: str, topic: str) -> Any:
        pub = self._pubs.get(key)
        if pub is None:
            import zenoh

            block = any(topic.startswith(p) for p in self.lossless)
            pub = self._open().declare_publisher(
                key,
                encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP,
                reliability=zenoh.Reliability.RELIABLE,
            )
            self._pubs[key] = pub
            self._seq[key] = 0
        return pub

    def _route(self, topic: str) -> tuple[int, str, str, bool]:
        """Where messages of ``topic`` go, worked out once per topic: (0 publish, 1 not one of
        ``topics``, 2 no robot; the key; the robot's topic; whether it is ledgered)."""
        r = self._routes.get(topic)
        if r is not None:
            return r
        robot, sub = self.robot, topic
        if self.topics and not any(topic.startswith(p) for p in self.topics):
            r = (1, "", topic, False)
        else:
            if not robot:
                parts = [p for p in topic.split("/") if p]
                if len(parts) < 2 or not ROBOT_RE.match(parts[0]):
                    r = (2, "", topic, False)
                else:
                    robot, sub = parts[0], "/" + "/".join(parts[1:])
            if r is None:
                r = (0, output_key(robot, sub, self.root), sub,
                     bool(self.ledger) and any(sub.startswith(p) for p in self.lossless))
        if len(self._routes) < 4096:  # topics are few; a stream of distinct ones is not cached
            self._routes[topic] = r
        return r

    def process(self, msg: Message, emit: Emit) -> None:
        what, key, topic, lossless = self._route(msg.topic)
        if what:
            if what == 1:
                self._skipped += 1
            else:
                self._no_robot += 1
            return
        if lossless and self._already:
            k = (msg.topic, int(msg.log_time))
            left = self._already.get(k, 0)
            if left:  # published before the crash, after the restored snapshot
                if left == 1:
                    del self._already[k]
                else:
                    self._already[k] = left - 1
                self._deduplicated += 1
                return
        pub = self._publisher(key, topic)
        n = self._seq[key]
        self._seq[key] = n + 1
        payload = msg.payload
        fast = getattr(payload, "to_json_bytes", None)  # a payload's own encoding of to_json()
        data = fast() if fast is not None else _to_json(to_jsonable(payload))
        pub.put(data, attachment=encode_attachment(self._epoch, n, int(msg.log_time), now_ns()))
        self._published += 1
        if lossless:
            self._ledger_write(f"{int(msg.log_time)}\t{msg.topic}\n".encode())

    # -- state: where the ledger was at the snapshot ----------------------------------
    def snapshot(self) -> dict[str, Any]:
        return {"ledger_bytes": self._ledger_bytes} if self.ledger else {}

    def restore(self, state: dict[str, Any]) -> None:
        if not self.ledger or not state:
            return
        at = int(state.get("ledger_bytes", 0))
        self._ledger_from = self._ledger_bytes = at
        self._already = {}
        try:
            with open(self.ledger, "rb") as f:
                f.seek(at)
                tail = f.read()
        except FileNotFoundError:
            return
        for line in tail.decode("utf-8", "replace").splitlines():
            t, _, topic = line.partition("\t")
            if topic and t.lstrip("-").isdigit():
                k = (topic, int(t))
                self._already[k] = self._already.get(k, 0) + 1
        # the ledger goes on after the snapshot's part plus what the crashed run published
        self._ledger_bytes = at + len(tail)

    def close(self) -> None:
        if self._ledger_fd is not None:
            os.close(self._ledger_fd)
            self._ledger_fd = None
        undeclare_all(self._pubs.values())
        self._pubs.clear()
        if self._session_ref is not None:
            self._session_ref.close()
            self._session_ref = None
        self._session = None

    def stats(self) -> dict[str, Any]:
        return {"published": self._published, "skipped": self._skipped, "no_robot": self._no_robot,
                "keys": len(self._pubs), "deduplicated": self._deduplicated}

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        """A session of its own on loopback (ephemeral port), connected to nothing: puts go nowhere."""
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.testing import Case

        msgs = [Message("/decisions" if i % 2 else "/estimate/tap", i * 1000, {"i": i, "x": i / 3}) for i in range(8)]
        return Case({"robot": "contract", "listen": ["tcp/127.0.0.1:0"]}, msgs, sink=True, stateful=False)
