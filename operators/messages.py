"""Payload types the haptic operators exchange (topic names in :data:`TOPIC`).

The hot path is :class:`SampleBatch`: one trial's samples as numpy arrays, many
samples per message. Everything here is plain data with ``to_json()``.

>>> info = TrialInfo("s/o/tap/0", "s", "o", "tap", 0, 0)
>>> info.exploration
('s', 'o', 0)
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "PROPERTIES",
    "PRIMITIVES",
    "TOPIC",
    "Decision",
    "EstimateBatch",
    "FeatureRow",
    "SampleBatch",
    "TrialEnd",
    "TrialInfo",
]

#: the four mechanical properties, in feature order (paper: kappa, nu, psi, upsilon)
PROPERTIES: tuple[str, ...] = ("stiffness", "viscosity", "restitution", "friction")
PRIMITIVES: tuple[str, ...] = ("tap", "indent", "slide")

#: in-pipeline topics
TOPIC = {
    "samples": "/trial/samples",
    "end": "/trial/end",
    "estimate": "/estimate",  # + "/<primitive>"
    "features": "/features",
    "decisions": "/decisions",
    "metrics": "/metrics",
}


@dataclass(frozen=True)
class TrialInfo:
    """Who and what a trial is (from its start event)."""

    trial_id: str
    session: str
    object: str
    primitive: str
    repetition: int
    start_ns: int

    @property
    def exploration(self) -> tuple[str, str, int]:
        """The key shared by the three primitives of one exploration."""
        return (self.session, self.object, self.repetition)

    def to_json(self) -> dict[str, Any]:
        return {
            "trial_id": self.trial_id,
            "session": self.session,
            "object": self.object,
            "primitive": self.primitive,
            "repetition": self.repetition,
            "start_ns": self.start_ns,
        }


@dataclass
class SampleBatch:
    """Consecutive samples of one trial, aligned on the force sensor's stamps.

    ``force_*`` in N, ``pos_*`` in m (float64). ``command`` holds the reference
    channels when the recording has them (``ref_normal`` ... ``force_tangential``).
    """

    trial: TrialInfo
    t_ns: np.ndarray
    force_n: np.ndarray
    force_t: np.ndarray
    pos_n: np.ndarray
    pos_t: np.ndarray
    command: dict[str, np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self.t_ns)

    def to_json(self) -> dict[str, Any]:
        return {"trial_id": self.trial.trial_id, "n": len(self), "t0_ns": int(self.t_ns[0]) if len(self) else None}


@dataclass
class TrialEnd:
    """A trial is over. ``valid`` is False with ``reasons`` when it must not be used."""

    trial: TrialInfo
    end_ns: int
    n_samples: int
    valid: bool = True
    reasons: tuple[str, ...] = ()
    truth: dict[str, float] | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            **self.trial.to_json(),
            "end_ns": self.end_ns,
            "n_samples": self.n_samples,
            "valid": self.valid,
            "reasons": list(self.reasons),
            "truth": self.truth,
        }


#: the JSON of a trial's identity as an estimate starts with it, by trial (an estimator's trials
#: come one after another: a few entries, bounded)
_HEADS: dict[int, tuple[TrialInfo, str]] = {}
_KEYS: dict[str, str] = {}  # a property name as a JSON string


def _json_head(info: TrialInfo) -> str:
    got = _HEADS.get(id(info))
    if got is not None and got[0] is info:
        return got[1]
    if len(_HEADS) >= 64:
        _HEADS.clear()
    head = (f'{{"trial_id":{json.dumps(info.trial_id)},"primitive":{json.dumps(info.primitive)},'
            f'"object":{json.dumps(info.object)},')
    _HEADS[id(info)] = (info, head)
    return head


def _json_last(d: dict[str, np.ndarray]) -> str:
    """``{name: last value}`` as JSON (what ``to_jsonable`` and ``json`` make of it)."""
    parts = []
    for k, v in d.items():
        if len(v):
            key = _KEYS.get(k)
            if key is None:
                if len(_KEYS) >= 256:
                    _KEYS.clear()
                key = _KEYS[k] = json.dumps(k if type(k) is str else str(k))
            x = float(v[-1])
            parts.append(f"{key}:{x!r}" if math.isfinite(x) else f"{key}:null")
    return "{" + ",".join(parts) + "}"


@dataclass
class EstimateBatch:
    """Running estimates of one trial over one input batch.

    ``values[name]`` and ``variances[name]`` are arrays aligned with ``t_ns``.
    """

    trial: TrialInfo
    t_ns: np.ndarray
    values: dict[str, np.ndarray]
    variances: dict[str, np.ndarray] = field(default_factory=dict)

    def to_json_bytes(self) -> bytes:
        """:meth:`to_json` as the sinks encode it (compact JSON, a non-finite float as ``null``),
        written directly: one running estimate per live 10-sample batch and robot, where the
        generic conversion and encoder cost 20 us; the trial's part is encoded once per trial.

        >>> info = TrialInfo("s/mug/indent/0", "s", "mug", "indent", 0, 0)
        >>> b = EstimateBatch(info, np.array([5, 6]), {"k": np.array([1.0, 2.5])}, {"k": np.array([0.1, np.nan])})
        >>> b.to_json_bytes()
        b'{"trial_id":"s/mug/indent/0","primitive":"indent","object":"mug","t_ns":6,"n":2,"estimate":{"k":2.5},"variance":{"k":null}}'
        """
        n = len(self.t_ns)
        return (f'{_json_head(self.trial)}"t_ns":{int(self.t_ns[-1]) if n else "null"},"n":{n},'
                f'"estimate":{_json_last(self.values)},"variance":{_json_last(self.variances)}}}').encode()

    def to_json(self) -> dict[str, Any]:
        last = {k: float(v[-1]) for k, v in self.values.items() if len(v)}
        var = {k: float(v[-1]) for k, v in self.variances.items() if len(v)}
        return {
            "trial_id": self.trial.trial_id,
            "primitive": self.trial.primitive,
            "object": self.trial.object,
            "t_ns": int(self.t_ns[-1]) if len(self.t_ns) else None,
            "n": int(len(self.t_ns)),
            "estimate": last,
            "variance": var,
        }


@dataclass
class FeatureRow:
    """One exploration as one feature vector (the recogniser's input)."""

    session: str
    object: str
    repetition: int
    stiffness: float = math.nan
    viscosity: float = math.nan
    restitution: float = math.nan
    friction: float = math.nan
    valid: bool = True
    reason: str = ""
    truth: dict[str, float] | None = None
    t_ns: int = 0

    @property
    def x(self) -> np.ndarray:
        """The feature vector in :data:`PROPERTIES` order."""
        return np.array([self.stiffness, self.viscosity, self.restitution, self.friction], dtype=float)

    def to_json(self) -> dict[str, Any]:
        row: dict[str, Any] = {
            "object": self.object,
            "repetition": self.repetition,
            "stiffness": self.stiffness,
            "viscosity": self.viscosity,
            "restitution": self.restitution,
            "friction": self.friction,
            "valid": self.valid,
            "reason": self.reason,
        }
        if self.truth:
            for k in PROPERTIES:
                row[f"true_{k}"] = self.truth.get(k, math.nan)
        row["session"] = self.session
        return row


@dataclass
class Decision:
    """The recogniser's answer for one feature row.

    ``known`` says whether the gate called it known; ``label`` is a known class
    name or a novel cluster name (``"novel-<id>"``); ``true_label`` is the
    object label when the data has one (for monitoring only: never used to decide).
    """

    index: int
    known: bool
    label: str
    score: float
    true_label: str = ""
    cluster: int = -1
    t_ns: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "known": self.known,
            "label": self.label,
            "score": self.score,
            "true_label": self.true_label,
            "cluster": self.cluster,
            **self.extra,
        }
