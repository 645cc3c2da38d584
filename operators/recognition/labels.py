"""Label commands in a pipeline: resolve one against the clusterer step, pass it through the steps.

The recogniser's steps are a DAG (gate -> classifier | clusterer), and only the clusterer knows a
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
from streamosr_haptics.operators.recognition.decide_ops import ClassifierOperator, ClustererOperator
from streamosr_haptics.operators.recognition.gate_op import GateOperator

__all__ = ["apply_label", "recogniser_steps", "resolve"]


def resolve(cmd: LabelCommand, clusterer_op: Any) -> LabelCommand:
    """``cmd`` with the cluster's samples and stream indices from a clusterer step.

    ``ValueError`` names the live clusters if the cluster does not exist.
    """
    samples, indices = clusterer_op.cluster_members(cmd.cluster)
    return LabelCommand(cmd.cluster, cmd.name, samples, tuple(indices))


def recogniser_steps(operators: dict[str, Any]) -> tuple[str, str, str]:
    """The (gate, classifier, clusterer) step names of a built pipeline's operators."""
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
    g, c, k = recogniser_steps(operators)
    resolved = cmd if cmd.resolved else resolve(cmd, operators[k])
    out: list[Message] = []
    operators[g].process(Message(LABEL_TOPIC, log_time, resolved), out.append)
    for msg in list(out):
        if msg.topic == LABEL_TOPIC:
            operators[c].process(msg, out.append)
            operators[k].process(msg, out.append)
    return out
