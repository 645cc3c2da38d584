"""``open-set-split``: the paper's protocol split as a step (buffer rows, emit train then test)."""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr.errors import DataError
from streamosr.message import Message
from streamosr.operator import Emit, Operator, Param
from streamosr_haptics.operators.messages import FeatureRow
from streamosr_haptics.operators.recogniser.features_io import FeatureTable
from streamosr_haptics.operators.recogniser.scaling import FeatureScaler
from streamosr_haptics.operators.recogniser.splits import prepare_table, split_at
from streamosr_haptics.operators.recognition.rows import (
    LOG_COLUMNS,
    RT,
    STEP_NS,
    RecognitionRow,
    row_from_state,
    row_to_state,
    with_reason,
)

__all__ = ["OpenSetSplitOperator", "auto_known_classes"]


def auto_known_classes(n_objects: int) -> int:
    """The paper's share of known classes (12 of 20) for ``n_objects``: 60 %, within [1, n - 1].

    >>> auto_known_classes(20), auto_known_classes(4), auto_known_classes(2)
    (12, 2, 1)
    """
    return int(min(max(round(0.6 * n_objects), 1), max(n_objects - 1, 1)))


class OpenSetSplitOperator(Operator):
    """Buffer feature rows; at end of stream emit the protocol's train rows then test rows."""

    name = "open-set-split"
    params = {
        "known_classes": Param(int, 12, interval=(0, None),
                               doc="known classes drawn (0: auto, 60 % of the objects as the paper's 12 of 20)"),
        "repetition": Param(int, 0, interval=(0, None), doc="which repetition of the protocol"),
        "seed": Param(int, 0, interval=(0, None), doc="protocol seed (as `evaluate --seed`)"),
        "train_fraction": Param(float, 0.75, interval=(0.0, 1.0), open_low=True,
                                doc="fraction of each known class's rows that train"),
        "log_columns": LOG_COLUMNS,
    }

    def setup(self) -> None:
        FeatureScaler(log_columns=self.log_columns)
        self._rows: list[FeatureRow] = []
        self._last = 0
        self._rejected = 0
        self._emitted = False

    def process(self, msg: Message, emit: Emit) -> None:
        row = msg.payload
        if not isinstance(row, FeatureRow):
            raise TypeError(f"expected a FeatureRow on {msg.topic!r}; got {type(row).__name__}")
        self._last = max(self._last, msg.log_time)
        self._rows.append(row)
        t = prepare_table(FeatureTable.from_rows([row]), tuple(self.log_columns))
        if not t.valid[0]:
            self._rejected += 1
            emit(Message(RT["rejected"], msg.log_time,
                         RecognitionRow(-1, "rejected", with_reason(row, str(t.reason[0])))))

    def flush(self, emit: Emit) -> None:
        if self._emitted or not self._rows:
            return
        self._emitted = True
        table = prepare_table(FeatureTable.from_rows(self._rows), tuple(self.log_columns))
        keep = np.flatnonzero(table.valid)
        valid = table.subset(keep)
        n_classes = len(np.unique(valid.labels))
        k = self.known_classes or auto_known_classes(n_classes)
        if n_classes < 2 or k >= n_classes:
            raise DataError(f"step {self.step_name!r}: {len(valid)} valid feature rows of "
                            f"{n_classes} objects; the protocol needs more objects than "
                            f"known_classes={k} (at least 2 objects, with known_classes below their number)")
        self.known_classes_used_ = k
        split = split_at(valid.labels, repetition=self.repetition,
                         known_classes=k, seed=self.seed,
                         train_fraction=self.train_fraction)
        self.known_ = list(split.known)
        known = set(split.known)
        t = self._last
        for j, i in enumerate(split.train):
            t += STEP_NS
            emit(Message(RT["train"], t, RecognitionRow(j, "train", self._rows[keep[i]], True)))
        for k, i in enumerate(split.test):
            t += STEP_NS
            row = self._rows[keep[i]]
            emit(Message(RT["test"], t, RecognitionRow(k, "test", row, row.object in known)))
        self._counts = {"train": len(split.train), "test": len(split.test)}

    def table(self) -> FeatureTable:
        """Every feature row received so far (invalid ones flagged), e.g. to write a CSV."""
        return prepare_table(FeatureTable.from_rows(self._rows, source=self.step_name or self.name),
                             tuple(self.log_columns))

    def stats(self) -> dict[str, Any]:
        return {"rows": len(self._rows), "rejected": self._rejected,
                "known": getattr(self, "known_", []), **getattr(self, "_counts", {})}

    def snapshot(self) -> dict[str, Any]:
        return {"rows": [row_to_state(r) for r in self._rows], "last": self._last,
                "rejected": self._rejected, "emitted": self._emitted}

    def restore(self, state: dict[str, Any]) -> None:
        self._rows = [row_from_state(r) for r in state["rows"]]
        self._last = int(state["last"])
        self._rejected = int(state["rejected"])
        self._emitted = bool(state["emitted"])

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.testing import Case
        from streamosr_haptics.operators.recognition import examples

        return Case({"known_classes": 4, "seed": 1}, examples.feature_stream())
