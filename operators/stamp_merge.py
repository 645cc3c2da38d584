"""Emit sensor samples and trial events in stamp order, as the decoder's input records.

Both ROS 2 adapters (``ros2-haptics``) and the trial finder (``trial-finder``)
produce what ``sensor-decoder`` consumes (``recordings/FORMAT.md``): force,
position (and command) batches as CDR and trial events as JSON, each wrapped
in the engine's raw record (:class:`streamosr.records.RawRecord`, as ``mcap-source`` would
have read it from a file). :class:`StampMerger` holds samples per stream and events
until every stream has passed an event's stamp, then emits, for each event in
stamp order, the samples before it (``< start``; ``<= end``), then the event.
So no emitted batch straddles a trial boundary. Samples are emitted in blocks
of ``block_ms`` aligned to the stamp clock (and cut at the events), so each stream's
batches depend only on the samples and events, never on how they came batched (the order
between streams, and the log times given from it, may).

>>> import numpy as np
>>> from streamosr_haptics.operators.codec import decode_batch
>>> out = []
>>> mg = StampMerger(("force", "position"), prefix="")
>>> t = np.arange(10, dtype=np.int64)
>>> mg.add_samples("force", t, [t * 1.0, t * 0.0])
>>> mg.add_event(4, "start", b'{"event": "start"}')
>>> mg.add_samples("position", t, [t * 1.0, t * 0.0])
>>> mg.drain(out.append, final=True)
>>> [(m.topic, len(decode_batch(m.payload.data, 2)[0]) if m.topic != "/haptics/trial" else "event") for m in out]
[('/haptics/force', 4), ('/haptics/position', 4), ('/haptics/trial', 'event'), ('/haptics/force', 6), ('/haptics/position', 6)]
"""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr.message import Message
from streamosr.operator import Emit
from streamosr.records import ChannelInfo, RawRecord
from streamosr_haptics.operators.codec import ENCODINGS, SCHEMA_TEXT, SCHEMAS, TOPICS, encode_batch

__all__ = ["StampMerger", "record_channel"]

_ENC = {k: v[0] for k, v in ENCODINGS.items()}  # kind -> message encoding
_SCHEMA_ENC = dict(ENCODINGS.values())  # message encoding -> schema encoding
_INF = 2**63 - 1


def record_channel(kind: str, prefix: str = "") -> ChannelInfo:
    """The channel of a synthesised record of ``kind`` (topic ``prefix + TOPICS[kind]``; ids 0:
    no file defines it)."""
    enc = _ENC[kind]
    return ChannelInfo(0, prefix + TOPICS[kind], enc, 0, SCHEMAS[kind], _SCHEMA_ENC[enc], SCHEMA_TEXT[kind].encode())


class StampMerger:
    """Per-stream sample buffers and pending events, drained in stamp order."""

    def __init__(self, streams: tuple[str, ...], prefix: str = "", block_ms: float = 500.0):
        self.streams = streams
        self.prefix = prefix
        self.block = max(1, int(block_ms * 1_000_000))
        self.channels = {k: record_channel(k, prefix) for k in (*streams, "trial", "ground_truth")}
        self._t: dict[str, list[np.ndarray]] = {k: [] for k in streams}
        self._v: dict[str, list[list[np.ndarray]]] = {k: [] for k in streams}
        self.last = dict.fromkeys(streams, -_INF)  # newest stamp received per stream
        self.seen = dict.fromkeys(streams, False)
        self._events: list[tuple[int, int, int, bytes, str]] = []  # (cut, order, stamp, json bytes, kind)
        self._order = 0
        self._lt = -_INF
        self.emitted_samples = dict.fromkeys(streams, 0)
        self.emitted_events = 0

    # -- input -----------------------------------------------------------------------------
    def add_samples(self, kind: str, stamps: np.ndarray, values: list[np.ndarray]) -> None:
        if not len(stamps):
            return
        self._t[kind].append(np.asarray(stamps, np.int64))
        self._v[kind].append([np.asarray(v, np.float64) for v in values])
        self.last[kind] = max(self.last[kind], int(stamps[-1]))
        self.seen[kind] = True

    def add_event(self, stamp: int | None, event: str, data: bytes, kind: str = "trial") -> None:
        """A trial event (``event`` "start"/"end") or, with ``kind="ground_truth"``, ground truth
        (emitted after the samples at its stamp); ``stamp`` None: emit at the next drain."""
        s = -_INF if stamp is None else int(stamp)
        # a start cuts before its stamp (samples at the stamp belong to the trial), an end after
        self._events.append((s - 1 if event == "start" and stamp is not None else s, self._order, s, data, kind))
        self._order += 1

    def horizon(self) -> int:
        """Samples up to this stamp have arrived on every stream seen so far."""
        lasts = [self.last[k] for k in self.streams if self.seen[k]]
        return min(lasts) if lasts else -_INF

    def pending(self) -> int:
        return sum(int(sum(t.size for t in self._t[k])) for k in self.streams)

    # -- output ----------------------------------------------------------------------------
    def _take(self, kind: str, upto: int) -> tuple[np.ndarray, list[np.ndarray]] | None:
        ts = self._t[kind]
        if not ts:
            return None
        t = np.concatenate(ts) if len(ts) > 1 else ts[0]
        vals = self._v[kind]
        v = [np.concatenate([b[c] for b in vals]) if len(vals) > 1 else vals[0][c] for c in range(len(vals[0]))]
        n = int(np.searchsorted(t, upto, side="right"))
        if n == 0:
            self._t[kind], self._v[kind] = [t], [v]
            return None
        if n == t.size:
            self._t[kind], self._v[kind] = [], []
        else:
            self._t[kind], self._v[kind] = [t[n:]], [[c[n:] for c in v]]
        return t[:n], [c[:n] for c in v]

    def _emit_samples(self, emit: Emit, upto: int) -> None:
        taken = {k: self._take(k, upto) for k in self.streams}
        blocks = {k: t[0] // self.block for k, t in taken.items() if t is not None}
        if not blocks:
            return
        ids = np.unique(np.concatenate(list(blocks.values())))
        for b in ids.tolist():  # one message per block and stream, blocks in order
            for kind in self.streams:
                got = taken[kind]
                if got is None:
                    continue
                lo, hi = np.searchsorted(blocks[kind], [b, b + 1])
                if lo == hi:
                    continue
                t = got[0][lo:hi]
                self._lt = max(self._lt, int(t[-1]))
                ch = self.channels[kind]
                data = encode_batch(t, [c[lo:hi] for c in got[1]])
                emit(Message(ch.topic, self._lt, RawRecord(ch, data, self._lt)))
                self.emitted_samples[kind] += int(t.size)

    def drain(self, emit: Emit, *, until: int | None = None, final: bool = False) -> None:
        """Emit everything up to ``min(horizon, until)`` (everything when ``final``)."""
        h = _INF if final else self.horizon()
        if until is not None and not final:
            h = min(h, until)
        if self._events:
            self._events.sort()
            while self._events and self._events[0][0] <= h:
                cut, _, stamp, data, kind = self._events.pop(0)
                self._emit_samples(emit, cut)
                self._lt = max(self._lt, stamp)
                lt = self._lt if self._lt > -_INF else 0
                emit(Message(self.channels[kind].topic, lt, RawRecord(self.channels[kind], data, lt)))
                self.emitted_events += 1
        # whole blocks only (a block is complete once a later stamp has arrived on every stream)
        self._emit_samples(emit, h if h == _INF else ((h + 1) // self.block) * self.block - 1)

    # -- state -------------------------------------------------------------------------------
    def to_state(self) -> dict[str, Any]:
        out: dict[str, Any] = {"last": dict(self.last), "seen": dict(self.seen), "lt": self._lt,
                               "order": self._order, "events": [[e[0], e[1], e[2], e[3].decode(), e[4]] for e in self._events],
                               "emitted_samples": dict(self.emitted_samples), "emitted_events": self.emitted_events}
        for k in self.streams:
            got = self._take(k, _INF)
            t, v = got if got is not None else (np.zeros(0, np.int64), [])
            if got is not None:
                self._t[k], self._v[k] = [t], [v]
            out[f"t_{k}"] = t
            out[f"n_{k}"] = len(v)
            for c, a in enumerate(v):
                out[f"v_{k}_{c}"] = a
        return out

    @classmethod
    def from_state(cls, st: dict[str, Any], streams: tuple[str, ...], **settings: Any) -> StampMerger:
        """A merger of ``streams`` (and ``settings``) holding what :meth:`to_state` returned."""
        mg = cls(streams, **settings)
        mg.last = {k: int(v) for k, v in st["last"].items()}
        mg.seen = {k: bool(v) for k, v in st["seen"].items()}
        mg._lt = int(st["lt"])
        mg._order = int(st["order"])
        mg._events = [(int(a), int(b), int(c), str(d).encode(), str(k)) for a, b, c, d, k in st["events"]]
        mg.emitted_samples = {k: int(v) for k, v in st["emitted_samples"].items()}
        mg.emitted_events = int(st["emitted_events"])
        for k in mg.streams:
            t = np.asarray(st[f"t_{k}"], np.int64)
            n = int(st[f"n_{k}"])
            mg._t[k] = [t] if t.size else []
            mg._v[k] = [[np.asarray(st[f"v_{k}_{c}"], np.float64) for c in range(n)]] if t.size else []
        return mg

