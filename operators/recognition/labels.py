"""Label commands in a pipeline: to the ``open-set-recogniser`` step, or through the paper's three steps.

A pipeline whose recogniser is one ``open-set-recogniser`` step (the shipped specs) gives the
command to that step, which promotes the cluster in its model (any method). The paper's method
composed part by part is a DAG (gate -> classifier | clusterer), and only the clusterer knows a
cluster's members, so a :class:`~streamosr_haptics.operators.recogniser.promotion.LabelCommand` is
first **resolved** against the clusterer (:func:`resolve`: its samples and stream indices are
attached); the resolved command then flows in stream order on ``/recognition/label`` through the
gate, which updates itself and forwards it, to the classifier and the clusterer.
:func:`apply_label` does both for a built pipeline (``streamosr label``, the live worker's command
topic, the recogniser service).
"""

from __future__ import annotations

from typing import Any

from streamosr.message import Message
from streamosr_haptics.operators.recogniser.promotion import LABEL_TOPIC, LabelCommand
from streamosr_haptics.operators.recognition.decide_ops import (
    NBClassifierOperator,
    OnlineClustererOperator,
)
from streamosr_haptics.operators.recognition.gate_op import NoveltyGateOperator
from streamosr_haptics.operators.recognition.recogniser_op import OpenSetRecogniserOperator

__all__ = ["apply_label", "label_step", "recogniser_steps", "resolve"]


def resolve(cmd: LabelCommand, clusterer_op: Any) -> LabelCommand:
    """``cmd`` with the cluster's samples and stream indices from a clusterer step.

    ``ValueError`` names the live clusters if the cluster does not exist.
    """
    samples, indices = clusterer_op.cluster_members(cmd.cluster)
    return LabelCommand(cmd.cluster, cmd.name, samples, tuple(indices))


def recogniser_steps(operators: dict[str, Any]) -> tuple[str, str, str]:
    """The (gate, classifier, clusterer) step names of a built pipeline's operators."""
    found = {}
    for kind in (NoveltyGateOperator, NBClassifierOperator, OnlineClustererOperator):
        names = [n for n, op in operators.items() if isinstance(op, kind)]
        if len(names) != 1:
            raise ValueError(f"promotion needs exactly one {kind.name!r} step; the pipeline has "
                             f"{len(names)} ({', '.join(names) or 'none'})")
        found[kind] = names[0]
    return found[NoveltyGateOperator], found[NBClassifierOperator], found[OnlineClustererOperator]


def label_step(operators: dict[str, Any]) -> str:
    """The step that takes label commands in a built pipeline, whose consumers get the outcome:
    its one ``open-set-recogniser`` step, else the paper's gate step (``ValueError`` says what
    the pipeline has when it has neither)."""
    one = [n for n, op in operators.items() if isinstance(op, OpenSetRecogniserOperator)]
    if len(one) > 1:
        raise ValueError(f"promotion needs one recogniser; the pipeline has {len(one)} "
                         f"{OpenSetRecogniserOperator.name!r} steps ({', '.join(one)})")
    if one:
        return one[0]
    try:
        return recogniser_steps(operators)[0]
    except ValueError as exc:
        raise ValueError(f"promotion needs one {OpenSetRecogniserOperator.name!r} step or the paper's three "
                         f"steps: {exc}") from None


def apply_label(operators: dict[str, Any], cmd: LabelCommand, log_time: int = 0) -> list[Any]:
    """Apply ``cmd`` to the recogniser of a built pipeline (``BuiltPipeline.operators``), as the
    stream would: the ``open-set-recogniser`` step promotes in its model; the paper's three steps
    get it resolved against the clusterer, then through the gate to the classifier and clusterer.

    Returns the messages the steps emitted (the ``/recognition/promoted`` event, and with three
    steps the forwarded command), for the caller to record or publish.
    """
    step = label_step(operators)
    if isinstance(operators[step], OpenSetRecogniserOperator):
        out: list[Message] = []
        operators[step].process(Message(LABEL_TOPIC, log_time, cmd), out.append)
        return out
    g, c, k = recogniser_steps(operators)
    resolved = cmd if cmd.resolved else resolve(cmd, operators[k])
    out = []
    operators[g].process(Message(LABEL_TOPIC, log_time, resolved), out.append)
    for msg in list(out):
        if msg.topic == LABEL_TOPIC:
            operators[c].process(msg, out.append)
            operators[k].process(msg, out.append)
    return out
