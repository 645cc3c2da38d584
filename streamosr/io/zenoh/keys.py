"""Key expressions, the per-put attachment and the stream markers of streamosr's zenoh layout.

Robots publish under ``streamosr/<robot>/<kind>``; results go under
``streamosr/<robot>/out/...`` (``docs/LIVE.md``). Every put carries an
attachment: version, publisher epoch, per-key sequence number, log time and
publication wall time (33 bytes, version 1), and, from version 2 (41 bytes), the
robot-wide publication order (one counter over every key of the publisher, from 0),
which lets a subscriber put samples recovered from several keys' caches back in the
order the robot published them.

>>> decode_attachment(encode_attachment(7, 3, 10, 20)).seq
3
>>> a = encode_attachment(7, 3, 10, 20, order=12)
>>> len(a), decode_attachment(a).seq, attachment_order(a)
(41, 3, 12)
>>> input_key("arm-1", "force")
'streamosr/arm-1/force'
"""

from __future__ import annotations

import os
import re
import secrets
import socket
import struct
import time
from typing import NamedTuple

from streamosr.errors import ConfigError

KEY_ROOT = "streamosr"

_ATT = struct.Struct("<BQQqq")
ATTACHMENT_SIZE = _ATT.size
_ATT_VERSION = 1
_ATT2 = struct.Struct("<BQQqqQ")
ATTACHMENT_V2_SIZE = _ATT2.size
_PUB_NS = struct.Struct("<q")  # at byte 25 of both versions
ROBOT_RE = re.compile(r"^[A-Za-z0-9.-][A-Za-z0-9_.-]*$")
_ROBOT_EXPR_RE = re.compile(r"^(\*|\*\*|(?:[A-Za-z0-9_.-]|\$\*)+)$")
RESERVED_KINDS = ("out", "robot", "pipeline", "cmd")


class Attachment(NamedTuple):
    """What every streamosr put carries besides its payload."""

    epoch: int
    seq: int
    log_time: int
    pub_ns: int


def encode_attachment(epoch: int, seq: int, log_time: int, pub_ns: int, order: int | None = None) -> bytes:
    """The attachment bytes: 33 (version 1), or 41 (version 2) with the robot-wide ``order``."""
    if order is None:
        return _ATT.pack(_ATT_VERSION, epoch, seq, log_time, pub_ns)
    return _ATT2.pack(2, epoch, seq, log_time, pub_ns, order)


def attachment_pub_ns(data: bytes | None) -> int | None:
    """The publisher's wall clock (ns) at the put of an attachment of ours, else ``None``
    (cheap: no validation beyond the size; :func:`decode_attachment` checks).

    >>> attachment_pub_ns(encode_attachment(1, 2, 3, 44, 5)), attachment_pub_ns(b"x")
    (44, None)
    """
    if data is not None and len(data) in (ATTACHMENT_SIZE, ATTACHMENT_V2_SIZE):
        return _PUB_NS.unpack_from(data, 25)[0]
    return None


def attachment_order(data: bytes | None) -> int | None:
    """The robot-wide publication order of a version-2 attachment, else ``None``."""
    if data is not None and len(data) == ATTACHMENT_V2_SIZE and data[0] == 2:
        return int.from_bytes(data[33:41], "little")
    return None


def decode_attachment(data: bytes | None) -> Attachment:
    """Inverse of :func:`encode_attachment`; ``ValueError`` says what is wrong.

    >>> decode_attachment(b"x")
    Traceback (most recent call last):
    ...
    ValueError: attachment has 1 bytes, expected 33 (streamosr v1) or 41 (v2)
    """
    if data is None:
        raise ValueError("no attachment (expected 33 bytes: version, epoch, seq, log time, publication time)")
    n = len(data)
    if n != ATTACHMENT_SIZE and n != ATTACHMENT_V2_SIZE:
        raise ValueError(f"attachment has {n} bytes, expected {ATTACHMENT_SIZE} (streamosr v1) "
                         f"or {ATTACHMENT_V2_SIZE} (v2)")
    version, epoch, seq, log_time, pub = _ATT.unpack_from(data)
    if version != (_ATT_VERSION if n == ATTACHMENT_SIZE else 2):
        raise ValueError(f"attachment version {version}, expected {_ATT_VERSION if n == ATTACHMENT_SIZE else 2} "
                         f"for {n} bytes")
    return Attachment(epoch, seq, log_time, pub)


def check_robot_id(robot: str, setting: str = "robot") -> str:
    """``robot`` if it is a valid robot id (one key chunk), else :class:`ConfigError`."""
    if not isinstance(robot, str) or not ROBOT_RE.match(robot) or robot in ("_workers",):
        raise ConfigError(
            setting, "one key chunk of letters, digits, '_', '-', '.' (not starting with '_')", robot
        )
    return robot


def check_robot_expr(expr: str) -> str:
    if not isinstance(expr, str) or not _ROBOT_EXPR_RE.match(expr):
        raise ConfigError(
            "robots", "robot-id key expressions such as '*', 'arm-3' or 'lab-a-$*' (one key chunk each)", expr
        )
    return "*" if expr == "**" else expr


def input_key(robot: str, kind: str, root: str = KEY_ROOT) -> str:
    """``<root>/<robot>/<kind>``.

    >>> input_key("arm-3", "force")
    'streamosr/arm-3/force'
    """
    return f"{root}/{robot}/{kind}"


def output_key(robot: str, topic: str, root: str = KEY_ROOT) -> str:
    """``<root>/<robot>/out/<topic without its leading slash>``.

    >>> output_key("arm-3", "/estimate/tap")
    'streamosr/arm-3/out/estimate/tap'
    """
    path = "/".join(p for p in topic.split("/") if p)
    return f"{root}/{robot}/out/{path or 'root'}"


def command_key(robot: str, command: str, root: str = KEY_ROOT) -> str:
    """``<root>/<robot>/cmd/<command>``: commands *to* the pipeline serving ``robot``
    (two chunks after the robot, so never taken for a robot's input kind).

    >>> command_key("arm-3", "label")
    'streamosr/arm-3/cmd/label'
    """
    return f"{root}/{robot}/cmd/{command}"


def robot_token_key(robot: str, root: str = KEY_ROOT) -> str:
    """Liveliness key of a robot's publisher."""
    return f"{root}/{robot}/robot"


def pipeline_token_key(robot: str | None, pipeline_id: str, root: str = KEY_ROOT) -> str:
    """Liveliness key of a pipeline serving ``robot`` (``None``: a wildcard)."""
    return f"{root}/{robot}/pipeline/{pipeline_id}" if robot else f"{root}/_workers/{pipeline_id}"


def now_ns() -> int:
    return time.time_ns()


def default_id(step: str) -> str:
    host = re.sub(r"[^A-Za-z0-9_.-]", "-", socket.gethostname()) or "host"
    return f"{host}-{os.getpid()}-{step or 'zenoh'}-{secrets.token_hex(2)}"
