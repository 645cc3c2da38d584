"""Bags (rosbag2 in MCAP or sqlite3 storage, ROS 1 bags) as batches of CDR messages.

What a bag path holds (its files and topics) is :func:`~streamosr.io.rosbag.meta.resolve`
(re-exported here).

``rosbag-source`` replays them. At 1 kHz a bag holds one message per sample, so
it never makes one Python object per message: each decompressed chunk is
scanned by a compiled loop (numba) that finds every record, and the messages of
one topic in a chunk become one :class:`Ros2Batch` (zero-copy slices of the
chunk, at most ``batch`` messages) whose :meth:`Ros2Batch.columns` decodes them
all at once (:mod:`streamosr.io.rosbag.cdr`). Batches of one chunk are emitted in
the order of their last log time, which is the batch's log time; each batch's
``watermark`` is the log time up to which every message of the bag (any topic)
has been emitted with it or before it (exact for a bag whose chunks do not
overlap in time, as ROS 2 and rosbags write them), so a consumer can put
messages of several topics back in time order.

A bag in sqlite3 storage and a ROS 1 bag are read through rosbags' readers
(:mod:`streamosr.io.rosbag.db3`, :mod:`streamosr.io.rosbag.ros1`) into the same
batches: their messages, which those readers yield one at a time, are gathered
per topic (one buffer and offsets, :mod:`streamosr.io.rosbag.windows`), and a ROS 1
batch converts its payloads to CDR when it is first decoded.

>>> import os, tempfile
>>> from rosbags.rosbag2 import StoragePlugin, Writer
>>> from rosbags.typesys import Stores, get_typestore
>>> ts = get_typestore(Stores.ROS2_HUMBLE)
>>> S = ts.types["std_msgs/msg/String"]
>>> bag = os.path.join(tempfile.mkdtemp(), "bag")
>>> with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
...     c = w.add_connection("/chatter", S.__msgtype__, typestore=ts)
...     for k in range(3):
...         w.write(c, 10 + k, ts.serialize_cdr(S(f"hi {k}"), S.__msgtype__))
>>> resolve(bag).topics
{'/chatter': 'std_msgs/msg/String'}
>>> src = RosbagSource(paths=[bag])
>>> [(m.topic, m.log_time, m.payload.columns()["data"]) for c in src.chunks() for m in c]
[('/chatter', 12, ['hi 0', 'hi 1', 'hi 2'])]
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
from mcap.exceptions import EndOfFile, RecordLengthLimitExceeded
from mcap.records import Channel, Chunk, Schema
from mcap.records import Message as McapMessage

from streamosr.errors import ConfigError, DamagedInput, UserError
from streamosr.io.mcap.reader import READ_ERRORS, SkippingReader
from streamosr.io.mcap.records import ChunkError, decompress_chunk, split_chunk
from streamosr.io.rosbag.batch import Ros2Batch
from streamosr.io.rosbag.cdr import MessageBatch, gather
from streamosr.io.rosbag.db3 import read_sqlite3
from streamosr.io.rosbag.meta import BagInfo, is_bag, resolve
from streamosr.io.rosbag.ros1 import read_ros1
from streamosr.io.rosbag.unfinished import describe_end, repair_hint
from streamosr.message import Message
from streamosr.operator import Param, Source
from streamosr.records import ChannelInfo

__all__ = ["BagInfo", "Ros2Batch", "RosbagSource", "is_bag", "resolve", "warm_up"]


# -- chunk scanning -----------------------------------------------------------------------
@functools.cache
def _scanner() -> Any:
    from numba import njit

    @njit(cache=True)
    def scan(buf):  # pragma: no cover - compiled
        """(opcode, body start, body length) of every record; the offset where framing stopped."""
        n = buf.size
        cap = n // 9 + 1
        ops = np.empty(cap, np.uint8)
        starts = np.empty(cap, np.int64)
        lens = np.empty(cap, np.int64)
        pos = 0
        k = 0
        while pos + 9 <= n:
            ln = np.int64(0)
            for j in range(8):
                ln |= np.int64(buf[pos + 1 + j]) << (8 * j)
            body = pos + 9
            if ln < 0 or ln > n - body:
                break
            ops[k] = buf[pos]
            starts[k] = body
            lens[k] = ln
            k += 1
            pos = body + ln
        return ops[:k], starts[:k], lens[:k], pos

    return scan


def warm_up() -> None:
    """Compile the chunk scanner now (or load it from numba's cache), e.g. before timing it."""
    _scanner()(np.zeros(16, np.uint8))


class RosbagSource(Source):
    """Replay bags (rosbag2 folders, metadata.yaml, .mcap, .db3; ROS 1 .bag) as :class:`Ros2Batch` messages."""

    name = "rosbag-source"
    params = {
        "paths": Param(list, items=str, path=True, doc="bag folders (or their metadata.yaml, or .mcap/.db3 files, or ROS 1 .bag files), replayed in order"),
        "topics": Param(list, [], items=str, doc="only these topics (empty: every topic)"),
        "batch": Param(int, 4096, interval=(1, None), doc="most messages of one topic in one batch"),
        "chunk": Param(int, 64, interval=(1, None), doc="batches per chunk handed to the pipeline"),
        "validate_crcs": Param(bool, True, doc="check chunk CRCs"),
        "on_damage": Param(
            str, "error", choices=("error", "warn"),
            doc="damaged or unfinished bag: 'error' raises a DataError after emitting everything readable "
            "(exit code 2); 'warn' only reports it in the stats",
        ),
    }

    def validate(self) -> None:
        if not self.paths:
            raise ConfigError("paths", "a non-empty list of bag folders or .mcap files", self.paths)

    def setup(self) -> None:
        self._progress_fn: Callable[[int, int | None], None] | None = None
        self._total_bytes = self._done_bytes = 0
        self._allow = frozenset(self.topics) if self.topics else None
        self._skip_batches = 0
        self._reset()

    def _reset(self) -> None:
        self._bags: list[BagInfo] = []
        self._counts: dict[str, int] = {}
        self._channels: dict[str, ChannelInfo] = {}
        self._batches = 0
        self._messages = 0
        self._skipped_topic = 0
        self._regressions = 0
        self._last_lt = -(2**63)
        self._watermark = -(2**63)
        self._damage: list[str] = []
        self._unfinished: list[dict[str, Any]] = []

    def open(self) -> None:
        self._reset()
        try:
            self._bags = [resolve(p) for p in self.paths]
        except UserError as exc:
            raise UserError(f"step {self.step_name or self.name!r}: {exc}") from None
        self._total_bytes = sum(os.path.getsize(f) for b in self._bags for f in b.files if os.path.isfile(f))
        self._done_bytes = 0

    def on_progress(self, fn: Callable[[int, int | None], None] | None) -> None:
        """Call ``fn(bytes_read, total_bytes)`` as the bags' files are read."""
        self._progress_fn = fn

    def bags(self) -> list[BagInfo]:
        return list(self._bags)

    # -- reading -------------------------------------------------------------------------
    def _file_batches(self, path: str) -> Iterator[Ros2Batch]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, ChannelInfo] = {}
        loose: list[McapMessage] = []

        types = {t: ty for b in self._bags for t, ty in b.topics.items()}

        def add_channel(rec: Channel) -> None:
            sch = schemas.get(rec.schema_id)
            # a schema record lost to damage: the type the bag's summary or metadata.yaml gives
            name = sch.name if sch else types.get(rec.topic, "")
            info = ChannelInfo(rec.id, rec.topic, rec.message_encoding, rec.schema_id,
                               name, sch.encoding if sch else ("ros2msg" if name else ""),
                               bytes(sch.data) if sch else b"", dict(rec.metadata))
            channels[rec.id] = info
            self._channels.setdefault(rec.topic, info)

        def flush_loose() -> Iterator[Ros2Batch]:
            if not loose:
                return
            by: dict[int, list[McapMessage]] = {}
            for m in loose:
                by.setdefault(m.channel_id, []).append(m)
            loose.clear()
            out = []
            for cid, ms in by.items():
                ch = channels.get(cid)
                if ch is None:
                    continue
                lt = np.array([m.log_time for m in ms], np.int64)
                out.append(Ros2Batch(ch, lt, MessageBatch.from_list([bytes(m.data) for m in ms])))
            yield from self._count(sorted(out, key=lambda b: int(b.log_time[-1])))

        try:
            f = open(path, "rb")  # noqa: SIM115 - closed below
        except OSError as exc:
            raise UserError(f"{path}: cannot read ({exc.strerror or exc})") from None
        first = self._messages
        with f:
            reader = SkippingReader(f, emit_chunks=True, validate_crcs=self.validate_crcs,
                             record_size_limit=max(64, os.fstat(f.fileno()).st_size))
            good = 0  # byte offset after the last complete record
            last_lt = [-1]  # the last log time emitted from this file
            try:
                for rec in reader.records:
                    good = int(getattr(getattr(reader, "_stream", None), "count", good))
                    if isinstance(rec, Chunk):
                        yield from flush_loose()
                        for b in self._chunk_batches(path, rec, schemas, channels, add_channel):
                            last_lt[0] = max(last_lt[0], int(b.log_time[-1]))
                            yield b
                        if self._progress_fn is not None:
                            self._progress_fn(self._done_bytes + f.tell(), self._total_bytes)
                    elif isinstance(rec, Schema):
                        schemas[rec.id] = rec
                    elif isinstance(rec, Channel):
                        add_channel(rec)
                    elif isinstance(rec, McapMessage):
                        last_lt[0] = max(last_lt[0], int(rec.log_time))
                        loose.append(rec)
                        if len(loose) >= self.batch:
                            yield from flush_loose()
            except READ_ERRORS as exc:
                stopped: BaseException | None = exc
            else:
                stopped = None
            yield from flush_loose()
            if stopped is not None:
                self._file_ended(path, stopped, good, first, last_lt)
            self._done_bytes += os.fstat(f.fileno()).st_size

    def _file_ended(self, path: str, exc: BaseException, good: int, first: int, last_lt: list[int]) -> None:
        """Reading an MCAP file stopped at ``exc``: a cut file (it ends inside a record, or a record
        claims more bytes than are left) is unfinished, anything else damaged; both are named."""
        size = os.path.getsize(path)
        n = self._messages - first
        if isinstance(exc, (EndOfFile, EOFError, RecordLengthLimitExceeded)):
            problem = ("the file ends inside a record" if isinstance(exc, (EndOfFile, EOFError))
                       else "a record claims more bytes than the file holds")
            self._unfinished.append({"path": path, "offset": good, "size": size, "messages": n,
                                     "log_time": last_lt[0], "detail": problem})
            self._damage.append(describe_end(path, good, size, n, last_lt[0], problem))
            return
        self._damage.append(f"{path}: damaged at byte {good} of {size} ({type(exc).__name__}: {exc}); reading "
                            f"stopped after {n} messages of this file")

    def _other_batches(self, storage: str, path: str) -> Iterator[Ros2Batch]:
        """A sqlite3 storage file or a ROS 1 bag, read by rosbags (``bag_sqlite3``, ``bag_ros1``)."""
        read = read_sqlite3 if storage == "sqlite3" else read_ros1
        for window in read(path, batch=self.batch, window=4 * self.batch, damage=self._damage,
                           channels=self._channels, unfinished=self._unfinished):
            yield from self._count(window)
            if self._progress_fn is not None:
                self._progress_fn(self._done_bytes, self._total_bytes)
        self._done_bytes += os.path.getsize(path)

    def _chunk_batches(self, path: str, rec: Chunk, schemas: dict[int, Schema],
                       channels: dict[int, ChannelInfo], add_channel: Any) -> Iterator[Ros2Batch]:
        try:
            data = decompress_chunk(rec, validate_crc=self.validate_crcs)
        except ChunkError as exc:
            self._damage.append(f"{path}: damaged chunk ({exc}; skipped)")
            return
        buf = np.frombuffer(data, np.uint8)
        ops, starts, lens, end = _scanner()(buf)
        if end != buf.size:
            self._damage.append(f"{path}: bad record framing inside a chunk at byte {end} of {buf.size} "
                                "(the rest of the chunk skipped)")
        for k in np.flatnonzero((ops == 0x03) | (ops == 0x04)):
            s, ln = int(starts[k]), int(lens[k])
            try:
                recs = list(split_chunk(data[s - 9:s + ln]))
            except (ChunkError, UnicodeDecodeError) as exc:
                self._damage.append(f"{path}: a damaged schema or channel record in a chunk ({exc}; skipped)")
                continue
            for kind, r in recs:
                if kind == "schema":
                    schemas[r.id] = r
                elif kind == "channel":
                    add_channel(r)
        msg = ops == 0x05
        s = starts[msg]
        ln = lens[msg]
        if not s.size:
            return
        if np.any(ln < 22):
            self._damage.append(f"{path}: a message record shorter than its header in a chunk (chunk skipped)")
            return
        head = gather(buf, s, 14)  # channel id (u16), sequence (u32), log time (u64)
        cid = head[:, :2].copy().view("<u2").ravel().astype(np.int64)
        lt = head[:, 6:14].copy().view("<u8").ravel().astype(np.int64)
        out = []
        for c in np.unique(cid):
            ch = channels.get(int(c))
            idx = np.flatnonzero(cid == c)
            if ch is None:
                self._damage.append(f"{path}: {idx.size} message(s) of unknown channel {int(c)}")
                continue
            for a in range(0, idx.size, self.batch):
                sel = idx[a:a + self.batch]
                out.append(Ros2Batch(ch, lt[sel], MessageBatch(buf, s[sel] + 22, ln[sel] - 22)))
        out.sort(key=lambda b: int(b.log_time[-1]))
        yield from self._count(out)

    def _count(self, batches: list[Ros2Batch]) -> Iterator[Ros2Batch]:
        # watermark: all messages up to the earliest first log time still to come were emitted
        rest = [int(b.log_time[0]) for b in batches]
        tail = np.minimum.accumulate(np.array(rest[::-1] or [0], np.int64))[::-1]
        for i, b in enumerate(batches):
            nxt = int(tail[i + 1]) - 1 if i + 1 < len(batches) else int(max(x.log_time[-1] for x in batches))
            self._watermark = max(self._watermark, nxt)
            b.watermark = self._watermark
            topic = b.topic
            self._counts[topic] = self._counts.get(topic, 0) + len(b)
            self._messages += len(b)
            if self._allow is not None and topic not in self._allow:
                self._skipped_topic += len(b)
                continue
            yield b

    def chunks(self) -> Iterator[list[Message]]:
        if not self._bags:
            self.open()
        buf: list[Message] = []
        damaged_bags: list[str] = []  # the bags to name in the repair hint
        for bag in self._bags:
            before = len(self._damage)
            for path in bag.files:
                for b in (self._file_batches(path) if bag.storage == "mcap" else self._other_batches(bag.storage, path)):
                    lt = int(b.log_time[-1])
                    self._batches += 1
                    if self._batches <= self._skip_batches:
                        continue
                    if lt < self._last_lt:
                        self._regressions += 1
                    self._last_lt = max(lt, self._last_lt)
                    buf.append(Message(b.topic, lt, b))
                    if len(buf) >= self.chunk:
                        yield buf
                        buf = []
            if len(self._damage) > before:
                damaged_bags.append(bag.path)
        if buf:
            yield buf
        if self._damage and self.on_damage == "error":
            exc = DamagedInput(self.damage_report())
            exc.hint = repair_hint(damaged_bags)
            raise exc

    def damage_report(self) -> str:
        """One line naming every unfinished or damaged file (empty when the bags were intact)."""
        if not self._damage:
            return ""
        what = "unfinished bag" if len(self._unfinished) == len(self._damage) else "damaged bag input"
        return f"{what} (everything readable was replayed): " + "; ".join(self._damage)

    # -- state and reporting -------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """The resume point: how many batches were emitted (batching is deterministic)."""
        return {"batches": max(self._batches, self._skip_batches)}

    def restore(self, state: dict[str, Any]) -> None:
        if state:
            try:
                self._skip_batches = int(state["batches"])
            except (KeyError, TypeError, ValueError):
                raise ValueError(f"rosbag-source state needs an integer 'batches'; got {state!r}") from None

    def position(self) -> dict[str, Any]:
        return {"batches": self._batches, "log_time": self._last_lt}

    def channels(self) -> dict[str, ChannelInfo]:
        return dict(self._channels)

    def stats(self) -> dict[str, Any]:
        return {
            "bags": [b.path for b in self._bags],
            "files": sum(len(b.files) for b in self._bags),
            "messages": self._messages,
            "batches": self._batches,
            "per_topic": dict(self._counts),
            "skipped_topic_filter": self._skipped_topic,
            "log_time_regressions": self._regressions,
            "damage": list(self._damage),
            "unfinished": [dict(u) for u in self._unfinished],
        }
