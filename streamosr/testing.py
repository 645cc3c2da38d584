"""The operator contract as a public check, for operators in this repository and outside it.

Every operator of streamosr keeps one contract (cf. river's ``check_estimator``):
it builds from its settings and rejects an unknown setting naming it and the
step; ``get_params`` round-trips; ``validate()`` only checks (called again, it
changes no attribute: runtime state is made in ``setup()``); inputs are not
mutated; one batch or many give the same outputs; two fresh instances give the same outputs (seeded),
and so does one after ``warm_up()``; an operator declaring ``snapshot_copies`` has snapshots
that later processing leaves as they were; a snapshot
taken at any cut, saved as npz bytes (never pickle) and restored into a fresh
instance gives the outputs of an uninterrupted run; ``stats()`` is JSON-able. A
:class:`~streamosr.operator.PushSource` is checked on its push path instead: the case's
``items`` given to ``convert`` at once or one by one, by two fresh instances, and across a
snapshot taken at any cut (restored into a fresh, attached instance) give the same messages.

A plugin author runs the same suite on their own operator: give the class a
``contract_case`` (settings and the messages to feed it), or pass a :class:`Case`.
Every registered operator of streamosr carries its case on its class, with its data
built by installed code, so the suite runs on an installed copy as well
(``docs/PLUGINS.md``; ``examples/plugin``).

>>> from streamosr.message import Message
>>> from streamosr.operator import Operator, Param
>>> class Scale(Operator):
...     '''Multiply numeric payloads.'''
...     name = "example-scale"
...     params = {"factor": Param(float, 2.0)}
...     def process(self, msg, emit):
...         emit(msg.with_payload(msg.payload * self.factor))
...     @classmethod
...     def contract_case(cls, tmp_path):
...         return Case({"factor": 3.0}, [Message("/x", i, float(i)) for i in range(5)], stateful=False)
>>> check_operator(Scale)
>>> class Leaky(Scale):
...     '''Counts in a class attribute: two instances disagree.'''
...     name = "example-leaky"
...     seen = 0
...     def process(self, msg, emit):
...         Leaky.seen += 1
...         emit(msg.with_payload(Leaky.seen))
>>> check_operator(Leaky)
Traceback (most recent call last):
...
AssertionError: example-leaky: one batch vs many give different outputs
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from streamosr.errors import ConfigError
from streamosr.io.payload import to_jsonable
from streamosr.message import Message
from streamosr.operator import Operator, PushSource
from streamosr.state import dumps_state, loads_state

__all__ = ["Case", "check_operator", "deep_equal", "frozen_copy"]


@dataclasses.dataclass
class Case:
    """How to build an operator for the contract and what to feed it."""

    settings: dict[str, Any]
    messages: list[Message] = dataclasses.field(default_factory=list)
    #: outputs depend on file side effects only (sinks): the run is checked, not the emits
    sink: bool = False
    #: the operator has state worth the snapshot test
    stateful: bool = True
    #: a push source's case: what its dispatcher hands :meth:`~streamosr.operator.PushSource.convert`
    items: list[Any] = dataclasses.field(default_factory=list)
    #: and what :meth:`~streamosr.operator.PushSource.attach` gets (None: attach is not called)
    feed: Any = None


def deep_equal(a: Any, b: Any) -> bool:
    """Equality of payloads: messages, dataclasses, dicts, sequences, numpy arrays, NaN-aware."""
    if isinstance(a, Message) and isinstance(b, Message):
        return a.topic == b.topic and a.log_time == b.log_time and deep_equal(a.payload, b.payload)
    if type(a) is not type(b):
        if isinstance(a, (int, float, np.generic)) and isinstance(b, (int, float, np.generic)):
            return deep_equal(float(a), float(b))
        return False
    if isinstance(a, np.ndarray):
        return a.shape == b.shape and a.dtype == b.dtype and bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))
    if dataclasses.is_dataclass(a):
        return all(deep_equal(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(deep_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(deep_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    return bool(a == b)


def frozen_copy(msgs: list[Message]) -> list[Message]:
    """Deep copies, to check that inputs are not mutated."""
    return [Message(m.topic, m.log_time, copy.deepcopy(m.payload)) for m in msgs]


def _run(op: Operator, msgs: list[Message], *, one_by_one: bool = False, flush: bool = True) -> list[Message]:
    out: list[Message] = []
    if one_by_one:
        for m in msgs:
            op.process_batch([m], out.append)
    else:
        op.process_batch(list(msgs), out.append)
    if flush:
        op.flush(out.append)
    return out


def _require(ok: bool, message: str) -> None:
    if not ok:  # an explicit raise: the message is the same under pytest's assertion rewriting
        raise AssertionError(message)


def check_operator(cls: type[Operator], case: Case | None = None, tmp_path: str | Path | None = None) -> None:
    """Run the contract on ``cls``; :class:`AssertionError` names the property that failed.

    ``case`` defaults to ``cls.contract_case(tmp_path)``; ``tmp_path`` (for sinks'
    files) defaults to a fresh temporary folder.
    """
    if tmp_path is None:
        with tempfile.TemporaryDirectory(prefix="streamosr-contract-") as tmp:
            check_operator(cls, case, tmp)
        return
    tmp_path = Path(tmp_path)
    name = cls.name or cls.__name__
    if case is None:
        case = cls.contract_case(tmp_path)
        if case is None:
            raise AssertionError(f"{name}: no contract case (give the class a contract_case classmethod)")

    built: list[Operator] = []

    def build(step: str, settings: dict[str, Any] | None = None) -> Operator:
        op = cls.build(step, dict(case.settings if settings is None else settings))
        built.append(op)
        return op

    try:
        cls.build("x", {**case.settings, "no_such_setting": 1})
    except ConfigError as exc:
        _require("step 'x': setting 'no_such_setting'" in str(exc), f"{name}: unknown setting error: {exc}")
    else:
        raise AssertionError(f"{name}: an unknown setting was accepted")

    def run(op: Operator, msgs: list[Message], *, one_by_one: bool = False, flush: bool = True) -> list[Message]:
        """Feed ``op``, then close it, as the runner closes its steps (files, sessions)."""
        out = _run(op, msgs, one_by_one=one_by_one, flush=flush)
        built.remove(op)
        op.close()
        return out

    try:
        if issubclass(cls, PushSource):
            _check_push(case, name, build)
        else:
            _check(case, name, build, run)
    finally:  # what is still open (the interrupted runs of the snapshot cuts, or after a failure)
        for op in built:
            op.close()


def _check(case: Case, name: str, build: Callable[..., Operator], run: Callable[..., list[Message]]) -> None:
    """The properties after the settings check; ``build`` makes instances, ``run`` feeds and closes one."""
    op = build(f"contract-{name}")
    _require(build("again", op.get_params()).get_params() == op.get_params(),
             f"{name}: get_params does not round-trip")
    msgs = case.messages
    before = frozen_copy(msgs)
    ref = run(build(f"contract-{name}"), msgs)
    _require(deep_equal(msgs, before), f"{name}: inputs were mutated")
    if case.sink:
        run(build(f"contract-{name}"), msgs)
        return _check_validate(op, name)
    _require(deep_equal(run(build(f"contract-{name}"), msgs, one_by_one=True), ref),
             f"{name}: one batch vs many give different outputs")
    _require(deep_equal(run(build(f"contract-{name}"), msgs), ref), f"{name}: two fresh instances differ")
    warm = build(f"contract-{name}")
    warm.warm_up()
    _require(deep_equal(run(warm, msgs), ref), f"{name}: warm_up() changes its outputs")
    json.dumps(to_jsonable(op.stats()))
    if not case.stateful:
        return _check_validate(op, name)
    for cut in sorted({0, 1, len(msgs) // 2, len(msgs) - 1, len(msgs)}):
        first = build(f"contract-{name}")
        out = _run(first, msgs[:cut], flush=False)
        if type(first).snapshot_copies:  # the claim: processing after it never changes a snapshot
            state = first.snapshot()
            kept = copy.deepcopy(state)
            _run(first, msgs[cut:], flush=True)
            _require(deep_equal(state, kept), f"{name}: snapshot_copies, but processing after "
                     f"the snapshot at {cut} messages changed it")
            first = build(f"contract-{name}")
            out = _run(first, msgs[:cut], flush=False)
        blob = dumps_state(first.snapshot())  # left open: closed at the end, as a run that stopped
        second = build(f"contract-{name}")
        second.restore(loads_state(blob))
        out += run(second, msgs[cut:])
        _require(deep_equal(out, ref), f"{name}: snapshot/restore after {cut} messages changes the outputs")
    _check_validate(op, name)


def _check_push(case: Case, name: str, build: Callable[..., Operator]) -> None:
    """The push path of a :class:`~streamosr.operator.PushSource`: ``convert`` over the case's items."""
    _require(bool(case.items), f"{name}: a push source's case needs items (what its dispatcher hands convert)")

    def attached(op: Operator) -> PushSource:
        assert isinstance(op, PushSource)
        if case.feed is not None:
            op.attach(case.feed)
        return op

    def push(op: PushSource, items: list[Any], *, one_by_one: bool = False) -> list[Message]:
        if not one_by_one:
            return op.convert(list(items))
        return [m for item in items for m in op.convert([item])]

    op = build(f"contract-{name}")
    _require(build("again", op.get_params()).get_params() == op.get_params(),
             f"{name}: get_params does not round-trip")
    items = case.items
    before = copy.deepcopy(items)
    ref = push(attached(build(f"contract-{name}")), items)
    _require(deep_equal(items, before), f"{name}: items were mutated")
    _require(bool(ref), f"{name}: convert gave no message for the case's items")
    _require(deep_equal(push(attached(build(f"contract-{name}")), items, one_by_one=True), ref),
             f"{name}: convert at once vs one by one give different messages")
    first = attached(build(f"contract-{name}"))
    _require(deep_equal(push(first, items), ref), f"{name}: two fresh instances differ")
    json.dumps(to_jsonable(first.stats()))
    for cut in sorted({0, 1, len(items) // 2, len(items) - 1, len(items)}):
        first = attached(build(f"contract-{name}"))
        out = push(first, items[:cut])
        blob = dumps_state(first.snapshot())
        second = build(f"contract-{name}")
        second.restore(loads_state(blob))
        out += push(attached(second), items[cut:])
        _require(deep_equal(out, ref), f"{name}: snapshot/restore after {cut} items changes the messages")
    _check_validate(op, name)


def _check_validate(op: Operator, name: str) -> None:
    """A second :meth:`~streamosr.operator.Operator.validate` adds, drops or rebinds no
    attribute: it only checks (the runtime state is :meth:`~streamosr.operator.Operator.setup`'s)."""
    before = dict(vars(op))
    op.validate()
    after = vars(op)
    changed = sorted(k for k in before.keys() | after.keys()
                     if k not in before or k not in after or after[k] is not before[k])
    _require(not changed, f"{name}: validate() changed {', '.join(changed)} (validate only checks "
             "settings; runtime state belongs in setup())")
