"""``novelty-gate``: scale each row and route it to known or novel (paper eq. 1)."""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr.errors import DataError
from streamosr.message import Message
from streamosr.operator import Emit, Param
from streamosr_haptics.operators.recogniser.gate import GATE_PARAMS, NoveltyGate
from streamosr_haptics.operators.recogniser.open_set import gate_decide
from streamosr_haptics.operators.recogniser.scaling import FeatureScaler
from streamosr_haptics.operators.recognition.rows import (
    LOG_COLUMNS,
    RT,
    RecognitionRow,
    TrainedOperator,
    label_command,
    live_row,
    load_training,
)

__all__ = ["NoveltyGateOperator"]


class NoveltyGateOperator(TrainedOperator):
    """Novelty gate: scale features, route each row to known or novel by ln p(x|Y) >= tau_nov."""

    name = "novelty-gate"
    model_attr = "_gate"
    params = {
        **GATE_PARAMS,
        "log_columns": LOG_COLUMNS,
        "train_features": Param(str, "", path=True, doc="features CSV to train on (live use); empty: "
                                             "train on /recognition/train rows"),
    }

    def setup(self) -> None:
        self._scaler = FeatureScaler(log_columns=self.log_columns)
        self._gate = NoveltyGate(score=self.score, tau_nov=self.tau_nov, threshold=self.threshold,
                                 target_novel_rate=self.target_novel_rate, epsilon=self.epsilon,
                                 per_class=self.per_class, calibration=self.calibration,
                                 calibration_fraction=self.calibration_fraction,
                                 cv_folds=self.cv_folds, var_smoothing=self.var_smoothing,
                                 promotion_prior=self.promotion_prior,
                                 promotion_weight=self.promotion_weight, seed=self.seed)
        self._promotions = 0
        self._train: list[RecognitionRow] = []
        self._train_t: list[int] = []
        self._fitted = False
        self._n_live = 0
        self._counts = {"known": 0, "novel": 0, "rejected": 0}

    @property
    def scaler(self) -> FeatureScaler:
        """The feature scaler (fitted on the training rows with the gate)."""
        return self._scaler

    def fit(self, emit: Emit | None = None) -> None:
        """Fit the scaler and gate now; the scaled training rows go to ``emit`` (if given)."""
        if self.train_features and not self._train:
            table = load_training(self.train_features, self.step_name, tuple(self.log_columns))
            X, y = table.X, table.labels
        else:
            if not self._train:
                raise DataError(f"step {self.step_name!r}: a test row arrived before any training "
                                f"row (and no train_features is set)")
            X = np.array([r.row.x for r in self._train])
            y = np.array([r.row.object for r in self._train])
        self._scaler.fit(X)
        Z = self._scaler.transform(X)
        self._gate.fit(Z, y)
        self._fitted = True
        for r, t, z in zip(self._train, self._train_t, Z):
            if emit is not None:
                emit(Message(RT["train"], t, RecognitionRow(r.index, r.role, r.row, r.truth_known, z)))
        self._train, self._train_t = [], []

    def process(self, msg: Message, emit: Emit) -> None:
        if msg.topic == RT["train"]:
            if self._fitted:
                raise DataError(f"step {self.step_name!r}: training row after the gate was fitted")
            self._train.append(msg.payload)
            self._train_t.append(msg.log_time)
            return
        if msg.topic == RT["label"]:
            self._label(msg, emit)
            return
        if msg.topic == RT["test"]:
            rr = msg.payload
        elif msg.topic == RT["features"]:
            rr = live_row(msg, self._n_live)
            self._n_live += 1
            if not self._scaler.usable(rr.row.x)[0] or not rr.row.valid:
                self._counts["rejected"] += 1
                emit(Message(RT["rejected"], msg.log_time, rr))
                return
        else:
            return
        if not self._fitted:
            self.fit(emit)
        if rr.role == "live" and rr.row.object:
            # ground truth of known-ness, for monitoring only: is the labelled object a trained class?
            rr.truth_known = bool(rr.row.object in set(self._gate.classes_.tolist()))
        z = self._scaler.transform(rr.row.x)
        known, score = gate_decide(self._gate, z)
        self._counts["known" if known else "novel"] += 1
        emit(Message(RT["known"] if known else RT["novel"], msg.log_time,
                     RecognitionRow(rr.index, rr.role, rr.row, rr.truth_known, z, known, score)))

    def _label(self, msg: Message, emit: Emit) -> None:
        """A resolved label command: the gate learns the class, then forwards the command."""
        cmd = label_command(msg, self.step_name)
        if not self._fitted:
            raise DataError(f"step {self.step_name!r}: label command for cluster {cmd.cluster} "
                            "before the gate was fitted (no cluster can exist yet)")
        new_class = cmd.name not in set(self._gate.classes_.tolist())
        before = float(self._gate.tau_nov_)
        self._gate.promote(cmd.samples, cmd.name)
        self._promotions += 1
        emit(msg)
        emit(Message(RT["promoted"], msg.log_time, {
            "cluster": cmd.cluster, "name": cmd.name, "n": len(cmd.samples), "new_class": new_class,
            "tau_nov_before": before, "tau_nov_after": float(self._gate.tau_nov_),
            "indices": list(cmd.indices or ()), "classes": len(self._gate.classes_)}))

    def flush(self, emit: Emit) -> None:
        if not self._fitted and self._train:
            self.fit(emit)

    def stats(self) -> dict[str, Any]:
        return {**self._counts, "tau_nov": getattr(self._gate, "tau_nov_", None),
                "promotions": self._promotions}

    def snapshot(self) -> dict[str, Any]:
        s: dict[str, Any] = {"train": [r.to_state() for r in self._train], "train_t": self._train_t,
                             "fitted": self._fitted, "n_live": self._n_live, "counts": self._counts,
                             "promotions": self._promotions}
        if self._fitted:
            s["scaler"] = self._scaler.to_state()
            s["gate"] = self._gate.to_state()
        return s

    def restore(self, state: dict[str, Any]) -> None:
        self._train = [RecognitionRow.from_state(r) for r in state["train"]]
        self._train_t = [int(t) for t in state["train_t"]]
        self._fitted = bool(state["fitted"])
        self._n_live = int(state["n_live"])
        self._counts = {k: int(v) for k, v in state["counts"].items()}
        self._promotions = int(state.get("promotions", 0))
        if self._fitted:
            self._scaler = FeatureScaler.from_state(state["scaler"])
            self._gate = NoveltyGate.from_state(state["gate"])

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.testing import Case
        from streamosr_haptics.operators.recognition import examples

        return Case({}, examples.split_with_label())
