"""Trials without markers: ``trial-finder`` synthesises the trial events from the signals.

It sits before ``sensor-decoder`` and consumes (and re-emits) the decoder's
input records (``recordings/FORMAT.md``). Any trial events or ground truth in
the input are dropped (counted): the trials are the ones found here.

The rule (``docs/ROS2.md`` lists its failure cases):

1. **Contact**: normal force above ``force_on_n``; contacts separated by less
   than ``merge_ms`` are one (a tap bounces).
2. **Primitive** of a contact from ``on`` to ``off``: *tap* when it lasts at
   most ``tap_max_ms`` (a short impact); else *slide* when the tangential
   position travels at least ``slide_min_m`` under load; else *indent* when the
   normal position moves at least ``indent_min_m`` (sustained normal
   oscillation); anything else is not a trial (counted as ``unclassified``).
3. **Window**: a tap's trial is ``[on - tap_pre_ms, off + tap_post_ms]`` (the
   approach and the rebound are what its estimator measures), an indent's and
   a slide's ``[on, off]``; a window never reaches back into the previous trial.
4. **Labels**: the object (and repetition) of the label interval holding the
   contact's middle (``intervals``, from a sidecar CSV), else ``object``; the
   repetition counts the explorations of that object: it goes up when a
   primitive comes again.

Samples are held until the window they may belong to is decided, then
emitted in stamp order with the events (:class:`~streamosr_haptics.operators.stamp_merge.StampMerger`).

>>> import numpy as np
>>> from streamosr_haptics.operators.codec import SCHEMAS, encode_batch
>>> from streamosr.records import RawRecord
>>> from streamosr_haptics.operators.stamp_merge import record_channel
>>> from streamosr.message import Message
>>> from streamosr.operator import collect
>>> t = np.arange(1, 3001, dtype=np.int64) * 1_000_000
>>> fn = np.where((t > 1_000_000_000) & (t < 1_050_000_000), 2.0, 0.0)  # a 50 ms impact
>>> z = np.zeros(t.size)
>>> msgs = [Message("/haptics/" + k, int(t[-1]), RawRecord(record_channel(k), encode_batch(t, [fn, z] if k == "force" else [z, z])))
...         for k in ("force", "position")]
>>> out = collect(TrialFinderOperator(session="s", object="cup"), msgs)
>>> [m.payload.data.decode()[:60] for m in out if m.topic == "/haptics/trial"][0]
'{"event":"start","stamp_ns":401000000,"session":"s","object"'
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from streamosr.message import Message
from streamosr.operator import Emit, Operator, Param
from streamosr_haptics.operators.codec import CHANNELS, TOPICS, CdrError, decode_batch, encode_json
from streamosr_haptics.operators.stamp_merge import StampMerger

__all__ = ["TrialFinderOperator", "through_finder"]

_SENSORS = ("force", "position", "command")
_MS = 1_000_000
_INF = 2**63 - 1


def _check_intervals(v: list[Any]) -> str | None:
    for i, d in enumerate(v):
        if not isinstance(d, dict) or not (("start_ns" in d and "end_ns" in d) or ("start_s" in d and "end_s" in d)):
            return f"a list of tables with start_ns/end_ns (or start_s/end_s) and object (item {i} is {d!r})"
        if not isinstance(d.get("object", ""), str):
            return f"intervals with a string object (item {i})"
    return None


class TrialFinderOperator(Operator):
    """Find contacts and their primitive in the force/position streams; emit trial events."""

    name = "trial-finder"
    params = {
        "prefix": Param(str, "", doc="prefix of the input and output topics (one robot of several)"),
        "session": Param(str, "auto", doc="session of the trials found"),
        "object": Param(str, "", doc="object label when no interval names one"),
        "intervals": Param(list, [], check_fn=_check_intervals,
                           doc="label intervals: tables of start_ns/end_ns (or start_s/end_s from the first "
                           "sample), object and optionally repetition"),
        "force_on_n": Param(float, 0.15, interval=(0.0, None), open_low=True, doc="contact: normal force above this, N"),
        "merge_ms": Param(float, 100.0, interval=(0.0, None), doc="contacts closer than this are one (bounces)"),
        "min_contact_ms": Param(float, 5.0, interval=(0.0, None), doc="shorter contacts are ignored (spikes)"),
        "tap_max_ms": Param(float, 300.0, interval=(0.0, None), open_low=True, doc="a contact this short is a tap"),
        "tap_pre_ms": Param(float, 600.0, interval=(0.0, None), doc="a tap's trial starts this long before contact"),
        "tap_post_ms": Param(float, 600.0, interval=(0.0, None), doc="and ends this long after it"),
        "slide_min_m": Param(float, 0.01, interval=(0.0, None), open_low=True,
                             doc="tangential travel under load that makes a slide, m"),
        "indent_min_m": Param(float, 1e-4, interval=(0.0, None), open_low=True,
                              doc="normal travel under load that makes an indentation, m"),
    }

    def setup(self) -> None:
        self._topics = {self.prefix + TOPICS[k]: k for k in TOPICS}
        self._merge = int(self.merge_ms * _MS)
        self._pre = int(self.tap_pre_ms * _MS)
        self._post = int(self.tap_post_ms * _MS)
        self._reset()

    def _reset(self) -> None:
        self._merger = StampMerger(_SENSORS, prefix=self.prefix)
        self._pos_t: list[np.ndarray] = []
        self._pos_v: list[np.ndarray] = []
        self._on = -1  # open contact: first stamp above the threshold (-1: none)
        self._ready: list[tuple[int, int]] = []  # contacts over, waiting for their positions
        self._above = -1  # its last stamp above the threshold
        self._last = -_INF  # newest force stamp
        self._first = -1  # first sample stamp (for intervals in seconds)
        self._prev_end = -_INF
        self._explo: dict[str, Any] = {"object": None, "rep": -1, "seen": []}
        self._reps: Counter = Counter()
        self._c: Counter = Counter()
        self._trials: list[dict[str, Any]] = []
        self._bad = ""
        self._unclassified: list[dict[str, Any]] = []

    # -- data path ---------------------------------------------------------------------------
    def process(self, msg: Message, emit: Emit) -> None:
        self.process_batch([msg], emit)

    def process_batch(self, msgs: list[Message], emit: Emit) -> None:
        for m in msgs:
            kind = self._topics.get(m.topic)
            if kind not in _SENSORS:
                self._c["dropped_" + (kind or "other")] += 1
                continue
            try:
                t, ch = decode_batch(m.payload.data, len(CHANNELS[kind]))
            except (CdrError, AttributeError) as exc:
                self._c[f"bad_{kind}"] += 1
                self._bad = f"{m.topic}: {exc}"
                continue
            t = np.array(t, np.int64)
            vals = [np.array(c, np.float64) for c in ch]
            self._merger.add_samples(kind, t, vals)
            if kind == "position":
                self._pos_t.append(t)
                self._pos_v.append(np.stack(vals))
            elif kind == "force":
                if self._first < 0 and t.size:
                    self._first = int(t[0])
                self._contacts(t, vals[0])
            # decided and released after each message: the output never depends on the batching
            self._maybe_close()
            self._release(emit)

    def _contacts(self, t: np.ndarray, fn: np.ndarray) -> None:
        if not t.size:
            return
        a = t[fn > self.force_on_n]
        if a.size:
            if self._on >= 0 and int(a[0]) - self._above > self._merge:
                self._end_contact()
            breaks = np.flatnonzero(np.diff(a) > self._merge)
            ends = np.r_[breaks, a.size - 1]
            starts = np.r_[0, breaks + 1]
            for k, (s, e) in enumerate(zip(starts, ends)):  # one iteration per contact, not per sample
                if self._on < 0:
                    self._on = int(a[s])
                self._above = int(a[e])
                if k < ends.size - 1:
                    self._end_contact()
        self._last = max(self._last, int(t[-1]))

    def _end_contact(self) -> None:
        self._ready.append((self._on, self._above))
        self._on = self._above = -1

    def _maybe_close(self, final: bool = False) -> None:
        """Decide the contacts that are over once the position stream has caught up with them."""
        if self._on >= 0 and (final or self._last - self._above > max(self._merge, self._post)):
            self._end_contact()
        pos_last = self._merger.last["position"]  # no position yet: wait (a decoder needs it anyway)
        while self._ready and (final or pos_last >= self._ready[0][1]):
            self._close(*self._ready.pop(0))

    def _close(self, on: int, off: int) -> None:
        if off - on < self.min_contact_ms * _MS:
            self._c["short_contacts"] += 1
            return
        pt = np.concatenate(self._pos_t) if self._pos_t else np.zeros(0, np.int64)
        pv = np.concatenate(self._pos_v, axis=1) if self._pos_v else np.zeros((2, 0))
        sel = (pt >= on) & (pt <= off)
        travel_n = float(np.ptp(pv[0, sel])) if sel.any() else 0.0
        travel_t = float(np.ptp(pv[1, sel])) if sel.any() else 0.0
        if off - on <= self.tap_max_ms * _MS:
            prim, start, end = "tap", on - self._pre, off + self._post
        elif travel_t >= self.slide_min_m:
            prim, start, end = "slide", on, off
        elif travel_n >= self.indent_min_m:
            prim, start, end = "indent", on, off
        else:
            self._c["unclassified"] += 1
            self._unclassified.append({"start_ns": on, "end_ns": off, "travel_normal_m": travel_n,
                                       "travel_tangential_m": travel_t, "positions": int(sel.sum())})
            return
        start = max(start, self._prev_end + 1)
        self._prev_end = end
        obj, rep = self._label((on + off) // 2)
        e = self._explo
        if obj != e["object"] or prim in e["seen"] or rep is not None and rep != e["rep"]:
            r = rep if rep is not None else self._reps[obj]
            self._reps[obj] = max(self._reps[obj], r + 1)
            self._explo = e = {"object": obj, "rep": r, "seen": []}
        e["seen"].append(prim)
        tid = f"{self.session}/{obj or 'unknown'}/{prim}/{e['rep']}"
        ev = {"stamp_ns": int(start), "session": self.session, "object": obj, "primitive": prim,
              "repetition": int(e["rep"]), "trial_id": tid}
        self._merger.add_event(int(start), "start", encode_json({"event": "start", **ev}))
        self._merger.add_event(int(end), "end", encode_json({**ev, "event": "end", "stamp_ns": int(end)}))
        self._c[f"trials_{prim}"] += 1
        self._trials.append({"trial_id": tid, "start_ns": int(start), "end_ns": int(end),
                             "contact_ms": (off - on) / _MS, "travel_normal_m": travel_n, "travel_tangential_m": travel_t})
        # positions before this window are no longer needed
        keep = pt > end
        self._pos_t = [pt[keep]]
        self._pos_v = [pv[:, keep]]

    def _label(self, mid: int) -> tuple[str, int | None]:
        for d in self.intervals:
            if "start_ns" in d:
                a, b = int(d["start_ns"]), int(d["end_ns"])
            else:
                a = self._first + int(float(d["start_s"]) * 1e9)
                b = self._first + int(float(d["end_s"]) * 1e9)
            if a <= mid <= b:
                r = d.get("repetition")
                return str(d.get("object", "")), (int(r) if r is not None else None)
        return self.object, None

    def _release(self, emit: Emit, final: bool = False) -> None:
        """Emit what no undecided trial can still claim."""
        if final:
            self._maybe_close(final=True)
            self._merger.drain(emit, final=True)
            return
        hold = self._ready[0][0] if self._ready else (self._on if self._on >= 0 else self._last)
        until = hold - self._pre - 1 if hold > -_INF else -_INF
        self._merger.drain(emit, until=max(until, self._prev_end))
        if self._on < 0 and not self._ready and self._pos_t:
            pt = np.concatenate(self._pos_t)
            pv = np.concatenate(self._pos_v, axis=1)
            keep = pt >= self._last - self._pre
            self._pos_t, self._pos_v = [pt[keep]], [pv[:, keep]]

    def flush(self, emit: Emit) -> None:
        self._release(emit, final=True)

    # -- state and reporting -------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        pt = np.concatenate(self._pos_t) if self._pos_t else np.zeros(0, np.int64)
        pv = np.concatenate(self._pos_v, axis=1) if self._pos_v else np.zeros((2, 0))
        return {"merger": self._merger.to_state(), "pos_t": pt, "pos_v": pv,
                "scalars": [self._on, self._above, self._last, self._first, self._prev_end],
                "ready": [list(r) for r in self._ready],
                "explo": dict(self._explo), "reps": dict(self._reps), "counts": dict(self._c),
                "trials": list(self._trials)}

    def restore(self, state: dict[str, Any]) -> None:
        if not state:
            return
        self._reset()
        self._merger = StampMerger.from_state(state["merger"], _SENSORS, prefix=self.prefix)
        self._pos_t = [np.asarray(state["pos_t"], np.int64)]
        self._pos_v = [np.asarray(state["pos_v"], np.float64).reshape(2, -1)]
        self._on, self._above, self._last, self._first, self._prev_end = (int(x) for x in state["scalars"])
        self._ready = [(int(a), int(b)) for a, b in state["ready"]]
        self._explo = {**state["explo"], "seen": list(state["explo"]["seen"])}
        self._reps = Counter(state["reps"])
        self._c = Counter(state["counts"])
        self._trials = list(state["trials"])

    def stats(self) -> dict[str, Any]:
        out: dict[str, Any] = {**self._c, "trials": list(self._trials[-50:]),
                               "unclassified_contacts": list(self._unclassified[-50:])}
        if self._bad:
            out["last_bad_record"] = self._bad
        return out

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        """The records of a tiny robot session without trial events (a tap, a press)."""
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.testing import Case
        from streamosr_haptics.operators.example_inputs import unmarked_records

        return Case({"session": "c", "object": "cup"}, unmarked_records())


def through_finder(finder: TrialFinderOperator | None, emit: Emit) -> Emit:
    """Where an input operator's records go: downstream (``emit``), or through ``finder`` first."""
    return emit if finder is None else lambda m: finder.process_batch([m], emit)
