"""The estimator operators' ``threads``: the trials of a batch at once, as one thread gives them.

Outputs (their bytes and order), counters and state are the same for any number of threads and
any cut of the stream into batches; a failure on a thread fails where, and as, one thread fails.
"""

from __future__ import annotations

import numpy as np
import pytest

from streamosr.builtins import ArraySource
from streamosr.message import Message
from streamosr.pipeline import Pipeline
from streamosr.runner import Runner
from streamosr.state import dumps_state
from streamosr_haptics.operators.estimators.indent import IndentEstimator
from streamosr_haptics.operators.estimators.operators import (
    IndentEstimatorOperator,
    SlideEstimatorOperator,
)
from streamosr_haptics.operators.estimators.testsignals import indent_trial, slide_trial
from streamosr_haptics.operators.example_inputs import trial_info, trial_messages
from streamosr_haptics.operators.messages import EstimateBatch

T0 = 10**18


def _stream() -> list[Message]:
    """Five indentation trials with a slide between two of them, the last trial open at the end,
    and a trial id used again after its end."""
    rng = np.random.default_rng(5)
    msgs: list[Message] = []
    for k in range(5):
        tr = indent_trial(rng, stiffness=float(10 ** rng.uniform(2.5, 4)), viscosity=float(rng.uniform(2, 20)),
                          duration=1.3, t0_ns=T0 + k * 2 * 10**9)
        msgs += trial_messages(tr, trial_info("indent", rep=k % 4), batch=int(rng.integers(150, 400)))
        if k == 1:
            sl = slide_trial(rng, duration=0.5)
            msgs += trial_messages(sl, trial_info("slide"), batch=200)
    return msgs[:-3]  # the last trial has no end


def _key(m: Message) -> tuple:
    p = m.payload
    if isinstance(p, EstimateBatch):
        arrays = [p.t_ns] + [p.values[k] for k in sorted(p.values)] + [p.variances[k] for k in sorted(p.variances)]
        return m.topic, m.log_time, p.trial, b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)
    return m.topic, m.log_time, p


def _run(op: IndentEstimatorOperator, msgs: list[Message], cuts: list[int]) -> list[tuple]:
    out: list[Message] = []
    bounds = [0, *cuts, len(msgs)]
    for a, b in zip(bounds[:-1], bounds[1:]):
        op.process_batch(msgs[a:b], out.append)
    op.close()
    return [_key(m) for m in out]


@pytest.mark.exact
@pytest.mark.parametrize("threads", [2, 3])
@pytest.mark.parametrize("cuts", [[], [7], [5, 11, 12, 30], list(range(1, 60, 3))])
def test_any_threads_and_batches_give_what_one_thread_gives(threads, cuts):
    msgs = _stream()
    one = IndentEstimatorOperator()
    want = []
    for m in msgs:
        one.process(m, want.append)
    many = IndentEstimatorOperator(threads=threads)
    assert many.vectorised and not one.vectorised
    assert _run(many, msgs, cuts) == [_key(m) for m in want]
    assert many.stats() == one.stats()
    assert dumps_state(many.snapshot()) == dumps_state(one.snapshot())
    assert one.stats()["open_trials"] == 1 and one.stats()["other_primitive_messages"] > 0


def test_a_failure_on_a_thread_fails_where_one_thread_fails(monkeypatch):
    msgs = _stream()
    bad = next(i for i, m in enumerate(msgs) if m.payload.trial.repetition == 2)
    real = IndentEstimator.update

    def update(self, t_ns, *rest):
        if int(t_ns[0]) == int(msgs[bad].payload.t_ns[0]):
            raise RuntimeError("sensor on fire")
        return real(self, t_ns, *rest)

    monkeypatch.setattr(IndentEstimator, "update", update)
    outs, states = [], []
    for op in (IndentEstimatorOperator(), IndentEstimatorOperator(threads=2)):
        out: list[Message] = []
        op.process_batch(msgs[:3], out.append)  # trial 0 open when the failing batch comes
        assert op.stats()["open_trials"] == 1
        with pytest.raises(RuntimeError, match="sensor on fire"):
            if op.vectorised:
                op.process_batch(msgs[3:], out.append)
            else:
                for m in msgs[3:]:
                    op.process(m, out.append)
        outs.append([_key(m) for m in out])
        states.append(dumps_state(op.snapshot()))
        op.close()
    assert outs[0] == outs[1] and len(outs[0]) > 0
    assert states[0] == states[1]


def test_under_skip_the_runner_gives_the_same_dead_letters(monkeypatch):
    msgs = _stream()
    real = IndentEstimator.update

    def update(self, t_ns, *rest):
        if len(t_ns) % 7 == 3:
            raise ValueError(f"bad batch of {len(t_ns)}")
        return real(self, t_ns, *rest)

    monkeypatch.setattr(IndentEstimator, "update", update)
    got = []
    for threads in (1, 2):
        p = Pipeline("threads")
        p.add("src", ArraySource, messages=msgs, chunk=40)
        p.add("indent", "indent-estimator", inputs=["src"], threads=threads, on_error="skip")
        p.add("out", "memory-sink", inputs=["indent"])
        built = p.build()
        runner = Runner(built, handle_signals=False)
        runner.run()
        got.append(([_key(m) for m in built.operators["out"].messages],
                    [(d.step, d.reason, d.log_time) for d in runner.dead_letters]))
    assert got[0] == got[1] and got[0][1]


def test_threads_are_an_operator_setting_not_the_estimators():
    op = SlideEstimatorOperator(threads=4)
    assert "threads" not in op._settings and op.vectorised


def test_a_trial_whose_first_batch_fails_stays_open(monkeypatch):
    """As before threads: the trial is opened before its first update, so a failing first batch
    (a dead letter under ``on_error="skip"``) leaves it open and its next batches go on with it."""
    msgs = _stream()

    def update(self, *args):
        raise RuntimeError("first batch lost")

    monkeypatch.setattr(IndentEstimator, "update", update)
    op = IndentEstimatorOperator()
    with pytest.raises(RuntimeError):
        op.process(msgs[0], [].append)
    assert op.stats()["open_trials"] == 1
