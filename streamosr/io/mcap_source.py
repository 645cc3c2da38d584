"""Replay MCAP files (or a pipe) as raw message records, surviving damaged input.

``mcap-source`` reads one or several MCAP files with mcap's streaming reader
(it works on pipes, and salvages what a truncated file holds, where the
seeking reader sorting by log time yields nothing) with CRC validation on. It
emits ``Message(topic, log_time, RawRecord)``: the payload carries the channel
(topic, schema name and encoding, message encoding) and the message bytes;
decoding is the job of an operator that knows the schema.

Ordering: each file is replayed in file order; several files of one source are
merged by log time (ties by file order in ``paths``). A file whose log times
go backwards is replayed as written and every regression is counted
(``log_time_regressions``); the decoder flags the trials it touches.

Damage (truncation, CRC mismatch, bad framing; mcap raises ``struct.error``,
``ValueError``, ``OverflowError``, ``UnicodeDecodeError``, ``McapError`` or
``EndOfFile`` for it): every message read before the damage has already gone
downstream and stays there. A chunk whose compression or CRC is bad is skipped
whole (its messages are counted as lost) and reading goes on with the next
chunk; damage to the outer record framing ends that file. With
``on_damage = "error"`` (the default) the source raises a :class:`DataError`
naming each file, the byte offset reached and the messages read once
everything readable has been emitted: the runner flushes every step first, so
results computed before the damage are written, and the CLI exits with code 2.
With ``on_damage = "warn"`` the damage is only reported in :meth:`stats`
(``damage``) and the run ends normally.

>>> import io, os, tempfile
>>> from mcap.writer import Writer
>>> path = os.path.join(tempfile.mkdtemp(), "a.mcap")
>>> with open(path, "wb") as f:
...     w = Writer(f); w.start()
...     sid = w.register_schema("demo.Text", "jsonschema", b"{}")
...     cid = w.register_channel("/demo", "json", sid)
...     for t in (10, 20, 30):
...         w.add_message(cid, t, b'{"x": 1}', t)
...     w.finish()
>>> src = McapSource(paths=[path])
>>> src.open()
>>> msgs = [m for chunk in src.chunks() for m in chunk]
>>> [(m.topic, m.log_time, m.payload.schema_name) for m in msgs]
[('/demo', 10, 'demo.Text'), ('/demo', 20, 'demo.Text'), ('/demo', 30, 'demo.Text')]
>>> src.stats()["messages"], src.stats()["damage"]
(3, [])
"""

from __future__ import annotations

import heapq
import os
import struct
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import IO, Any

from mcap.exceptions import EndOfFile, InvalidMagic, McapError, RecordLengthLimitExceeded
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Metadata, Schema, Statistics
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader

from streamosr.errors import DataError, UserError
from streamosr.io.mcap_records import (
    ChannelInfo,
    ChunkError,
    RawRecord,
    decompress_chunk,
    split_chunk,
)
from streamosr.message import Message
from streamosr.operator import Param, Source

__all__ = ["Damage", "McapSource", "RawRecord", "ChannelInfo", "READ_ERRORS"]

#: what mcap (and the decompressors) raise on damaged input
READ_ERRORS: tuple[type[BaseException], ...] = (
    McapError,
    struct.error,
    ValueError,  # includes CRCValidationError and UnicodeDecodeError
    OverflowError,
    UnicodeDecodeError,
    EOFError,
    MemoryError,
    KeyError,
    IndexError,
)

_MAX_RECORD = 4 * 2**30
#: message index, chunk index, attachment index, metadata index, summary offset
_SKIP_OPS = frozenset({0x07, 0x08, 0x0A, 0x0D, 0x0E})


class _Reader(StreamReader):
    """mcap's StreamReader, skipping the index and summary records a replay never uses.

    Parsing every MessageIndex entry field by field took about a third of the
    replay time of a large recording; the skipped bytes still pass through the
    data-section CRC. Everything else is mcap's own reading code.
    """

    def _read_record(self, opcode: int, length: int) -> Any:
        if opcode in _SKIP_OPS:
            self._stream.read(length)
            return None
        return super()._read_record(opcode, length)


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


def _kind_of(exc: BaseException) -> str:
    if isinstance(exc, (EndOfFile, EOFError)):
        return "truncated"
    if isinstance(exc, InvalidMagic):
        return "not an MCAP file"
    if "crc" in str(exc).lower():
        return "crc"
    return "framing"


class _FileReader:
    """Iterate one file's messages; keeps counters and the damage it met."""

    def __init__(self, source: McapSource, index: int, path: str):
        self.src = source
        self.index = index
        self.path = path
        self.name = "<stdin>" if path == "-" else path
        self.size: int | None = None
        self.stream: IO[bytes] | None = None
        self.reader: StreamReader | None = None
        self.messages = 0
        self.last_log_time = -1
        self.regressions = 0
        self.good = 0  # byte offset after the last complete record
        self.done = False

    def open(self) -> None:
        if self.path == "-":
            self.stream = sys.stdin.buffer
        else:
            try:
                self.stream = open(self.path, "rb")  # noqa: SIM115 - closed in close()
                self.size = os.fstat(self.stream.fileno()).st_size
            except FileNotFoundError:
                raise UserError(f"step {self.src.step_name or 'mcap-source'!r}: {self.path}: no such file") from None
            except IsADirectoryError:
                from streamosr.io.rosbag_meta import is_bag

                hint = (": a ROS 2 bag, read by rosbag-source + ros2-haptics (pipelines/ros2_estimate.toml, "
                        "docs/ROS2.md)" if is_bag(self.path) else "")
                raise UserError(f"step {self.src.step_name or 'mcap-source'!r}: {self.path}: is a folder, "
                                f"expected an MCAP file{hint}") from None
            except OSError as exc:
                raise UserError(f"{self.path}: cannot read ({exc.strerror or exc})") from None
        limit = _MAX_RECORD if self.size is None else max(64, min(_MAX_RECORD, self.size))
        self.reader = _Reader(
            self.stream, emit_chunks=True, validate_crcs=self.src.validate_crcs, record_size_limit=limit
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
        if kind is None and self.offset() <= 8 and not self.src._headers_of(self.name):
            kind = "not an MCAP file"
            detail = f"no MCAP magic and header ({detail})"
        d = Damage(
            self.name,
            self.offset() if offset is None else offset,
            self.size,
            self.messages,
            kind or _kind_of(exc),
            detail,
            fatal,
        )
        self.src._damage.append(d)

    def messages_iter(self) -> Iterator[Message]:
        """The file's messages (after topic filter and resume point)."""
        src = self.src
        assert self.reader is not None
        schemas: dict[int, Schema] = {}
        channels: dict[int, ChannelInfo] = {}
        allow = src._allow
        after = src.start_after_ns
        counts = src._topic_counts
        idx = self.index
        validate = src.validate_crcs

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
                src._channels.setdefault(info.topic, info)
                if rec.schema_id and sch is None:
                    src._missing_schema += 1

        def one(cid: int, log_time: int, pub: int, seq: int, data: Any) -> Message | None:
            ch = channels.get(cid)
            if ch is None:
                src._unknown_channel += 1
                return None
            if log_time < self.last_log_time:
                self.regressions += 1
                src._regressions += 1
            self.last_log_time = log_time
            if log_time < src._lt_range[0]:
                src._lt_range[0] = log_time
            if log_time > src._lt_range[1]:
                src._lt_range[1] = log_time
            self.messages += 1
            src._bytes_payload += len(data)
            c = counts.get(ch.topic)
            if c is None:
                counts[ch.topic] = 1
            else:
                counts[ch.topic] = c + 1
            if allow is not None and ch.topic not in allow:
                src._skipped_topic += 1
                return None
            if log_time <= after:
                src._skipped_resume += 1
                return None
            src._emitted += 1
            src._pos = (idx, self.messages, log_time)
            return Message(ch.topic, log_time, RawRecord(ch, data, pub, seq, idx))

        try:
            for rec in self.reader.records:
                self.good = self.offset()
                if isinstance(rec, Chunk):
                    start = self.good - (53 + len(rec.compression) + len(rec.data))
                    try:
                        data = decompress_chunk(rec, validate_crc=validate)
                        recs = list(split_chunk(data))
                    except (ChunkError, UnicodeDecodeError) as exc:
                        src._chunks_skipped += 1
                        self.damage(exc, fatal=False, kind="damaged chunk", offset=start)
                        continue
                    src._chunks += 1
                    for kind, r in recs:
                        if kind == "message":
                            m = one(r[0], r[2], r[3], r[1], r[4])
                            if m is not None:
                                yield m
                        elif kind == "channel":
                            add_channel(r)
                        else:
                            schemas[r.id] = r
                    src._progress(self)
                elif isinstance(rec, McapMessage):
                    m = one(rec.channel_id, rec.log_time, rec.publish_time, rec.sequence, rec.data)
                    if m is not None:
                        yield m
                elif isinstance(rec, Channel):
                    add_channel(rec)
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Metadata):
                    src._metadata.append({"name": rec.name, "metadata": dict(rec.metadata)})
                elif isinstance(rec, Statistics):
                    src._file_stats.append({"path": self.name, "message_count": rec.message_count})
                elif isinstance(rec, Header):
                    src._headers.append({"path": self.name, "profile": rec.profile, "library": rec.library})
                elif isinstance(rec, (DataEnd, Footer)):
                    pass
                else:  # attachments, indexes, summary records
                    src._other_records[type(rec).__name__] = src._other_records.get(type(rec).__name__, 0) + 1
        except READ_ERRORS as exc:
            self.damage(exc, fatal=True)
        finally:
            self.done = True
            src._progress(self)
            self.close()


class McapSource(Source):
    """Replay MCAP files (``-`` = standard input) as raw records, merged by log time."""

    name = "mcap-source"
    params = {
        "paths": Param(list, items=str, doc="MCAP files to replay ('-' reads standard input)"),
        "topics": Param(list, [], items=str, doc="only these topics (empty: every topic)"),
        "chunk": Param(int, 256, interval=(1, None), doc="messages per chunk handed to the pipeline"),
        "on_damage": Param(
            str, "error", choices=("error", "warn"),
            doc="damaged input: 'error' raises a DataError after emitting everything readable "
            "(exit code 2); 'warn' only reports it in the stats",
        ),
        "validate_crcs": Param(bool, True, doc="check chunk and data-section CRCs"),
        "start_after_ns": Param(int, -1, doc="resume: skip messages with log_time <= this"),
    }

    def validate(self) -> None:
        if not self.paths:
            from streamosr.errors import ConfigError

            raise ConfigError("paths", "a non-empty list of MCAP files", self.paths)
        if self.paths.count("-") > 1:
            from streamosr.errors import ConfigError

            raise ConfigError("paths", "at most one '-' (standard input)", self.paths)

    def setup(self) -> None:
        self._allow = frozenset(self.topics) if self.topics else None
        self._resume: tuple[int, int] | None = None
        self._progress_fn: Callable[[int, int | None], None] | None = None
        self._reset()

    def _reset(self) -> None:
        self._readers: list[_FileReader] = []
        self._damage: list[Damage] = []
        self._channels: dict[str, ChannelInfo] = {}
        self._topic_counts: dict[str, int] = {}
        self._metadata: list[dict[str, Any]] = []
        self._headers: list[dict[str, Any]] = []
        self._file_stats: list[dict[str, Any]] = []
        self._other_records: dict[str, int] = {}
        self._skipped_topic = 0
        self._skipped_resume = 0
        self._unknown_channel = 0
        self._missing_schema = 0
        self._regressions = 0
        self._bytes_payload = 0
        self._emitted = 0
        self._chunks = 0
        self._chunks_skipped = 0
        self._pos: tuple[int, int, int] = (0, 0, -1)
        self._emitted_at: tuple[int, int] = (-(2**63), 0)
        self._lt_range = [2**63, -(2**63)]

    # -- progress ---------------------------------------------------------------
    def on_progress(self, fn: Callable[[int, int | None], None] | None) -> None:
        """Call ``fn(bytes_read, total_bytes)`` as files are read (total None for a pipe)."""
        self._progress_fn = fn

    def total_bytes(self) -> int | None:
        sizes = [r.size for r in self._readers]
        return None if any(s is None for s in sizes) else sum(s for s in sizes if s is not None)

    def bytes_read(self) -> int:
        return sum(r.offset() if r.reader is not None else 0 for r in self._readers)

    def _progress(self, _reader: _FileReader) -> None:
        if self._progress_fn is not None:
            self._progress_fn(self.bytes_read(), self.total_bytes())

    # -- source ----------------------------------------------------------------
    def open(self) -> None:
        self._reset()
        readers = [_FileReader(self, i, p) for i, p in enumerate(self.paths)]
        try:
            for r in readers:
                r.open()
        except BaseException:
            for r in readers:
                r.close()
            raise
        self._readers = readers

    def _merged(self) -> Iterator[Message]:
        iters = [r.messages_iter() for r in self._readers]
        if len(iters) == 1:
            yield from iters[0]
            return
        keyed = [((m.log_time, k, m) for m in it) for k, it in enumerate(iters)]
        for _, _, m in heapq.merge(*keyed, key=lambda t: (t[0], t[1])):
            yield m

    def chunks(self) -> Iterator[list[Message]]:
        if not self._readers:
            self.open()
        size = self.chunk
        merged = self._merged()
        buf: list[Message] = []
        if self._resume is not None:
            # skip what a checkpointed run already emitted: everything before its last
            # log time, then as many messages at exactly that time as it had emitted
            t, ties = self._resume
            self._emitted_at = self._resume
            for m in merged:
                lt = m.log_time
                if lt < t or (lt == t and ties > 0):
                    ties -= lt == t
                    self._skipped_resume += 1
                    continue
                buf.append(m)
                break
            self._resume = None
        append = buf.append
        for m in merged:
            append(m)
            if len(buf) >= size:
                self._mark(buf)
                yield buf
                buf = []
                append = buf.append
        if buf:
            self._mark(buf)
            yield buf
        if self._damage and self.on_damage == "error":
            raise DataError(self.damage_report())

    def _mark(self, buf: list[Message]) -> None:
        """Remember the last emitted log time and how many messages at it were emitted."""
        t = buf[-1].log_time
        k = 0
        for m in reversed(buf):
            if m.log_time != t:
                break
            k += 1
        if k == len(buf) and t == self._emitted_at[0]:
            k += self._emitted_at[1]
        self._emitted_at = (t, k)

    def snapshot(self) -> dict[str, Any]:
        """The resume point: the last emitted log time and the count emitted at it."""
        t, k = self._resume if self._resume is not None else self._emitted_at
        return {"log_time": t, "ties": k}

    def restore(self, state: dict[str, Any]) -> None:
        if not state:
            return
        try:
            self._resume = (int(state["log_time"]), int(state["ties"]))
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"mcap-source state needs integer 'log_time' and 'ties'; got {state!r}") from None

    def close(self) -> None:
        for r in self._readers:
            r.close()

    # -- reporting --------------------------------------------------------------
    def _headers_of(self, name: str) -> bool:
        return any(h["path"] == name for h in self._headers)

    def damage_report(self) -> str:
        """One line per damaged spot (empty when the input was intact)."""
        if not self._damage:
            return ""
        head = (
            f"damaged MCAP input ({len(self._damage)} problem{'s' if len(self._damage) > 1 else ''}; "
            f"{self._emitted} messages before and around the damage were replayed and kept): "
        )
        return head + "; ".join(d.describe() for d in self._damage)

    @property
    def damage(self) -> list[Damage]:
        return list(self._damage)

    def channels(self) -> dict[str, ChannelInfo]:
        """Every topic seen, with its schema (first channel of that topic)."""
        return dict(self._channels)

    def metadata(self) -> list[dict[str, Any]]:
        return list(self._metadata)

    def position(self) -> dict[str, Any]:
        f, n, t = self._pos
        return {"file_index": f, "path": self.paths[f] if self.paths else "", "messages": n, "log_time": t}

    def stats(self) -> dict[str, Any]:
        return {
            "files": len(self.paths),
            "messages": sum(r.messages for r in self._readers),
            "emitted": self._emitted,
            "per_topic": dict(self._topic_counts),
            "skipped_topic_filter": self._skipped_topic,
            "skipped_before_resume": self._skipped_resume,
            "unknown_channel": self._unknown_channel,
            "channels_without_schema_record": self._missing_schema,
            "log_time_regressions": self._regressions,
            "payload_bytes": self._bytes_payload,
            "log_time_range": list(self._lt_range) if self._lt_range[0] <= self._lt_range[1] else None,
            "bytes_read": self.bytes_read() if self._readers else 0,
            "total_bytes": self.total_bytes() if self._readers else None,
            "chunks": self._chunks,
            "chunks_skipped": self._chunks_skipped,
            "metadata_records": len(self._metadata),
            "headers": list(self._headers),
            "other_records": dict(self._other_records),
            "damage": [d.to_json() for d in self._damage],
        }
