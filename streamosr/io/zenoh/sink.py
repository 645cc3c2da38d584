"""``zenoh-sink``: pipeline results back on ``<root>/<robot>/out/<topic>`` as JSON."""

from __future__ import annotations

import json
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
from streamosr.io.zenoh.ledger import CLOSE_FENCE_S, SNAPSHOT_FENCE_S, Ledger, fence_key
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
    is recorded (topic, log time) in that file once the router has it: a
    fence (a query after the puts, same link and priority) confirms what was
    put before it (:mod:`streamosr.io.zenoh.ledger`), after each batch and,
    waiting up to 0.1 s for it, at each snapshot; the snapshot holds the ledger's length
    and what no fence confirmed. A pipeline restored from that snapshot
    regenerates what came after it; the sink skips (and counts as
    ``deduplicated``) each message the ledger says the router had, and
    publishes the unconfirmed ones again. None is lost; one is published twice
    only if the process dies within a round trip of its put, with the same
    topic and log time (the consumer's idempotency key, with the robot and
    trial id).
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
        self._ledger = Ledger(self.ledger) if self.ledger else None
        self._again: list[list[Any]] = []  # unconfirmed before the restored snapshot: published again
        self._already: dict[tuple[str, int], int] = {}  # published after the snapshot, before the crash
        self._deduplicated = 0
        self._republished = 0
        self._routes: dict[str, tuple[int, str, str, bool]] = {}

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

    def process_batch(self, msgs: list[Message], emit: Emit) -> None:
        if self._again:
            self._publish_again()
        process = self.process
        for m in msgs:
            process(m, emit)
        if self._ledger is not None and self._session is not None:
            self._ledger.fence_async(self._session, fence_key(self.root, self._epoch))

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
        payload = msg.payload
        fast = getattr(payload, "to_json_bytes", None)  # a payload's own encoding of to_json()
        data = fast() if fast is not None else _to_json(to_jsonable(payload))
        self._put(key, topic, msg.topic, int(msg.log_time), data, lossless)

    def _put(self, key: str, topic: str, full_topic: str, log_time: int, data: bytes | str, lossless: bool) -> None:
        pub = self._publisher(key, topic)
        n = self._seq[key]
        self._seq[key] = n + 1
        pub.put(data, attachment=encode_attachment(self._epoch, n, log_time, now_ns()))
        self._published += 1
        if lossless and self._ledger is not None:
            text = data.decode() if isinstance(data, bytes) else data
            self._ledger.put(log_time, full_topic, [key, topic, full_topic, log_time, text])

    def _publish_again(self) -> None:
        """Publish what the restored snapshot held unconfirmed (the crashed run's router may not have had it)."""
        again, self._again = self._again, []
        for key, topic, full_topic, log_time, text in again:
            self._put(str(key), str(topic), str(full_topic), int(log_time), str(text), True)
            self._republished += 1

    def _fence(self, wait_s: float) -> None:
        """Wait (up to ``wait_s``) for the router to confirm what was published (a snapshot, the close)."""
        if self._ledger is not None and self._session is not None:
            try:
                self._ledger.fence(self._session, fence_key(self.root, self._epoch), wait_s)
            except Exception:  # a closed session: what is pending stays so, in the snapshot
                pass

    # -- state: where the ledger was at the snapshot ----------------------------------
    def snapshot(self) -> dict[str, Any]:
        if self._ledger is None:
            return {}
        self._fence(SNAPSHOT_FENCE_S)
        state: dict[str, Any] = {"ledger_bytes": self._ledger.size}
        unconfirmed = self._again + self._ledger.unconfirmed()
        if unconfirmed:
            state["unconfirmed"] = unconfirmed
        return state

    def restore(self, state: dict[str, Any]) -> None:
        if self._ledger is None or not state:
            return
        at = int(state.get("ledger_bytes", 0))
        self._ledger.continued = True
        self._ledger.size = at
        self._again = [list(x) for x in state.get("unconfirmed", [])]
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
        # the ledger goes on after the snapshot's part plus what the crashed run's router had
        self._ledger.size = at + len(tail)
        for _key, _topic, full_topic, log_time, _text in self._again:  # published again, not regenerated
            k = (str(full_topic), int(log_time))
            if self._already.get(k, 0) > 1:
                self._already[k] -= 1
            else:
                self._already.pop(k, None)

    def close(self) -> None:
        if self._again:
            try:
                self._publish_again()
            except Exception:  # no session to publish on: they stay unconfirmed, in the next snapshot
                pass
        self._fence(CLOSE_FENCE_S)
        if self._ledger is not None:
            self._ledger.close()
        undeclare_all(self._pubs.values())
        self._pubs.clear()
        if self._session_ref is not None:
            self._session_ref.close()
            self._session_ref = None
        self._session = None

    def stats(self) -> dict[str, Any]:
        return {"published": self._published, "skipped": self._skipped, "no_robot": self._no_robot,
                "keys": len(self._pubs), "deduplicated": self._deduplicated, "republished": self._republished,
                "unconfirmed": self._ledger.pending if self._ledger is not None else 0}

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        """A session of its own on loopback (ephemeral port), connected to nothing: puts go nowhere."""
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.testing import Case

        msgs = [Message("/decisions" if i % 2 else "/estimate/tap", i * 1000, {"i": i, "x": i / 3}) for i in range(8)]
        return Case({"robot": "contract", "listen": ["tcp/127.0.0.1:0"]}, msgs, sink=True, stateful=False)
