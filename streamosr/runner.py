"""The runner: moves chunks of messages through a built pipeline.

Replay is deterministic: replay sources are merged in log-time order (ties by
source declaration order) and the merged stream is cut into chunks of at most
``chunk_size`` messages; each chunk passes through the steps in topological
order, so a step sees its inputs in log-time order whatever the chunking.

Live sources run in threads that put chunks on one bounded queue of
``queue_size`` chunks. Backpressure policy (``backpressure``):

- ``"block"`` (default): a full queue blocks the producer thread; with zenoh's
  reliable, blocking congestion control this slows the publisher and loses nothing.
- ``"drop-oldest"``: a full queue drops its oldest chunk; every dropped chunk and
  message is counted in the stats (``dropped_chunks``, ``dropped_messages``).

How a run ends decides what happens to pending work:

- at the end of the sources (``"end"``) or after ``max_messages`` (``"limit"``:
  the first N messages treated as the whole stream) every step is flushed in
  order (pending results, e.g. an exploration still open, are emitted) and
  closed; file sinks then give their file its final name;
- on SIGINT / SIGTERM (``"signal"``) nothing is flushed: work cut short by the
  stop (an exploration half read) stays in the operators' state, so it is
  neither reported (e.g. as an invalid trial) nor lost (``--checkpoint`` saves
  it and ``--resume`` continues it); every step is closed, so file sinks leave a
  finished ``PATH.partial`` holding everything completed before the stop;
- after a failing step (``"error"``) the other steps are flushed (nothing
  computed is lost) but the sinks are not told their input is complete, so
  their files stay ``PATH.partial`` too.

Per-step counters (messages in and out, errors, time spent) are in
:attr:`RunResult.stats` (:mod:`streamosr.result`); where the run stopped in
:attr:`RunResult.messages_read` and :attr:`RunResult.last_log_time`. Pulling the
sources is :mod:`streamosr.feeds`.

(Why this module is over 400 lines: it is one class, whose push API, step
execution with its error policies, flush and stop rules share the run's state;
split further, that state would have to become public.)
"""

from __future__ import annotations

import copy
import heapq
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

from streamosr.errors import StepError
from streamosr.feeds import live_chunks, replay_chunks
from streamosr.latency import heap_frozen
from streamosr.message import DEAD_LETTER_TOPIC, DeadLetter, Message
from streamosr.operator import Operator, PushSource, Sink, Source
from streamosr.pipeline import DEAD_LETTER, BuiltPipeline
from streamosr.result import RunResult, StepStats

__all__ = ["Runner", "RunResult", "StepStats"]

_perf = time.perf_counter_ns

#: a batch step under ``on_error="skip"`` checkpoints its state for a rollback every this many
#: batches or messages (see :meth:`Runner._skip_batch`). The batches since the checkpoint are
#: kept for the replay, and in a live worker (batches of one to three messages, 20 robots) they
#: were the process's medium-lived objects: kept for 512 batches, they made the collector's
#: young collections 4-11 ms and its full ones up to 77 ms (docs/LIVE.md, "Garbage collection").
#: A checkpoint every 32 batches: the decoder's snapshot (about 100 us on this machine, live)
#: plus, for an operator whose snapshot is not its own copy (``Operator.snapshot_copies``), a
#: deep copy of it (160 us more for the decoder's, which is its own copy: 4 % of a live robot's
#: pipeline CPU saved).
ROLLBACK_EVERY = 32
ROLLBACK_MESSAGES = 1024


class Runner:
    """Run a :class:`BuiltPipeline` to the end of its sources (or a stop).

    ``progress`` is called as ``progress(messages_read)`` after each chunk.
    ``max_messages`` stops after that many source messages (then flushes, as at
    the end of the input).
    """

    def __init__(
        self,
        pipeline: BuiltPipeline,
        *,
        chunk_size: int = 256,
        queue_size: int = 64,
        backpressure: str = "block",
        progress: Callable[[int], None] | None = None,
        max_messages: int | None = None,
        keep_dead_letters: int = 1000,
        handle_signals: bool = True,
        checkpoint: str | None = None,
        checkpoint_every_s: float | None = None,
    ):
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1; got {chunk_size}")
        if backpressure not in ("block", "drop-oldest"):
            raise ValueError(f"backpressure must be 'block' or 'drop-oldest'; got {backpressure!r}")
        self.p = pipeline
        self.chunk_size = chunk_size
        self.queue_size = queue_size
        self.backpressure = backpressure
        self.progress = progress
        self.max_messages = max_messages
        self.keep_dead_letters = keep_dead_letters
        self.handle_signals = handle_signals
        self.checkpoint = checkpoint
        self.checkpoint_every_s = checkpoint_every_s
        self._last_checkpoint = time.monotonic()
        self.stats = {n: StepStats(pipeline.steps[n].operator_name) for n in pipeline.order}
        self.dead_letters: list[DeadLetter] = []
        self.dead_letter_count = 0
        self._pending_dead: list[Message] = []
        self._stop_reason: str | None = None
        self._signal: int | None = None
        self._started = False
        self._dropped = [0, 0]
        sources = self._sources = frozenset(pipeline.sources)
        self._steps = [n for n in pipeline.order if n not in sources]
        self._dl_consumers = [n for n in self._steps if DEAD_LETTER in pipeline.steps[n].inputs]
        self._inputs = {n: [i for i in pipeline.steps[n].inputs] for n in self._steps}
        self._skip = {n: pipeline.steps[n].on_error == "skip" for n in self._steps}
        # per skip batch step: (checkpoint, batches since, messages since); see _skip_batch
        self._rollback: dict[str, tuple[dict[str, Any], list[list[Message]], int]] = {}
        self._vectorised = {n: pipeline.operators[n].vectorised for n in self._steps}
        #: per step, what _run_step needs, looked up once: (operator, stats, skip, vectorised)
        self._step_info = {n: (pipeline.operators[n], self.stats[n], self._skip[n], self._vectorised[n])
                           for n in self._steps}
        #: the steps in order with their inputs (one input: the name, else the tuple)
        self._plan = [(n, self._inputs[n][0] if len(self._inputs[n]) == 1 else tuple(self._inputs[n]))
                      for n in self._steps]

    # -- control --------------------------------------------------------------
    def stop(self, reason: str = "signal", signum: int | None = None) -> None:
        """Ask the run to stop after the current chunk (thread- and signal-safe)."""
        if reason == "signal" and self._signal is None:
            self._signal = int(signum) if signum is not None else int(signal.SIGINT)
        self._stop_reason = reason
        for s in self.p.sources:
            src = self.p.operators[s]
            if isinstance(src, Source):
                try:
                    src.stop()
                except Exception:
                    pass

    # -- one chunk ---------------------------------------------------------------
    def _dead(self, step: str, msg: Message, exc: BaseException) -> None:
        reason = f"{type(exc).__name__}: {exc}"
        st = self.stats[step]
        st.errors += 1
        st.error_reasons[reason[:200]] += 1
        self.dead_letter_count += 1
        dl = DeadLetter(step, reason, msg.topic, msg.log_time, msg.payload)
        if len(self.dead_letters) < self.keep_dead_letters:
            self.dead_letters.append(dl)
        if self._dl_consumers and msg.topic != DEAD_LETTER_TOPIC:
            self._pending_dead.append(Message(DEAD_LETTER_TOPIC, msg.log_time, dl))

    def _run_step(self, name: str, batch: list[Message], out: list[Message]) -> None:
        op, st, skip, vectorised = self._step_info[name]
        emit = out.append
        st.messages_in += len(batch)
        t0 = _perf()
        if not skip:
            m = batch[0]
            try:
                if vectorised:
                    op.process_batch(batch, emit)
                else:
                    process = op.process
                    for m in batch:  # noqa: B007 - m names the failing message
                        process(m, emit)
            except Exception as exc:
                st.errors += 1
                st.time_ns += _perf() - t0
                raise StepError(name, m.topic, m.log_time, exc) from exc
        elif vectorised:
            self._skip_batch(name, op, batch, out)
        else:
            self._one_by_one(name, op, batch, emit)
        st.time_ns += _perf() - t0
        st.messages_out += len(out)

    def _skip_batch(self, name: str, op: Operator, batch: list[Message], out: list[Message]) -> None:
        """A batch step under ``on_error="skip"``: a failing batch is rolled back (state as before
        it, its outputs dropped) and processed again one message at a time, so that only the
        failing messages become dead letters.

        The rollback point is a checkpoint (a deep copy of the step's snapshot) taken every
        :data:`ROLLBACK_EVERY` batches (or :data:`ROLLBACK_MESSAGES` messages), not before each
        batch (a snapshot per 10-sample batch cost a live worker a fifth of its time): on a
        failure the step is restored to it and the batches since are processed again with their
        outputs dropped (they went downstream already; a step's output is a function of its
        state and input, as resuming requires), then the failing batch one message at a time.
        A sink's writes cannot be taken back: a failing batch of a sink is written again one
        message at a time (a sink whose batch write can fail part-way writes it atomically)."""
        if isinstance(op, Sink):  # a sink's effect is outside: nothing to replay; its own per-message path
            try:
                op.process_batch(batch, out.append)
            except Exception:
                self._one_by_one(name, op, batch, out.append)
            return
        ck = self._rollback.get(name)
        if ck is None or len(ck[1]) >= ROLLBACK_EVERY or ck[2] >= ROLLBACK_MESSAGES:
            state = op.snapshot()
            ck = self._rollback[name] = (state if op.snapshot_copies else copy.deepcopy(state), [], 0)
        part: list[Message] = []
        try:
            op.process_batch(batch, part.append)
        except Exception:
            del self._rollback[name]
            op.restore(ck[0])
            for done in ck[1]:
                op.process_batch(done, lambda _m: None)
            self._one_by_one(name, op, batch, out.append)
            return
        out.extend(part)
        ck[1].append(batch)
        self._rollback[name] = (ck[0], ck[1], ck[2] + len(batch))

    def _one_by_one(self, name: str, op: Operator, batch: list[Message], emit: Callable[[Message], None]) -> None:
        """``process`` each message; a failing one becomes a dead letter and the rest go on."""
        if type(op).process is Operator.process:  # only a vectorised path: batches of one

            def process(m: Message, emit: Callable[[Message], None]) -> None:
                op.process_batch([m], emit)
        else:
            process = op.process
        i, n = 0, len(batch)
        while i < n:
            try:
                for i in range(i, n):  # noqa: B020 - resumes after a failure
                    process(batch[i], emit)
                i = n
            except Exception as exc:
                self._dead(name, batch[i], exc)
                i += 1

    def _pass(self, outputs: dict[str, list[Message]]) -> None:
        get = outputs.get
        for name, ins in self._plan:
            if type(ins) is str:
                batch = get(ins)
                if not batch:
                    continue
            else:  # the common case is one input with messages: no list, no merge
                batch = None
                parts = None
                for i in ins:
                    o = get(i)
                    if o:
                        if batch is None:
                            batch = o
                        elif parts is None:
                            parts = [batch, o]
                        else:
                            parts.append(o)
                if batch is None:
                    continue
                if parts is not None:
                    batch = list(heapq.merge(*parts, key=_log_time))
            out: list[Message] = []
            self._run_step(name, batch, out)
            outputs[name] = out
        if self._pending_dead:
            dead, self._pending_dead = self._pending_dead, []
            self._pass({DEAD_LETTER: dead})

    def _flush_all(self, sinks: bool = True) -> list[str]:
        """Flush every non-source step in order, passing what it emits downstream.

        ``sinks=False`` (after a failure) passes the flushed messages to the
        sinks but does not flush the sinks themselves (their input is incomplete);
        neither does a step failing to flush for the sinks after it.
        """
        failures = []
        self._rollback.clear()  # a flush changes state outside process_batch: no replay across it
        for idx, name in enumerate(self._steps):
            op = self.p.operators[name]
            out: list[Message] = []
            t0 = _perf()
            try:
                if (sinks and not failures) or not isinstance(op, Sink):
                    op.flush(out.append)
            except Exception as exc:
                failures.append(f"step {name!r} failed to flush: {type(exc).__name__}: {exc}")
                self.stats[name].errors += 1
            self.stats[name].time_ns += _perf() - t0
            self.stats[name].messages_out += len(out)
            if out:
                downstream = {name: out}
                for later in self._steps[idx + 1 :]:
                    ins = self._inputs[later]
                    parts = [downstream[i] for i in ins if downstream.get(i)]
                    if not parts:
                        continue
                    batch = parts[0] if len(parts) == 1 else list(heapq.merge(*parts, key=_log_time))
                    o2: list[Message] = []
                    try:
                        self._run_step(later, batch, o2)
                    except StepError as exc:
                        failures.append(str(exc))
                        continue
                    downstream[later] = o2
        return failures

    # -- sources --------------------------------------------------------------
    # -- the run ----------------------------------------------------------------
    def start(self, *, open_sources: bool = True) -> None:
        """Begin a run driven from outside (push mode), or the first step of :meth:`run`.

        ``open_sources=False`` when the caller feeds the sources' messages itself
        (:meth:`feed`), e.g. a live worker that receives them from a shared hub.

        >>> from streamosr.pipeline import Pipeline
        >>> from streamosr.builtins import ArraySource
        >>> from streamosr.message import Message
        >>> p = Pipeline("push")
        >>> _ = p.add("src", ArraySource, messages=[])
        >>> _ = p.add("out", "memory-sink", inputs=["src"])
        >>> r = Runner(p.build(), handle_signals=False)
        >>> r.start(open_sources=False)
        >>> r.feed("src", [Message("/x", 1, 1.0), Message("/x", 2, 2.0)])
        >>> res = r.finish()
        >>> res.stopped, res.messages_read, [m.payload for m in r.p.operators["out"].messages]
        ('end', 2, [1.0, 2.0])
        """
        if self._started:
            raise RuntimeError("this Runner was already started; build a new one for another run")
        self._started = True
        self._t_start = time.perf_counter()
        self._read = 0
        self._last_time: int | None = None
        if open_sources:
            for s in self.p.sources:
                self.p.operators[s].open()  # type: ignore[attr-defined]

    def attach(self, source: str, feed: Any) -> PushSource:
        """Drive the :class:`~streamosr.operator.PushSource` step ``source`` from outside (after
        ``start(open_sources=False)``): attach it to ``feed`` and return it; the caller then passes
        ``convert(items)`` and ``tick()``'s messages to :meth:`feed`. :class:`TypeError` for a
        step that is no push source."""
        if source not in self._sources:
            raise KeyError(f"{source!r} is not a source step of pipeline {self.p.name!r}")
        op = self.p.operators[source]
        if not isinstance(op, PushSource):
            raise TypeError(f"step {source!r} ({type(op).__name__}) is not a push source: it cannot be fed from outside")
        op.attach(feed)
        return op

    def feed(self, source: str, messages: list[Message]) -> None:
        """Pass ``messages`` (in log-time order) through the pipeline as emitted by step ``source``.

        Raises :class:`StepError` when a step under the ``fail`` policy fails;
        pass it to :meth:`finish` as ``error``.
        """
        if source not in self._sources:
            raise KeyError(f"{source!r} is not a source step of pipeline {self.p.name!r}")
        if messages:
            self.feed_group({source: messages})

    def feed_group(self, group: dict[str, list[Message]]) -> None:
        """One chunk from several sources at once (merged by log time where a step has several inputs)."""
        for name, chunk in group.items():
            self.stats[name].messages_out += len(chunk)
            self._read += len(chunk)
            t_last = chunk[-1].log_time
            if self._last_time is None or t_last > self._last_time:
                self._last_time = t_last
        self._pass(group)
        if self.progress is not None:
            self.progress(self._read)
        if self.checkpoint and self.checkpoint_every_s is not None:
            now = time.monotonic()
            if now - self._last_checkpoint >= self.checkpoint_every_s:
                self.save_checkpoint()
                self._last_checkpoint = now
        if self.max_messages is not None and self._read >= self.max_messages:
            self._stop_reason = "limit"

    def emit_from(self, step: str, messages: list[Message]) -> None:
        """Pass ``messages`` to the steps after ``step``, as if ``step`` had emitted them.

        For work done on a step between batches (e.g. a command applied to it)
        whose results its consumers must see; nothing is counted as read.
        """
        if step not in self.p.operators:
            raise KeyError(f"no step {step!r} in pipeline {self.p.name!r}")
        if messages:
            self.stats[step].messages_out += len(messages)
            self._pass({step: list(messages)})

    @property
    def stopping(self) -> bool:
        """Whether a stop was asked (signal, limit): the caller of :meth:`feed` should finish."""
        return self._stop_reason is not None

    def finish(self, error: BaseException | None = None) -> RunResult:
        """End the run: flush (as the way it ended allows), close every step, return the result.

        How it ended is ``"error"`` when ``error`` is given, else the stop asked
        (``"signal"``, ``"limit"``), else ``"end"``; see the module docstring for
        what each one flushes. The checkpoint, if any, is saved before any flush.
        """
        if not self._started:
            raise RuntimeError("finish() before start()")
        failures: list[str] = []
        stopped = "error" if error is not None else (self._stop_reason or "end")
        try:
            if self.checkpoint:
                # saved before any final flush, so a resumed run continues where this one stopped
                try:
                    self.save_checkpoint()
                except Exception as exc:
                    failures.append(f"cannot write checkpoint {self.checkpoint}: {type(exc).__name__}: {exc}")
            if stopped != "signal":
                # after a failure the other steps still flush what they hold (nothing computed is
                # lost), but sinks are not told the input is complete: their files stay .partial
                flush_failures = self._flush_all(sinks=stopped != "error")
                if flush_failures and stopped in ("end", "limit"):
                    stopped = "error"  # an output is incomplete: the sinks kept their .partial files
                failures += flush_failures
        finally:
            for name in self.p.order:
                try:
                    self.p.operators[name].close()
                except Exception as exc:
                    failures.append(f"step {name!r} failed to close: {type(exc).__name__}: {exc}")
        for s in self.p.sources:
            self.stats[s].messages_in = 0
        self.result = RunResult(
            pipeline=self.p.name,
            stats=self.stats,
            operator_stats={n: self.p.operators[n].stats() for n in self.p.order},
            dead_letters=self.dead_letters,
            dead_letter_count=self.dead_letter_count,
            stopped=stopped,
            wall_s=time.perf_counter() - self._t_start,
            dropped_chunks=self._dropped[0],
            dropped_messages=self._dropped[1],
            error=(str(error) if error is not None else ("; ".join(failures) if failures else None)),
            signal=self._signal if stopped == "signal" else None,
            messages_read=self._read,
            last_log_time=self._last_time,
        )
        return self.result

    def run(self) -> RunResult:
        """Pull every source to the end (or a stop), then :meth:`finish`; built on the push API."""
        sources = self.p.sources
        live = [s for s in sources if getattr(self.p.operators[s], "live", False)]
        replay = [s for s in sources if s not in live]
        old_handlers = {}
        if self.handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                old_handlers[sig] = signal.signal(sig, lambda signum, _frame: self.stop("signal", signum))
        error: BaseException | None = None
        # what exists now outlives the run; frozen again after the first chunk, once the steps have
        # loaded what they load lazily (numba's kernels): full collections then scan only what the
        # run makes, and those the run makes are what cost (measured: 0.30 -> 0.06 s on the full session)
        with heap_frozen() as freeze_again:
            try:
                try:
                    self.start()
                    gens = []
                    if replay:
                        gens.append(replay_chunks({n: self.p.operators[n] for n in replay}, self.chunk_size))
                    if live:
                        gens.append(live_chunks({n: self.p.operators[n] for n in live},
                                                chunk_size=self.chunk_size, queue_size=self.queue_size,
                                                backpressure=self.backpressure, dropped=self._dropped,
                                                stopped=lambda: self._stop_reason is not None))
                    first = True
                    for gen in gens:
                        for group in gen:
                            self.feed_group(group)
                            if first:
                                freeze_again()
                                first = False
                            if self.stopping:
                                break
                        if self.stopping:
                            break
                except KeyboardInterrupt:
                    self.stop("signal", signal.SIGINT)
                except BaseException as exc:
                    error = exc
                if not self._started:  # failed before start() set the clock
                    self._started, self._t_start, self._read, self._last_time = True, time.perf_counter(), 0, None
                result = self.finish(error)
            finally:
                for sig, h in old_handlers.items():
                    signal.signal(sig, h)
        if error is not None:
            raise error
        return result

    # -- state -----------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """Every step's state and every source's position."""
        out: dict[str, Any] = {"pipeline": self.p.name, "steps": {}, "positions": {}}
        for n in self.p.order:
            op = self.p.operators[n]
            out["steps"][n] = op.snapshot()
            if isinstance(op, Source):
                out["positions"][n] = op.position()
        return out

    def save_checkpoint(self, path: str | None = None) -> None:
        """Write :meth:`snapshot` to ``path`` (default: the ``checkpoint`` file) as npz."""
        # deferred: streamosr.state loads numpy; the engine imports without it (checkpoints only)
        from streamosr.state import save_state

        target = path or self.checkpoint
        if target is None:
            raise ValueError("no checkpoint path given")
        save_state(target, self.snapshot())

    def restore(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`snapshot` returned (same pipeline)."""
        steps = state.get("steps", {})
        missing = sorted(set(self.p.order) - set(steps))
        if missing:
            raise ValueError(f"state has no entry for steps {missing}")
        if state.get("pipeline") not in (None, self.p.name):
            raise ValueError(f"state is of pipeline {state.get('pipeline')!r}, not {self.p.name!r}")
        self._rollback.clear()
        for n in self.p.order:
            self.p.operators[n].restore(steps[n])


def _log_time(m: Message) -> int:
    return m.log_time

