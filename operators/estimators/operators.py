"""Stream adapters: the estimators and the steady-state extractor as pipeline operators.

``tap-estimator``, ``indent-estimator`` and ``slide-estimator`` take the sensor
decoder's :class:`~streamosr_haptics.operators.messages.SampleBatch` (``TOPIC["samples"]``) and
:class:`~streamosr_haptics.operators.messages.TrialEnd` (``TOPIC["end"]``) messages, keep the trials of
their primitive and ignore the rest. Per input batch they emit one
:class:`~streamosr_haptics.operators.messages.EstimateBatch` on ``TOPIC["estimate"] + "/<primitive>"``
(the running estimate and its variance per sample); at a trial's end they forward
its ``TrialEnd`` on ``TOPIC["end"]`` with the estimator's reasons added (``valid``
False when there are any). Each trial gets a fresh estimator (reset per trial).

``steady-state`` takes the three estimators' outputs and emits one
:class:`~streamosr_haptics.operators.messages.FeatureRow` per exploration on ``TOPIC["features"]``
(see :class:`~streamosr_haptics.operators.estimators.steady_state.SteadyState`).

>>> import numpy as np
>>> from streamosr.operator import collect
>>> from streamosr_haptics.operators.messages import SampleBatch, TrialEnd, TrialInfo
>>> from streamosr_haptics.operators.estimators.testsignals import slide_trial
>>> tr = slide_trial(np.random.default_rng(0), friction=0.4, duration=4.0)
>>> info = TrialInfo("s/o/slide/0", "s", "o", "slide", 0, int(tr["t_ns"][0]))
>>> batch = SampleBatch(info, tr["t_ns"], tr["force_n"], tr["force_t"], tr["pos_n"], tr["pos_t"])
>>> end = TrialEnd(info, int(tr["t_ns"][-1]), len(batch))
>>> out = collect(SlideEstimatorOperator(), [Message("/trial/samples", 1, batch), Message("/trial/end", 2, end)])
>>> [m.topic for m in out], out[1].payload.valid
(['/estimate/slide', '/trial/end'], True)
"""

from __future__ import annotations

from collections import Counter
from concurrent.futures import ThreadPoolExecutor, wait
from importlib import import_module
from itertools import chain
from typing import Any, ClassVar

from streamosr.message import Message
from streamosr.operator import Emit, Operator, Param
from streamosr_haptics.operators.estimators.base import BACKENDS, Estimator
from streamosr_haptics.operators.estimators.indent import IndentEstimator
from streamosr_haptics.operators.estimators.slide import SlideEstimator
from streamosr_haptics.operators.estimators.steady_state import STEADY_PARAMS, SteadyState
from streamosr_haptics.operators.estimators.tap import TapEstimator
from streamosr_haptics.operators.messages import (
    TOPIC,
    EstimateBatch,
    FeatureRow,
    SampleBatch,
    TrialEnd,
    TrialInfo,
)

__all__ = ["IndentEstimatorOperator", "SlideEstimatorOperator", "SteadyStateOperator", "TapEstimatorOperator"]


def _info(d: dict[str, Any]) -> TrialInfo:
    return TrialInfo(d["trial_id"], d["session"], d["object"], d["primitive"], int(d["repetition"]),
                     int(d["start_ns"]))


#: settings of the estimator operators that are not the estimator's
OPERATOR_PARAMS = {
    "threads": Param(int, 1, interval=(1, 64),
                     doc="trials of one input batch estimated at once, on this many threads (the kernels "
                         "release the GIL; outputs, their order, counters and state are one thread's): for "
                         "batch work, whose batches hold several trials (pipelines/estimate.toml sets 2)"),
}


class _EstimatorOperator(Operator):
    """Base: one estimator per open trial of :attr:`estimator_cls`'s primitive.

    With ``threads`` > 1, :meth:`process_batch` estimates the trials of a batch at once (one
    trial's messages in order on one thread; different trials are independent), then accounts
    for and emits every message in the batch's order, as one thread would. A failure on any
    thread restores the state from before the batch and processes it again on this thread, so it
    fails where, and as, one thread fails.
    """

    estimator_cls: ClassVar[type[Estimator]]

    def validate(self) -> None:
        self.estimator_cls(**self._estimator_settings())  # cross-setting checks now, not at the first trial

    def _estimator_settings(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.estimator_cls.params}

    def setup(self) -> None:
        self._settings = self._estimator_settings()
        self._primitive = self.estimator_cls.primitive
        self._topic = f"{TOPIC['estimate']}/{self._primitive}"
        self._open: dict[str, tuple[TrialInfo, Estimator]] = {}
        self._counts: Counter = Counter()
        self._reasons: Counter = Counter()
        self._pool: ThreadPoolExecutor | None = None

    @property
    def vectorised(self) -> bool:
        return self.threads > 1

    def warm_up(self) -> None:
        """Compile the backend's kernels (or load them from numba's cache): 10-30 s on a fresh
        install, which a live worker spends before it subscribes, not on its first robot."""
        warm = getattr(import_module(BACKENDS[self._settings["backend"]]), "warm_up", None)
        if warm is not None:
            warm()

    def _mine(self, p: Any) -> bool:
        return isinstance(p, (SampleBatch, TrialEnd)) and p.trial.primitive == self._primitive

    def _compute(self, p: SampleBatch | TrialEnd, entry: tuple[TrialInfo, Estimator] | None) -> tuple[Any, Any]:
        """The estimator's work on one message of its trial (what a thread runs): ``(the trial's
        new entry or None, the estimate or the trial's reasons)``."""
        if isinstance(p, SampleBatch):
            new = None
            if entry is None:
                entry = new = (p.trial, self.estimator_cls(**self._settings))
            return new, entry[1].update(p.t_ns, p.force_n, p.force_t, p.pos_n, p.pos_t)
        # a trial the decoder flagged may have had its later samples withheld
        # (invalid_samples = "drop"): judge the samples that came, up to the last one, not
        # up to the trial's end (else the withheld tail reads as "no contact in the last ...")
        end = p.end_ns if p.valid else None
        return None, (entry[1].reasons(end) if entry is not None else ["no samples reached the estimator"])

    def _account(self, msg: Message, done: tuple[Any, Any], emit: Emit) -> None:
        """Counters, the open trials and the output of one message whose work is ``done``."""
        p = msg.payload
        new, out = done
        if isinstance(p, SampleBatch):
            if new is not None:
                self._open[p.trial.trial_id] = new
            self._counts["batches"] += 1
            self._counts["samples"] += len(p)
            emit(Message(self._topic, msg.log_time, EstimateBatch(p.trial, p.t_ns, out.values, out.variances)))
            return
        self._open.pop(p.trial.trial_id, None)
        mine = out
        self._counts["trials"] += 1
        if mine:
            self._counts["invalid_trials"] += 1
            self._reasons.update(r.split(" (")[0] for r in mine)
        emit(Message(TOPIC["end"], msg.log_time,
                     TrialEnd(p.trial, p.end_ns, p.n_samples, valid=p.valid and not mine,
                              reasons=tuple(p.reasons) + tuple(mine), truth=p.truth)))

    def _other(self, p: Any) -> None:
        if isinstance(p, (SampleBatch, TrialEnd)):
            self._counts["other_primitive_messages"] += 1
        else:
            self._counts["ignored"] += 1

    def process(self, msg: Message, emit: Emit) -> None:
        p = msg.payload
        if not self._mine(p):
            self._other(p)
            return
        entry = self._open.get(p.trial.trial_id)
        if entry is None and isinstance(p, SampleBatch):  # open before the update: a failing
            entry = self._open[p.trial.trial_id] = (p.trial, self.estimator_cls(**self._settings))  # one stays open
        self._account(msg, self._compute(p, entry), emit)

    def _trial(self, msgs: list[Message], trial_id: str, idx: list[int]) -> list[tuple[int, tuple[Any, Any]]]:
        """One trial's messages of a batch, in order (on a pool thread)."""
        entry = self._open.get(trial_id)
        out = []
        for i in idx:
            p = msgs[i].payload
            done = self._compute(p, entry)
            if isinstance(p, TrialEnd):
                entry = None
            elif done[0] is not None:
                entry = done[0]
            out.append((i, done))
        return out

    def process_batch(self, msgs: list[Message], emit: Emit) -> None:
        trials: dict[str, list[int]] = {}
        if self.threads > 1:
            for i, m in enumerate(msgs):
                if self._mine(m.payload):
                    trials.setdefault(m.payload.trial.trial_id, []).append(i)
        if len(trials) < 2:
            for m in msgs:
                self.process(m, emit)
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix=self.step_name or self.name)
        before = self.snapshot()
        futures = [self._pool.submit(self._trial, msgs, t, idx) for t, idx in trials.items()]
        wait(futures)  # every thread done before the state is used (or restored)
        if any(f.exception() is not None for f in futures):
            self.restore(before)  # and fail as one thread does: where and how it fails
            for m in msgs:
                self.process(m, emit)
            return
        done = dict(chain.from_iterable(f.result() for f in futures))
        for i, m in enumerate(msgs):
            if i in done:
                self._account(m, done[i], emit)
            else:
                self._other(m.payload)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def snapshot(self) -> dict[str, Any]:
        return {
            "open": [{"trial": info.to_json(), "estimator": est.to_state()} for info, est in self._open.values()],
            "counts": dict(self._counts),
            "reasons": dict(self._reasons),
        }

    def restore(self, state: dict[str, Any]) -> None:
        self._open = {}
        for item in state.get("open", []):
            info = _info(item["trial"])
            est = self.estimator_cls.from_state(item["estimator"], **self._settings)
            self._open[info.trial_id] = (info, est)
        self._counts = Counter(state.get("counts", {}))
        self._reasons = Counter(state.get("reasons", {}))

    def stats(self) -> dict[str, Any]:
        return {**{k: int(v) for k, v in self._counts.items()}, "open_trials": len(self._open),
                "invalid_reasons": dict(self._reasons.most_common(10))}

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        """One seeded trial of the estimator's primitive (testsignals), as the decoder emits it."""
        import numpy as np

        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.testing import Case
        from streamosr_haptics.operators.estimators.testsignals import trial
        from streamosr_haptics.operators.example_inputs import trial_info, trial_messages

        primitive = cls.estimator_cls.primitive
        seed, duration, batch = {"tap": (0, 0.8, 150), "indent": (1, 1.5, 300), "slide": (2, 1.5, 300)}[primitive]
        tr = trial(primitive, np.random.default_rng(seed), duration=duration)
        return Case({}, trial_messages(tr, trial_info(primitive), batch=batch))


class TapEstimatorOperator(_EstimatorOperator):
    """Coefficient of restitution per tapping trial (see streamosr_haptics.operators.estimators.tap)."""

    name = "tap-estimator"
    estimator_cls = TapEstimator
    params = {**TapEstimator.params, **OPERATOR_PARAMS}


class IndentEstimatorOperator(_EstimatorOperator):
    """Stiffness and viscosity per indentation trial: dual Kalman filter (streamosr_haptics.operators.estimators.indent)."""

    name = "indent-estimator"
    estimator_cls = IndentEstimator
    params = {**IndentEstimator.params, **OPERATOR_PARAMS}


class SlideEstimatorOperator(_EstimatorOperator):
    """Friction coefficient per sliding trial (see streamosr_haptics.operators.estimators.slide)."""

    name = "slide-estimator"
    estimator_cls = SlideEstimator
    params = {**SlideEstimator.params, **OPERATOR_PARAMS}


class SteadyStateOperator(Operator):
    """One feature row per exploration from the three estimators (steady state of section V.B)."""

    name = "steady-state"
    params = STEADY_PARAMS

    def setup(self) -> None:
        self._ss = SteadyState(**self.get_params())
        self._last_log = 0

    def _emit(self, rows: list[FeatureRow], log_time: int, emit: Emit) -> None:
        for row in rows:
            emit(Message(TOPIC["features"], log_time, row))

    def process(self, msg: Message, emit: Emit) -> None:
        p = msg.payload
        self._last_log = max(self._last_log, msg.log_time)
        if isinstance(p, EstimateBatch):
            self._ss.add(p)
        elif isinstance(p, TrialEnd):
            self._emit(self._ss.end_trial(p), msg.log_time, emit)

    def flush(self, emit: Emit) -> None:
        self._emit(self._ss.flush(), self._last_log, emit)

    def snapshot(self) -> dict[str, Any]:
        return {"steady": self._ss.to_state(), "last_log": self._last_log}

    def restore(self, state: dict[str, Any]) -> None:
        self._ss = SteadyState.from_state(state["steady"], **self.get_params())
        self._last_log = int(state.get("last_log", 0))

    def stats(self) -> dict[str, Any]:
        return self._ss.stats()

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        """The estimators' outputs of two explorations, the second incomplete."""
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.testing import Case
        from streamosr_haptics.operators.example_inputs import estimate_messages

        return Case({}, estimate_messages())
