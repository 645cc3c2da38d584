"""The open-set recogniser as one object: the recogniser's operators chained in-process.

:class:`OpenSetRecogniser` is not a second implementation: it builds the
pipeline's own steps (``novelty-gate`` -> ``nb-classifier`` | ``online-clusterer``,
:mod:`~streamosr_haptics.operators.recognition.operators`) and passes each sample
through them exactly as the runner does in ``pipelines/replay.toml`` and in a live
worker. So the paper's evaluation protocol (:func:`~streamosr_haptics.operators.recognition.protocol.run_stream`,
``streamosr evaluate`` / ``experiment``), streaming replay and live make their
decisions with the same code.

Each decision model is pluggable (the baselines of ``streamosr experiment`` drop
theirs in; see the steps' ``use_model``):

- ``gate``: ``fit(Z, y)``, ``decide(Z) -> (known, score)`` or ``is_known(Z)``
  (with ``score_samples(Z)`` if it has a score, else NaN is reported);
- ``classifier``: ``fit(Z, y)``, ``predict(Z) -> labels``;
- ``clusterer``: ``fit(Z, y)`` (may ignore its arguments), ``learn_one(z) -> int``
  cluster id, optionally ``remove_outliers() -> positions`` (positions among the
  samples it was given, in order; those samples become outliers).

``Z`` are features after the gate step's
:class:`~streamosr_haptics.operators.recognition.scaling.FeatureScaler` (log
stiffness/viscosity, standardised with training statistics); ``log_columns=()``
gives plain standardisation.

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> X = np.vstack([rng.normal(m, 0.05 * m, (20, 4)) for m in (1.0, 2.0, 4.0)])
>>> y = np.repeat(["a", "b", "c"], 20)
>>> rec = OpenSetRecogniser(seed=0).fit(X, y)
>>> step = rec.learn_one(np.array([2.0, 2.0, 2.0, 2.0]))
>>> step.known, step.label
(True, 'b')
>>> rec.learn_one(np.array([9.0, 9.0, 9.0, 9.0])).label
'novel-0'
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from streamosr.message import Message
from streamosr_haptics.operators.messages import PROPERTIES, FeatureRow
from streamosr_haptics.operators.recognition.decide_ops import ClassifierOperator, ClustererOperator
from streamosr_haptics.operators.recognition.gate_op import GateOperator
from streamosr_haptics.operators.recognition.rows import RT, RecognitionRow, novel_label
from streamosr_haptics.operators.recognition.scaling import FeatureScaler

__all__ = ["OpenSetRecogniser", "Step", "novel_label"]


@dataclass(frozen=True)
class Step:
    """One decision: gate verdict, label, novelty score, cluster id (-1 if known)."""

    known: bool
    label: str
    score: float
    cluster: int = -1


def _plain(settings: dict[str, Any] | None) -> dict[str, Any]:
    """Settings with numpy scalars as Python values (the steps' Param checks want plain types)."""
    return {k: (v.item() if isinstance(v, np.generic) else v) for k, v in (settings or {}).items()}


def _row(x: np.ndarray, label: str = "") -> FeatureRow:
    return FeatureRow("", label, 0, *(float(v) for v in x))


def _drop(_: Message) -> None:
    pass


class OpenSetRecogniser:
    """Gate, classify known samples, cluster novel ones online (the pipeline's steps, in-process).

    Parameters
    ----------
    gate, classifier, clusterer :
        Decision models to plug into the steps (see module docstring); ``None``
        keeps the step's own (:class:`NoveltyGate`, :class:`NaiveBayesClassifier`,
        :class:`OnlineClusterer`).
    seed : int
        Seeds the gate's calibration folds and the clusterer's generated points.
    gate_settings, clusterer_settings : dict
        Settings of the ``novelty-gate`` / ``online-clusterer`` steps (their Param tables).
    log_columns : tuple of str
        Properties the scaler log-transforms.
    """

    def __init__(
        self,
        *,
        gate: Any = None,
        classifier: Any = None,
        clusterer: Any = None,
        seed: int = 0,
        gate_settings: dict[str, Any] | None = None,
        clusterer_settings: dict[str, Any] | None = None,
        log_columns: tuple[str, ...] = ("stiffness", "viscosity"),
    ):
        self.seed = int(seed)
        self._parts = (gate, classifier, clusterer)
        self._gate_settings = {"seed": self.seed, **_plain(gate_settings),
                               "log_columns": list(log_columns)}
        self._clusterer_settings = {"seed": self.seed, **_plain(clusterer_settings),
                                    "log_columns": list(log_columns)}
        self._build()

    def _build(self) -> None:
        gate, classifier, clusterer = self._parts
        g = GateOperator.build("novelty-gate", self._gate_settings)
        smoothing = getattr(gate, "var_smoothing", None) if gate is not None \
            else self._gate_settings.get("var_smoothing")
        c = ClassifierOperator.build("nb-classifier", {
            "var_smoothing": float(smoothing) if isinstance(smoothing, (int, float)) else 1e-9,
            # the classifier promotes as the gate does (unset: both take the Param defaults)
            **{k: self._gate_settings[k] for k in ("promotion_prior", "promotion_weight")
               if k in self._gate_settings},
            "log_columns": self._gate_settings["log_columns"]})
        k = ClustererOperator.build("online-clusterer", self._clusterer_settings)
        if gate is not None:
            g.use_model(gate)
        if classifier is not None:
            c.use_model(classifier)
        if clusterer is not None:
            k.use_model(clusterer)
        #: the steps, by role (``promotion.apply_label`` takes this dict)
        self.steps: dict[str, Any] = {"gate": g, "classifier": c, "clusterer": k}
        self.n_seen_ = 0

    # -- the parts, as the experiments inspect them ----------------------------------------
    @property
    def gate(self) -> Any:
        return self.steps["gate"].model

    @property
    def classifier(self) -> Any:
        return self.steps["classifier"].model

    @property
    def clusterer(self) -> Any:
        return self.steps["clusterer"].model

    @property
    def scaler(self) -> FeatureScaler:
        return self.steps["gate"].scaler

    @property
    def routed_(self) -> list[int]:
        """Stream positions sent to the clusterer, in order."""
        return self.steps["clusterer"].indices

    # -- fit and decide ------------------------------------------------------------------
    def fit(self, X: np.ndarray, y: np.ndarray) -> OpenSetRecogniser:
        """Fit scaler, gate, classifier and the clusterer's regression on known-class rows."""
        X = np.asarray(X, float)
        y = np.asarray(y).astype(str)
        if X.ndim != 2 or X.shape[1] != len(PROPERTIES) or len(y) != len(X):
            raise ValueError(f"fit needs X of shape (n, {len(PROPERTIES)}) ({', '.join(PROPERTIES)}) "
                             f"and one label per row; got X {X.shape}, y {y.shape}")
        self._build()
        g, c, k = self.steps["gate"], self.steps["classifier"], self.steps["clusterer"]
        for i, (x, label) in enumerate(zip(X, y)):
            g.process(Message(RT["train"], i, RecognitionRow(i, "train", _row(x, str(label)))), _drop)
        scaled: list[Message] = []
        g.fit(scaled.append)
        for m in scaled:
            c.process(m, _drop)
            k.process(m, _drop)
        c.fit()
        k.fit()
        self._t = len(X)
        return self

    def learn_one(self, x: np.ndarray) -> Step:
        """Decide one raw sample; novel samples update the clusterer."""
        pos = self.n_seen_
        self.n_seen_ += 1
        self._t += 1
        routed: list[Message] = []
        msg = Message(RT["test"], self._t, RecognitionRow(pos, "test", _row(np.asarray(x, float))))
        self.steps["gate"].process(msg, routed.append)
        (m,) = routed
        out: list[Message] = []
        self.steps["classifier" if m.topic == RT["known"] else "clusterer"].process(m, out.append)
        d = out[0].payload
        return Step(bool(d.known), str(d.label), float(d.score), int(d.cluster))

    def finish(self) -> list[int]:
        """End of stream: remove outlier clusters; return the stream positions removed."""
        return sorted(self.steps["clusterer"].remove_outliers())
