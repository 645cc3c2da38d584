"""Promote a novel cluster to a known class (the known set grows while the stream runs).

A user (or :class:`AutoPromotion`) names a cluster and a class name. Then

1. the cluster's real samples (its generated points left out) leave the
   clusterer, and the cluster-estimation regression is refitted with them as a
   new known class (:meth:`OnlineClusterer.promote`: from kept sums, eqs. 8-9);
2. the gate's class statistics gain the class by sums (count, mean, variance:
   :meth:`GaussianClasses.add_samples`, no refit) and tau_nov is re-derived from
   the enlarged training set by the gate's own rule (:meth:`NoveltyGate.promote`);
3. the classifier's class statistics gain it the same way.

Later samples of that object pass the gate and are classified with its name.
If the name is already a known class, the samples join that class instead (a
known object the gate had wrongly called novel).

Messages. A :class:`LabelCommand` names ``cluster`` and ``name``. The recogniser
steps are a DAG (gate -> classifier | clusterer), and only the clusterer knows a
cluster's members, so a command is first **resolved** against the clusterer
(:func:`resolve`: its samples and stream indices are attached); the resolved
command then flows in stream order on ``/recognition/label`` through the gate,
which updates itself and forwards it, to the classifier and the clusterer.
:func:`apply_label` does both for a built pipeline (``streamosr label``, the
live worker's command topic). Everything is deterministic: the same stream with
the same commands at the same positions gives the same decisions.

>>> import numpy as np
>>> from streamosr_haptics.operators.recognition.recogniser import OpenSetRecogniser
>>> rng = np.random.default_rng(0)
>>> X = np.vstack([rng.normal(m, 0.05 * m, (20, 4)) for m in (1.0, 2.0, 4.0)])
>>> rec = OpenSetRecogniser(seed=0).fit(X, np.repeat(["a", "b", "c"], 20))
>>> new = rng.normal(3.0, 0.15, (6, 4))
>>> [rec.learn_one(x).label for x in new[:5]]
['novel-0', 'novel-0', 'novel-0', 'novel-0', 'novel-0']
>>> promote(rec, 0, "mug").n
5
>>> step = rec.learn_one(new[5])
>>> step.known, step.label
(True, 'mug')
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from streamosr.params import Configurable, Param

__all__ = ["AutoPromotion", "LabelCommand", "Promotion", "apply_label", "promote", "resolve"]

#: the topic of (resolved) label commands inside the recogniser
LABEL_TOPIC = "/recognition/label"
#: the topic of promotion events (what was promoted, for the record)
PROMOTED_TOPIC = "/recognition/promoted"


@dataclass(frozen=True)
class LabelCommand:
    """Cluster ``cluster`` is object ``name``; ``samples`` / ``indices`` once resolved.

    >>> LabelCommand.from_json({"cluster": 3, "name": "mug"})
    LabelCommand(cluster=3, name='mug', samples=None, indices=None)
    >>> LabelCommand.from_json({"cluster": "x", "name": "mug"})
    Traceback (most recent call last):
    ...
    ValueError: label command: 'cluster' must be an integer cluster id >= 0; got 'x'
    """

    cluster: int
    name: str
    samples: np.ndarray | None = None
    indices: tuple[int, ...] | None = None

    @property
    def resolved(self) -> bool:
        return self.samples is not None

    @classmethod
    def from_json(cls, d: Any) -> LabelCommand:
        """Parse ``{"cluster": int, "name": str}`` (what users send), checking both fields."""
        if not isinstance(d, dict):
            raise ValueError(f"label command: expected a JSON object with 'cluster' and 'name'; "
                             f"got {type(d).__name__}")
        c, name = d.get("cluster"), d.get("name")
        if isinstance(c, bool) or not isinstance(c, int) or c < 0:
            raise ValueError(f"label command: 'cluster' must be an integer cluster id >= 0; got {c!r}")
        if not isinstance(name, str) or not name.strip():
            raise ValueError(f"label command: 'name' must be a non-empty class name; got {name!r}")
        if name.startswith("novel-") or name == "outlier":
            raise ValueError(f"label command: 'name' {name!r} is reserved for clusters and outliers")
        samples = d.get("samples")
        indices = d.get("indices")
        return cls(c, name.strip(),
                   None if samples is None else np.asarray(samples, float).reshape(len(samples), -1),
                   None if indices is None else tuple(int(i) for i in indices))

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"cluster": self.cluster, "name": self.name}
        if self.samples is not None:
            out["samples"] = np.asarray(self.samples, float).tolist()
        if self.indices is not None:
            out["indices"] = list(self.indices)
        return out

    def to_state(self) -> dict[str, Any]:
        return self.to_json()


@dataclass(frozen=True)
class Promotion:
    """What a promotion did: the cluster, the class, its n samples, tau_nov before and after."""

    cluster: int
    name: str
    n: int
    new_class: bool
    tau_before: float
    tau_after: float
    indices: tuple[int, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {"cluster": self.cluster, "name": self.name, "n": self.n, "new_class": self.new_class,
                "tau_nov_before": self.tau_before, "tau_nov_after": self.tau_after,
                "indices": list(self.indices)}


def promote(recogniser: Any, cluster: int, name: str) -> Promotion:
    """Promote cluster ``cluster`` of an :class:`OpenSetRecogniser` to known class ``name``.

    The command is resolved and passed through the recogniser's steps as the stream
    would pass it (:func:`apply_label`); steps with plugged models cannot promote.
    """
    out = apply_label(recogniser.steps, LabelCommand(int(cluster), str(name)))
    e = next(m.payload for m in out if m.topic == PROMOTED_TOPIC)
    return Promotion(int(e["cluster"]), str(e["name"]), int(e["n"]), bool(e["new_class"]),
                     float(e["tau_nov_before"]), float(e["tau_nov_after"]), tuple(e["indices"]))


class AutoPromotion(Configurable):
    """Promote a cluster by itself once it is big and compact (off unless ``min_samples > 0``).

    The rule: a live cluster with at least ``min_samples`` real samples whose real
    samples' variance, in every feature, is at most ``max_spread`` times the largest
    variance of that feature among the known training classes (it is no wider than
    the widest known object) is promoted as class ``"<prefix><cluster id>"``.
    Clusters are checked in id order after each sample; a wide cluster (several
    objects merged, or a drifting one) is never promoted, however big.

    >>> AutoPromotion(min_samples=0).enabled
    False
    """

    params = {
        "min_samples": Param(int, 0, interval=(0, None),
                             doc="real samples a cluster needs to be promoted (0: off)"),
        "max_spread": Param(float, 1.0, interval=(0.0, None), open_low=True,
                            doc="largest variance, as a multiple of the widest known class's"),
        "prefix": Param(str, "auto-", check_fn=lambda p: None if p and not p.startswith("novel-")
                        else "a non-empty prefix not starting with 'novel-'",
                        doc="class name prefix of an automatically promoted cluster"),
    }

    @property
    def enabled(self) -> bool:
        return self.min_samples > 0

    def candidates(self, clusterer: Any) -> list[int]:
        """Ids of the clusters the rule promotes now."""
        if not self.enabled:
            return []
        widest = clusterer.widest_var_
        out = []
        for c in clusterer.clusters_:
            if c.n_real < self.min_samples:
                continue
            spread = clusterer.real_points(c.id).var(axis=0)
            if np.all(spread <= self.max_spread * widest):
                out.append(c.id)
        return out


def resolve(cmd: LabelCommand, clusterer_op: Any) -> LabelCommand:
    """``cmd`` with the cluster's samples and stream indices from a clusterer step.

    ``ValueError`` names the live clusters if the cluster does not exist.
    """
    samples, indices = clusterer_op.cluster_members(cmd.cluster)
    return LabelCommand(cmd.cluster, cmd.name, samples, tuple(indices))


def recogniser_steps(operators: dict[str, Any]) -> tuple[str, str, str]:
    """The (gate, classifier, clusterer) step names of a built pipeline's operators."""
    from streamosr_haptics.operators.recognition.operators import (
        ClassifierOperator,
        ClustererOperator,
        GateOperator,
    )

    found = {}
    for kind in (GateOperator, ClassifierOperator, ClustererOperator):
        names = [n for n, op in operators.items() if isinstance(op, kind)]
        if len(names) != 1:
            raise ValueError(f"promotion needs exactly one {kind.name!r} step; the pipeline has "
                             f"{len(names)} ({', '.join(names) or 'none'})")
        found[kind] = names[0]
    return found[GateOperator], found[ClassifierOperator], found[ClustererOperator]


def apply_label(operators: dict[str, Any], cmd: LabelCommand, log_time: int = 0) -> list[Any]:
    """Resolve ``cmd`` and pass it through the gate, classifier and clusterer steps of a
    built pipeline (``BuiltPipeline.operators``), as the stream would.

    Returns the messages the steps emitted (the forwarded command and the
    ``/recognition/promoted`` event), for the caller to record or publish.
    """
    from streamosr.message import Message

    g, c, k = recogniser_steps(operators)
    resolved = cmd if cmd.resolved else resolve(cmd, operators[k])
    out: list[Message] = []
    operators[g].process(Message(LABEL_TOPIC, log_time, resolved), out.append)
    for msg in list(out):
        if msg.topic == LABEL_TOPIC:
            operators[c].process(msg, out.append)
            operators[k].process(msg, out.append)
    return out
