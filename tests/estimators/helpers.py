"""Shared helpers of the estimator tests: trials as messages (the package's example inputs), runs through operators."""

from __future__ import annotations

import numpy as np

from streamosr import Message
from streamosr_haptics.operators.estimators.testsignals import trial
from streamosr_haptics.operators.example_inputs import trial_info as info
from streamosr_haptics.operators.example_inputs import trial_messages as as_messages
from streamosr_haptics.operators.messages import EstimateBatch, TrialEnd

__all__ = ["as_messages", "info", "make_trial", "run_estimator"]


def make_trial(primitive: str, seed: int = 0, **kw) -> dict:
    return trial(primitive, np.random.default_rng(seed), **kw)


def run_estimator(op, msgs: list[Message]) -> tuple[list[EstimateBatch], TrialEnd | None]:
    out: list[Message] = []
    op.process_batch(list(msgs), out.append)
    op.flush(out.append)
    ests = [m.payload for m in out if isinstance(m.payload, EstimateBatch)]
    ends = [m.payload for m in out if isinstance(m.payload, TrialEnd)]
    return ests, (ends[-1] if ends else None)
