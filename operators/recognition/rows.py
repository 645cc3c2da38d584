"""What flows between the recogniser's operators: topics, rows on their way, shared steps.

:class:`RecognitionRow` carries one feature row through the gate to the
classifier or the clusterer; :class:`TrainedOperator` is the part the classifier and
the clusterer share (collect the gate's scaled training rows, or train from a
features CSV). The operators themselves are in ``split_op``, ``gate_op``,
``decide_ops`` and ``monitor_op``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np

from streamosr.errors import DataError
from streamosr.message import Message
from streamosr.operator import Operator
from streamosr_haptics.operators.messages import TOPIC, Decision, FeatureRow
from streamosr_haptics.operators.recogniser.features_io import FeatureTable, read_features
from streamosr_haptics.operators.recogniser.gate import CLASSIFIER_PARAMS
from streamosr_haptics.operators.recogniser.open_set import novel_label
from streamosr_haptics.operators.recogniser.promotion import (
    LABEL_TOPIC,
    PROMOTED_TOPIC,
    LabelCommand,
)
from streamosr_haptics.operators.recogniser.scaling import LOG_COLUMNS as SCALER_LOG_COLUMNS
from streamosr_haptics.operators.recogniser.scaling import FeatureScaler
from streamosr_haptics.operators.recogniser.splits import prepare_table

__all__ = [
    "CURVE_KEYS", "LOG_COLUMNS", "PROMOTION_PRIOR", "RT", "STEP_NS", "RecognitionRow",
    "TrainedOperator", "decision", "label_command", "live_row", "load_training",
    "novel_label", "row_from_state", "row_to_state", "with_reason",
]

#: topics of the recogniser
RT = {
    "train": "/recognition/train",
    "test": "/recognition/test",
    "rejected": "/recognition/rejected",
    "known": "/recognition/known",
    "novel": "/recognition/novel",
    "outliers": "/recognition/outliers",
    "summary": "/recognition/summary",
    "label": LABEL_TOPIC,
    "promoted": PROMOTED_TOPIC,
    "decisions": TOPIC["decisions"],
    "metrics": TOPIC["metrics"],
    "features": TOPIC["features"],
}

STEP_NS = 1000  # virtual time between emitted rows

#: running metrics the monitor keeps per decision (the ARI curve of the paper's Fig. 5)
CURVE_KEYS = ("n", "ari", "known_accuracy", "novel_accuracy", "overall_accuracy",
              "recognition_rate")


def row_to_state(r: FeatureRow) -> dict[str, Any]:
    return {f.name: getattr(r, f.name) for f in fields(FeatureRow)}


def row_from_state(s: dict[str, Any]) -> FeatureRow:
    return FeatureRow(**{k: (float("nan") if v is None and k in ("stiffness", "viscosity",
                                                                   "restitution", "friction") else v)
                         for k, v in s.items()})


@dataclass
class RecognitionRow:
    """A feature row on its way through the recogniser.

    ``index`` is the stream position (test rows) or the training position;
    ``role`` is ``"train"``, ``"test"`` or ``"live"``; ``truth_known`` says whether
    its object is one of the known classes (``None`` when unknown, e.g. live);
    ``z`` the scaled features, ``known`` / ``score`` the gate's verdict.
    """

    index: int
    role: str
    row: FeatureRow
    truth_known: bool | None = None
    z: np.ndarray | None = None
    known: bool | None = None
    score: float = math.nan

    def to_json(self) -> dict[str, Any]:
        return {"index": self.index, "role": self.role, **self.row.to_json(),
                "truth_known": self.truth_known, "known": self.known, "score": self.score}

    def to_state(self) -> dict[str, Any]:
        return {"index": self.index, "role": self.role, "row": row_to_state(self.row),
                "truth_known": self.truth_known, "z": self.z, "known": self.known,
                "score": self.score}

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> RecognitionRow:
        z = s["z"]
        return cls(int(s["index"]), s["role"], row_from_state(s["row"]), s["truth_known"],
                   None if z is None else np.asarray(z, float), s["known"],
                   float("nan") if s["score"] is None else float(s["score"]))


#: the settings of the recogniser's parts are their classes' tables (defaults written once)
LOG_COLUMNS = SCALER_LOG_COLUMNS
PROMOTION_PRIOR = CLASSIFIER_PARAMS["promotion_prior"]


def load_training(path: str, step: str, log_columns: tuple[str, ...]) -> FeatureTable:
    table = prepare_table(read_features(path), log_columns).valid_rows()
    if len(table) == 0:
        raise DataError(f"step {step!r}: {path} has no valid training rows")
    return table


def with_reason(row: FeatureRow, reason: str) -> FeatureRow:
    s = row_to_state(row)
    s["valid"] = False
    s["reason"] = reason
    return row_from_state(s)


class TrainedOperator(Operator):
    """Shared: collect ``/recognition/train`` rows (scaled ``z``) or train from a CSV, then
    decide with the step's model (an adapter over a plain model of
    :mod:`~streamosr_haptics.operators.recogniser`)."""

    #: the attribute holding the model
    model_attr: ClassVar[str] = "_model"
    #: what arrived when no training row had (for the error)
    fit_before: ClassVar[str] = "a row"

    def fit(self) -> None:
        """Fit the model now (from the collected training rows, else ``train_features``)."""
        self.model.fit(*self._training_matrix(self.fit_before))
        self._fitted = True

    @property
    def model(self) -> Any:
        """The plain model this step decides with."""
        return getattr(self, self.model_attr)

    def _init_training(self) -> None:
        self._Z: list[np.ndarray] = []
        self._y: list[str] = []
        self._fitted = False

    def _collect(self, rr: RecognitionRow) -> None:
        if self._fitted:
            raise DataError(f"step {self.step_name!r}: a training row arrived after the model was "
                            f"fitted (training rows must precede the stream)")
        if rr.z is None:
            raise DataError(f"step {self.step_name!r}: training row {rr.index} has no scaled "
                            f"features; put novelty-gate before this step")
        self._Z.append(np.asarray(rr.z, float))
        self._y.append(rr.row.object)

    def _training_state(self) -> dict[str, Any]:
        Z = np.array(self._Z, float) if self._Z else np.zeros((0, 4))
        return {"Z": Z, "y": list(self._y),
                "fitted": self._fitted}

    def _training_matrix(self, what: str) -> tuple[np.ndarray, np.ndarray]:
        """Scaled training features and labels: the collected rows, else ``train_features``."""
        if not self._Z and self.train_features:  # type: ignore[attr-defined]
            log_columns = tuple(self.log_columns)  # type: ignore[attr-defined]
            table = load_training(self.train_features, self.step_name, log_columns)  # type: ignore[attr-defined]
            sc = FeatureScaler(log_columns=log_columns).fit(table.X)
            self._Z = list(sc.transform(table.X))
            self._y = list(table.labels)
        if not self._Z:
            raise DataError(f"step {self.step_name!r}: {what} arrived before any training "
                            f"row (and no train_features is set)")
        return np.array(self._Z), np.array(self._y)

    def _add_training(self, cmd: LabelCommand) -> None:
        """Promoted samples become training rows too (a later refit would include them)."""
        self._Z.extend(np.asarray(cmd.samples, float))
        self._y.extend([cmd.name] * len(cmd.samples))

    def _restore_training(self, s: dict[str, Any]) -> None:
        self._Z = [np.asarray(z, float) for z in s["Z"]]
        self._y = [str(v) for v in s["y"]]
        self._fitted = bool(s["fitted"])


def live_row(msg: Message, n: int) -> RecognitionRow:
    row = msg.payload
    if not isinstance(row, FeatureRow):
        raise TypeError(f"expected a FeatureRow on {msg.topic!r}; got {type(row).__name__}")
    return RecognitionRow(n, "live", row, None)


def label_command(msg: Message, step: str, *, resolved: bool = True) -> LabelCommand:
    """The :class:`LabelCommand` of ``msg`` (a dict payload is parsed), resolved unless
    ``resolved=False`` (a step that resolves it itself), else DataError."""
    cmd = msg.payload
    try:
        if isinstance(cmd, dict):
            cmd = LabelCommand.from_json(cmd)
    except ValueError as exc:
        raise DataError(f"step {step!r}: {msg.topic}: {exc}") from None
    if not isinstance(cmd, LabelCommand):
        raise DataError(f"step {step!r}: expected a label command on {msg.topic!r}; got "
                        f"{type(cmd).__name__}")
    if resolved and not cmd.resolved:
        raise DataError(f"step {step!r}: label command for cluster {cmd.cluster} carries no samples: "
                        "resolve it against the clusterer first (streamosr_haptics.operators.recognition.labels."
                        "apply_label, `streamosr label`, the live worker's command topic)")
    return cmd


def decision(rr: RecognitionRow, label: str, cluster: int, extra: dict[str, Any]) -> Decision:
    return Decision(
        index=rr.index, known=bool(rr.known), label=label, score=rr.score,
        true_label=rr.row.object, cluster=cluster, t_ns=rr.row.t_ns,
        extra={"truth_known": rr.truth_known, "role": rr.role, "repetition": rr.row.repetition,
               "session": rr.row.session, **extra},
    )
