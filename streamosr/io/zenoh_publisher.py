"""Publish one robot's messages over zenoh: reliable, blocking, sequence-numbered (the attachment of
:mod:`streamosr.io.zenoh_keys`)."""

from __future__ import annotations

import secrets
from typing import Any

from streamosr.errors import ConfigError
from streamosr.io.zenoh_keys import (
    _RESERVED_KINDS,
    KEY_ROOT,
    _now_ns,
    check_robot_id,
    encode_attachment,
    input_key,
    robot_token_key,
)

__all__ = ["RobotPublisher", "undeclare_all"]


def undeclare_all(entities: Any) -> None:
    """Undeclare zenoh publishers/tokens at close; a session already gone is not an error."""
    for e in list(entities):
        try:
            e.undeclare()
        except Exception:
            pass


class RobotPublisher:
    """Publish one robot's messages: reliable, blocking, sequence-numbered.

    ``put(kind, data, log_time, schema=..., encoding="cdr")`` publishes ``data``
    on ``<root>/<robot>/<kind>``. The publisher's liveliness token
    ``<root>/<robot>/robot`` lives as long as it does.

    Parameters
    ----------
    session
        An open zenoh session.
    robot
        The robot id (one key chunk).
    """

    def __init__(self, session: Any, robot: str, *, root: str = KEY_ROOT, epoch: int | None = None):
        import zenoh

        self._z = zenoh
        self.session = session
        self.robot = check_robot_id(robot)
        self.root = root
        self.epoch = secrets.randbits(63) if epoch is None else int(epoch)
        self._pubs: dict[str, Any] = {}
        self._seq: dict[str, int] = {}
        self._encodings: dict[tuple[str, str], Any] = {}
        self.sent = 0
        self._token = session.liveliness().declare_token(robot_token_key(self.robot, root))

    def _publisher(self, kind: str) -> Any:
        pub = self._pubs.get(kind)
        if pub is None:
            z = self._z
            if kind in _RESERVED_KINDS or "/" in kind or not kind:
                raise ConfigError("kind", f"one key chunk other than {', '.join(_RESERVED_KINDS)}", kind)
            pub = self.session.declare_publisher(
                input_key(self.robot, kind, self.root),
                congestion_control=z.CongestionControl.BLOCK,
                reliability=z.Reliability.RELIABLE,
            )
            self._pubs[kind] = pub
            self._seq.setdefault(kind, 0)
        return pub

    def put(self, kind: str, data: bytes, log_time: int, *, schema: str = "", encoding: str = "cdr",
            seq: int | None = None) -> int:
        """Publish ``data`` on ``kind``; returns the sequence number it got.

        ``seq`` forces a sequence number (tests use it to simulate loss).
        """
        pub = self._publisher(kind)
        n = self._seq[kind] if seq is None else int(seq)
        self._seq[kind] = n + 1
        key = (encoding, schema)
        enc = self._encodings.get(key)
        if enc is None:
            base = self._z.Encoding.APPLICATION_JSON if encoding == "json" else (
                self._z.Encoding.APPLICATION_CDR if encoding == "cdr" else self._z.Encoding(encoding))
            enc = base.with_schema(schema) if schema else base
            self._encodings[key] = enc
        pub.put(data, encoding=enc, attachment=encode_attachment(self.epoch, n, int(log_time), _now_ns()))
        self.sent += 1
        return n

    def close(self) -> None:
        """Undeclare the publishers and the liveliness token (the session stays open)."""
        undeclare_all(self._pubs.values())
        self._pubs.clear()
        try:
            self._token.undeclare()
        except Exception:
            pass


# -- hub: one subscriber, a bounded queue per robot ---------------------------------
