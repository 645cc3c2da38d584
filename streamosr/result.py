"""What a run reports: per-step counters and how it ended (:class:`RunResult`)."""

from __future__ import annotations

import signal
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from streamosr.message import DeadLetter

__all__ = ["RunResult", "StepStats"]


@dataclass
class StepStats:
    """Counters of one step."""

    operator: str
    messages_in: int = 0
    messages_out: int = 0
    errors: int = 0
    time_ns: int = 0
    error_reasons: Counter = field(default_factory=Counter)

    def to_json(self) -> dict[str, Any]:
        return {
            "operator": self.operator,
            "messages_in": self.messages_in,
            "messages_out": self.messages_out,
            "errors": self.errors,
            "time_s": self.time_ns / 1e9,
            "error_reasons": dict(self.error_reasons.most_common(20)),
        }


@dataclass
class RunResult:
    """What a run did: counters, dead letters, how it ended."""

    pipeline: str
    stats: dict[str, StepStats]
    operator_stats: dict[str, dict[str, Any]]
    dead_letters: list[DeadLetter]
    dead_letter_count: int
    stopped: str  # "end", "signal", "error", "limit"
    wall_s: float
    dropped_chunks: int = 0
    dropped_messages: int = 0
    error: str | None = None
    signal: int | None = None  # the signal number when stopped by SIGINT / SIGTERM
    messages_read: int = 0  # source messages read
    last_log_time: int | None = None  # log time of the last source message read

    @property
    def complete(self) -> bool:
        """Whether the run reached the end of its input (or its message limit)."""
        return self.stopped in ("end", "limit")

    def to_json(self) -> dict[str, Any]:
        return {
            "pipeline": self.pipeline,
            "stopped": self.stopped,
            "signal": signal.Signals(self.signal).name if self.signal else None,
            "messages_read": self.messages_read,
            "last_log_time": self.last_log_time,
            "error": self.error,
            "wall_s": self.wall_s,
            "dropped_chunks": self.dropped_chunks,
            "dropped_messages": self.dropped_messages,
            "dead_letters": self.dead_letter_count,
            "dead_letter_samples": [d.to_json() for d in self.dead_letters[:20]],
            "steps": {
                k: {**v.to_json(), **({"operator_stats": self.operator_stats[k]} if self.operator_stats.get(k) else {})}
                for k, v in self.stats.items()
            },
        }

    def format_table(self) -> str:
        """Per-step counters as a plain-text table."""
        rows = [("step", "operator", "in", "out", "errors", "time s")]
        for k, v in self.stats.items():
            rows.append((k, v.operator, str(v.messages_in), str(v.messages_out), str(v.errors), f"{v.time_ns / 1e9:.3f}"))
        widths = [max(len(r[i]) for r in rows) for i in range(6)]
        lines = ["  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))) for r in rows]
        lines.append(f"stopped: {self.stopped}; wall {self.wall_s:.3f} s; dead letters {self.dead_letter_count}")
        if self.dropped_chunks:
            lines.append(f"dropped by backpressure: {self.dropped_chunks} chunks, {self.dropped_messages} messages")
        for k, extra in self.operator_stats.items():
            if extra:
                lines.append(f"{k}: " + ", ".join(f"{a}={b}" for a, b in extra.items()))
        return "\n".join(lines)
