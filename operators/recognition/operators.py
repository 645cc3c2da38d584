"""Pipeline operators of the recogniser (thin wrappers of the plain classes).

The replay pipeline (``pipelines/replay.toml``) runs the paper's protocol on the
feature rows of a recording::

    /features ─▶ open-set-split ─▶ novelty-gate ─┬▶ nb-classifier ──┬▶ recognition-monitor
                                                 └▶ online-clusterer ┘

- ``open-set-split`` buffers :class:`~streamosr_haptics.operators.messages.FeatureRow` messages; at
  end of stream it draws the known classes and the train / test rows exactly as
  :func:`~streamosr_haptics.operators.recognition.protocol.splits` does (repetition ``repetition``
  of ``seed``) and emits the training rows on ``/recognition/train`` then the test
  rows, in stream order, on ``/recognition/test``. Emitted rows carry *virtual*
  log times 1 µs apart after the last input (their exploration time stays in
  the row's ``t_ns``). Invalid rows are forwarded on ``/recognition/rejected``
  and counted, never streamed.
- ``novelty-gate`` fits the feature scaler and the gate on the training rows (at
  the first test row), forwards the training rows with their scaled features
  ``z``, and routes each test row to ``/recognition/known`` or ``/recognition/novel``
  with its score ln p(x|Y).
- ``nb-classifier`` (training rows + known rows) and ``online-clusterer``
  (training rows + novel rows) emit one :class:`~streamosr_haptics.operators.messages.Decision` per
  row on ``/decisions``; at end of stream the clusterer removes outlier clusters
  and emits their samples on ``/recognition/outliers``.
- ``recognition-monitor`` emits the running metrics after every decision on
  ``/metrics`` and, at end of stream, the final metrics on ``/recognition/summary``.

For a live robot (no protocol split) set ``train_features`` of the gate, the
classifier and the clusterer to a features CSV: they train on all its valid rows
and decide every incoming ``/features`` row.

A resolved :class:`~streamosr_haptics.operators.recognition.promotion.LabelCommand` on
``/recognition/label`` promotes a novel cluster to a known class: the gate learns
it, forwards the command and emits ``/recognition/promoted``; the classifier and
the clusterer apply the forwarded command (``promotion.apply_label`` resolves and
applies one for a built pipeline).

Everything these operators hold round-trips through ``snapshot()`` / ``restore()``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from streamosr.errors import DataError
from streamosr.message import Message
from streamosr.operator import Emit, Operator, Param
from streamosr_haptics.operators.messages import TOPIC, Decision, FeatureRow
from streamosr_haptics.operators.recognition.ari import RecognitionMonitor
from streamosr_haptics.operators.recognition.clusterer import CLUSTERER_PARAMS, OnlineClusterer
from streamosr_haptics.operators.recognition.features_io import FeatureTable, read_features
from streamosr_haptics.operators.recognition.gate import (
    CLASSIFIER_PARAMS,
    GATE_PARAMS,
    NaiveBayesClassifier,
    NoveltyGate,
)
from streamosr_haptics.operators.recognition.promotion import (
    LABEL_TOPIC,
    PROMOTED_TOPIC,
    LabelCommand,
)
from streamosr_haptics.operators.recognition.protocol import prepare_table, split_at
from streamosr_haptics.operators.recognition.recogniser import novel_label
from streamosr_haptics.operators.recognition.scaling import LOG_COLUMNS, FeatureScaler

__all__ = [
    "CURVE_KEYS",
    "ClassifierOperator",
    "ClustererOperator",
    "GateOperator",
    "MonitorOperator",
    "RT",
    "RecognitionRow",
    "SplitOperator",
    "auto_known_classes",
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

_STEP_NS = 1000  # virtual time between emitted rows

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
_LOG_COLUMNS = LOG_COLUMNS


def _load_training(path: str, step: str, log_columns: tuple[str, ...]) -> FeatureTable:
    table = prepare_table(read_features(path), log_columns).valid_rows()
    if len(table) == 0:
        raise DataError(f"step {step!r}: {path} has no valid training rows")
    return table


def auto_known_classes(n_objects: int) -> int:
    """The paper's share of known classes (12 of 20) for ``n_objects``: 60 %, within [1, n - 1].

    >>> auto_known_classes(20), auto_known_classes(4), auto_known_classes(2)
    (12, 2, 1)
    """
    return int(min(max(round(0.6 * n_objects), 1), max(n_objects - 1, 1)))


class SplitOperator(Operator):
    """Buffer feature rows; at end of stream emit the protocol's train rows then test rows."""

    name = "open-set-split"
    params = {
        "known_classes": Param(int, 12, interval=(0, None),
                               doc="known classes drawn (0: auto, 60 % of the objects as the paper's 12 of 20)"),
        "repetition": Param(int, 0, interval=(0, None), doc="which repetition of the protocol"),
        "seed": Param(int, 0, interval=(0, None), doc="protocol seed (as `evaluate --seed`)"),
        "train_fraction": Param(float, 0.75, interval=(0.0, 1.0), open_low=True,
                                doc="fraction of each known class's rows that train"),
        "log_columns": _LOG_COLUMNS,
    }

    def validate(self) -> None:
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
                         RecognitionRow(-1, "rejected", _with_reason(row, str(t.reason[0])))))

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
            t += _STEP_NS
            emit(Message(RT["train"], t, RecognitionRow(j, "train", self._rows[keep[i]], True)))
        for k, i in enumerate(split.test):
            t += _STEP_NS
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


def _with_reason(row: FeatureRow, reason: str) -> FeatureRow:
    s = row_to_state(row)
    s["valid"] = False
    s["reason"] = reason
    return row_from_state(s)


class _Trained(Operator):
    """Shared: collect ``/recognition/train`` rows (scaled ``z``) or train from a CSV."""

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
            table = _load_training(self.train_features, self.step_name, log_columns)  # type: ignore[attr-defined]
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


def _live_row(msg: Message, n: int) -> RecognitionRow:
    row = msg.payload
    if not isinstance(row, FeatureRow):
        raise TypeError(f"expected a FeatureRow on {msg.topic!r}; got {type(row).__name__}")
    return RecognitionRow(n, "live", row, None)


class GateOperator(_Trained):
    """Novelty gate: scale features, route each row to known or novel by ln p(x|Y) >= tau_nov."""

    name = "novelty-gate"
    params = {
        **GATE_PARAMS,
        "log_columns": _LOG_COLUMNS,
        "train_features": Param(str, "", doc="features CSV to train on (live use); empty: "
                                             "train on /recognition/train rows"),
    }

    def validate(self) -> None:
        self._scaler = FeatureScaler(log_columns=self.log_columns)
        self._gate = NoveltyGate(score=self.score, tau_nov=self.tau_nov, threshold=self.threshold,
                                 target_novel_rate=self.target_novel_rate, epsilon=self.epsilon,
                                 per_class=self.per_class, calibration=self.calibration,
                                 calibration_fraction=self.calibration_fraction,
                                 cv_folds=self.cv_folds, var_smoothing=self.var_smoothing,
                                 promotion_prior=self.promotion_prior, seed=self.seed)
        self._promotions = 0
        self._train: list[RecognitionRow] = []
        self._train_t: list[int] = []
        self._fitted = False
        self._n_live = 0
        self._counts = {"known": 0, "novel": 0, "rejected": 0}

    def fit(self, emit: Emit | None = None) -> None:
        """Fit the scaler and gate now; the scaled training rows go to ``emit`` (if given)."""
        if self.train_features and not self._train:
            table = _load_training(self.train_features, self.step_name, tuple(self.log_columns))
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
            rr = _live_row(msg, self._n_live)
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
        k, sc = self._gate.decide(z[None])
        known, score = bool(k[0]), float(sc[0])
        self._counts["known" if known else "novel"] += 1
        emit(Message(RT["known"] if known else RT["novel"], msg.log_time,
                     RecognitionRow(rr.index, rr.role, rr.row, rr.truth_known, z, known, score)))

    def _label(self, msg: Message, emit: Emit) -> None:
        """A resolved label command: the gate learns the class, then forwards the command."""
        cmd = _label_command(msg, self.step_name)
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
            s["scaler"] = self._scaler.snapshot()
            s["gate"] = self._gate.snapshot()
        return s

    def restore(self, state: dict[str, Any]) -> None:
        self._train = [RecognitionRow.from_state(r) for r in state["train"]]
        self._train_t = [int(t) for t in state["train_t"]]
        self._fitted = bool(state["fitted"])
        self._n_live = int(state["n_live"])
        self._counts = {k: int(v) for k, v in state["counts"].items()}
        self._promotions = int(state.get("promotions", 0))
        if self._fitted:
            self._scaler = FeatureScaler.from_snapshot(state["scaler"])
            self._gate = NoveltyGate.from_snapshot(state["gate"])


def _label_command(msg: Message, step: str) -> LabelCommand:
    """The resolved :class:`LabelCommand` of ``msg`` (a dict payload is parsed), else DataError."""
    cmd = msg.payload
    try:
        if isinstance(cmd, dict):
            cmd = LabelCommand.from_json(cmd)
    except ValueError as exc:
        raise DataError(f"step {step!r}: {msg.topic}: {exc}") from None
    if not isinstance(cmd, LabelCommand):
        raise DataError(f"step {step!r}: expected a label command on {msg.topic!r}; got "
                        f"{type(cmd).__name__}")
    if not cmd.resolved:
        raise DataError(f"step {step!r}: label command for cluster {cmd.cluster} carries no samples: "
                        "resolve it against the clusterer first (streamosr_haptics.operators.recognition.promotion."
                        "apply_label, `streamosr label`, the live worker's command topic)")
    return cmd


def _decision(rr: RecognitionRow, label: str, cluster: int, extra: dict[str, Any]) -> Decision:
    return Decision(
        index=rr.index, known=bool(rr.known), label=label, score=rr.score,
        true_label=rr.row.object, cluster=cluster, t_ns=rr.row.t_ns,
        extra={"truth_known": rr.truth_known, "role": rr.role, "repetition": rr.row.repetition,
               "session": rr.row.session, **extra},
    )


class ClassifierOperator(_Trained):
    """Classify rows the gate called known: argmax_y p(y|x) of a Gaussian NB."""

    name = "nb-classifier"
    params = {
        **CLASSIFIER_PARAMS,
        "log_columns": _LOG_COLUMNS,
        "train_features": Param(str, "", doc="features CSV to train on (live use)"),
    }

    def validate(self) -> None:
        self._init_training()
        self._clf = NaiveBayesClassifier(var_smoothing=self.var_smoothing,
                                         promotion_prior=self.promotion_prior)

    def fit(self) -> None:
        """Fit the classifier now (from the collected training rows, else ``train_features``)."""
        self._clf.fit(*self._training_matrix("a row to classify"))
        self._fitted = True

    def process(self, msg: Message, emit: Emit) -> None:
        if msg.topic == RT["train"]:
            self._collect(msg.payload)
            return
        if msg.topic == RT["label"]:
            cmd = _label_command(msg, self.step_name)
            if not self._fitted:
                self.fit()
            self._clf.promote(cmd.samples, cmd.name)
            self._add_training(cmd)
            return
        if msg.topic != RT["known"]:
            return
        if not self._fitted:
            self.fit()
        rr: RecognitionRow = msg.payload
        p = self._clf.predict_proba(rr.z[None])[0]
        k = int(np.argmax(p))
        emit(Message(RT["decisions"], msg.log_time,
                     _decision(rr, str(self._clf.classes_[k]), -1, {"probability": float(p[k])})))

    def snapshot(self) -> dict[str, Any]:
        s = self._training_state()
        if self._fitted:
            s["clf"] = self._clf.snapshot()
        return s

    def restore(self, state: dict[str, Any]) -> None:
        self._restore_training(state)
        if self._fitted:
            self._clf = NaiveBayesClassifier.from_snapshot(state["clf"])


class ClustererOperator(_Trained):
    """Cluster rows the gate called novel, online (paper eqs. 2-5, 10-11)."""

    name = "online-clusterer"
    params = {
        **CLUSTERER_PARAMS,
        "remove_outliers_at_end": Param(bool, True, doc="remove outlier clusters at end of stream"),
        "log_columns": _LOG_COLUMNS,
        "train_features": Param(str, "", doc="features CSV to train on (live use)"),
    }

    def validate(self) -> None:
        self._init_training()
        self._cl = OnlineClusterer(alpha=self.alpha, beta=self.beta, n_gen=self.n_gen,
                                   tau_update=self.tau_update, tau_out=self.tau_out,
                                   lambda_mu=self.lambda_mu, lambda_sigma2=self.lambda_sigma2,
                                   seed=self.seed)
        self._index: list[int] = []
        self._rows: list[RecognitionRow] = []
        self._last = 0
        self._done = False

    def fit(self) -> None:
        """Fit the cluster regression now (from the collected training rows, else ``train_features``)."""
        self._cl.fit(*self._training_matrix("a novel row"))
        self._fitted = True

    def process(self, msg: Message, emit: Emit) -> None:
        if msg.topic == RT["train"]:
            self._collect(msg.payload)
            return
        if msg.topic == RT["label"]:
            cmd = _label_command(msg, self.step_name)
            samples, indices = self.cluster_members(cmd.cluster)
            if tuple(indices) != tuple(cmd.indices or indices) or not np.array_equal(samples,
                                                                                      cmd.samples):
                raise DataError(f"step {self.step_name!r}: label command for cluster {cmd.cluster} "
                                "was resolved against another state (its samples differ)")
            self._cl.promote(cmd.cluster, cmd.name)
            self._add_training(cmd)
            return
        if msg.topic != RT["novel"]:
            return
        if not self._fitted:
            self.fit()
        rr: RecognitionRow = msg.payload
        probs = self._cl.probabilities(rr.z)
        c = self._cl.learn_one(rr.z)
        self._index.append(rr.index)
        self._rows.append(rr)
        self._last = max(self._last, msg.log_time)
        emit(Message(RT["decisions"], msg.log_time,
                     _decision(rr, novel_label(c), c, {"probability": probs.get(c, 1.0),
                                                       "n_clusters": len(self._cl.clusters_)})))

    def cluster_members(self, cluster: int) -> tuple[np.ndarray, list[int]]:
        """Real samples (scaled) and stream indices of live cluster ``cluster``.

        ``ValueError`` names the live clusters when there is no such cluster.
        """
        if not self._fitted:
            raise ValueError(f"step {self.step_name!r}: no cluster {cluster}: nothing clustered yet")
        try:
            c = self._cl.cluster(int(cluster))
        except KeyError as exc:
            raise ValueError(f"step {self.step_name!r}: {exc.args[0]}") from None
        return self._cl.real_points(c.id).copy(), [self._index[p] for p in c.members]

    def clusters(self) -> list[dict[str, Any]]:
        """The live clusters: id, size and the stream indices of their samples."""
        if not self._fitted:
            return []
        return [{"cluster": c.id, "n": c.n_real, "indices": [self._index[p] for p in c.members]}
                for c in self._cl.clusters_]

    def remove_outliers(self) -> list[int]:
        """Remove outlier clusters now; return the stream indices of their samples."""
        return [self._index[p] for p in self._cl.remove_outliers()]

    def flush(self, emit: Emit) -> None:
        if self._done or not self._fitted or not self.remove_outliers_at_end:
            return
        self._done = True
        positions = self._cl.remove_outliers()
        emit(Message(RT["outliers"], self._last + 1, {
            "indices": [self._index[p] for p in positions],
            "objects": [self._rows[p].row.object for p in positions],
            "tau_out": self.tau_out,
            "clusters_kept": len(self._cl.clusters_),
        }))

    def stats(self) -> dict[str, Any]:
        if not self._fitted:
            return {"clustered": 0}
        return {"clustered": len(self._index), "clusters": len(self._cl.clusters_),
                "outliers_removed": len(self._cl.removed_), "promoted": len(self._cl.promoted_)}

    def snapshot(self) -> dict[str, Any]:
        s = self._training_state()
        s.update({"index": list(self._index), "rows": [r.to_state() for r in self._rows],
                  "last": self._last, "done": self._done})
        if self._fitted:
            s["clusterer"] = self._cl.snapshot()
        return s

    def restore(self, state: dict[str, Any]) -> None:
        self._restore_training(state)
        self._index = [int(i) for i in state["index"]]
        self._rows = [RecognitionRow.from_state(r) for r in state["rows"]]
        self._last = int(state["last"])
        self._done = bool(state["done"])
        if self._fitted:
            self._cl = OnlineClusterer.from_snapshot(state["clusterer"])


class MonitorOperator(Operator):
    """Running open-set metrics and online ARI after every decision (O(1) per update)."""

    name = "recognition-monitor"
    params = {}

    def validate(self) -> None:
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
