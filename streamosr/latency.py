"""Latency histograms with fixed bins, and the process's garbage-collector pauses and freezes.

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

import contextlib
import gc
import math
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence

__all__ = ["BINS", "BIN_LOW_MS", "PER_DECADE", "GcPauses", "StageHistogram", "bin_upper_ms",
           "heap_frozen", "merge", "percentile"]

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


_OLDEST = len(gc.get_count()) - 1  # the oldest generation's number (2)


class GcPauses:
    """The garbage collector's pauses in this process, from ``gc.callbacks`` (every thread's
    collections: the GIL stops them all).

    >>> with GcPauses() as p:
    ...     _ = gc.collect()
    >>> p.collections >= 1 and p.full >= 1 and p.pause_s >= 0.0
    True

    With ``freeze_after_ms``, a full collection that took at least that long marks what survived
    it to be frozen (:meth:`freeze_if_due`, called by the process's own loop between work): a
    long-running process's full collections then scan only what came since, not again and again
    the objects that lived through the last one. What is frozen is still freed by reference
    counting; only cyclic garbage among it waits for :meth:`compact`.

    >>> with GcPauses(freeze_after_ms=0.0) as p:
    ...     _ = gc.collect()
    ...     p.freeze_if_due(), p.freeze_if_due(), p.freezes
    (True, False, 1)
    >>> gc.unfreeze()

    With ``freeze_every_s``, :meth:`freeze_if_due` also freezes what exists once that long has
    passed since the last freeze: objects then reach the older generations only briefly, so the
    young collections scan a tenth of a second's survivors and a full collection has next to
    nothing to scan. The price is that cyclic garbage made since waits for :meth:`compact` (a
    process that makes next to none, as the live worker's pipelines, loses nothing to it).

    >>> p = GcPauses(freeze_every_s=3600.0)
    >>> p.freeze_if_due(), p.freeze_if_due(), p.freezes
    (True, False, 1)
    >>> gc.unfreeze()
    """

    def __init__(self, freeze_after_ms: float | None = None, freeze_every_s: float | None = None) -> None:
        self.collections = 0
        self.pause_s = 0.0
        self.max_ms = 0.0
        self.over_1ms = 0
        self.full = 0  # full (oldest-generation) collections
        self.full_max_ms = 0.0
        self.freezes = 0
        self.compactions = 0
        self.freeze_after_ms = freeze_after_ms
        self.freeze_every_s = freeze_every_s
        self._next_freeze = float("-inf")  # monotonic time of the next periodic freeze
        self._freeze_due = False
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
            ms = dt * 1e3
            if ms > self.max_ms:
                self.max_ms = ms
            if dt > 1e-3:
                self.over_1ms += 1
            if info.get("generation") == _OLDEST:
                self.full += 1
                if ms > self.full_max_ms:
                    self.full_max_ms = ms
                if self.freeze_after_ms is not None and ms >= self.freeze_after_ms:
                    self._freeze_due = True  # frozen by the owner's loop, not inside a collection

    def freeze_if_due(self) -> bool:
        """Freeze (``gc.freeze``) what exists if a slow full collection ran since the last call
        (or ``freeze_every_s`` passed since the last freeze); True if it did. Cheap when nothing
        is due: a test of one attribute (and a clock read)."""
        if not self._freeze_due:
            if self.freeze_every_s is None:
                return False
            now = time.monotonic()
            if now < self._next_freeze:
                return False
            self._next_freeze = now + self.freeze_every_s
        self._freeze_due = False
        gc.freeze()  # (constant time: the generations' lists are moved, not walked)
        self.freezes += 1
        return True

    def compact(self) -> None:
        """Give the frozen objects back to the collector, collect everything once (one full
        pause, counted), then freeze what survived: the cyclic garbage frozen objects left (the
        pipeline of a robot's ended run) is freed."""
        gc.unfreeze()
        gc.collect()
        gc.freeze()
        self._freeze_due = False
        self.compactions += 1

    def start(self) -> GcPauses:
        if self._cb not in gc.callbacks:
            gc.callbacks.append(self._cb)
        return self

    def stop(self) -> None:
        if self._cb in gc.callbacks:
            gc.callbacks.remove(self._cb)

    def to_json(self) -> dict:
        return {"collections": self.collections, "pause_s": self.pause_s, "max_ms": self.max_ms,
                "over_1ms": self.over_1ms, "full": self.full, "full_max_ms": self.full_max_ms,
                "freezes": self.freezes, "compactions": self.compactions}

    def __enter__(self) -> GcPauses:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


_frozen_lock = threading.Lock()
_frozen_users = 0  # heap_frozen blocks open in this process (runs in several threads)


@contextlib.contextmanager
def heap_frozen() -> Iterator[Callable[[], None]]:
    """Inside the block, what exists at its start is frozen (``gc.freeze``): a batch run's full
    collections scan what the run makes, not again and again the modules, numba's objects and the
    built pipeline that outlive it. It yields a function that freezes what exists by then (call
    it once what is loaded lazily has loaded). On leaving the last open block of the process,
    everything is unfrozen: cyclic garbage frozen meanwhile is collected as usual after it.

    >>> with heap_frozen() as again:
    ...     frozen = gc.get_freeze_count() > 0
    ...     again()
    >>> frozen, gc.get_freeze_count()
    (True, 0)

    Blocks nest and may be open in several threads at once; the heap is unfrozen when the last
    one closes. (A process that freezes for itself, as the live worker does, should not run
    batch pipelines in these blocks meanwhile: the last one to close unfreezes that too.)
    """
    global _frozen_users
    with _frozen_lock:
        _frozen_users += 1
        gc.freeze()
    try:
        yield gc.freeze
    finally:
        with _frozen_lock:
            _frozen_users -= 1
            if _frozen_users == 0:
                gc.unfreeze()
