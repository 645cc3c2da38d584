"""Latency histograms with fixed bins, and the process's garbage-collector pauses.

A live worker times each input message in stages (the transport up to its subscriber, the
wait in its queue, the compute until the batch's outputs are published) and publishes the
counts with its metrics; whoever reads them (``bench live``) adds histograms up and reads
percentiles off them. The bins are fixed (10 per decade from 10 us to 100 s), so counts from
different processes and moments add up by position and travel as plain lists.

>>> h = StageHistogram()
>>> for ms in (0.5, 0.6, 0.7, 12.0):
...     h.add_ns(int(ms * 1e6))
>>> h.n
4
>>> round(percentile(h.counts, 50), 2), round(percentile(h.counts, 100), 1)
(0.63, 12.6)
>>> percentile(merge([h.counts, h.counts]), 50) == percentile(h.counts, 50)
True
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Iterable, Sequence

__all__ = ["BINS", "BIN_LOW_MS", "PER_DECADE", "GcPauses", "StageHistogram", "bin_upper_ms", "merge",
           "percentile"]

#: lower edge of the first bin (ms); anything faster counts there
BIN_LOW_MS = 0.01
#: bins per decade
PER_DECADE = 10
#: number of bins (7 decades: 10 us to 100 s; slower counts in the last one)
BINS = 7 * PER_DECADE


def bin_upper_ms(i: int) -> float:
    """Upper edge of bin ``i`` in ms.

    >>> round(bin_upper_ms(0), 5), round(bin_upper_ms(BINS - 1))
    (0.01259, 100000)
    """
    return BIN_LOW_MS * 10 ** ((i + 1) / PER_DECADE)


class StageHistogram:
    """Counts of durations in the fixed bins (:data:`BINS`), plus their sum and maximum."""

    __slots__ = ("counts", "n", "sum_ms", "max_ms")

    def __init__(self) -> None:
        self.counts = [0] * BINS
        self.n = 0
        self.sum_ms = 0.0
        self.max_ms = 0.0

    def add_ns(self, ns: int) -> None:
        """Count one duration of ``ns`` nanoseconds (negative: clocks apart, counted as 0)."""
        ms = ns / 1e6 if ns > 0 else 0.0
        i = int(PER_DECADE * math.log10(ms / BIN_LOW_MS)) if ms > BIN_LOW_MS else 0
        self.counts[i if i < BINS else BINS - 1] += 1
        self.n += 1
        self.sum_ms += ms
        if ms > self.max_ms:
            self.max_ms = ms

    def to_json(self) -> dict:
        return {"n": self.n, "sum_ms": self.sum_ms, "max_ms": self.max_ms, "counts": list(self.counts)}


def merge(histograms: Iterable[Sequence[int]]) -> list[int]:
    """The bin-wise sum of count lists."""
    out = [0] * BINS
    for counts in histograms:
        for i, c in enumerate(counts):
            out[i] += c
    return out


def percentile(counts: Sequence[int], q: float) -> float:
    """The ``q``-th percentile (0..100) of binned durations, in ms: the upper edge of the bin
    it falls in, interpolated geometrically inside the bin (NaN for no counts)."""
    total = sum(counts)
    if total == 0:
        return math.nan
    rank = q / 100.0 * total
    seen = 0
    for i, c in enumerate(counts):
        if c and seen + c >= rank:
            frac = (rank - seen) / c
            lo = BIN_LOW_MS * 10 ** (i / PER_DECADE) if i else 0.0
            hi = bin_upper_ms(i)
            return hi if lo == 0.0 else lo * (hi / lo) ** frac
        seen += c
    return bin_upper_ms(BINS - 1)


class GcPauses:
    """The garbage collector's pauses in this process, from ``gc.callbacks`` (every thread's
    collections: the GIL stops them all).

    >>> with GcPauses() as p:
    ...     _ = gc.collect()
    >>> p.collections >= 1 and p.pause_s >= 0.0
    True
    """

    def __init__(self) -> None:
        self.collections = 0
        self.pause_s = 0.0
        self.max_ms = 0.0
        self.over_1ms = 0
        self._t0: float | None = None

    def _cb(self, phase: str, info: dict) -> None:
        # no lock: the callback runs in whichever thread's allocation started the collection,
        # possibly one inside to_json (a lock held there would deadlock it); collections do
        # not nest and the GIL is held, so these updates are not torn
        if phase == "start":
            self._t0 = time.perf_counter()
        elif self._t0 is not None:
            dt = time.perf_counter() - self._t0
            self._t0 = None
            self.collections += 1
            self.pause_s += dt
            if dt * 1e3 > self.max_ms:
                self.max_ms = dt * 1e3
            if dt > 1e-3:
                self.over_1ms += 1

    def start(self) -> GcPauses:
        if self._cb not in gc.callbacks:
            gc.callbacks.append(self._cb)
        return self

    def stop(self) -> None:
        if self._cb in gc.callbacks:
            gc.callbacks.remove(self._cb)

    def to_json(self) -> dict:
        n, pause, top, over = self.collections, self.pause_s, self.max_ms, self.over_1ms
        return {"collections": n, "pause_s": pause, "max_ms": top, "over_1ms": over}

    def __enter__(self) -> GcPauses:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
