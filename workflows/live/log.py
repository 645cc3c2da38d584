"""What a live worker says on stderr: one line per robot appeared or gone, per exploration decided.

The worker adds a ``memory-sink`` step named ``log`` to each robot's pipeline (after the
recogniser's steps, or after the steady state without a recogniser); after each batch it takes
what the step kept and turns it into lines with :func:`lines`. ``live --quiet`` says none of it.

>>> from streamosr.message import Message
>>> from streamosr_haptics.operators.messages import Decision
>>> d = Decision(index=2, known=False, label="novel-0", score=-6.19, true_label="mug", cluster=0)
>>> lines("arm-1", [Message("/decisions", 0, d)])
['arm-1: exploration 3 decided: novel, novel-0 (cluster 0, score -6.19; the recording names it mug)']
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from streamosr.message import Message

__all__ = ["LOG_STEP", "appeared", "lines", "went"]

#: the name of the step the worker adds
LOG_STEP = "log"


def _score(v: Any) -> str:
    try:
        return f"score {float(v):.2f}"
    except (TypeError, ValueError):
        return "no score"


def lines(robot: str, messages: Iterable[Message]) -> list[str]:
    """One line per decision (``/decisions``), rejected row (``/recognition/rejected``) and, for a
    worker without a recogniser, feature row (``/features``); anything else is not said."""
    out = []
    for m in messages:
        p = m.payload
        if m.topic == "/decisions":
            truth = f"; the recording names it {p.true_label}" if getattr(p, "true_label", "") else ""
            if p.known:
                prob = p.extra.get("probability")
                extra = f", p {prob:.2f}" if isinstance(prob, float) else ""
                out.append(f"{robot}: exploration {p.index + 1} decided: known, {p.label} "
                           f"({_score(p.score)}{extra}{truth})")
            else:
                out.append(f"{robot}: exploration {p.index + 1} decided: novel, {p.label} "
                           f"(cluster {p.cluster}, {_score(p.score)}{truth})")
        elif m.topic == "/recognition/rejected":
            row = p.row
            why = row.reason or "a feature is missing or not finite"
            named = f" ({row.object})" if row.object else ""
            out.append(f"{robot}: exploration {p.index + 1}{named} rejected: {why}")
        elif m.topic == "/features":
            state = "valid" if p.valid else f"invalid: {p.reason}"
            named = f" ({p.object})" if p.object else ""
            out.append(f"{robot}: exploration{named} ended: stiffness {p.stiffness:.4g}, viscosity "
                       f"{p.viscosity:.4g}, restitution {p.restitution:.3g}, friction {p.friction:.3g} ({state})")
    return out


def appeared(robot: str, run: int, resumed: bool) -> str:
    """>>> appeared("arm-1", 1, False)
    'arm-1: robot appeared (pipeline run 1)'
    """
    how = "resumed from its saved state" if resumed else "appeared"
    return f"{robot}: robot {how} (pipeline run {run})"


def went(robot: str, messages: int, gaps: int, missing: int, errors: list[str]) -> str:
    """>>> went("arm-1", 1500, 0, 0, [])
    'arm-1: robot went (1,500 messages, 0 gaps)'
    """
    text = f"{robot}: robot went ({messages:,} messages, {gaps} gap{'' if gaps == 1 else 's'}"
    if missing:
        text += f", {missing:,} missing"
    text += ")"
    if errors:
        text += f"; its pipeline failed: {errors[-1]}"
    return text
