"""The sensor decoder's mutable state as one dataclass, and its settings in runtime form.

:class:`DecoderState` is everything :class:`~streamosr_haptics.operators.sensor.SensorDecoderOperator`
changes while it runs: a reset is a new instance, and :meth:`DecoderState.snapshot` /
:meth:`DecoderState.restore` go over :func:`dataclasses.fields`, each field declaring how
it is written (JSON values and numpy arrays, never pickle) and read back, so a field added
here cannot be left out of a checkpoint (``tests/mcap/test_decoder_state.py`` round-trips
every field). The few operations that only touch the state (flag a trial, pack a stream)
live here too. :class:`DecoderConfig` is the validated settings as the hot path reads them.

>>> from streamosr.state import dumps_state, loads_state
>>> st = DecoderState()
>>> st.flag("gap", "a gap with no trial open")
>>> st.counts["outside_trial_gap"]
1
>>> back = DecoderState.from_state(loads_state(dumps_state(st.to_state())))
>>> back.counts == st.counts, back.max_lt == st.max_lt
(True, True)
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Callable
from typing import Any

from streamosr_haptics.operators.sensor_buffers import INF, SENSORS, OpenTrial, SensorStream

__all__ = ["DecoderConfig", "DecoderState"]


@dataclasses.dataclass(frozen=True)
class DecoderConfig:
    """The decoder's settings as the data path uses them (built once in ``setup()``)."""

    topic: dict[str, str]  # content kind -> topic
    kind_by_topic: dict[str, str]
    gap_ns: int  # max_gap_ms in ns
    max_gap_ms: float  # for messages
    lookback_ns: int
    drop_flagged: bool  # invalid_samples == "drop"
    batch_samples: int
    command: bool
    coalesce: bool = False


def _field(factory: Callable[[], Any], dump: Callable[[Any], Any], load: Callable[[Any], Any]) -> Any:
    """A state field: its initial value, how it is written and how it is read back."""
    return dataclasses.field(default_factory=factory, metadata={"dump": dump, "load": load})


def _counter() -> Any:
    return _field(Counter, dict, Counter)


def _new_streams() -> dict[str, SensorStream]:
    return {k: SensorStream(k) for k in SENSORS}


def _opt_trial(v: Any, write: bool) -> Any:
    if v is None:
        return None
    return v.to_state() if write else OpenTrial.from_state(v)


@dataclasses.dataclass(eq=False)
class DecoderState:
    """The decoder's mutable state; every field is checkpointed."""

    streams: dict[str, SensorStream] = _field(
        _new_streams, lambda v: {k: s.to_state() for k, s in v.items()},
        lambda v: {k: SensorStream.from_state(k, v[k]) for k in SENSORS})
    #: the open trial, if any
    trial: OpenTrial | None = _field(lambda: None, lambda v: _opt_trial(v, True), lambda v: _opt_trial(v, False))
    #: trials started while the open one still waits for its last samples
    queue: list[OpenTrial] = _field(list, lambda v: [q.to_state() for q in v],
                                    lambda v: [OpenTrial.from_state(q) for q in v])
    #: ground truth by trial id, waiting for its trial to close
    truth: dict[str, dict[str, float]] = _field(
        dict, lambda v: {k: dict(x) for k, x in v.items()},
        lambda v: {k: {p: float(x) for p, x in t.items()} for k, t in v.items()})
    #: ids of closed trials (insertion-ordered, bounded), to count late ground truth
    finished: dict[str, None] = _field(dict, list, dict.fromkeys)
    #: the latest log time seen
    max_lt: int = _field(lambda: -INF, int, int)
    #: problem and message counters by name (``SensorDecoderOperator.counters``)
    counts: Counter = _counter()
    #: skipped messages by "topic [schema]: why"
    skipped: Counter = _counter()
    #: invalid trials by reason
    invalid: Counter = _counter()
    #: the first invalid trials with their reasons
    invalid_detail: list[dict[str, Any]] = _field(list, list, list)
    #: force samples outside any trial (key "force")
    outside: Counter = _counter()
    #: hints for the user by key (misnamed topics, channels without a schema)
    hints: dict[str, str] = _field(dict, dict, dict)
    #: (stamp, key, text) of problems past the open trial's end, for the trial that holds the stamp
    pending_flags: list[tuple[int, str, str]] = _field(
        list, lambda v: [list(p) for p in v], lambda v: [(int(a), str(b), str(c)) for a, b, c in v])
    #: the first SampleBatch was emitted (or a trial closed)
    started: bool = _field(lambda: False, bool, bool)

    # -- checkpoint ------------------------------------------------------------------
    def to_state(self) -> dict[str, Any]:
        """Every field as JSON values and numpy arrays (pack the streams first)."""
        return {f.name: f.metadata["dump"](getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> DecoderState:
        """A new state from what :meth:`to_state` wrote; a field missing from it is an error."""
        names = [f.name for f in dataclasses.fields(cls)]
        missing = [n for n in names if n not in state]
        if missing:
            raise ValueError(f"sensor-decoder state without {', '.join(missing)}")
        return cls(**{f.name: f.metadata["load"](state[f.name]) for f in dataclasses.fields(cls)})

    # -- operations on the state alone ------------------------------------------------
    def flag(self, key: str, text: str, at: int | None = None) -> None:
        """Flag the open trial (the next one for a log time past the open one's end),
        or count the problem when none is open."""
        tr = self.trial
        if self.queue and at is not None and tr is not None and tr.end_ns is not None and at > tr.end_ns:
            tr = next((q for q in reversed(self.queue) if q.info.start_ns <= at), self.queue[0])
        if tr is not None:
            tr.flag(key, text)
        else:
            self.counts[f"outside_trial_{key}"] += 1

    def problem_at(self, stamp: int, key: str, count: int, kind: str) -> None:
        """Flag the trial whose span holds ``stamp`` (now, or when it opens)."""
        self.counts[f"{kind}_samples_out_of_order"] += count
        text = f"{kind} stamps do not increase ({count} samples at or before an earlier stamp, first {stamp} ns)"
        tr = self.trial
        if tr is not None and stamp >= tr.info.start_ns and (tr.end_ns is None or stamp <= tr.end_ns):
            tr.flag(key, text)
        elif tr is not None and tr.end_ns is not None and stamp > tr.end_ns:
            self.pending_flags.append((stamp, key, text))
        else:
            self.counts[f"outside_trial_{key}"] += 1

    def pack(self, s: SensorStream) -> None:
        """Decode a stream's raw batches; samples whose stamps do not increase are dropped, flagged."""
        for stamp, count in s.pack():
            self.counts[f"samples_{s.kind}"] -= count
            self.problem_at(stamp, f"{s.kind} time backwards", count, s.kind)

    def caught_up(self, stamp: int) -> bool:
        """Force and position (the format's required streams), and command once seen,
        reached ``stamp``. A recording without position closes its trials at the next
        start event (flagged: no position)."""
        st = self.streams
        return st["force"].last >= stamp and st["position"].last >= stamp and (
            not st["command"].seen or st["command"].last >= stamp
        )

    def drop_streams(self) -> None:
        """End of stream: forget every buffered sample (the bookkeeping stays)."""
        for s in self.streams.values():
            s.clear()
