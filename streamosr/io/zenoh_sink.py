"""``zenoh-sink``: pipeline results back on ``<root>/<robot>/out/<topic>`` as JSON."""

from __future__ import annotations

import json
import secrets
from typing import Any

from streamosr.io.payload import to_jsonable
from streamosr.io.zenoh_config import ZENOH_SETTINGS, session_args, shared_session
from streamosr.io.zenoh_hub import ZenohHub
from streamosr.io.zenoh_keys import (
    _ROBOT_RE,
    _now_ns,
    check_robot_id,
    encode_attachment,
    output_key,
)
from streamosr.io.zenoh_publisher import undeclare_all
from streamosr.message import Message
from streamosr.operator import Emit, Param, Sink

__all__ = ["ZenohSink"]


class ZenohSink(Sink):
    """Publish messages as JSON under ``<root>/<robot>/out/<topic>``.

    The payload is the message payload as JSON (``to_json()`` when it has
    one); the attachment is the streamosr attachment (sequence per key, the
    message's log time, the publication time). Topics in ``lossless`` (by
    prefix) are published reliable and blocking; the rest (running estimates)
    drop under congestion rather than stall the pipeline. With ``robot``
    empty, the robot is the first chunk of each topic (``/arm-3/decisions``).
    """

    name = "zenoh-sink"
    params = {
        "robot": Param(str, "", doc="the robot these results are about; empty: first topic chunk"),
        "topics": Param(list, [], items=str, doc="only these topics, by prefix (empty: all)"),
        "lossless": Param(list, ["/decisions", "/metrics", "/trial", "/features"], items=str,
                          doc="topic prefixes published reliable + blocking; others may drop under congestion"),
        "hub": Param(str, "", doc="name of a ZenohHub of this process whose session to use"),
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

    def process(self, msg: Message, emit: Emit) -> None:
        topic = msg.topic
        if self.topics and not any(topic.startswith(p) for p in self.topics):
            self._skipped += 1
            return
        robot = self.robot
        if not robot:
            parts = [p for p in topic.split("/") if p]
            if len(parts) < 2 or not _ROBOT_RE.match(parts[0]):
                self._no_robot += 1
                return
            robot, topic = parts[0], "/" + "/".join(parts[1:])
        key = output_key(robot, topic, self.root)
        pub = self._publisher(key, topic)
        n = self._seq[key]
        self._seq[key] = n + 1
        data = json.dumps(to_jsonable(msg.payload), separators=(",", ":"))
        pub.put(data, attachment=encode_attachment(self._epoch, n, int(msg.log_time), _now_ns()))
        self._published += 1

    def close(self) -> None:
        undeclare_all(self._pubs.values())
        self._pubs.clear()
        if self._session_ref is not None:
            self._session_ref.close()
            self._session_ref = None
        self._session = None

    def stats(self) -> dict[str, Any]:
        return {"published": self._published, "skipped": self._skipped, "no_robot": self._no_robot,
                "keys": len(self._pubs)}

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        """A session of its own on loopback (ephemeral port), connected to nothing: puts go nowhere."""
        from streamosr.testing import Case

        msgs = [Message("/decisions" if i % 2 else "/estimate/tap", i * 1000, {"i": i, "x": i / 3}) for i in range(8)]
        return Case({"robot": "contract", "listen": ["tcp/127.0.0.1:0"]}, msgs, sink=True, stateful=False)
