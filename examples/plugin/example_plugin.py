"""An operator written outside streamosr's packages, checked with streamosr's own contract suite.

Install it with an entry point in your own package's ``pyproject.toml``::

    [project.entry-points."streamosr.operators"]
    mine = "example_plugin:OPERATORS"

or name it in a spec as ``operator = "example_plugin:RunningMean"``. Its ``contract_case``
(the settings and messages to feed it) lets streamosr's own contract suite check it, in your
tests (``test_example_plugin.py`` beside this file; ``docs/PLUGINS.md``)::

    from streamosr.testing import check_operator
    check_operator(RunningMean)

The suite raises :class:`AssertionError` naming the property an operator breaks:

>>> from streamosr.testing import check_operator
>>> check_operator(RunningMean)
>>> check_operator(ForgetfulMean)
Traceback (most recent call last):
...
AssertionError: example-forgetful-mean: snapshot/restore after 5 messages changes the outputs
"""

from __future__ import annotations

from typing import Any

from streamosr.message import Message
from streamosr.operator import Emit, Operator, Param
from streamosr.testing import Case

__all__ = ["OPERATORS", "ForgetfulMean", "RunningMean"]


class RunningMean(Operator):
    """The running mean of a numeric payload field, emitted with every message."""

    name = "example-running-mean"
    params = {"field": Param(str, "x", doc="payload field to average")}

    def setup(self) -> None:
        self._n = 0
        self._sum = 0.0

    def process(self, msg: Message, emit: Emit) -> None:
        self._n += 1
        self._sum += float(msg.payload[self.field])
        emit(msg.with_payload({"mean": self._sum / self._n, "n": self._n}, topic="/mean"))

    def snapshot(self) -> dict[str, Any]:
        return {"n": self._n, "sum": self._sum}

    def restore(self, state: dict[str, Any]) -> None:
        self._n, self._sum = int(state["n"]), float(state["sum"])

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Case:
        """What the contract suite feeds it: ten messages with a numeric field ``x``."""
        return Case({"field": "x"}, [Message("/a", i, {"x": float(i)}) for i in range(10)])


class ForgetfulMean(RunningMean):
    """A bug the suite catches: the state it keeps is not all the state it uses."""

    name = "example-forgetful-mean"

    def snapshot(self) -> dict[str, Any]:
        return {"n": self._n, "sum": 0.0}


OPERATORS = {RunningMean.name: "example_plugin:RunningMean"}
