"""``open-set-recogniser``: one step that decides every row with a recognition method's model.

The three steps ``novelty-gate`` -> ``nb-classifier`` | ``online-clusterer`` compose the paper's
method part by part; this step holds a whole model of any method of
:mod:`~streamosr_haptics.operators.recogniser.methods` (``method = "paper"`` or another) and calls
its verbs: it collects ``/recognition/train`` rows (or reads ``train_features``), fits the model
at the first row to decide, then for each ``/recognition/test`` row (or live ``/features`` row)
emits the row as routed (``/recognition/known`` or ``/recognition/novel``, with its score: what
``novelty-gate`` emits, for the live view) and the model's
:class:`~streamosr_haptics.operators.messages.Decision` on ``/decisions``; a live row that cannot
be decided goes to ``/recognition/rejected``. A label command on ``/recognition/label`` promotes
a cluster (``model.promote``) and emits ``/recognition/promoted``; at end of stream the model's
outlier clusters are removed and their samples emitted on ``/recognition/outliers``. The model's
state (and its method) is the step's snapshot; :meth:`OpenSetRecogniserOperator.stats` has the gate's and
the clusterer's counts of the three steps, for every method.

Its decisions are those of the model run directly (the evaluation protocol's), and, with
``method = "paper"``, those of the three steps (a test compares them).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr.errors import DataError
from streamosr.message import Message
from streamosr.operator import Emit, Operator, Param
from streamosr_haptics.operators.messages import PROPERTIES
from streamosr_haptics.operators.recogniser import methods
from streamosr_haptics.operators.recogniser.features_io import measured
from streamosr_haptics.operators.recogniser.promotion import AutoPromotion
from streamosr_haptics.operators.recogniser.scaling import FeatureScaler
from streamosr_haptics.operators.recognition.rows import (
    LOG_COLUMNS,
    RT,
    RecognitionRow,
    decision,
    label_command,
    live_row,
    load_training,
    row_from_state,
    row_to_state,
    with_reason,
)

__all__ = ["OpenSetRecogniserOperator", "state_method"]


def _features_check(v: list[str]) -> str | None:
    if len(set(v)) != len(v) or any(p not in PROPERTIES for p in v):
        return f"distinct properties out of {', '.join(PROPERTIES)} (empty: the training rows')"
    return None


def state_method(state: dict[str, Any]) -> str:
    """The method of an ``open-set-recogniser`` step's snapshot (a snapshot without one, of a fitted
    model, by its model's shape: the paper's holds a gate, a Bayes model its known bank)."""
    if state.get("method"):
        return str(state["method"])
    model = state.get("model") or {}
    return "bayes" if "known" in model and "gate" not in model else "paper"


class OpenSetRecogniserOperator(Operator):
    """Decide every row with one model of a recognition method (fit on the training rows)."""

    name = "open-set-recogniser"
    params = {
        "method": Param(str, "paper", choices=tuple(sorted(methods.METHODS)),
                        doc="the recognition method (operators/recogniser/methods.py); a spec that "
                            "names none gets the paper's; the shipped specs' param `method` is bayes"),
        "settings": Param(dict, {}, doc="the method model's keyword arguments (paper: "
                                        "gate_settings, clusterer_settings)"),
        "seed": Param(int, 0, interval=(0, None), doc="seed of the model"),
        "log_columns": LOG_COLUMNS,
        "train_features": Param(str, "", path=True, doc="features CSV to train on (live use); empty: "
                                                        "train on /recognition/train rows"),
        "remove_outliers_at_end": Param(bool, True, doc="remove outlier clusters at end of stream"),
        "features": Param(list, [], items=str, check_fn=_features_check,
                          doc="the properties to recognise on (empty: those the training rows have, "
                              "all four for a full session); a live session with only some "
                              "primitives (slides only: [\"friction\"]) is recognised on theirs, "
                              "the Gaussian models' marginals"),
    }

    def setup(self) -> None:
        self._model = self._make(tuple(self.features) or PROPERTIES)
        self._train: list[RecognitionRow] = []
        self._fitted = False
        self._eager = False  # fitted by fit() before any row (a live worker's): clustering from the start
        self._classes: set[str] = set()
        self._rows: list[RecognitionRow] = []  # the rows the model decided, in order
        self._n_live = 0
        self._last = 0
        self._done = False
        self._counts = {"known": 0, "novel": 0, "rejected": 0, "promotions": 0}

    def _make(self, features: tuple[str, ...]) -> Any:
        """A new model of the step's method on ``features``; sets what a row is decided on."""
        settings = {"log_columns": tuple(self.log_columns), **self.settings}
        if tuple(features) != PROPERTIES:
            settings["features"] = list(features)
        model = methods.make(self.method, seed=self.seed, settings=settings)
        self._use(features)
        return model

    def _use(self, features: tuple[str, ...]) -> None:
        self._features = tuple(features)
        self._cols = [PROPERTIES.index(p) for p in self._features]
        logs = [c for c in self.log_columns if c in self._features]
        self._usable = FeatureScaler(log_columns=logs, features=list(self._features)).usable

    def _reject_reason(self, x: np.ndarray) -> str:
        lacking = [p for p, v in zip(self._features, x[self._cols]) if not np.isfinite(v)]
        if lacking:
            return (f"no {', '.join(lacking)} (the model recognises on {', '.join(self._features)}; "
                    f"a session without that primitive: set {self.step_name}.features)")
        return f"not positive in {' or '.join(c for c in self.log_columns if c in self._features)} (log-scaled)"

    @property
    def model(self) -> Any:
        """The method's model (fitted at the first row to decide)."""
        return self._model

    def fit(self) -> None:
        """Fit the model now (a live worker fits it before the first row; else the first row to
        decide does)."""
        self._fit()
        self._eager = True

    def _fit(self) -> None:
        if self.train_features and not self._train:
            table = load_training(self.train_features, self.step_name, tuple(self.log_columns))
            X, y, have = table.X, table.labels, table.features
        elif self._train:
            X = np.array([r.row.x for r in self._train])
            y = np.array([r.row.object for r in self._train])
            have = measured(X, np.ones(len(X), bool))
        else:
            raise DataError(f"step {self.step_name!r}: a row to decide arrived before any training "
                            "row (and no train_features is set)")
        want = tuple(self.features) or have
        lacking = [p for p in want if p not in have]
        if lacking:
            raise DataError(f"step {self.step_name!r}: features {list(want)}: the training rows "
                            f"{'of ' + self.train_features + ' ' if self.train_features else ''}have no "
                            f"{', '.join(lacking)} (they have {', '.join(have)})")
        if want != self._features:
            self._model = self._make(want)
        if want != PROPERTIES:  # C order, as the full table is (numpy sums F order differently)
            X = np.ascontiguousarray(X[:, self._cols])
        if not np.isfinite(X).all():
            raise DataError(f"step {self.step_name!r}: training rows without {', '.join(want)}: "
                            "every training row needs the properties recognised on")
        self._model.fit(X, y)
        self._classes = set(np.asarray(y).astype(str).tolist())
        self._fitted = True
        self._train = []

    def process(self, msg: Message, emit: Emit) -> None:
        # the end-of-stream outliers are stamped after the last training, label or decided row
        # (what the paper's clusterer step sees), not after a rejected row or another topic
        if msg.topic in (RT["train"], RT["label"]):
            self._last = max(self._last, msg.log_time)
        if msg.topic == RT["train"]:
            if self._fitted:
                raise DataError(f"step {self.step_name!r}: training row after the model was fitted")
            self._train.append(msg.payload)
            return
        if msg.topic == RT["label"]:
            self._label(msg, emit)
            return
        if msg.topic == RT["test"]:
            rr: RecognitionRow = msg.payload
        elif msg.topic == RT["features"]:
            rr = live_row(msg, self._n_live)
            self._n_live += 1
            if not self._fitted and (self.train_features or self._train):
                self._fit()  # first: the properties it recognises on are the training rows'
            if not rr.row.valid:
                self._counts["rejected"] += 1
                emit(Message(RT["rejected"], msg.log_time, rr))
                return
            if not self._usable(rr.row.x[self._cols])[0]:
                self._counts["rejected"] += 1
                emit(Message(RT["rejected"], msg.log_time,
                             RecognitionRow(rr.index, rr.role, with_reason(rr.row, self._reject_reason(rr.row.x)))))
                return
            if rr.row.object:
                rr.truth_known = rr.row.object in self._classes if self._fitted else None
        else:
            return
        if not self._fitted:
            self._fit()
            if rr.role == "live" and rr.row.object:
                rr.truth_known = rr.row.object in self._classes
        self._last = max(self._last, msg.log_time)
        step = self._model.learn_one(rr.row.x[self._cols])
        self._counts["known" if step.known else "novel"] += 1
        rr = RecognitionRow(rr.index, rr.role, rr.row, rr.truth_known, None, step.known, step.score)
        self._rows.append(rr)
        emit(Message(RT["known"] if step.known else RT["novel"], msg.log_time, rr))
        extra: dict[str, Any] = {"probability": step.probability}
        if not step.known:
            extra["n_clusters"] = self._n_clusters()
        emit(Message(RT["decisions"], msg.log_time, decision(rr, step.label, step.cluster, extra)))

    def _label(self, msg: Message, emit: Emit) -> None:
        cmd = label_command(msg, self.step_name, resolved=False)
        if not self._fitted:
            raise DataError(f"step {self.step_name!r}: label command for cluster {cmd.cluster} "
                            "before the model was fitted (no cluster can exist yet)")
        try:
            p = self._model.promote(cmd.cluster, cmd.name)
        except KeyError as exc:
            raise DataError(f"step {self.step_name!r}: {exc.args[0]}") from None
        self._classes.add(cmd.name)
        self._counts["promotions"] += 1
        event = {**p.to_json(), "indices": [self._rows[q].index for q in p.indices]}  # stream indices
        emit(Message(RT["promoted"], msg.log_time, {**event, "classes": len(self._classes)}))

    def _clustering(self) -> bool:
        """Whether the novel clusters are at work, as the paper's clusterer step is: fitted up front
        (:meth:`fit`), else from the first novel row; before, it has no outliers nor cluster stats."""
        return self._fitted and (self._eager or self._counts["novel"] > 0)

    def _n_clusters(self) -> int:
        """The model's live novel clusters (a model lists their ids, or the paper's clusterer holds them)."""
        if hasattr(self._model, "cluster_ids"):
            return len(self._model.cluster_ids())
        return len(getattr(getattr(self._model, "clusterer", None), "clusters_", ()))

    def flush(self, emit: Emit) -> None:
        if not self._fitted and self._train:  # training rows and nothing to decide: fitted all the same
            self._fit()
        if self._done or not self._clustering() or not self.remove_outliers_at_end:
            return
        self._done = True
        removed = self._model.finish()
        emit(Message(RT["outliers"], self._last + 1, {
            "indices": [self._rows[p].index for p in removed],
            "objects": [self._rows[p].row.object for p in removed],
            "tau_out": getattr(self._model, "tau_out", getattr(getattr(self._model, "clusterer", None),
                                                               "tau_out", None)),
            "clusters_kept": self._n_clusters(),
        }))

    def stats(self) -> dict[str, Any]:
        """Counts of the rows decided (``known``, ``novel``, ``rejected``), ``promotions``, the method
        and its ``tau_nov`` (and ``features``, when the model recognises on some properties only);
        once clustering (:meth:`_clustering`), as the clusterer step counts them:
        ``clustered`` (rows routed to them), ``clusters`` (live), ``outliers_removed`` (samples),
        ``promoted`` (clusters)."""
        gate = getattr(self._model, "gate", self._model)
        out = {**self._counts, "method": self.method, "tau_nov": getattr(gate, "tau_nov_", None),
               "clustered": self._counts["novel"]}
        if self._features != PROPERTIES:  # a model of some properties says which
            out["features"] = list(self._features)
        if self._clustering():
            model = getattr(self._model, "clusterer", self._model)
            out.update(clusters=self._n_clusters(), outliers_removed=len(getattr(model, "removed_", ())),
                       promoted=len(getattr(model, "promoted_", ())))
        return out

    # -- what `streamosr label` lists and promotes -------------------------------------------
    def known_classes(self) -> list[str]:
        """The classes the model knows (trained and promoted), sorted."""
        return sorted(self._classes)

    def clusters(self) -> list[dict[str, Any]]:
        """The live novel clusters: id, size and the stream indices of their samples."""
        if not self._fitted:
            return []
        m = self._model
        if hasattr(m, "cluster_ids"):
            members = {c: m.cluster_members(c) for c in m.cluster_ids()}
        else:
            members = {c.id: m.cluster_members(c.id)[1] for c in m.clusterer.clusters_}
        return [{"cluster": int(c), "n": len(pos), "indices": [self._rows[p].index for p in pos]}
                for c, pos in members.items()]

    def promoted(self) -> list[tuple[int, str]]:
        """(cluster, class name) of every promotion so far, in order."""
        if not self._fitted:
            return []
        return list(getattr(getattr(self._model, "clusterer", self._model), "promoted_", ()))

    def promotion_candidates(self, min_samples: int, max_spread: float) -> list[int]:
        """The clusters the automatic rule (:class:`~streamosr_haptics.operators.recogniser.promotion.
        AutoPromotion`) promotes now."""
        if not self._fitted:
            return []
        if hasattr(self._model, "promotion_candidates"):
            return list(self._model.promotion_candidates(min_samples, max_spread))

        return AutoPromotion(min_samples=min_samples, max_spread=max_spread).candidates(self._model.clusterer)

    def snapshot(self) -> dict[str, Any]:
        s: dict[str, Any] = {
            "method": self.method, "train": [r.to_state() for r in self._train], "fitted": self._fitted, "eager": self._eager,
            "classes": sorted(self._classes), "n_live": self._n_live, "last": self._last,
            "done": self._done, "counts": dict(self._counts),
            "rows": [{"index": r.index, "role": r.role, "row": row_to_state(r.row),
                      "truth_known": r.truth_known} for r in self._rows]}
        if self._fitted:
            s["model"] = self._model.to_state()
        return s

    def restore(self, state: dict[str, Any]) -> None:
        saved = state_method(state)
        if saved != self.method:
            raise DataError(f"step {self.step_name!r}: the state holds a model of method {saved!r}; this "
                            f"step runs method {self.method!r} (resume with method {saved!r}, or start "
                            "without the state)")
        self._train = [RecognitionRow.from_state(r) for r in state["train"]]
        self._fitted = bool(state["fitted"])
        self._eager = bool(state.get("eager", self._fitted))  # (a state without it: as before, fitted)
        self._classes = {str(c) for c in state["classes"]}
        self._n_live = int(state["n_live"])
        self._last = int(state["last"])
        self._done = bool(state["done"])
        self._counts = {k: int(v) for k, v in state["counts"].items()}
        self._rows = [RecognitionRow(int(r["index"]), r["role"], row_from_state(r["row"]),
                                     r["truth_known"]) for r in state["rows"]]
        if self._fitted:
            self._model = methods.from_state(self.method, state["model"])
            self._use(tuple(getattr(self._model, "features", PROPERTIES)))

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.testing import Case
        from streamosr_haptics.operators.recognition import examples

        return Case({"settings": {"clusterer_settings": {"tau_out": 2}}}, examples.split_stream())
