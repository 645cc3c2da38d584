"""Reading one MCAP file as raw records with mcap's streaming reader, salvaging damage.

:class:`FileReader` is the per-file part of ``mcap-source``
(:mod:`streamosr.io.mcap.source` documents the damage rules); :class:`SkippingReader`
(:mod:`streamosr.io.mcap.records`, re-exported) is mcap's ``StreamReader`` skipping the index
records a replay never uses.
"""

from __future__ import annotations

import os
import sys
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from itertools import count
from typing import IO, Any

from mcap.exceptions import EndOfFile, InvalidMagic, RecordLengthLimitExceeded
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Metadata, Schema, Statistics
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader

from streamosr.errors import UserError
from streamosr.io.file_kind import KIND_NAMES, sniff
from streamosr.io.mcap.records import (
    READ_ERRORS,
    ChunkError,
    SkippingReader,
    decompress_chunk,
    split_chunk,
)
from streamosr.io.rosbag.meta import is_bag
from streamosr.message import Message
from streamosr.records import ChannelInfo, RawRecord

__all__ = ["READ_ERRORS", "Damage", "FileReader", "ReadCounts", "SkippingReader", "kind_of"]

_MAX_RECORD = 4 * 2**30


@dataclass
class Damage:
    """One damaged spot: which file, how far reading got, what was wrong."""

    path: str
    offset: int
    size: int | None
    messages: int
    kind: str  # "truncated", "chunk", "crc", "framing"
    detail: str
    fatal: bool  # True when reading the file stopped there

    def describe(self) -> str:
        size = f" of {self.size}" if self.size is not None else ""
        what = "reading stopped" if self.fatal else "skipped, reading went on"
        return (
            f"{self.path}: {self.kind} at byte {self.offset}{size} after {self.messages} messages "
            f"({self.detail}; {what})"
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "offset": self.offset,
            "size": self.size,
            "messages": self.messages,
            "kind": self.kind,
            "detail": self.detail,
            "fatal": self.fatal,
        }


def kind_of(exc: BaseException) -> str:
    if isinstance(exc, (EndOfFile, EOFError)):
        return "truncated"
    if isinstance(exc, InvalidMagic):
        return "not an MCAP file"
    if "crc" in str(exc).lower():
        return "crc"
    return "framing"


@dataclass
class ReadCounts:
    """What one :class:`FileReader` counted and found; ``mcap-source`` aggregates its files'.

    What is found in an order across files (channels, records, damage, the last emitted
    message) carries a tick of the clock the files' readers share, so the source can merge
    them in the order they were read.
    """

    messages: int = 0
    emitted: int = 0
    skipped_topic: int = 0
    skipped_resume: int = 0
    unknown_channel: int = 0
    missing_schema: int = 0
    regressions: int = 0
    payload_bytes: int = 0
    chunks: int = 0
    chunks_skipped: int = 0
    lt_min: int = 2**63
    lt_max: int = -(2**63)
    per_topic: dict[str, int] = field(default_factory=dict)
    other_records: dict[str, int] = field(default_factory=dict)
    #: topic -> (tick, its first channel)
    channels: dict[str, tuple[int, ChannelInfo]] = field(default_factory=dict)
    #: (tick, record): metadata records, statistics records, headers, damage
    metadata: list[tuple[int, dict[str, Any]]] = field(default_factory=list)
    file_stats: list[tuple[int, dict[str, Any]]] = field(default_factory=list)
    headers: list[tuple[int, dict[str, Any]]] = field(default_factory=list)
    damage: list[tuple[int, Damage]] = field(default_factory=list)
    #: (tick, messages read, log time) of the last emitted message
    last: tuple[int, int, int] = (-1, 0, -1)


#: chunks unpacked (decompressed, CRC-checked, split into records) on a second thread ahead of the
#: one being handled, by default (``mcap-source``'s ``read_ahead``); each holds its uncompressed
#: bytes (a few MB) until handled
CHUNKS_AHEAD = 2


def _unpack(rec: Chunk, validate: bool) -> tuple[list[tuple[str, Any]] | None, BaseException | None]:
    """A chunk's records, or what is wrong with it (run on the unpacking thread)."""
    try:
        return list(split_chunk(decompress_chunk(rec, validate_crc=validate))), None
    except (ChunkError, UnicodeDecodeError) as exc:
        return None, exc


class FileReader:
    """Iterate one file's messages; keeps its counters and the damage it met (:class:`ReadCounts`)."""

    def __init__(self, index: int, path: str, *, validate_crcs: bool = True, topics: frozenset[str] | None = None,
                 start_after_ns: int = -1, step_name: str = "", tick: Callable[[], int] | None = None,
                 on_progress: Callable[[], None] | None = None, ahead: int = CHUNKS_AHEAD):
        self.index = index
        self.path = path
        self.name = "<stdin>" if path == "-" else path
        self.validate_crcs = validate_crcs
        self.topics = topics
        self.start_after_ns = start_after_ns
        self.step_name = step_name
        self.tick = tick if tick is not None else count().__next__
        self.on_progress = on_progress
        self.ahead = ahead
        self.counts = ReadCounts()
        self.size: int | None = None
        self.stream: IO[bytes] | None = None
        self.reader: StreamReader | None = None
        self.last_log_time = -1
        self.good = 0  # byte offset after the last complete record
        self.done = False

    @property
    def messages(self) -> int:
        return self.counts.messages

    def _progress(self) -> None:
        if self.on_progress is not None:
            self.on_progress()

    def open(self) -> None:
        if self.path == "-":
            self.stream = sys.stdin.buffer
        else:
            try:
                self.stream = open(self.path, "rb")  # noqa: SIM115 - closed in close()
                self.size = os.fstat(self.stream.fileno()).st_size
            except FileNotFoundError:
                raise UserError(f"step {self.step_name or 'mcap-source'!r}: {self.path}: no such file") from None
            except IsADirectoryError:
                hint = (": a ROS 2 bag, read by rosbag-source + ros2-haptics (pipelines/ros2_estimate.toml, "
                        "docs/ROS2.md)" if is_bag(self.path) else "")
                raise UserError(f"step {self.step_name or 'mcap-source'!r}: {self.path}: is a folder, "
                                f"expected an MCAP file{hint}") from None
            except OSError as exc:
                raise UserError(f"{self.path}: cannot read ({exc.strerror or exc})") from None
            if (kind := sniff(self.path)) in ("ros1", "sqlite3"):
                self.close()
                raise UserError(f"step {self.step_name or 'mcap-source'!r}: {self.path}: {KIND_NAMES[kind]}, "
                                "expected an MCAP file: a bag is read by rosbag-source + ros2-haptics "
                                "(pipelines/ros2_estimate.toml, docs/ROS2.md)")
        limit = _MAX_RECORD if self.size is None else max(64, min(_MAX_RECORD, self.size))
        self.reader = SkippingReader(
            self.stream, emit_chunks=True, validate_crcs=self.validate_crcs, record_size_limit=limit
        )

    def offset(self) -> int:
        ds = getattr(self.reader, "_stream", None)
        return int(getattr(ds, "count", 0))

    def close(self) -> None:
        if self.stream is not None and self.path != "-":
            self.stream.close()
        self.stream = None

    def damage(self, exc: BaseException, *, fatal: bool, kind: str | None = None, offset: int | None = None) -> None:
        if isinstance(exc, RecordLengthLimitExceeded) and self.size is not None and kind is None:
            kind = "truncated"
            offset = self.good
            detail = f"{exc}: a record after byte {self.good} claims more bytes than the file holds"
        elif isinstance(exc, MemoryError):
            detail = "a record length too large to read (corrupt length field)"
        elif isinstance(exc, (EndOfFile, EOFError)) and offset is None:
            detail = (
                f"the file ends at byte {self.offset()}, inside a record after byte {self.good} "
                "(the end of the last complete record)"
                if self.offset() > self.good else "the file ends before its footer"
            )
            offset = self.good
        else:
            detail = f"{type(exc).__name__}: {exc}"
        if kind is None and self.offset() <= 8 and not self.counts.headers:
            kind = "not an MCAP file"
            detail = f"no MCAP magic and header ({detail})"
        d = Damage(
            self.name,
            self.offset() if offset is None else offset,
            self.size,
            self.counts.messages,
            kind or kind_of(exc),
            detail,
            fatal,
        )
        self.counts.damage.append((self.tick(), d))

    def messages_iter(self) -> Iterator[Message]:
        """The file's messages (after topic filter and resume point)."""
        assert self.reader is not None
        c = self.counts
        tick = self.tick
        schemas: dict[int, Schema] = {}
        channels: dict[int, ChannelInfo] = {}
        first = c.channels
        allow = self.topics
        after = self.start_after_ns
        counts = c.per_topic
        idx = self.index
        validate = self.validate_crcs

        def add_channel(rec: Channel) -> None:
            sch = schemas.get(rec.schema_id)
            info = ChannelInfo(
                rec.id,
                rec.topic,
                rec.message_encoding,
                rec.schema_id,
                sch.name if sch else "",
                sch.encoding if sch else "",
                bytes(sch.data) if sch else b"",
                dict(rec.metadata),
            )
            old = channels.get(rec.id)
            if old is None or old.topic != info.topic or old.schema_id != info.schema_id:
                channels[rec.id] = info
                if info.topic not in first:
                    first[info.topic] = (tick(), info)
                if rec.schema_id and sch is None:
                    c.missing_schema += 1

        def one(cid: int, log_time: int, pub: int, seq: int, data: Any) -> Message | None:
            ch = channels.get(cid)
            if ch is None:
                c.unknown_channel += 1
                return None
            if log_time < self.last_log_time:
                c.regressions += 1
            self.last_log_time = log_time
            if log_time < c.lt_min:
                c.lt_min = log_time
            if log_time > c.lt_max:
                c.lt_max = log_time
            c.messages += 1
            c.payload_bytes += len(data)
            n = counts.get(ch.topic)
            if n is None:
                counts[ch.topic] = 1
            else:
                counts[ch.topic] = n + 1
            if allow is not None and ch.topic not in allow:
                c.skipped_topic += 1
                return None
            if log_time <= after:
                c.skipped_resume += 1
                return None
            c.emitted += 1
            c.last = (tick(), c.messages, log_time)
            return Message(ch.topic, log_time, RawRecord(ch, data, pub, seq, idx))

        def handle(rec: Any, good: int, start: int, unpacked: Future | None) -> Iterator[Message]:
            self.good = good
            if isinstance(rec, Chunk):
                assert unpacked is not None
                recs, exc = unpacked.result()
                if exc is not None:
                    c.chunks_skipped += 1
                    self.damage(exc, fatal=False, kind="damaged chunk", offset=start)
                    return
                c.chunks += 1
                for kind, r in recs:
                    if kind == "message":
                        m = one(r[0], r[2], r[3], r[1], r[4])
                        if m is not None:
                            yield m
                    elif kind == "channel":
                        add_channel(r)
                    else:
                        schemas[r.id] = r
                self._progress()
            elif isinstance(rec, McapMessage):
                m = one(rec.channel_id, rec.log_time, rec.publish_time, rec.sequence, rec.data)
                if m is not None:
                    yield m
            elif isinstance(rec, Channel):
                add_channel(rec)
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Metadata):
                c.metadata.append((tick(), {"name": rec.name, "metadata": dict(rec.metadata)}))
            elif isinstance(rec, Statistics):
                c.file_stats.append((tick(), {"path": self.name, "message_count": rec.message_count}))
            elif isinstance(rec, Header):
                c.headers.append((tick(), {"path": self.name, "profile": rec.profile, "library": rec.library}))
            elif isinstance(rec, (DataEnd, Footer)):
                pass
            else:  # attachments, indexes, summary records
                c.other_records[type(rec).__name__] = c.other_records.get(type(rec).__name__, 0) + 1

        # Records are read here, in file order, and handled in that order; a chunk's decompression
        # and split run on a second thread up to ``ahead`` chunks ahead of the one handled
        # (zstd, lz4 and the CRC release the GIL, so another core unpacks while this one decodes).
        pending: deque[tuple[Any, int, int, Future | None]] = deque()
        in_flight = 0
        ahead = self.ahead
        fatal: BaseException | None = None
        pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mcap-unpack")
        try:
            try:
                for rec in self.reader.records:
                    good = self.offset()
                    if isinstance(rec, Chunk):
                        start = good - (53 + len(rec.compression) + len(rec.data))
                        pending.append((rec, good, start, pool.submit(_unpack, rec, validate)))
                        in_flight += 1
                    else:
                        pending.append((rec, good, 0, None))
                    while pending and (pending[0][3] is None or in_flight >= ahead):
                        item = pending.popleft()
                        in_flight -= item[3] is not None
                        yield from handle(*item)
            except READ_ERRORS as exc:
                fatal = exc
            while pending:  # what was read in full before the end (or a read error) is handled
                yield from handle(*pending.popleft())
            if fatal is not None:
                self.damage(fatal, fatal=True)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
            self.done = True
            self._progress()
            self.close()
