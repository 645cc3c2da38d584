"""``convert --repair``: a finished bag written from everything an unfinished (or damaged) one holds.

:func:`repair` writes a bag of the input's own storage with rosbags' own writers, so ROS tools
(``ros2 bag info``, ``rosbag info``, rosbags' ``AnyReader``) open it:

- **rosbag2, MCAP or sqlite3 storage**: the bag is replayed with ``rosbag-source`` (an unfinished
  MCAP file read as a stream, :mod:`streamosr.io.rosbag.unfinished`; a ``.db3`` as far as SQLite
  reads it, :mod:`streamosr.io.rosbag.db3`) and every complete message is written in log-time
  order by ``rosbags.rosbag2.Writer`` in the same storage: MCAP with its summary and chunk index,
  or a committed ``.db3``; either with a ``metadata.yaml``;
- **ROS 1**: the bag is walked record by record (:mod:`streamosr.io.rosbag.ros1_stream`) and every
  complete message written, with its connection's own type, definition and md5sum, by
  ``rosbags.rosbag1.Writer``: ``OUT`` is a ``.bag`` with its index.

Tests: ``tests/ros2/test_cut_bags.py`` and ``tests/ros2/test_cut_db3_ros1.py`` (cut copies of
rosbags-written bags, repaired and read back with rosbags' ``AnyReader``).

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
from streamosr.io.rosbag.ros1_stream import Ros1Scan, walk_ros1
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


#: the storage a repair writes, in words
WRITTEN = {"mcap": "rosbag2, MCAP storage with summary and index, metadata.yaml",
           "sqlite3": "rosbag2, sqlite3 storage, metadata.yaml",
           "ros1": "ROS 1 bag with its index"}


def repair(bag: str, out: str) -> dict[str, Any]:
    """Write a finished bag at ``out`` of the storage of ``bag`` (:data:`WRITTEN`) from every
    complete message it holds (any storage :class:`~streamosr.io.rosbag.source.RosbagSource` reads).

    Returns what was written (``storage``, ``messages``, ``topics``, ``files``) and what of the input
    was unfinished or damaged."""
    if os.path.exists(out):
        raise UserError(f"{out}: exists; --repair writes a new bag")
    src = RosbagSource(paths=[bag], on_damage="warn")
    src.open()
    (info,) = src.bags()
    if info.storage == "ros1":
        if not out.endswith(".bag"):
            raise UserError(f"{out}: a ROS 1 bag is repaired into a new .bag file; give OUT ending in .bag")
        return _repair_ros1(info.files, out, bag)
    plugin = StoragePlugin.SQLITE3 if info.storage == "sqlite3" else StoragePlugin.MCAP
    written = 0
    conns: dict[str, Any] = {}
    pending: list[tuple[int, int, str, bytes]] = []
    try:
        with Writer(out, version=9, storage_plugin=plugin) as w:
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
    files = sorted(str(p) for p in Path(out).glob("*.mcap" if info.storage == "mcap" else "*.db3"))
    return {"bag": bag, "out": out, "storage": info.storage, "written": WRITTEN[info.storage], "files": files,
            "messages": written, "topics": sorted(conns), "unfinished": stats.get("unfinished", []),
            "damage": stats["damage"]}


def _repair_ros1(files: list[str], out: str, bag: str) -> dict[str, Any]:
    """ROS 1 bag files walked record by record, every complete message written by rosbags' ROS 1 writer."""
    # deferred: rosbags' ROS 1 writer is needed only to repair a ROS 1 bag
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag1 import WriterError as WriterError1

    written = 0
    conns: dict[tuple[str, str, str, str], Any] = {}
    unfinished: list[dict[str, Any]] = []
    damage: list[str] = []
    try:
        with Writer1(Path(out)) as w:
            for f in files:
                scan = Ros1Scan(f)
                for cid, t, data in walk_ros1(f, scan):
                    c = scan.connections.get(cid)
                    if c is None:
                        continue
                    key = (c.topic, c.msgtype, c.msgdef.data, c.digest)
                    if key not in conns:
                        conns[key] = w.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest,
                                                      callerid=c.ext.callerid, latching=c.ext.latching)
                    w.write(conns[key], t, data)
                    written += 1
                if scan.problem or scan.damage or scan.unfinished:
                    damage.append(scan.describe() + "".join(f"; {d}" for d in scan.damage))
                if scan.unfinished:
                    unfinished.append({"path": f, "offset": scan.end, "size": scan.size, "messages": scan.messages,
                                       "log_time": scan.last_log_time, "detail": scan.problem})
    except WriterError1 as exc:
        raise UserError(f"{out}: rosbags cannot write the repaired bag ({exc})") from None
    return {"bag": bag, "out": out, "storage": "ros1", "written": WRITTEN["ros1"], "files": [out],
            "messages": written, "topics": sorted({k[0] for k in conns}), "unfinished": unfinished, "damage": damage}
