"""``convert --repair``: a finished bag written from everything an unfinished (or damaged) one holds.

:func:`repair` replays the bag with ``rosbag-source`` (an unfinished MCAP file read as a stream:
:mod:`streamosr.io.rosbag.unfinished`) and writes every complete message, in log-time order, with
rosbags' own writer (``rosbags.rosbag2.Writer``, MCAP storage): the result has an MCAP summary and
chunk index and a ``metadata.yaml``, so ROS tools (``ros2 bag info``, rosbags' ``AnyReader``) open it.

Tests: ``tests/ros2/test_cut_bags.py`` (cut copies of a rosbags-written bag, repaired and read
back with rosbags' ``AnyReader``).

>>> repair("/nonexistent", "/nonexistent-fixed")
Traceback (most recent call last):
...
streamosr.errors.UserError: step 'rosbag-source': /nonexistent: no such file or folder
"""

from __future__ import annotations

import heapq
import os
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.errors import WriterError

from streamosr.errors import UserError
from streamosr.io.rosbag.source import RosbagSource

__all__ = ["repair"]


def _typestore_for(name: str, text: str) -> Any:
    """A rosbags typestore knowing ``name`` from its ``ros2msg`` schema text (rosbags' parser)."""
    # deferred: rosbags' type system is only needed once a connection is written
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if not text.strip():  # a bag without message definitions: the type as ROS 2 defines it
        ts = get_typestore(Stores.LATEST)
        if name not in ts.types:
            raise UserError(f"message type {name!r}: the bag holds no definition and rosbags does not know it")
        return ts
    ts = get_typestore(Stores.EMPTY)
    ts.register(get_types_from_msg(text, name))
    return ts


def repair(bag: str, out: str) -> dict[str, Any]:
    """Write a finished bag at ``out`` (rosbag2, MCAP storage: summary, index and ``metadata.yaml``,
    written by ``rosbags.rosbag2.Writer``) from every complete message of ``bag`` (any storage
    :class:`~streamosr.io.rosbag.source.RosbagSource` reads), in log-time order.

    Returns what was written and what of the input was unfinished or damaged."""
    if os.path.exists(out):
        raise UserError(f"{out}: exists; --repair writes a new bag folder")
    src = RosbagSource(paths=[bag], on_damage="warn")
    src.open()
    (info,) = src.bags()
    if info.storage == "ros1":
        raise UserError(f"{bag}: a ROS 1 bag; --repair writes ROS 2 bags from MCAP or sqlite3 storage "
                        "(`rosbag reindex` repairs a ROS 1 .bag.active)")
    written = 0
    conns: dict[str, Any] = {}
    pending: list[tuple[int, int, str, bytes]] = []
    try:
        with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as w:
            def put(upto: int | None) -> int:
                n = 0
                while pending and (upto is None or pending[0][0] <= upto):
                    lt, _, topic, data = heapq.heappop(pending)
                    w.write(conns[topic], lt, data)
                    n += 1
                return n

            seq = 0
            for chunk in src.chunks():
                for m in chunk:
                    b = m.payload
                    if b.topic not in conns:
                        ch = b.channel
                        if ch.schema_encoding not in ("ros2msg", ""):
                            raise UserError(f"{bag}: topic {b.topic!r} has a {ch.schema_encoding} schema; "
                                            "--repair writes ros2msg schemas only")
                        text = ch.schema_data.decode("utf-8", errors="replace")
                        conns[b.topic] = w.add_connection(b.topic, b.msgtype,
                                                          typestore=_typestore_for(b.msgtype, text),
                                                          serialization_format=ch.message_encoding or "cdr")
                    for i in range(len(b)):
                        heapq.heappush(pending, (int(b.log_time[i]), seq, b.topic, b.messages.data(i)))
                        seq += 1
                written += put(chunk[-1].payload.watermark)
            written += put(None)
    except WriterError as exc:
        raise UserError(f"{out}: rosbags cannot write the repaired bag ({exc})") from None
    stats = src.stats()
    files = sorted(str(p) for p in Path(out).glob("*.mcap"))
    return {"bag": bag, "out": out, "files": files, "messages": written, "topics": sorted(conns),
            "unfinished": stats.get("unfinished", []), "damage": stats["damage"]}
