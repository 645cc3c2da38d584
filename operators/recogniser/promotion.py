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

In a pipeline, a :class:`LabelCommand` names ``cluster`` and ``name``; it is resolved against
the clusterer step and flows through the gate to the classifier and the clusterer
(:mod:`~streamosr_haptics.operators.recognition.labels`). Everything is deterministic: the same
stream with the same commands at the same positions gives the same decisions.

>>> import numpy as np
>>> from streamosr_haptics.operators.recogniser.open_set import OpenSetRecogniser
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

__all__ = ["LABEL_TOPIC", "PROMOTED_TOPIC", "AutoPromotion", "LabelCommand", "Promotion", "promote"]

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
    """Promote cluster ``cluster`` of a recogniser (``recogniser.promote``) to known class ``name``."""
    return recogniser.promote(int(cluster), str(name))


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
