"""Seeded example streams of the recogniser's steps (their contract cases and doctests).

A small synthetic feature table shaped like a simulated session (log-normal
stiffness and viscosity, normal restitution and friction per object), and the
messages each step of ``pipelines/replay.toml`` receives from the one before (each made by
running the step before, looked up by its registered name, so this module imports no step).
Package code, so a plugin author's contract run needs nothing from the test tree.

>>> t = table(objects=3, trials=4, seed=0)
>>> t.X.shape, sorted(set(t.labels.tolist()))
((12, 4), ['obj00', 'obj01', 'obj02'])
>>> [m.topic for m in split_stream()][:1]
['/recognition/train']
"""

from __future__ import annotations

import numpy as np

from streamosr.message import Message
from streamosr.registry import resolve as operator_class
from streamosr_haptics.operators.messages import FeatureRow
from streamosr_haptics.operators.recogniser.features_io import FeatureTable
from streamosr_haptics.operators.recogniser.promotion import LABEL_TOPIC, LabelCommand
from streamosr_haptics.operators.recognition.rows import RT

__all__ = ["decision_stream", "feature_stream", "gated_stream", "rows", "split_stream", "table",
           "with_label"]


def table(objects: int = 8, trials: int = 10, seed: int = 0, spread: float = 0.06) -> FeatureTable:
    """``objects`` classes x ``trials`` rows; log-normal stiffness/viscosity, normal others."""
    rng = np.random.default_rng(seed)
    X, labels = [], []
    for o in range(objects):
        k, v = 10 ** rng.uniform(2, 5), 10 ** rng.uniform(0, 2)
        e, f = rng.uniform(0.1, 0.8), rng.uniform(0.1, 0.9)
        for _ in range(trials):
            X.append([k * np.exp(rng.normal(0, spread)), v * np.exp(rng.normal(0, spread)),
                      e + rng.normal(0, spread / 2), f + rng.normal(0, spread / 2)])
            labels.append(f"obj{o:02d}")
    n = len(labels)
    return FeatureTable(np.array(X), np.array(labels), np.arange(n) % trials,
                        np.array(["s"] * n), np.ones(n, bool), np.array([""] * n), "synthetic")


def rows(t: FeatureTable) -> list[FeatureRow]:
    """The table as FeatureRow payloads (t_ns increasing)."""
    return [FeatureRow("s", str(t.labels[i]), int(t.repetition[i]), *map(float, t.X[i]),
                       valid=bool(t.valid[i]), reason=str(t.reason[i]), t_ns=(i + 1) * 10**9)
            for i in range(len(t))]


def _contract_table() -> FeatureTable:
    return table(objects=6, trials=8, seed=1, spread=0.2)


def feature_stream() -> list[Message]:
    """``/features`` messages of the contract table (what ``open-set-split`` receives)."""
    return [Message(RT["features"], r.t_ns, r) for r in rows(_contract_table())]


def split_stream() -> list[Message]:
    """``open-set-split``'s output on :func:`feature_stream` (4 known classes, seed 1)."""
    op = operator_class("open-set-split")(known_classes=4, seed=1)
    for m in feature_stream():
        op.process(m, lambda _: None)
    out: list[Message] = []
    op.flush(out.append)
    return out


def gated_stream() -> list[Message]:
    """``novelty-gate``'s output on :func:`split_stream`."""
    op = operator_class("novelty-gate")()
    out: list[Message] = []
    op.process_batch(split_stream(), out.append)
    op.flush(out.append)
    return out


def with_label(msgs: list[Message], at: float = 0.7) -> list[Message]:
    """``msgs`` (gate output) with a resolved label command for the largest cluster at ``at``
    of the stream (resolved against a clusterer fed the messages before it)."""
    cut = int(at * len(msgs))
    clu = operator_class("online-clusterer")(tau_out=2)
    for m in msgs[:cut]:
        clu.process(m, lambda _: None)
    big = max(clu.clusters(), key=lambda c: (c["n"], -c["cluster"]))
    samples, indices = clu.cluster_members(big["cluster"])
    cmd = LabelCommand(big["cluster"], "promoted-obj", samples, tuple(indices))
    return [*msgs[:cut], Message(LABEL_TOPIC, msgs[cut - 1].log_time, cmd), *msgs[cut:]]


def split_with_label() -> list[Message]:
    """:func:`split_stream` with a resolved label command the gate learns from."""
    msgs = split_stream()
    cut = int(0.8 * len(msgs))
    gated: list[Message] = []
    operator_class("novelty-gate")().process_batch(msgs[:cut], gated.append)
    z = np.array([m.payload.z for m in gated if m.topic == RT["novel"]][-3:])
    cmd = LabelCommand(0, "promoted-obj", z, (0, 1, 2))
    return [*msgs[:cut], Message(LABEL_TOPIC, msgs[cut - 1].log_time, cmd), *msgs[cut:]]


def decision_stream() -> list[Message]:
    """The classifier's and the clusterer's decisions on :func:`gated_stream`, in time order."""
    out: list[Message] = []
    clf, clu = operator_class("nb-classifier")(), operator_class("online-clusterer")(tau_out=2)
    for m in gated_stream():
        clf.process(m, out.append)
        clu.process(m, out.append)
    clu.flush(out.append)
    return sorted(out, key=lambda m: m.log_time)
