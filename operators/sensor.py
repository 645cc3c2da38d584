"""Decode a recording's raw MCAP records into per-trial sample batches.

``sensor-decoder`` consumes the messages of ``mcap-source`` (payload: a raw
record with schema name, message encoding and bytes) or of ``zenoh-source``
carrying the same bytes, for a recording in the format of
``recordings/FORMAT.md``, and emits:

- :class:`~streamosr_haptics.operators.messages.SampleBatch` on ``TOPIC["samples"]``: consecutive
  samples of one trial, on the force sensor's stamps, float64;
- :class:`~streamosr_haptics.operators.messages.TrialEnd` on ``TOPIC["end"]`` when a trial is
  over, with ``valid``/``reasons`` and the ground truth (``truth``) when the
  recording has it.

Content is identified by schema name (``streamosr_msgs/msg/ForceBatch``, ...)
on the topic chosen for it in ``topics`` (defaults: the format's topics; a
recording with other names replays with ``topics = {force = "/ati/wrench"}``);
a channel there with no schema at all and the kind's message encoding (a zenoh
robot whose encodings lack ``;<schema>``) is read as that kind, with a hint.
Anything else is skipped and counted in :meth:`SensorDecoderOperator.stats` (with a
hint naming the topic when it was a chosen one). Empty batches are accepted in
both CDR layouts (:func:`streamosr_haptics.operators.codec.empty_batch_problem`).

Trials: a sample belongs to the trial whose start and end stamps enclose its
own stamp (both included), never by the batch it came in: a batch may begin
before a start event it is logged after. A trial is closed once every sensor
stream has delivered samples up to its end stamp and a message later than the
end has arrived (so ground truth logged at the end stamp is attached), or at
the next start event, or at end of stream.

Alignment: position (and command) samples are matched to each force stamp
exactly when a sample has the same stamp; otherwise they are interpolated
linearly between the two neighbouring samples, if those are at most
``max_gap_ms`` apart; before the first or after the last sample of the
stream the nearest sample is held if it is at most ``max_gap_ms`` away;
otherwise the force sample has no position and is withheld (counted; the
trial is flagged).

Validation: NaN/inf in force or position, stamps that do not increase, gaps
in the force stream longer than ``max_gap_ms`` (inside the trial and at its
start or end), a trial with no end event, an aborted trial, log times that go
backwards, a malformed payload (CDR or JSON) in a trial: the trial's
``TrialEnd`` has ``valid=False`` and the reasons. Bad samples are never
emitted; with ``invalid_samples = "drop"`` (the default) no further samples of
a flagged trial are emitted either. Consumers must treat ``TrialEnd.valid`` as
authoritative: a gap or a missing end event is only known after samples were
emitted.

This module is the operator: its settings, the message loop and the trial
events. The rest has a module each: :mod:`~streamosr_haptics.operators.sensor_routes`
(which kind a channel carries), :mod:`~streamosr_haptics.operators.sensor_assembly`
(buffers to aligned, checked SampleBatches; opening and closing trials),
:mod:`~streamosr_haptics.operators.sensor_state` (the state, one dataclass, and
its checkpoint) and :mod:`~streamosr_haptics.operators.sensor_buffers` (stream
buffers, event parsing).

>>> from streamosr_haptics.operators.codec import ENCODINGS, SCHEMAS, encode_batch, encode_json
>>> from streamosr.message import Message
>>> from streamosr.operator import collect
>>> import numpy as np
>>> class Rec:  # what a raw record offers (the payload of mcap-source and zenoh-source)
...     def __init__(self, schema_name, message_encoding, data):
...         self.schema_name, self.message_encoding, self.data = schema_name, message_encoding, data
>>> def rec(kind, topic, enc, data):
...     return Rec(SCHEMAS[kind], enc, data)
>>> t = 10**9 + np.arange(5, dtype=np.int64) * 10**6
>>> ev = dict(event="start", stamp_ns=int(t[0]), session="s", object="cup",
...           primitive="tap", repetition=0, trial_id="s/cup/tap/0")
>>> x = np.linspace(0, 1, 5)
>>> msgs = [
...     Message("/haptics/trial", int(t[0]), rec("trial", "/haptics/trial", "json", encode_json(ev))),
...     Message("/haptics/force", int(t[-1]), rec("force", "/haptics/force", "cdr", encode_batch(t, [x, x]))),
...     Message("/haptics/position", int(t[-1]), rec("position", "/haptics/position", "cdr", encode_batch(t, [x, x]))),
...     Message("/haptics/trial", int(t[-1]), rec("trial", "/haptics/trial", "json",
...             encode_json({**ev, "event": "end", "stamp_ns": int(t[-1])}))),
... ]
>>> out = collect(SensorDecoderOperator(), msgs)
>>> [(m.topic, len(m.payload) if m.topic == "/trial/samples" else m.payload.valid) for m in out]
[('/trial/samples', 5), ('/trial/end', True)]
"""

from __future__ import annotations

from typing import Any

from streamosr.message import Message, StreamGap, StreamSilence
from streamosr.operator import Emit, Operator, Param
from streamosr_haptics.operators.codec import TOPICS, decode_json
from streamosr_haptics.operators.messages import TrialInfo
from streamosr_haptics.operators.sensor_assembly import (
    MAX_TRUTH,
    activate,
    add_sensor,
    advance,
    close,
    emit_ready,
    finish,
    release_old,
)
from streamosr_haptics.operators.sensor_buffers import SENSORS, OpenTrial, parse_event, parse_truth
from streamosr_haptics.operators.sensor_routes import Route, check_topics, route_of
from streamosr_haptics.operators.sensor_state import DecoderConfig, DecoderState

__all__ = ["SensorDecoderOperator"]

_MAX_QUEUE = 64  # trials started while the open one still waits for its last samples
_MSG_KEY = {k: f"messages_{k}" for k in ("force", "position", "command", "trial", "ground_truth")}


class SensorDecoderOperator(Operator):
    """Decode recording records (FORMAT.md) into per-trial SampleBatch / TrialEnd."""

    name = "sensor-decoder"
    #: every field's dump makes new containers, and the streams' arrays are replaced, never
    #: written in place (the contract suite checks it): rollback checkpoints need no deep copy
    snapshot_copies = True
    params = {
        "topics": Param(
            dict, {}, check_fn=check_topics,
            doc="topic per content kind (force, position, command, trial, ground_truth); "
            "kinds left out keep the format's default topic",
        ),
        "max_gap_ms": Param(
            float, 1.5, interval=(0.0, None), open_low=True,
            doc="largest step between consecutive samples (and to the trial's start/end) "
            "that is not a gap; 1.5 flags one missing sample at 1 kHz; a trial sampled slower is "
            "judged against 1.5 of its median stamp interval when that is longer",
        ),
        "invalid_samples": Param(
            str, "drop", choices=("drop", "keep"),
            doc="after a trial is flagged: 'drop' emits no more of its samples, "
            "'keep' goes on emitting its good samples",
        ),
        "batch_samples": Param(
            int, 2000, interval=(1, None),
            doc="emit a SampleBatch once this many force samples are buffered (and at each "
            "trial's end); smaller means lower latency live, larger means less overhead",
        ),
        "command": Param(
            bool, True,
            doc="decode the command stream into SampleBatch.command; false ignores it (counted), "
            "which saves about a third of the decoding time when no consumer needs the reference",
        ),
        "coalesce": Param(
            bool, False,
            doc="emit what is due once per call (the messages handed over together, and before "
            "any event or marker among them) instead of at every batch_samples: a live worker "
            "that fell behind catches up with fewer, larger batches; the samples, trial ends and "
            "features are the same, only where the batches (and running estimates) are cut "
            "depends on arrival; it never waits for messages (the zenoh source's `coalesce_ms` "
            "does, and adds that latency)",
        ),
        "lookback_ms": Param(
            float, 5000.0, interval=(0.0, None),
            doc="while no trial is open, samples older than this (behind the latest log time) "
            "are counted as outside any trial and released",
        ),
    }

    # -- configuration -------------------------------------------------------------
    def setup(self) -> None:
        topic = {**TOPICS, **self.topics}
        self._cfg = DecoderConfig(
            topic=topic,
            kind_by_topic={v: k for k, v in topic.items()},
            gap_ns=int(round(self.max_gap_ms * 1e6)),
            max_gap_ms=self.max_gap_ms,
            lookback_ns=int(round(self.lookback_ms * 1e6)),
            drop_flagged=self.invalid_samples == "drop",
            batch_samples=self.batch_samples,
            command=self.command,
            coalesce=self.coalesce,
        )
        self._st = DecoderState()
        #: one route per channel object, by id (a cache: rebuilt after restore)
        self._routes: dict[int, Route] = {}

    # -- data path ---------------------------------------------------------------------
    def process(self, msg: Message, emit: Emit) -> None:
        self.process_batch([msg], emit)

    def _marker(self, m: Message, rec: Any) -> bool:
        """zenoh-source's StreamGap / StreamSilence markers flag the open trial."""
        st = self._st
        lt = m.log_time
        if isinstance(rec, StreamGap):
            st.counts["transport_gaps"] += 1
            st.flag("transport gap", f"{rec.missing} {rec.kind} message(s) lost in transport "
                    f"before log time {lt} ns ({rec.reason})")
            return True
        if isinstance(rec, StreamSilence):
            st.counts["transport_silences"] += 1
            st.flag("silence", f"the robot went silent at log time {lt} ns ({rec.reason})")
            return True
        return False

    def process_batch(self, msgs: list[Message], emit: Emit) -> None:
        cfg = self._cfg
        st = self._st
        routes = self._routes
        counts = st.counts
        streams = st.streams
        force = streams["force"]
        batch = cfg.batch_samples
        coalesce = cfg.coalesce
        due = False  # coalesce: a batch is due, emitted before the next non-sensor message or at the end
        for m in msgs:
            lt = m.log_time
            if lt < st.max_lt:
                if due:  # emitted before the trial is flagged
                    due = False
                    self._emit_due(emit)
                counts["log_time_regressions"] += 1
                st.flag("log time", f"log time went backwards (to {lt} ns after {st.max_lt} ns)")
            else:
                st.max_lt = lt
            rec = m.payload
            ch = getattr(rec, "channel", None)
            r = routes.get(id(ch)) if ch is not None else None
            if r is None or r.channel is not ch or r.topic != m.topic:
                if ch is None and isinstance(rec, (StreamGap, StreamSilence)):
                    if due:  # the samples before a marker are emitted before it flags the trial
                        due = False
                        self._emit_due(emit)
                    self._marker(m, rec)
                    continue
                r = route_of(m.topic, rec, ch, cfg.topic, cfg.kind_by_topic, st.hints)
                if ch is not None:
                    routes[id(ch)] = r
            kind = r.kind
            if kind is None:
                st.skipped[r.skip] += 1
                continue
            counts[_MSG_KEY[kind]] += 1
            if kind == "command" and not cfg.command:
                continue
            sensor = kind in SENSORS
            if sensor:
                add_sensor(st, kind, lt, rec.data)
            else:
                if due:  # an event or ground truth: what was due goes first, as without coalescing
                    due = False
                    self._emit_due(emit)
                if kind == "trial":
                    self._event(m, rec.data, emit)
                else:
                    self._ground_truth(m, rec.data)
            # emission and closing depend only on the message sequence, never on how it was
            # cut into batches: the same input gives the same SampleBatches however it arrives
            # (with coalesce, the same samples and trial ends; only the batches' cuts differ)
            tr = st.trial
            if tr is None:
                if sensor:
                    release_old(cfg, st)
                continue
            end = tr.end_ns
            if end is not None and st.max_lt > end and st.caught_up(end):
                close(cfg, st, emit, None)
                advance(cfg, st, emit)
            elif sensor and force.count >= batch:
                if coalesce:
                    due = True
                else:
                    self._emit_due(emit)
        if due:
            self._emit_due(emit)

    def _emit_due(self, emit: Emit) -> None:
        """Emit the open trial's covered force samples once ``batch_samples`` are buffered."""
        cfg, st = self._cfg, self._st
        tr = st.trial
        streams = st.streams
        force = streams["force"]
        if tr is None or force.count < cfg.batch_samples:
            return
        hi = min(s.last for s in streams.values() if s.seen)
        # all streams caught up with the force stream, or (streams batched
        # differently) twice the batch size is waiting: emit what is covered;
        # the first emission waits for a later log time, so that every stream
        # the recording has (command is optional) has been seen once
        ready = streams["position"].seen and (st.started or st.max_lt > force.last)
        if ready and (hi >= force.last or force.count >= 2 * cfg.batch_samples) and (
            tr.last_t is None or hi > tr.last_t
        ):
            st.started = True
            emit_ready(cfg, st, emit, final=False)

    # -- events ------------------------------------------------------------------------
    def _event(self, m: Message, data: Any, emit: Emit) -> None:
        cfg, st = self._cfg, self._st
        try:
            ev, stamp, info, status, reason = parse_event(decode_json(data))
        except ValueError as exc:
            st.counts["malformed_events"] += 1
            st.flag("malformed event", f"malformed trial event at log time {m.log_time} ns ({exc})")
            return
        if ev == "start":
            cur = st.trial
            if cur is not None and (
                st.queue or (cur.end_ns is not None and not st.caught_up(cur.end_ns))
            ) and len(st.queue) < _MAX_QUEUE:
                # batches may span trial boundaries: the open trial's last samples can come
                # after later start events; the trials started meanwhile wait their turn
                st.queue.append(OpenTrial(info))
                st.counts["trials"] += 1
                return
            if cur is not None:
                close(cfg, st, emit, stamp)
                advance(cfg, st, emit)
            if st.trial is not None:  # the queue was full: close what is open
                close(cfg, st, emit, stamp)
                advance(cfg, st, emit)
            if st.trial is None:
                self._open(info)
            else:
                st.queue.append(OpenTrial(info))
                st.counts["trials"] += 1
            return
        tr = st.queue[-1] if st.queue else st.trial
        if tr is None:
            st.counts["end_without_start"] += 1
            return
        if tr.end_ns is not None:
            st.counts["duplicate_end_events"] += 1
            return
        if info.trial_id != tr.info.trial_id:
            st.counts["mismatched_end_events"] += 1
            tr.flag("mismatched end", f"end event for trial {info.trial_id!r} while {tr.info.trial_id!r} was open")
        if stamp < tr.info.start_ns:
            st.counts["malformed_events"] += 1
            tr.flag("malformed event", f"end stamp {stamp} ns is before the start stamp {tr.info.start_ns} ns")
            stamp = tr.info.start_ns
        if status == "aborted":
            tr.flag("aborted", "trial aborted" + (f": {reason}" if reason else ""))
        tr.end_ns = stamp

    def _open(self, info: TrialInfo) -> None:
        self._st.counts["trials"] += 1
        activate(self._st, OpenTrial(info))

    def _ground_truth(self, m: Message, data: Any) -> None:
        st = self._st
        try:
            tid, truth = parse_truth(decode_json(data))
        except ValueError as exc:
            st.counts["malformed_ground_truth"] += 1
            st.flag("malformed ground truth", f"malformed ground truth at log time {m.log_time} ns ({exc})")
            return
        if tid in st.finished:
            st.counts["late_ground_truth"] += 1
            return
        if len(st.truth) >= MAX_TRUTH:
            st.counts["unmatched_ground_truth"] += 1
            st.truth.pop(next(iter(st.truth)))
        st.truth[tid] = truth

    def flush(self, emit: Emit) -> None:
        finish(self._cfg, self._st, emit)

    # -- state -------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        st = self._st
        for s in st.streams.values():
            st.pack(s)
        return st.to_state()

    def restore(self, state: dict[str, Any]) -> None:
        self._st = DecoderState.from_state(state)
        self._routes = {}

    def stats(self) -> dict[str, Any]:
        st = self._st
        c = st.counts
        out: dict[str, Any] = {
            "topics": dict(self._cfg.topic),
            "trials": c["trials"],
            "valid_trials": c["valid_trials"],
            "invalid_trials": c["invalid_trials"],
            "invalid_reasons": dict(st.invalid.most_common()),
            "samples_emitted": c["samples_emitted"],
            "samples_withheld": c["samples_withheld"],
            "samples_outside_trials": st.outside["force"],
            "skipped": dict(st.skipped.most_common()),
        }
        for k in sorted(c):
            if k not in out and k not in ("trials", "valid_trials", "invalid_trials"):
                out[k] = c[k]
        spans = {k: s.span for k, s in st.streams.items() if s.span[0] <= s.span[1]}
        out["stamp_span_ns"] = {k: v[:2] for k, v in spans.items()}
        out["sample_rate_hz"] = {k: v[2] / (v[3] / 1e9) for k, v in spans.items() if v[3] > 0}
        no_schema = sum(k.endswith(" no schema") for k in st.hints)
        if no_schema:
            out["topics_without_schema"] = no_schema
        if st.hints:
            out["hints"] = list(st.hints.values())
        if st.invalid_detail:
            out["invalid_trial_detail"] = list(st.invalid_detail)
        return out

    @property
    def counters(self) -> dict[str, int]:
        """The raw counters (messages, samples, problems) by name."""
        return dict(self._st.counts)

    # -- the contract --------------------------------------------------------------------
    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        """Three short trials as mcap-source emits them (a NaN in one, no end event in another)."""
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.testing import Case
        from streamosr_haptics.operators.example_inputs import recording_messages

        return Case({"batch_samples": 50}, recording_messages())
