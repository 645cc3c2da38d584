"""``recognition-monitor``: running open-set metrics and the online ARI after every decision."""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr.message import Message
from streamosr.operator import Emit, Operator
from streamosr_haptics.operators.messages import Decision
from streamosr_haptics.operators.recogniser.ari import RecognitionMonitor
from streamosr_haptics.operators.recognition.rows import CURVE_KEYS, RT

__all__ = ["RecognitionMonitorOperator"]


class RecognitionMonitorOperator(Operator):
    """Running open-set metrics and online ARI after every decision (O(1) per update)."""

    name = "recognition-monitor"
    params = {}

    def setup(self) -> None:
        self._m = RecognitionMonitor()
        self._last = 0
        self._done = False
        self._curve: list[list[float]] = []

    def process(self, msg: Message, emit: Emit) -> None:
        self._last = max(self._last, msg.log_time)
        if msg.topic == RT["decisions"]:
            d: Decision = msg.payload
            tk = d.extra.get("truth_known")
            if tk is None:  # live: no ground truth of known-ness; count nothing
                return
            m = self._m.update(truth_known=bool(tk), known=d.known, true_label=d.true_label,
                               label=d.label, index=d.index)
            self._curve.append([m[k] for k in CURVE_KEYS])
            emit(Message(RT["metrics"], msg.log_time, {"index": d.index, **m}))
        elif msg.topic == RT["outliers"]:
            tracked = [i for i in msg.payload["indices"] if self._m.is_routed(i)]
            m = self._m.remove_outliers(tracked)
            emit(Message(RT["metrics"], msg.log_time, {"index": -1, "after_outlier_removal": True,
                                                       **m}))

    def flush(self, emit: Emit) -> None:
        if self._done:
            return
        self._done = True
        emit(Message(RT["summary"], self._last + 1, self._m.metrics()))

    def stats(self) -> dict[str, Any]:
        return self._m.metrics()

    def curve(self) -> dict[str, np.ndarray]:
        """Running metrics after each decision (before outlier removal), by name."""
        arr = np.array(self._curve, float).reshape(len(self._curve), len(CURVE_KEYS))
        return {k: arr[:, j] for j, k in enumerate(CURVE_KEYS)}

    def snapshot(self) -> dict[str, Any]:
        return {"monitor": self._m.to_state(), "last": self._last, "done": self._done,
                "curve": np.array(self._curve, float).reshape(len(self._curve), len(CURVE_KEYS))}

    def restore(self, state: dict[str, Any]) -> None:
        self._curve = [list(map(float, r)) for r in np.asarray(state["curve"], float)]
        self._m = RecognitionMonitor.from_state(state["monitor"])
        self._last = int(state["last"])
        self._done = bool(state["done"])

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.testing import Case
        from streamosr_haptics.operators.recognition import examples

        return Case({}, examples.decision_stream())
