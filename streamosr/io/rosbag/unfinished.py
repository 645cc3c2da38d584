"""Bag files a recorder did not finish, read as a stream; a finished bag written from them.

``ros2 bag record`` writes an MCAP file's summary (the schemas, channels, statistics and chunk
index a seeking reader needs) and the bag's ``metadata.yaml`` when it stops. A recorder that loses
power or is killed leaves neither: the file ends early, inside a chunk. What it holds is still read
as a stream, with mcap's ``StreamReader`` (:class:`~streamosr.io.mcap.reader.SkippingReader`) and
the chunk parser of our own recordings (:func:`~streamosr.io.mcap.records.split_chunk`):
:func:`scan_mcap` takes the topics and types from the schema and channel records that are there
and says where the file ends; :func:`repair` writes a finished bag (MCAP storage with summary and
index, and ``metadata.yaml``) with rosbags' own writer from everything readable.

>>> import os, tempfile
>>> from mcap.writer import Writer
>>> path = os.path.join(tempfile.mkdtemp(), "cut.mcap")
>>> with open(path, "wb") as f:
...     w = Writer(f); w.start(profile="ros2")
...     sid = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
...     cid = w.register_channel("/chatter", "cdr", sid)
...     for t in (10, 11, 12):
...         w.add_message(cid, t, b"\\0\\1\\0\\0\\3\\0\\0\\0hi\\0\\0", t)
...     w.finish()
>>> os.truncate(path, os.path.getsize(path) - 100)  # the summary is gone: a cut file
>>> s = scan_mcap(path)
>>> s.topics, s.counts, s.finished, s.messages, s.last_log_time
({'/chatter': 'std_msgs/msg/String'}, {'/chatter': 3}, False, 3, 12)
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded
from mcap.records import Channel, Chunk, Footer, Schema
from mcap.records import Message as McapMessage

from streamosr.errors import UserError
from streamosr.io.mcap.records import (
    READ_ERRORS,
    ChunkError,
    SkippingReader,
    decompress_chunk,
    split_chunk,
)

__all__ = ["McapScan", "describe_end", "reindex_hint", "repair_hint", "scan_mcap"]


@dataclass
class McapScan:
    """What one MCAP file holds, read as a stream to where it ends.

    ``finished``: the file ends with its footer (a recorder that stopped normally wrote it);
    ``end``: the byte offset after the last complete record; ``size``: the file's size;
    ``messages`` and ``last_log_time`` (ns, -1 for none): the complete messages before ``end``.
    """

    path: str
    size: int
    topics: dict[str, str] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    finished: bool = False
    summary: bool = False
    end: int = 0
    messages: int = 0
    last_log_time: int = -1
    problem: str = ""  # what stopped the reading (empty when it reached the footer)

    def describe(self) -> str:
        """One line: the file, that it is unfinished and where it ends (empty for a finished file)."""
        if self.finished:
            return ""
        return describe_end(self.path, self.end, self.size, self.messages, self.last_log_time, self.problem)


def describe_end(path: str, end: int, size: int, messages: int, last_log_time: int, problem: str = "", *,
                 missing: str = "no summary or index: the recorder did not close it") -> str:
    """The account of an unfinished bag file: where it ends, how much of it was read.

    >>> describe_end("b/b.mcap", 900, 1000, 12, 5, "the file ends inside a record")
    'b/b.mcap: unfinished bag file (no summary or index: the recorder did not close it): the last complete record ends at byte 900 of 1000 (the file ends inside a record); 12 complete messages read, the last at log time 5 ns'
    """
    why = f" ({problem})" if problem else ""
    last = f", the last at log time {last_log_time} ns" if messages else ""
    return (f"{path}: unfinished bag file ({missing}): the last complete "
            f"record ends at byte {end} of {size}{why}; {messages} complete messages read{last}")


def repair_hint(bags: list[str]) -> str:
    """How to mend unfinished or damaged bags so that ROS tools open them again (what a command
    adds to the error of a damaged bag input); empty for none.

    >>> repair_hint(["run1"])
    '`streamosr convert --repair run1 OUT` rewrites it as a finished bag from every complete message'
    >>> repair_hint(["a", "b"])[:60]
    '`streamosr convert --repair BAG OUT` rewrites each of a, b a'
    """
    if not bags:
        return ""
    if len(bags) == 1:
        return (f"`streamosr convert --repair {bags[0]} OUT` rewrites it as a finished bag from every "
                "complete message")
    return (f"`streamosr convert --repair BAG OUT` rewrites each of {', '.join(bags)} as a finished bag "
            "from every complete message")


def reindex_hint(path: str, storage: str = "mcap") -> str:
    """What ``ros2 bag reindex`` (``rosbag reindex`` for a ROS 1 bag) would need, and what streamosr
    does instead, for an unfinished bag of ``storage`` (``mcap``, ``sqlite3`` or ``ros1``).

    >>> reindex_hint("run.bag.active", "ros1")[:60]
    '`rosbag reindex run.bag.active` needs a ROS 1 installation; '
    """
    if storage == "ros1":
        return (f"`rosbag reindex {path}` needs a ROS 1 installation; it rewrites the bag in place with the index "
                f"records it lacks (keeping a backup of the original); `streamosr convert --repair {path} OUT.bag` "
                "writes a finished ROS 1 bag with its index from every complete message, and leaves the input as it is")
    if storage == "sqlite3":
        return (f"`ros2 bag reindex {path}` needs a ROS 2 installation with the sqlite3 storage plugin and rebuilds "
                "metadata.yaml only, from the .db3 as SQLite opens it (SQLite refuses a .db3 cut short as "
                "malformed); "
                f"`streamosr convert --repair {path} OUT` writes a finished bag (sqlite3 storage, every message "
                "committed, and metadata.yaml) from everything readable, and leaves the input as it is")
    return (f"`ros2 bag reindex {path}` needs a ROS 2 installation with the recording's storage plugin and "
            "rebuilds metadata.yaml only (the cut file keeps no summary or index); "
            f"`streamosr convert --repair {path} OUT` writes a finished bag (MCAP with summary and index, "
            "and metadata.yaml) from everything readable")


def _problem(exc: BaseException) -> str:
    if isinstance(exc, (EndOfFile, EOFError)):
        return "the file ends inside a record"
    if isinstance(exc, RecordLengthLimitExceeded):
        return "a record claims more bytes than the file holds"
    return f"{type(exc).__name__}: {exc}"


def scan_mcap(path: str) -> McapScan:
    """Read one MCAP file as a stream: its topics (from the schema and channel records met), messages
    per topic, whether it is finished and where it ends. Damage ends the scan; it never raises for it."""
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror or exc})") from None
    with f:
        size = os.fstat(f.fileno()).st_size
        scan = McapScan(path, size)
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        per: dict[int, int] = {}

        def channel(rec: Channel) -> None:
            channels[rec.id] = rec
            sch = schemas.get(rec.schema_id)
            scan.topics.setdefault(rec.topic, sch.name if sch else "")

        def message(cid: int, log_time: int) -> None:
            per[cid] = per.get(cid, 0) + 1
            scan.messages += 1
            scan.last_log_time = max(scan.last_log_time, log_time)

        reader = SkippingReader(f, emit_chunks=True, validate_crcs=True, record_size_limit=max(64, size))
        try:
            for rec in reader.records:
                if isinstance(rec, Chunk):
                    try:
                        recs = list(split_chunk(decompress_chunk(rec, validate_crc=True)))
                    except (ChunkError, UnicodeDecodeError):
                        recs = []  # a damaged chunk: its messages are not readable
                    for kind, r in recs:
                        if kind == "message":
                            message(r[0], r[2])
                        elif kind == "channel":
                            channel(r)
                        else:
                            schemas[r.id] = r
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channel(rec)
                elif isinstance(rec, McapMessage):
                    message(rec.channel_id, rec.log_time)
                elif isinstance(rec, Footer):
                    scan.finished = True
                    scan.summary = bool(rec.summary_start)
                scan.end = int(getattr(getattr(reader, "_stream", None), "count", scan.end))
        except READ_ERRORS as exc:
            scan.problem = _problem(exc)
    for cid, n in per.items():
        if cid in channels:
            t = channels[cid].topic
            scan.counts[t] = scan.counts.get(t, 0) + n
    return scan
