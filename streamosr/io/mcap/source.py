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
``on_damage = "error"`` (the default) the source raises a :class:`~streamosr.errors.DamagedInput` (a ``DataError``)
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
from collections.abc import Callable, Iterator
from itertools import count
from typing import Any

from streamosr.errors import ConfigError, DamagedInput
from streamosr.io.mcap.reader import READ_ERRORS, Damage, FileReader
from streamosr.message import Message
from streamosr.operator import Param, Source
from streamosr.records import ChannelInfo, RawRecord

__all__ = ["Damage", "McapSource", "RawRecord", "ChannelInfo", "READ_ERRORS"]


class McapSource(Source):
    """Replay MCAP files (``-`` = standard input) as raw records, merged by log time."""

    name = "mcap-source"
    params = {
        "paths": Param(list, items=str, path=True, doc="MCAP files to replay ('-' reads standard input)"),
        "topics": Param(list, [], items=str, doc="only these topics (empty: every topic)"),
        "chunk": Param(int, 256, interval=(1, None), doc="messages per chunk handed to the pipeline"),
        "read_ahead": Param(int, 2, interval=(1, 64),
                            doc="MCAP chunks unpacked (decompressed, CRC-checked, split) on a second thread ahead "
                                "of the one handed on; a larger `chunk` needs more to keep that thread busy "
                                "(each holds its uncompressed bytes, a few MB)"),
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
            raise ConfigError("paths", "a non-empty list of MCAP files", self.paths)
        if self.paths.count("-") > 1:
            raise ConfigError("paths", "at most one '-' (standard input)", self.paths)

    def setup(self) -> None:
        self._allow = frozenset(self.topics) if self.topics else None
        self._resume: tuple[int, int] | None = None
        self._progress_fn: Callable[[int, int | None], None] | None = None
        self._reset()

    def _reset(self) -> None:
        self._readers: list[FileReader] = []
        self._skipped_resume = 0  # skipped here, at a restored resume point (the readers count theirs)
        self._emitted_at: tuple[int, int] = (-(2**63), 0)

    # -- what the files' readers counted (each keeps its own ReadCounts) ---------
    def _sum(self, name: str) -> int:
        return sum(getattr(r.counts, name) for r in self._readers)

    def _in_read_order(self, name: str) -> list[Any]:
        return [x for _, x in sorted((t for r in self._readers for t in getattr(r.counts, name)), key=lambda t: t[0])]

    @property
    def damage_found(self) -> list[Damage]:
        """Every damaged spot, in the order the files' readers met them."""
        return self._in_read_order("damage")

    # -- progress ---------------------------------------------------------------
    def on_progress(self, fn: Callable[[int, int | None], None] | None) -> None:
        """Call ``fn(bytes_read, total_bytes)`` as files are read (total None for a pipe)."""
        self._progress_fn = fn

    def total_bytes(self) -> int | None:
        sizes = [r.size for r in self._readers]
        return None if any(s is None for s in sizes) else sum(s for s in sizes if s is not None)

    def bytes_read(self) -> int:
        return sum(r.offset() if r.reader is not None else 0 for r in self._readers)

    def _progress(self) -> None:
        if self._progress_fn is not None:
            self._progress_fn(self.bytes_read(), self.total_bytes())

    # -- source ----------------------------------------------------------------
    def open(self) -> None:
        self._reset()
        tick = count().__next__  # one clock for every file: what each found merges in reading order
        readers = [FileReader(i, p, validate_crcs=self.validate_crcs, topics=self._allow,
                              start_after_ns=self.start_after_ns, step_name=self.step_name, tick=tick,
                              on_progress=self._progress, ahead=self.read_ahead) for i, p in enumerate(self.paths)]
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
        if self._any_damage() and self.on_damage == "error":
            raise DamagedInput(self.damage_report())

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
    def _any_damage(self) -> bool:
        return any(r.counts.damage for r in self._readers)

    def damage_report(self) -> str:
        """One line per damaged spot (empty when the input was intact)."""
        found = self.damage_found
        if not found:
            return ""
        head = (
            f"damaged MCAP input ({len(found)} problem{'s' if len(found) > 1 else ''}; "
            f"{self._sum('emitted')} messages before and around the damage were replayed and kept): "
        )
        return head + "; ".join(d.describe() for d in found)

    @property
    def damage(self) -> list[Damage]:
        return list(self.damage_found)

    def channels(self) -> dict[str, ChannelInfo]:
        """Every topic seen, with its schema (first channel of that topic)."""
        first = sorted(((t, topic, info) for r in self._readers for topic, (t, info) in r.counts.channels.items()),
                       key=lambda x: x[0])
        out: dict[str, ChannelInfo] = {}
        for _, topic, info in first:
            out.setdefault(topic, info)
        return out

    def metadata(self) -> list[dict[str, Any]]:
        return self._in_read_order("metadata")

    def position(self) -> dict[str, Any]:
        last = max(((r.counts.last, r.index) for r in self._readers), default=((-1, 0, -1), 0))
        (tick, n, t), f = last
        if tick < 0:
            f = 0
        return {"file_index": f, "path": self.paths[f] if self.paths else "", "messages": n, "log_time": t}

    def _per_topic(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self._readers:
            for topic, n in r.counts.per_topic.items():
                out[topic] = out.get(topic, 0) + n
        return out

    def _other_records(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self._readers:
            for kind, n in r.counts.other_records.items():
                out[kind] = out.get(kind, 0) + n
        return out

    def stats(self) -> dict[str, Any]:
        lt_min = min((r.counts.lt_min for r in self._readers), default=2**63)
        lt_max = max((r.counts.lt_max for r in self._readers), default=-(2**63))
        return {
            "files": len(self.paths),
            "messages": self._sum("messages"),
            "emitted": self._sum("emitted"),
            "per_topic": self._per_topic(),
            "skipped_topic_filter": self._sum("skipped_topic"),
            "skipped_before_resume": self._skipped_resume + self._sum("skipped_resume"),
            "unknown_channel": self._sum("unknown_channel"),
            "channels_without_schema_record": self._sum("missing_schema"),
            "log_time_regressions": self._sum("regressions"),
            "payload_bytes": self._sum("payload_bytes"),
            "log_time_range": [lt_min, lt_max] if lt_min <= lt_max else None,
            "bytes_read": self.bytes_read() if self._readers else 0,
            "total_bytes": self.total_bytes() if self._readers else None,
            "chunks": self._sum("chunks"),
            "chunks_skipped": self._sum("chunks_skipped"),
            "metadata_records": len(self.metadata()),
            "headers": self._in_read_order("headers"),
            "other_records": self._other_records(),
            "damage": [d.to_json() for d in self.damage_found],
        }
