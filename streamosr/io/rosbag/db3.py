"""ROS 2 bags in sqlite3 storage (``.db3``, ROS 2 Humble's default) as batches of CDR messages.

The storage file is read by rosbags' own sqlite3 reader
(``rosbags.rosbag2.storage_sqlite3.Sqlite3Reader``, which rosbags' ``Reader`` uses for a
bag folder or a bare ``.db3``); its messages, which it yields one at a time in log-time
order, are gathered per topic into :class:`~streamosr.io.rosbag.Ros2Batch` windows
(:mod:`streamosr.io.rosbag.windows`), so the same column decoder and robot profiles apply
as for MCAP storage. The payloads are CDR already: nothing is converted.

**Damage**: rosbags' reader counts every topic's messages when it opens a file, so it
refuses a database with a damaged page anywhere. Such a file is then read row by row in
the order the recorder wrote it (Python's ``sqlite3``, ``SELECT ... FROM messages ORDER
BY id``) until the damage; what came before it is replayed and the damage is reported.
A file cut short (its page count says more pages than the file has) cannot be opened by
SQLite at all and is reported as such.

>>> import os, tempfile
>>> from rosbags.rosbag2 import StoragePlugin, Writer
>>> from rosbags.typesys import Stores, get_typestore
>>> ts = get_typestore(Stores.ROS2_HUMBLE)
>>> S = ts.types["std_msgs/msg/String"]
>>> bag = os.path.join(tempfile.mkdtemp(), "bag")
>>> with Writer(bag, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
...     c = w.add_connection("/chatter", S.__msgtype__, typestore=ts)
...     for k in range(3):
...         w.write(c, 10 + k, ts.serialize_cdr(S(f"hi {k}"), S.__msgtype__))
>>> sqlite3_topics(os.path.join(bag, "bag.db3"))
({'/chatter': 'std_msgs/msg/String'}, {'/chatter': 3})
>>> [(b.topic, b.log_time.tolist(), b.columns()["data"])
...  for w in read_sqlite3(os.path.join(bag, "bag.db3"), batch=10, window=100, damage=[]) for b in w]
[('/chatter', [10, 11, 12], ['hi 0', 'hi 1', 'hi 2'])]
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

from streamosr.errors import DataError
from streamosr.io.rosbag.batch import Ros2Batch
from streamosr.io.rosbag.windows import gather_windows
from streamosr.records import ChannelInfo

__all__ = ["read_sqlite3", "sqlite3_topics"]

_FORMATS = {1: "ros2msg", 2: "ros2idl"}


def _channel(cid: int, topic: str, msgtype: str, encoding: str, msgdef: Any = None) -> ChannelInfo:
    fmt = _FORMATS.get(getattr(getattr(msgdef, "format", None), "value", 0), "")
    data = str(getattr(msgdef, "data", "") or "").encode() if fmt else b""
    return ChannelInfo(int(cid), str(topic), str(encoding or "cdr"), int(cid), str(msgtype), fmt, data, {})


def _rosbags(path: str) -> Any:
    from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

    r = Sqlite3Reader(Path(path))
    r.open()
    return r


def _connect(path: str) -> Any:
    import sqlite3

    return sqlite3.connect(Path(path).resolve().as_uri() + "?immutable=1", uri=True)


def _salvage_channels(path: str) -> dict[int, ChannelInfo]:
    """The topics table read directly (the reader refused the file); DataError if even that fails."""
    import sqlite3

    try:
        con = _connect(path)
        try:
            rows = list(con.execute("SELECT id, name, type, serialization_format FROM topics"))
        finally:
            con.close()
    except sqlite3.Error as exc:
        if "no such table" in str(exc) or "no such column" in str(exc):
            raise DataError(f"{path}: an SQLite database, but not a ROS 2 bag's ({exc}; a rosbag2 .db3 has "
                            "tables topics and messages)") from None
        raise DataError(f"{path}: damaged SQLite database ({exc}): not even its topics can be read "
                        "(a .db3 cut short cannot be opened; nothing of it was read)") from None
    return {int(i): _channel(i, n, t, e) for i, n, t, e in rows}


def sqlite3_topics(path: str) -> tuple[dict[str, str], dict[str, int]]:
    """(topic -> message type, topic -> messages) of one ``.db3`` file.

    Raises :class:`~streamosr.errors.DataError` naming the file when it cannot be read at all.
    """
    from rosbags.rosbag2 import ReaderError

    try:
        r = _rosbags(path)
    except ReaderError:
        chans = _salvage_channels(path)
        return {c.topic: c.schema_name for c in chans.values()}, {}
    try:
        topics = {c.topic: c.msgtype for c in r.connections}
        counts: dict[str, int] = {}
        for c in r.connections:
            counts[c.topic] = counts.get(c.topic, 0) + int(c.msgcount)
        return topics, counts
    finally:
        r.close()


def read_sqlite3(path: str, *, batch: int, window: int, damage: list[str],
                 channels: dict[str, ChannelInfo] | None = None) -> Iterator[list[Any]]:
    """The messages of one ``.db3`` as windows of :class:`~streamosr.io.rosbag.Ros2Batch`.

    Damage (the reader's refusal, an error part-way) is appended to ``damage`` as one line
    naming the file; the windows read before it are yielded first. ``channels`` (topic ->
    channel) is filled as topics are found.
    """
    import sqlite3

    from rosbags.rosbag2 import ReaderError

    read = 0
    con = None
    reader = None
    try:
        reader = _rosbags(path)
        chans = {int(c.id): _channel(c.id, c.topic, c.msgtype, getattr(c.ext, "serialization_format", "cdr"),
                                     c.msgdef) for c in reader.connections}
        rows: Any = ((c.id, t, d) for c, t, d in reader.messages(reader.connections))
        how = ""
    except ReaderError as exc:
        try:
            chans = _salvage_channels(path)
        except DataError as err:
            damage.append(str(err))
            return
        con = _connect(path)
        rows = con.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY id")
        how = f" (rosbags' reader refused it: {exc}; read row by row)"
    for c in chans.values():
        if channels is not None:
            channels.setdefault(c.topic, c)
    try:
        for win in gather_windows(rows, batch=batch, window=window):
            out = []
            for cid, lt, msgs in win:
                ch = chans.get(int(cid))
                if ch is None:
                    damage.append(f"{path}: {len(msgs)} message(s) of unknown topic id {int(cid)}")
                    continue
                out.append(Ros2Batch(ch, lt, msgs))
                read += len(msgs)
            if out:
                yield out
        if how:
            damage.append(f"{path}: damaged SQLite database{how}; every message was read ({read})")
    except Exception as exc:
        # rosbags' reader raises apsw's errors (apsw comes with rosbags, it is not ours to import)
        if not isinstance(exc, (sqlite3.Error, ReaderError, OSError, ValueError)) and type(exc).__module__ != "apsw":
            raise
        damage.append(f"{path}: damaged SQLite database at message {read + 1} ({type(exc).__name__}: {exc}){how}; "
                      f"reading stopped after {read} messages of this file")
    finally:
        if reader is not None:
            reader.close()
        if con is not None:
            con.close()
