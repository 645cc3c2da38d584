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
from importlib import import_module
from typing import Any, ClassVar

from streamosr.message import Message
from streamosr.operator import Emit, Operator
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


class _EstimatorOperator(Operator):
    """Base: one estimator per open trial of :attr:`estimator_cls`'s primitive."""

    estimator_cls: ClassVar[type[Estimator]]

    def validate(self) -> None:
        self.estimator_cls(**self.get_params())  # cross-setting checks now, not at the first trial

    def setup(self) -> None:
        self._settings = self.get_params()
        self._primitive = self.estimator_cls.primitive
        self._topic = f"{TOPIC['estimate']}/{self._primitive}"
        self._open: dict[str, tuple[TrialInfo, Estimator]] = {}
        self._counts: Counter = Counter()
        self._reasons: Counter = Counter()

    def warm_up(self) -> None:
        """Compile the backend's kernels (or load them from numba's cache): 10-20 s on a fresh
        install, which a live worker spends before it subscribes, not on its first robot."""
        warm = getattr(import_module(BACKENDS[self._settings["backend"]]), "warm_up", None)
        if warm is not None:
            warm()

    def process(self, msg: Message, emit: Emit) -> None:
        p = msg.payload
        if isinstance(p, SampleBatch):
            if p.trial.primitive != self._primitive:
                self._counts["other_primitive_messages"] += 1
                return
            entry = self._open.get(p.trial.trial_id)
            if entry is None:
                entry = self._open[p.trial.trial_id] = (p.trial, self.estimator_cls(**self._settings))
            est = entry[1]
            out = est.update(p.t_ns, p.force_n, p.force_t, p.pos_n, p.pos_t)
            self._counts["batches"] += 1
            self._counts["samples"] += len(p)
            emit(Message(self._topic, msg.log_time, EstimateBatch(p.trial, p.t_ns, out.values, out.variances)))
        elif isinstance(p, TrialEnd):
            if p.trial.primitive != self._primitive:
                self._counts["other_primitive_messages"] += 1
                return
            entry = self._open.pop(p.trial.trial_id, None)
            # a trial the decoder flagged may have had its later samples withheld
            # (invalid_samples = "drop"): judge the samples that came, up to the last one, not
            # up to the trial's end (else the withheld tail reads as "no contact in the last ...")
            end = p.end_ns if p.valid else None
            mine = entry[1].reasons(end) if entry is not None else ["no samples reached the estimator"]
            self._counts["trials"] += 1
            if mine:
                self._counts["invalid_trials"] += 1
                self._reasons.update(r.split(" (")[0] for r in mine)
            emit(Message(TOPIC["end"], msg.log_time,
                         TrialEnd(p.trial, p.end_ns, p.n_samples, valid=p.valid and not mine,
                                  reasons=tuple(p.reasons) + tuple(mine), truth=p.truth)))
        else:
            self._counts["ignored"] += 1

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
    params = TapEstimator.params


class IndentEstimatorOperator(_EstimatorOperator):
    """Stiffness and viscosity per indentation trial: dual Kalman filter (streamosr_haptics.operators.estimators.indent)."""

    name = "indent-estimator"
    estimator_cls = IndentEstimator
    params = IndentEstimator.params


class SlideEstimatorOperator(_EstimatorOperator):
    """Friction coefficient per sliding trial (see streamosr_haptics.operators.estimators.slide)."""

    name = "slide-estimator"
    estimator_cls = SlideEstimator
    params = SlideEstimator.params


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
