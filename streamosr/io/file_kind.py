"""What kind of bag a path holds, told from its first bytes (never from its name).

A file is an **MCAP** file (``\\x89MCAP0\\r\\n``: a recording of ours or a ROS 2 bag's
storage file), an **SQLite** database (``SQLite format 3\\0``: a ROS 2 bag's sqlite3
storage file, ``.db3``) or a **ROS 1 bag** (``#ROSBAG V2.0\\n``); a folder is a rosbag2
bag when it holds a ``metadata.yaml`` (whose ``storage_identifier`` names its storage).
Anything else is not a bag, and is called that: :func:`require_bag_file` names the path
and what it starts with, so a text file or random bytes are never reported as a damaged
MCAP file.

>>> import os, tempfile
>>> path = os.path.join(tempfile.mkdtemp(), "notes.bag")
>>> _ = open(path, "w").write("hello, not a bag")
>>> sniff(path)
''
>>> require_bag_file(path)
Traceback (most recent call last):
...
streamosr.errors.UserError: not a bag or MCAP file: ... starts with 'hello, not a bag' (text); expected ...
"""

from __future__ import annotations

from pathlib import Path

from streamosr.errors import UserError

__all__ = ["KIND_NAMES", "MAGIC", "describe_head", "require_bag_file", "sniff", "sniff_bytes"]

#: the first bytes of each kind of file read
MAGIC: dict[str, bytes] = {
    "mcap": b"\x89MCAP0\r\n",
    "sqlite3": b"SQLite format 3\x00",
    "ros1": b"#ROSBAG V2.0\n",
}

#: each kind in words
KIND_NAMES: dict[str, str] = {
    "mcap": "an MCAP file",
    "sqlite3": "an SQLite file (a ROS 2 bag's sqlite3 storage)",
    "ros1": "a ROS 1 bag",
}

_HEAD = 16


def sniff_bytes(head: bytes) -> str:
    """The kind of file that starts with ``head``: ``mcap``, ``sqlite3``, ``ros1`` or ``''``.

    >>> sniff_bytes(b"#ROSBAG V2.0\\nE"), sniff_bytes(b"SQLite format 3\\x00..."), sniff_bytes(b"PK\\x03\\x04")
    ('ros1', 'sqlite3', '')
    """
    for kind, magic in MAGIC.items():
        if head.startswith(magic):
            return kind
    return ""


def _head(path: str | Path, n: int = _HEAD) -> bytes:
    with open(path, "rb") as f:
        return f.read(n)


def sniff(path: str | Path) -> str:
    """The kind of the file at ``path`` from its magic (``''``: none of them, or unreadable)."""
    try:
        return sniff_bytes(_head(path))
    except OSError:
        return ""


def describe_head(head: bytes) -> str:
    """What a file's first bytes look like, for a refusal: text quoted, bytes in hex.

    >>> describe_head(b""), describe_head(b"\\x00\\x01\\xfe"), describe_head(b"a,b,c\\n1,2,3")
    ('nothing (an empty file)', 'bytes 00 01 fe (binary)', "'a,b,c' (text)")
    """
    if not head:
        return "nothing (an empty file)"
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        text = ""
    if text and all(c.isprintable() or c in "\r\n\t" for c in text):
        first = text.splitlines()[0] if text.splitlines() else text
        return f"{first[:40]!r} (text)"
    return f"bytes {head[:8].hex(' ')} (binary)"


def require_bag_file(path: str | Path) -> str:
    """The kind of the bag file at ``path``; :class:`UserError` if it is none of them.

    The message is ``not a bag or MCAP file: PATH starts with ...``.
    """
    try:
        head = _head(path)
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror or exc})") from None
    kind = sniff_bytes(head)
    if not kind:
        raise UserError(f"not a bag or MCAP file: {path} starts with {describe_head(head)}; "
                        "expected an MCAP file, a ROS 2 sqlite3 .db3 or a ROS 1 .bag")
    return kind
