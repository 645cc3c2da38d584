"""``nb-classifier`` and ``online-clusterer``: a decision for every row the gate routed."""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr.errors import DataError
from streamosr.message import Message
from streamosr.operator import Emit, Param
from streamosr_haptics.operators.recogniser.clusterer import CLUSTERER_PARAMS, OnlineClusterer
from streamosr_haptics.operators.recogniser.gate import CLASSIFIER_PARAMS, NaiveBayesClassifier
from streamosr_haptics.operators.recognition.rows import (
    LOG_COLUMNS,
    RT,
    RecognitionRow,
    TrainedOperator,
    decision,
    label_command,
    novel_label,
)

__all__ = ["NBClassifierOperator", "OnlineClustererOperator"]


class NBClassifierOperator(TrainedOperator):
    """Classify rows the gate called known: argmax_y p(y|x) of a Gaussian NB."""

    name = "nb-classifier"
    model_attr = "_clf"
    fit_before = "a row to classify"
    params = {
        **CLASSIFIER_PARAMS,
        "log_columns": LOG_COLUMNS,
        "train_features": Param(str, "", path=True, doc="features CSV to train on (live use)"),
    }

    def setup(self) -> None:
        self._init_training()
        self._clf = NaiveBayesClassifier(var_smoothing=self.var_smoothing,
                                         promotion_prior=self.promotion_prior,
                                         promotion_weight=self.promotion_weight)

    def process(self, msg: Message, emit: Emit) -> None:
        if msg.topic == RT["train"]:
            self._collect(msg.payload)
            return
        if msg.topic == RT["label"]:
            cmd = label_command(msg, self.step_name)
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
        label, prob = self._clf.classify_one(rr.z)
        emit(Message(RT["decisions"], msg.log_time, decision(rr, label, -1, {"probability": prob})))

    def snapshot(self) -> dict[str, Any]:
        s = self._training_state()
        if self._fitted:
            s["clf"] = self._clf.to_state()
        return s

    def restore(self, state: dict[str, Any]) -> None:
        self._restore_training(state)
        if self._fitted:
            self._clf = NaiveBayesClassifier.from_state(state["clf"])

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.testing import Case
        from streamosr_haptics.operators.recognition import examples

        return Case({}, examples.with_label(examples.gated_stream()))


class OnlineClustererOperator(TrainedOperator):
    """Cluster rows the gate called novel, online (paper eqs. 2-5, 10-11)."""

    name = "online-clusterer"
    model_attr = "_cl"
    fit_before = "a novel row"
    params = {
        **CLUSTERER_PARAMS,
        "remove_outliers_at_end": Param(bool, True, doc="remove outlier clusters at end of stream"),
        "log_columns": LOG_COLUMNS,
        "train_features": Param(str, "", path=True, doc="features CSV to train on (live use)"),
    }

    def setup(self) -> None:
        self._init_training()
        self._cl = OnlineClusterer(alpha=self.alpha, beta=self.beta, n_gen=self.n_gen,
                                   tau_update=self.tau_update, tau_out=self.tau_out,
                                   lambda_mu=self.lambda_mu, lambda_sigma2=self.lambda_sigma2,
                                   seed=self.seed)
        self._index: list[int] = []
        self._rows: list[RecognitionRow] = []
        self._last = 0
        self._done = False

    def process(self, msg: Message, emit: Emit) -> None:
        # the stream's time, from every row seen (known ones too): the end-of-stream outlier
        # removal is stamped after it, even when no row was novel
        self._last = max(self._last, msg.log_time)
        if msg.topic == RT["train"]:
            self._collect(msg.payload)
            return
        if msg.topic == RT["label"]:
            cmd = label_command(msg, self.step_name)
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
        c, prob = self._cl.assign_one(rr.z)
        extra: dict[str, Any] = {"probability": prob, "n_clusters": len(self._cl.clusters_)}
        self._index.append(rr.index)
        self._rows.append(rr)
        emit(Message(RT["decisions"], msg.log_time, decision(rr, novel_label(c), c, extra)))

    @property
    def indices(self) -> list[int]:
        """Stream indices of every row clustered so far, in arrival order."""
        return list(self._index)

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
        if not self._fitted:
            return []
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
            return {"clustered": len(self._index)}
        return {"clustered": len(self._index), "clusters": len(self._cl.clusters_),
                "outliers_removed": len(self._cl.removed_), "promoted": len(self._cl.promoted_)}

    def snapshot(self) -> dict[str, Any]:
        s = self._training_state()
        s.update({"index": list(self._index), "rows": [r.to_state() for r in self._rows],
                  "last": self._last, "done": self._done})
        if self._fitted:
            s["clusterer"] = self._cl.to_state()
        return s

    def restore(self, state: dict[str, Any]) -> None:
        self._restore_training(state)
        self._index = [int(i) for i in state["index"]]
        self._rows = [RecognitionRow.from_state(r) for r in state["rows"]]
        self._last = int(state["last"])
        self._done = bool(state["done"])
        if self._fitted:
            self._cl = OnlineClusterer.from_state(state["clusterer"])

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.testing import Case
        from streamosr_haptics.operators.recognition import examples

        return Case({"tau_out": 2}, examples.with_label(examples.gated_stream()))
