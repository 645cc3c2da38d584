"""The paper's open-set recogniser as one plain model: scale, gate, classify or cluster.

:class:`OpenSetRecogniser` composes the paper's parts, each a plain numpy model:
:class:`~streamosr_haptics.operators.recogniser.scaling.FeatureScaler` (log stiffness and
viscosity, standardised with training statistics), the novelty gate
(:class:`~streamosr_haptics.operators.recogniser.gate.NoveltyGate`, eq. 1), the known-object
classifier (:class:`~streamosr_haptics.operators.recogniser.bayes.NaiveBayesClassifier`) and the
online clusterer (:class:`~streamosr_haptics.operators.recogniser.clusterer.OnlineClusterer`,
eqs. 2-11). It has the verbs every recogniser here has (river's, for one sample at a time):
``fit(X, y)``, ``predict_one(x)`` (no change of state), ``learn_one(x, label=None)``,
``promote(cluster, name)``, ``finish()`` and ``to_state()`` / ``from_state()``.

The pipeline's operators (``novelty-gate``, ``nb-classifier``, ``online-clusterer``;
:mod:`~streamosr_haptics.operators.recognition`) are adapters over the same parts and call the
same methods (:meth:`NoveltyGate.decide`, :meth:`NaiveBayesClassifier.classify_one`,
:meth:`OnlineClusterer.assign_one`), so replay, a live worker, the recogniser service and the
evaluation protocol decide with the same code.

The experiments plug other parts in (a baseline's novelty detector, classifier or clusterer):

- ``gate``: ``fit(Z, y)`` and ``decide(Z) -> (known, score)``, or ``is_known(Z)`` (with
  ``score_samples(Z)`` if it has a score; NaN otherwise);
- ``classifier``: ``fit(Z, y)`` and ``classify_one(z) -> (label, probability)``, or
  ``predict(Z)``;
- ``clusterer``: ``fit(Z, y)`` (it may ignore them), ``assign_one(z) -> (cluster, probability)``
  or ``learn_one(z) -> cluster``, and optionally ``remove_outliers() -> positions`` (among the
  samples it was given).

A recogniser with a plugged part promotes and saves its state only if that part can.
``Z`` are the features after the scaler.

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> X = np.vstack([rng.normal(m, 0.05 * m, (20, 4)) for m in (1.0, 2.0, 4.0)])
>>> y = np.repeat(["a", "b", "c"], 20)
>>> rec = OpenSetRecogniser(seed=0).fit(X, y)
>>> step = rec.learn_one(np.array([2.0, 2.0, 2.0, 2.0]))
>>> step.known, step.label
(True, 'b')
>>> rec.predict_one(np.array([9.0, 9.0, 9.0, 9.0])).label   # the cluster it would found
'novel-0'
>>> rec.learn_one(np.array([9.0, 9.0, 9.0, 9.0])).label
'novel-0'
>>> back = OpenSetRecogniser.from_state(rec.to_state())
>>> back.learn_one(np.array([9.1, 9.0, 9.0, 9.0])) == rec.learn_one(np.array([9.1, 9.0, 9.0, 9.0]))
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from streamosr_haptics.operators.messages import PROPERTIES
from streamosr_haptics.operators.recogniser.bayes import NaiveBayesClassifier
from streamosr_haptics.operators.recogniser.clusterer import OnlineClusterer
from streamosr_haptics.operators.recogniser.gate import NoveltyGate
from streamosr_haptics.operators.recogniser.promotion import Promotion
from streamosr_haptics.operators.recogniser.scaling import FeatureScaler

__all__ = ["OpenSetRecogniser", "Step", "novel_label"]


@dataclass(frozen=True)
class Step:
    """One decision: gate verdict, label, novelty score, cluster id (-1 if known) and the
    probability of the label (p(y|x) of a known class, p(u|x) of a cluster; NaN if the
    deciding part has none)."""

    known: bool
    label: str
    score: float
    cluster: int = -1
    probability: float = math.nan

    def __eq__(self, other: object) -> bool:  # NaN probabilities compare equal (a plugged part)
        if not isinstance(other, Step):
            return NotImplemented
        same_p = (self.probability == other.probability
                  or (math.isnan(self.probability) and math.isnan(other.probability)))
        return (self.known, self.label, self.score, self.cluster) == \
            (other.known, other.label, other.score, other.cluster) and same_p

    __hash__ = None  # type: ignore[assignment]


def novel_label(cluster: int) -> str:
    """The label of novel cluster ``cluster`` (``"novel-<id>"``; -1 is ``"outlier"``).

    >>> novel_label(3), novel_label(-1)
    ('novel-3', 'outlier')
    """
    return "outlier" if cluster < 0 else f"novel-{cluster}"


def _plain(settings: dict[str, Any] | None) -> dict[str, Any]:
    """Settings with numpy scalars as Python values (the parts' Param checks want plain types)."""
    return {k: (v.item() if isinstance(v, np.generic) else v) for k, v in (settings or {}).items()}


# -- the parts' verbs, with the fallbacks a plugged part may use ---------------------------------
def gate_decide(gate: Any, z: np.ndarray) -> tuple[bool, float]:
    """(known, score) of one scaled sample by a gate."""
    if hasattr(gate, "decide"):
        k, sc = gate.decide(z[None])
        return bool(k[0]), float(sc[0])
    known = bool(gate.is_known(z[None])[0])
    score = float(gate.score_samples(z[None])[0]) if hasattr(gate, "score_samples") else math.nan
    return known, score


def classify(classifier: Any, z: np.ndarray) -> tuple[str, float]:
    """(label, probability) of one scaled known sample."""
    if hasattr(classifier, "classify_one"):
        label, p = classifier.classify_one(z)
        return str(label), float(p)
    return str(classifier.predict(z[None])[0]), math.nan


def assign(clusterer: Any, z: np.ndarray) -> tuple[int, float]:
    """(cluster, probability) of one scaled novel sample, which the clusterer learns."""
    if hasattr(clusterer, "assign_one"):
        c, p = clusterer.assign_one(z)
        return int(c), float(p)
    return int(clusterer.learn_one(z)), math.nan


class OpenSetRecogniser:
    """Gate, classify known samples, cluster novel ones online (the paper's method).

    Parameters
    ----------
    gate, classifier, clusterer :
        Parts to plug in (see the module docstring); ``None`` keeps the paper's
        (:class:`NoveltyGate`, :class:`NaiveBayesClassifier`, :class:`OnlineClusterer`).
    seed : int
        Seeds the gate's calibration folds and the clusterer's generated points.
    gate_settings, clusterer_settings : dict
        Settings of the paper's gate / clusterer (their Param tables); the classifier takes the
        gate's ``var_smoothing``, ``promotion_prior`` and ``promotion_weight``.
    log_columns : tuple of str
        Properties the scaler log-transforms.
    features : tuple of str
        The properties recognised on, the columns of X (default all four): a subset recognises
        a session with only some primitives on the marginals of the same Gaussian models.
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
        features: tuple[str, ...] = PROPERTIES,
    ):
        self.seed = int(seed)
        self.gate_settings = {"seed": self.seed, **_plain(gate_settings)}
        self.clusterer_settings = {"seed": self.seed, **_plain(clusterer_settings)}
        self.log_columns = tuple(log_columns)
        self.features = tuple(features)
        self._plugged = {"gate": gate, "classifier": classifier, "clusterer": clusterer}
        self._build()

    def _build(self) -> None:
        p = self._plugged
        self.scaler = FeatureScaler(log_columns=list(self.log_columns), features=list(self.features))
        self.gate = p["gate"] if p["gate"] is not None else NoveltyGate(**self.gate_settings)
        smoothing = getattr(self.gate, "var_smoothing", None)
        self.classifier = p["classifier"] if p["classifier"] is not None else NaiveBayesClassifier(
            var_smoothing=float(smoothing) if isinstance(smoothing, (int, float)) else 1e-9,
            **{k: self.gate_settings[k] for k in ("promotion_prior", "promotion_weight")
               if k in self.gate_settings})
        self.clusterer = p["clusterer"] if p["clusterer"] is not None \
            else OnlineClusterer(**self.clusterer_settings)
        #: stream positions sent to the clusterer, in order
        self.routed_: list[int] = []
        self.n_seen_ = 0

    # -- fit and decide ----------------------------------------------------------------------
    def fit(self, X: np.ndarray, y: np.ndarray) -> OpenSetRecogniser:
        """Fit the scaler, gate, classifier and the clusterer's regression on known-class rows."""
        X = np.asarray(X, float)
        y = np.asarray(y).astype(str)
        d = len(self.features)
        if X.ndim != 2 or X.shape[1] != d or len(y) != len(X):
            raise ValueError(f"fit needs X of shape (n, {d}) ({', '.join(self.features)}) "
                             f"and one label per row; got X {X.shape}, y {y.shape}")
        self._build()
        Z = self.scaler.fit(X).transform(X)
        self.gate.fit(Z, y)
        self.classifier.fit(Z, y)
        self.clusterer.fit(Z, y)
        return self

    def _z(self, x: np.ndarray) -> np.ndarray:
        return self.scaler.transform(np.asarray(x, float))

    def predict_one(self, x: np.ndarray) -> Step:
        """The decision for raw sample ``x`` without learning from it (a novel sample's cluster
        is the one it would join, or the one it would found)."""
        z = self._z(x)
        known, score = gate_decide(self.gate, z)
        if known:
            label, p = classify(self.classifier, z)
            return Step(True, label, score, -1, p)
        c = int(self.clusterer.predict_one(z))
        if c < 0:
            return Step(False, novel_label(int(getattr(self.clusterer, "next_id_", 0))), score, -1)
        p = self.clusterer.probabilities(z).get(c, math.nan) \
            if hasattr(self.clusterer, "probabilities") else math.nan
        return Step(False, novel_label(c), score, c, p)

    def learn_one(self, x: np.ndarray, label: str | None = None) -> Step:
        """Decide raw sample ``x``; a novel sample updates the clusterer.

        With ``label`` (a user says what the object is), the sample also joins class ``label``
        of the gate and the classifier (a known class gains it by sums; a new name becomes a
        class), as a promotion of one sample does; the decision returned is the one made before.
        """
        pos = self.n_seen_
        self.n_seen_ += 1
        z = self._z(x)
        known, score = gate_decide(self.gate, z)
        if known:
            name, p = classify(self.classifier, z)
            step = Step(True, name, score, -1, p)
        else:
            c, p = assign(self.clusterer, z)
            self.routed_.append(pos)
            step = Step(False, novel_label(c), score, c, p)
        if label is not None:
            self._learn_class(z[None], str(label))
        return step

    def finish(self) -> list[int]:
        """End of stream: remove outlier clusters; return the stream positions removed."""
        if not hasattr(self.clusterer, "remove_outliers"):
            return []
        return sorted(self.routed_[p] for p in self.clusterer.remove_outliers())

    # -- the known set grows -----------------------------------------------------------------
    def cluster_members(self, cluster: int) -> tuple[np.ndarray, list[int]]:
        """Real samples (scaled) and stream positions of live cluster ``cluster``; ``KeyError``
        names the live clusters when there is none."""
        c = self.clusterer.cluster(int(cluster))
        return self.clusterer.real_points(c.id).copy(), [self.routed_[p] for p in c.members]

    def _learn_class(self, Z: np.ndarray, name: str) -> tuple[bool, float, float]:
        for part in ("gate", "classifier"):
            if not hasattr(getattr(self, part), "promote"):
                raise TypeError(f"{part} {type(getattr(self, part)).__name__} cannot learn a class")
        new_class = name not in set(np.asarray(self.gate.classes_).tolist())
        before = float(getattr(self.gate, "tau_nov_", math.nan))
        self.gate.promote(Z, name)
        self.classifier.promote(Z, name)
        return new_class, before, float(getattr(self.gate, "tau_nov_", math.nan))

    def promote(self, cluster: int, name: str) -> Promotion:
        """Novel cluster ``cluster`` becomes known class ``name`` (paper's parts: the gate and the
        classifier gain it by sums, tau_nov is re-derived, the clusterer's regression is refitted
        with it; :mod:`~streamosr_haptics.operators.recogniser.promotion`)."""
        if not hasattr(self.clusterer, "promote"):
            raise TypeError(f"clusterer {type(self.clusterer).__name__} cannot promote a cluster")
        Z, indices = self.cluster_members(cluster)
        new_class, before, after = self._learn_class(Z, str(name))
        self.clusterer.promote(int(cluster), str(name))
        return Promotion(int(cluster), str(name), len(Z), new_class, before, after, tuple(indices))

    # -- state --------------------------------------------------------------------------------
    def to_state(self) -> dict[str, Any]:
        """Everything the recogniser holds (plain values and arrays; ``streamosr.state`` writes it)."""
        for part in ("gate", "classifier", "clusterer"):
            if self._plugged[part] is not None:
                raise TypeError(f"to_state: the plugged {part} {type(getattr(self, part)).__name__} "
                                "has no state format; only the paper's parts are saved")
        return {"seed": self.seed, "gate_settings": dict(self.gate_settings),
                "clusterer_settings": dict(self.clusterer_settings),
                "log_columns": list(self.log_columns), "features": list(self.features),
                "scaler": self.scaler.to_state(),
                "gate": self.gate.to_state(), "classifier": self.classifier.to_state(),
                "clusterer": self.clusterer.to_state(), "routed": list(self.routed_),
                "n_seen": self.n_seen_}

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> OpenSetRecogniser:
        rec = cls(seed=int(s["seed"]), gate_settings=s["gate_settings"],
                  clusterer_settings=s["clusterer_settings"], log_columns=tuple(s["log_columns"]),
                  features=tuple(s.get("features", PROPERTIES)))
        rec.scaler = FeatureScaler.from_state(s["scaler"])
        rec.gate = NoveltyGate.from_state(s["gate"])
        rec.classifier = NaiveBayesClassifier.from_state(s["classifier"])
        rec.clusterer = OnlineClusterer.from_state(s["clusterer"])
        rec.routed_ = [int(v) for v in s["routed"]]
        rec.n_seen_ = int(s["n_seen"])
        return rec
