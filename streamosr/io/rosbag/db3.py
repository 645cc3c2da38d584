"""ROS 2 bags in sqlite3 storage (``.db3``, ROS 2 Humble's default) as batches of CDR messages.

The storage file is read by rosbags' own sqlite3 reader
(``rosbags.rosbag2.storage_sqlite3.Sqlite3Reader``, which rosbags' ``Reader`` uses for a
bag folder or a bare ``.db3``); its messages, which it yields one at a time in log-time
order, are gathered per topic into :class:`~streamosr.io.rosbag.Ros2Batch` windows
(:mod:`streamosr.io.rosbag.windows`), so the same column decoder and robot profiles apply
as for MCAP storage. The payloads are CDR already: nothing is converted.

**A recorder that did not close the file** (killed, or the machine lost power) leaves one of:

- its write-ahead log (``NAME.db3-wal``, rosbag2's ``resilient`` preset) or rollback journal
  (``NAME.db3-journal``) beside the ``.db3``: the committed messages are partly in that file.
  rosbags opens a ``.db3`` immutable, which ignores them, so the ``.db3`` and that file are
  copied to a temporary folder and opened there by SQLite, which applies the log (or rolls back
  the transaction that did not commit; a journal never synced is ignored, as SQLite ignores it);
  the bag's own files are never written;
- a ``.db3`` shorter than its header says (cut mid-page): SQLite refuses such a file unless
  told to read what is there (``PRAGMA writable_schema``, on a read-only, immutable connection).

Either way :func:`sqlite3_state` says so, and the ``messages`` table is read in the order the
recorder wrote it (``ORDER BY id``) until SQLite reports damage: every message it can read is
kept, a row whose fields a cut page left empty is skipped, and the account names the file, why
it is unfinished and where it ends (messages read, the last row id and log time). SQLite reaches
a row through the table's b-tree, whose upper pages are written as the table grows: a file cut
early can lose the pages that lead to rows it still holds, and those are not read.

**Damage** in a finished file: rosbags' reader counts every topic's messages when it opens a
file, so it refuses a database with a damaged page anywhere. Such a file is then read row by row
in the same way, and the damage is reported.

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
>>> sqlite3_state(os.path.join(bag, "bag.db3"))
''
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sqlite3
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from streamosr.errors import DataError
from streamosr.io.rosbag.batch import Ros2Batch
from streamosr.io.rosbag.sqlite_pages import scan_messages
from streamosr.io.rosbag.windows import gather_windows
from streamosr.records import ChannelInfo

__all__ = ["describe_db3_end", "read_sqlite3", "sqlite3_state", "sqlite3_topics"]

_FORMATS = {1: "ros2msg", 2: "ros2idl"}
_SIDE = ("-wal", "-journal")


def _channel(cid: int, topic: str, msgtype: str, encoding: str, msgdef: Any = None) -> ChannelInfo:
    fmt = _FORMATS.get(getattr(getattr(msgdef, "format", None), "value", 0), "")
    data = str(getattr(msgdef, "data", "") or "").encode() if fmt else b""
    return ChannelInfo(int(cid), str(topic), str(encoding or "cdr"), int(cid), str(msgtype), fmt, data, {})


def _rosbags(path: str) -> Any:
    # deferred: rosbags' sqlite3 reader loads apsw, needed only for a .db3
    from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

    r = Sqlite3Reader(Path(path))
    r.open()
    return r


#: the first bytes of a rollback journal SQLite would roll back (a "hot" one; a committed
#: transaction's journal is deleted, or its header zeroed)
_HOT_JOURNAL = bytes.fromhex("d9d505f920a163d7")


def _sidecars(path: str, *, to_apply: bool = False) -> list[str]:
    """The write-ahead log or rollback journal a recorder left beside ``path`` (non-empty); with
    ``to_apply`` only those SQLite applies: a log, or a hot journal (a journal whose header is still
    zero was never synced, and the ``.db3`` holds the last commit as it is)."""
    out = []
    for ext in _SIDE:
        try:
            with open(path + ext, "rb") as f:
                head = f.read(8)
        except OSError:
            continue
        if head and (ext == "-wal" or head == _HOT_JOURNAL or not to_apply):
            out.append(path + ext)
    return out


def _short(path: str) -> tuple[int, int, int]:
    """(file size, page size, pages the header counts) of an SQLite file; pages 0 when unknown."""
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        head = f.read(100)
    if len(head) < 100:
        return size, 0, 0
    page = int.from_bytes(head[16:18], "big")
    page = 65536 if page == 1 else page
    counted = int.from_bytes(head[28:32], "big")
    valid = head[24:28] == head[92:96]  # the header's page count is kept only while these agree
    return size, page, counted if valid else 0


def sqlite3_state(path: str) -> str:
    """Why the ``.db3`` at ``path`` is unfinished (its recorder did not close it), or ``''``.

    A write-ahead log or rollback journal beside it, or a file shorter than its header counts.
    """
    side = _sidecars(path)
    if side:
        kind = "write-ahead log" if side[0].endswith("-wal") else "rollback journal"
        return (f"its {kind} {os.path.basename(side[0])} ({os.path.getsize(side[0]):,} bytes) is still beside it, "
                "with what the recorder wrote last")
    try:
        size, page, counted = _short(path)
    except OSError:
        return ""
    if page and counted and size < page * counted:
        return (f"the file is cut short: {size:,} bytes, its header counts {counted:,} pages of {page:,} bytes "
                f"({page * counted:,} bytes)")
    return ""


def describe_db3_end(path: str, why: str, messages: int, last_id: int, last_log_time: int,
                     problem: str = "") -> str:
    """The account of an unfinished ``.db3``: why, and where it ends.

    >>> describe_db3_end("b/b.db3", "the file is cut short", 12, 14, 5, "database disk image is malformed")
    'b/b.db3: unfinished bag file (the recorder did not close it: the file is cut short): 12 complete messages read (rows up to id 14 of its messages table), the last at log time 5 ns; SQLite stopped there (database disk image is malformed)'
    """
    last = f" (rows up to id {last_id} of its messages table), the last at log time {last_log_time} ns" if (
        messages) else ""
    stop = f"; SQLite stopped there ({problem})" if problem else "; every row of its messages table was read"
    return f"{path}: unfinished bag file (the recorder did not close it: {why}): {messages} complete messages read{last}{stop}"


@contextlib.contextmanager
def _connection(path: str) -> Iterator[sqlite3.Connection]:
    """A connection reading what SQLite can of ``path``: on a copy (with its log or journal, which
    SQLite then applies) when a recorder left one beside it, else read-only and immutable."""
    side = _sidecars(path, to_apply=True)
    tmp = None
    try:
        if side:
            tmp = tempfile.mkdtemp(prefix="streamosr-db3-")
            copy = os.path.join(tmp, "bag.db3")
            shutil.copyfile(path, copy)
            for s in side:
                shutil.copyfile(s, copy + s[len(path):])
            con = sqlite3.connect(copy)
        else:
            con = sqlite3.connect(Path(path).resolve().as_uri() + "?immutable=1", uri=True)
            con.execute("PRAGMA writable_schema=ON")  # read a file cut short (its header counts more pages)
        try:
            yield con
        finally:
            con.close()
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def _definitions(con: sqlite3.Connection) -> dict[str, tuple[str, bytes]]:
    """Message type -> (schema encoding, definition) from a rosbag2 ``message_definitions`` table (if any)."""
    try:
        rows = list(con.execute("SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"))
    except sqlite3.Error:
        return {}
    return {str(t): (str(e), str(d or "").encode()) for t, e, d in rows if e in ("ros2msg", "ros2idl") and d}


def _read_channels(path: str, con: sqlite3.Connection) -> dict[int, ChannelInfo]:
    """The topics table read directly; DataError naming the file if even that fails."""
    try:
        rows = list(con.execute("SELECT id, name, type, serialization_format FROM topics"))
    except sqlite3.Error as exc:
        if "no such table" in str(exc) or "no such column" in str(exc):
            raise DataError(f"{path}: an SQLite database, but not a ROS 2 bag's ({exc}; a rosbag2 .db3 has "
                            "tables topics and messages)") from None
        raise DataError(f"{path}: damaged SQLite database ({exc}): not even its topics can be read "
                        "(nothing of it was read)") from None
    defs = _definitions(con)
    out = {}
    for i, n, t, e in rows:
        if i is None or n is None:
            continue
        fmt, text = defs.get(str(t), ("", b""))
        out[int(i)] = ChannelInfo(int(i), str(n), str(e or "cdr"), int(i), str(t or ""), fmt, text, {})
    return out


def sqlite3_topics(path: str) -> tuple[dict[str, str], dict[str, int]]:
    """(topic -> message type, topic -> messages) of one ``.db3`` file (no counts for one that is
    unfinished or damaged: those come from reading it).

    Raises :class:`~streamosr.errors.DataError` naming the file when it cannot be read at all.
    """
    # deferred: rosbags' sqlite3 reader loads apsw, needed only for a .db3
    from rosbags.rosbag2 import ReaderError

    if not sqlite3_state(path):
        try:
            r = _rosbags(path)
        except ReaderError:
            pass
        else:
            try:
                topics = {c.topic: c.msgtype for c in r.connections}
                counts: dict[str, int] = {}
                for c in r.connections:
                    counts[c.topic] = counts.get(c.topic, 0) + int(c.msgcount)
                return topics, counts
            finally:
                r.close()
    try:
        with _connection(path) as con:
            chans = _read_channels(path, con)
    except (sqlite3.Error, OSError) as exc:
        raise DataError(f"{path}: damaged SQLite database ({exc}): not even its topics can be read") from None
    return {c.topic: c.schema_name for c in chans.values()}, {}


class _Rows:
    """The ``messages`` table in the order the recorder wrote it, as ``(topic id, log time, data)``:
    rows a cut page left empty are skipped and counted, the last row id and log time kept. From
    SQLite, or (``scanned``) from the table's leaf pages (:mod:`.sqlite_pages`)."""

    def __init__(self, con: sqlite3.Connection, scanned: list[tuple[int, int, int, bytes]] | None = None):
        self.con = con
        self.scanned = scanned
        self.read = self.skipped = 0
        self.last_id = 0
        self.last_log_time = -1

    def __iter__(self) -> Iterator[tuple[int, int, bytes]]:
        rows = (self.scanned if self.scanned is not None
                else self.con.execute("SELECT id, topic_id, timestamp, data FROM messages ORDER BY id"))
        for rid, cid, lt, data in rows:
            if rid is None or cid is None or lt is None or data is None or rid <= self.last_id:
                self.skipped += 1
                continue
            self.last_id = int(rid)
            self.last_log_time = max(self.last_log_time, int(lt))
            self.read += 1
            yield cid, lt, data


def _windows(path: str, rows: Any, chans: dict[int, ChannelInfo], *, batch: int, window: int,
             damage: list[str]) -> Iterator[list[Any]]:
    for win in gather_windows(rows, batch=batch, window=window):
        out = []
        for cid, lt, msgs in win:
            ch = chans.get(int(cid))
            if ch is None:
                damage.append(f"{path}: {len(msgs)} message(s) of unknown topic id {int(cid)}")
                continue
            out.append(Ros2Batch(ch, lt, msgs))
        if out:
            yield out


def _is_read_error(exc: BaseException) -> bool:
    # rosbags' reader raises apsw's errors (apsw comes with rosbags, it is not ours to import)
    # deferred: rosbags' sqlite3 reader loads apsw, needed only for a .db3
    from rosbags.rosbag2 import ReaderError

    return isinstance(exc, (sqlite3.Error, ReaderError, OSError, ValueError)) or type(exc).__module__ == "apsw"


def read_sqlite3(path: str, *, batch: int, window: int, damage: list[str],
                 channels: dict[str, ChannelInfo] | None = None,
                 unfinished: list[dict[str, Any]] | None = None) -> Iterator[list[Any]]:
    """The messages of one ``.db3`` as windows of :class:`~streamosr.io.rosbag.Ros2Batch`.

    Damage (the reader's refusal, an error part-way) is appended to ``damage`` as one line
    naming the file; the windows read before it are yielded first. A file its recorder did not
    close (:func:`sqlite3_state`) is read as far as SQLite can, and also appended to
    ``unfinished`` (path, messages, last log time, why). ``channels`` (topic -> channel) is
    filled as topics are found.
    """
    # deferred: rosbags' sqlite3 reader loads apsw, needed only for a .db3
    from rosbags.rosbag2 import ReaderError

    why = sqlite3_state(path)
    how = ""
    # a file cut short (no log or journal beside it): its rows from the leaf pages, which SQLite
    # may not reach (a log or journal says what SQLite's view holds: read through SQLite)
    scan = scan_messages(path) if why and not _sidecars(path) else None
    if not why:
        try:
            reader = _rosbags(path)
        except ReaderError as exc:
            how = f" (rosbags' reader refused it: {exc}; read row by row)"
        else:
            yield from _by_rosbags(path, reader, batch=batch, window=window, damage=damage, channels=channels)
            return
    try:
        with _connection(path) as con:
            try:
                chans = _read_channels(path, con)
            except DataError as err:
                damage.append(str(err))
                return
            for c in chans.values():
                if channels is not None:
                    channels.setdefault(c.topic, c)
            rows = _Rows(con, scan.rows if scan is not None and scan.rows else None)
            problem = ""
            try:
                yield from _windows(path, rows, chans, batch=batch, window=window, damage=damage)
            except Exception as exc:
                if not _is_read_error(exc):
                    raise
                problem = f"{type(exc).__name__}: {exc}"
    except (sqlite3.Error, OSError) as exc:  # the copy, or SQLite applying the log
        damage.append(f"{path}: damaged SQLite database ({exc}); nothing of it was read")
        return
    skipped = f" ({rows.skipped} empty or out-of-order row(s) skipped)" if rows.skipped else ""
    if why:
        said = describe_db3_end(path, why, rows.read, rows.last_id, rows.last_log_time, problem) + skipped
        if rows.scanned is not None:
            lost = f", {scan.lost} cut off" if scan and scan.lost else ""
            said = said.replace("; every row of its messages table was read",
                                f"; read from its table leaf pages ({scan.pages if scan else 0} pages{lost}: "
                                "SQLite reaches the rows through pages the cut may have taken)")
        damage.append(said)
        if unfinished is not None:
            unfinished.append({"path": path, "storage": "sqlite3", "offset": -1, "size": os.path.getsize(path),
                               "messages": rows.read, "log_time": rows.last_log_time, "row_id": rows.last_id,
                               "detail": why + (f"; SQLite stopped there ({problem})" if problem else "")})
    elif problem:
        n = rows.read
        damage.append(f"{path}: damaged SQLite database at message {n + 1} ({problem}){how}; "
                      f"reading stopped after {n} messages of this file{skipped}{_no_metadata(path)}")
    else:
        damage.append(f"{path}: damaged SQLite database{how}; every message was read ({rows.read}){skipped}"
                      f"{_no_metadata(path)}")


def _no_metadata(path: str) -> str:
    """A note for a damaged ``.db3`` with no metadata.yaml beside it: rosbag2 writes that file when it
    stops, and a recorder killed inside a transaction (rosbag2's default preset keeps its journal in
    memory) leaves pages of it in the ``.db3``."""
    if (Path(path).parent / "metadata.yaml").is_file():
        return ""
    return " (no metadata.yaml beside it: the recorder may have been killed while writing)"


def _by_rosbags(path: str, reader: Any, *, batch: int, window: int, damage: list[str],
                channels: dict[str, ChannelInfo] | None) -> Iterator[list[Any]]:
    """A finished ``.db3`` read by rosbags' reader (in log-time order)."""
    read = [0]
    try:
        chans = {int(c.id): _channel(c.id, c.topic, c.msgtype, getattr(c.ext, "serialization_format", "cdr"),
                                     c.msgdef) for c in reader.connections}
        for c in chans.values():
            if channels is not None:
                channels.setdefault(c.topic, c)

        def rows() -> Iterator[tuple[int, int, bytes]]:
            for c, t, d in reader.messages(reader.connections):
                read[0] += 1
                yield c.id, t, d

        try:
            yield from _windows(path, rows(), chans, batch=batch, window=window, damage=damage)
        except Exception as exc:
            if not _is_read_error(exc):
                raise
            n = read[0]
            damage.append(f"{path}: damaged SQLite database at message {n + 1} ({type(exc).__name__}: {exc}); "
                          f"reading stopped after {n} messages of this file")
    finally:
        reader.close()
