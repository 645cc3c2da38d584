"""An operator written outside streamosr's packages, checked with streamosr's own contract suite.

Install it with an entry point in your own package's ``pyproject.toml``::

    [project.entry-points."streamosr.operators"]
    mine = "example_plugin:OPERATORS"

or name it in a spec as ``operator = "example_plugin:RunningMean"``. Check it, in your tests::

    from streamosr.testing import check_operator
    check_operator(RunningMean)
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
        return Case({"field": "x"}, [Message("/a", i, {"x": float(i)}) for i in range(10)])


class ForgetfulMean(RunningMean):
    """A bug the suite catches: the state it keeps is not all the state it uses."""

    name = "example-forgetful-mean"

    def snapshot(self) -> dict[str, Any]:
        return {"n": self._n, "sum": 0.0}


OPERATORS = {RunningMean.name: "example_plugin:RunningMean"}
