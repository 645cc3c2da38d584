"""Buffers and event parsing behind :class:`streamosr_haptics.operators.sensor.SensorDecoderOperator`.

:class:`SensorStream` holds one sensor stream's undecoded batches and packs them
into contiguous arrays; :class:`OpenTrial` is one trial's bookkeeping;
:func:`parse_event` and :func:`parse_truth` validate the JSON trial events and
ground truth of ``recordings/FORMAT.md``. Pure data handling: no files, no sockets.

>>> tid, truth = parse_truth({"trial_id": "s/cup/tap/0", "stiffness": 1, "viscosity": 2.0,
...                           "restitution": 0.5, "friction": 0.2})
>>> tid, truth["stiffness"]
('s/cup/tap/0', 1.0)
>>> parse_truth({"trial_id": "s/cup/tap/0", "stiffness": "stiff"})
Traceback (most recent call last):
...
ValueError: field 'stiffness' must be a number; got 'stiff'
"""

from __future__ import annotations

import dataclasses
import struct
from typing import Any

import numpy as np

from streamosr_haptics.operators.codec import CHANNELS
from streamosr_haptics.operators.messages import PRIMITIVES, PROPERTIES, TrialInfo

__all__ = ["INF", "SENSORS", "OpenTrial", "SensorStream", "batch_layout", "parse_event", "parse_truth"]

INF = np.iinfo(np.int64).max
_I8, _F4 = np.dtype("<i8"), np.dtype("<f4")  # made once: a dtype string is parsed at every call
#: the sample streams, in the order the decoder keeps them
SENSORS = ("force", "position", "command")


def batch_layout(n: int, n_ch: int) -> tuple[int, struct.Struct, tuple[int, ...], int]:
    """For a batch of ``n >= 1`` samples: its size, one struct reading the first and last
    stamp and every channel's element count (FORMAT.md layout), the expected counts, and
    where the counts start in the unpacked tuple (1 when n == 1: first and last are one
    stamp). Empty batches have a layout of their own (:func:`streamosr_haptics.operators.codec.empty_batch_problem`)."""
    need = 12 + 8 * n + n_ch * (4 + 4 * n)
    counts = "".join(f"I{4 * n}x" for _ in range(n_ch))
    if n == 1:
        return need, struct.Struct("<12xq" + counts), (n,) * n_ch, 1
    return need, struct.Struct(f"<12xq{8 * (n - 2)}xq" + counts), (n,) * n_ch, 2


class SensorStream:
    """The buffered, not yet emitted samples of one sensor stream.

    Validated messages are kept as raw CDR bytes (``raw``) and decoded in bulk
    by :meth:`pack`: consecutive messages of the same size are joined and read
    with one ``numpy.frombuffer`` per field, which gives the same arrays as
    :func:`streamosr_haptics.operators.codec.decode_batch` message by message (a test checks it)
    at a fraction of the per-message cost.
    """

    __slots__ = ("kind", "n_ch", "t", "ch", "raw", "last", "seen", "count", "layouts", "span")

    def __init__(self, kind: str):
        self.kind = kind
        self.n_ch = len(CHANNELS[kind])
        self.t = np.empty(0, np.int64)
        #: the decoded channels, one row each (float64, shape ``(n_ch, len(t))``)
        self.ch = np.empty((self.n_ch, 0), np.float64)
        self.raw: list[tuple[Any, int, int]] = []  # (bytes, n, size) or (None, arrays...) decoded
        self.last = -INF  # last accepted stamp
        self.seen = False
        self.count = 0  # samples buffered (decoded or not)
        self.layouts: dict[int, Any] = {}
        #: first stamp, last stamp, sample steps and their time inside messages
        self.span = [INF, -INF, 0, 0]

    def add_raw(self, data: Any, n: int, size: int, last: int) -> None:
        self.raw.append((data, n, size))
        self.count += n
        self.last = last
        self.seen = True

    def add_arrays(self, t: np.ndarray, ch: list[np.ndarray]) -> None:
        self.raw.append((None, t, ch))  # type: ignore[arg-type]
        self.count += len(t)
        self.last = int(t[-1])
        self.seen = True

    def pack(self) -> list[tuple[int, int]]:
        """Decode the raw messages; returns (first bad stamp, count) of stamps that did not increase.

        Consecutive messages of one size are read together: their stamps with one
        ``frombuffer`` and every channel with one more (a channel's element count sits
        before its values, so the channels of a message are rows of one float32 block,
        count first); float32 becomes float64 on the way. A live 10-sample message
        costs a handful of numpy calls whatever the number of channels.
        """
        if not self.raw:
            return []
        raw, self.raw = self.raw, []
        nch = self.n_ch
        ts: list[np.ndarray] = [self.t] if len(self.t) else []
        cs: list[np.ndarray] = [self.ch] if len(self.t) else []
        i, m = 0, len(raw)
        while i < m:
            data, n, size = raw[i]
            if data is None:  # already decoded (after repairing its stamps)
                ts.append(n)  # type: ignore[arg-type]
                cs.append(np.asarray(size, np.float64).reshape(nch, -1))
                i += 1
                continue
            j = i + 1
            while j < m and raw[j][0] is not None and raw[j][2] == size and raw[j][1] == n:
                j += 1
            g = j - i
            buf = data if g == 1 else b"".join([r[0] for r in raw[i:j]])
            if g == 1:
                ts.append(np.frombuffer(buf, _I8, n, 12))
                cs.append(np.frombuffer(buf, _F4, nch * (n + 1), 12 + 8 * n).reshape(nch, n + 1)[:, 1:])
            else:
                words = np.frombuffer(buf, np.uint8).reshape(g, size)
                ts.append(words[:, 12 : 12 + 8 * n].view("<i8").reshape(g * n))
                block = words[:, 12 + 8 * n : 12 + 8 * n + nch * 4 * (n + 1)].view("<f4").reshape(g, nch, n + 1)
                cs.append(block[:, :, 1:].transpose(1, 0, 2).reshape(nch, g * n))
            i = j
        if len(ts) == 1:
            self.t = ts[0].astype(np.int64)  # a copy: never a view of a message's bytes
            self.ch = cs[0].astype(np.float64)
        else:
            self.t = np.concatenate(ts)
            self.ch = np.concatenate(cs, axis=1, dtype=np.float64)
        total = self.count = len(self.t)
        if total > 1 and np.count_nonzero(self.t[1:] > self.t[:-1]) != total - 1:
            return self._repair()
        return []

    def take_aligned(self, t: np.ndarray, t_bytes: bytes) -> np.ndarray | None:
        """The live fast lane of alignment: when this stream's only pending data is one message
        whose stamps are exactly ``t`` (``t_bytes``, compared as bytes), its channels as float64
        (``(n_ch, len(t))``), keeping only its last sample, as :meth:`pack`, aligning and
        releasing everything before ``t[-1]`` would; else ``None`` (nothing changed)."""
        raw = self.raw
        if len(raw) != 1:
            return None
        data, n, _size = raw[0]
        if data is None or n != len(t) or data[12 : 12 + 8 * n] != t_bytes:
            return None
        nch = self.n_ch
        block = np.frombuffer(data, _F4, nch * (n + 1), 12 + 8 * n).reshape(nch, n + 1)[:, 1:].astype(np.float64)
        self.raw = []
        self.t = t[-1:]
        self.ch = block[:, -1:]
        self.count = 1
        return block

    def _repair(self) -> list[tuple[int, int]]:
        t = self.t
        prev = np.maximum.accumulate(np.concatenate(([t[0] - 1], t[:-1])))
        good = t > prev
        bad = ~good
        first = int(t[bad][0])
        count = int(bad.sum())
        self.t = t[good]
        self.ch = self.ch[:, good]
        self.count = len(self.t)
        self.last = int(self.t[-1]) if len(self.t) else self.last
        return [(first, count)]

    def drop_before(self, index: int) -> None:
        if index > 0:
            self.t = self.t[index:]
            self.ch = self.ch[:, index:]
            self.count = len(self.t) + sum(len(r[1]) if r[0] is None else r[1] for r in self.raw)

    def clear(self) -> None:
        """Forget every buffered sample (the bookkeeping stays)."""
        self.t = np.empty(0, np.int64)
        self.ch = np.empty((self.n_ch, 0), np.float64)
        self.raw = []
        self.count = 0

    def to_state(self) -> dict[str, Any]:
        """The buffered samples and bookkeeping (call :meth:`pack` first); ``layouts`` is a cache."""
        if self.raw:
            raise RuntimeError("pack() before to_state")
        return {
            "t": self.t.copy(),
            "ch": [np.asarray(c, np.float64) for c in self.ch],
            "last": int(self.last),
            "seen": self.seen,
            "span": [int(x) for x in self.span],
        }

    @classmethod
    def from_state(cls, kind: str, s: dict[str, Any]) -> SensorStream:
        st = cls(kind)
        st.t = np.asarray(s["t"], np.int64)
        st.ch = np.asarray(s["ch"], np.float64).reshape(st.n_ch, len(st.t))
        st.count = len(st.t)
        st.last = int(s["last"])
        st.seen = bool(s["seen"])
        st.span = [int(x) for x in s["span"]]
        return st


@dataclasses.dataclass(eq=False, slots=True)
class OpenTrial:
    """A trial being assembled: its info, end (when known), flags and what was emitted."""

    info: TrialInfo
    end_ns: int | None = None
    #: problem key -> the first text given for it (the TrialEnd's reasons, in order)
    reasons: dict[str, str] = dataclasses.field(default_factory=dict)
    emitted: int = 0
    first_t: int | None = None  # first force stamp seen in the trial
    last_t: int | None = None  # last force stamp seen in the trial
    #: median force-stamp interval of the trial's first batch (>= 3 samples): its sample period
    period_ns: int | None = None

    def flag(self, key: str, text: str) -> None:
        if key not in self.reasons:
            self.reasons[key] = text

    def to_state(self) -> dict[str, Any]:
        state = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        state["info"] = self.info.to_json()
        state["reasons"] = dict(self.reasons)
        return state

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> OpenTrial:
        """What :meth:`to_state` wrote (a key it did not write is an error, not a default)."""
        missing = sorted({f.name for f in dataclasses.fields(cls)} - set(s))
        if missing:
            raise ValueError(f"trial state without {', '.join(missing)}")
        return cls(**{**s, "info": TrialInfo(**s["info"]), "reasons": dict(s["reasons"])})


def parse_event(obj: dict[str, Any]) -> tuple[str, int, TrialInfo, str, str]:
    """Validate a trial event; returns (event, stamp, info, status, reason)."""

    def need(key: str, ok: bool, expected: str) -> None:
        if not ok:
            got = obj.get(key, "<missing>")
            raise ValueError(f"field {key!r} must be {expected}; got {got!r}")

    ev = obj.get("event")
    need("event", ev in ("start", "end"), "'start' or 'end'")
    stamp = obj.get("stamp_ns")
    need("stamp_ns", isinstance(stamp, int) and not isinstance(stamp, bool), "an integer")
    for key in ("session", "object", "trial_id"):
        need(key, isinstance(obj.get(key), str), "a string")
    need("primitive", obj.get("primitive") in PRIMITIVES, "one of " + ", ".join(PRIMITIVES))
    rep = obj.get("repetition")
    need("repetition", isinstance(rep, int) and not isinstance(rep, bool) and rep >= 0, "an integer >= 0")
    status = obj.get("status", "ok")
    need("status", status in ("ok", "aborted"), "'ok' or 'aborted'")
    reason = obj.get("reason", "")
    info = TrialInfo(obj["trial_id"], obj["session"], obj["object"], obj["primitive"], rep, stamp)
    return ev, stamp, info, status, str(reason)


def parse_truth(obj: dict[str, Any]) -> tuple[str, dict[str, float]]:
    """Validate a ground-truth record; returns (trial id, property -> value)."""
    tid = obj.get("trial_id")
    if not isinstance(tid, str):
        raise ValueError(f"field 'trial_id' must be a string; got {tid!r}")
    truth: dict[str, float] = {}
    for k in PROPERTIES:
        v = obj.get(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"field {k!r} must be a number; got {v!r}")
        truth[k] = float(v)
    return tid, truth
