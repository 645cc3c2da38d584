"""Generic operators that ship with the engine.

>>> from streamosr.operator import collect
>>> from streamosr.message import Message
>>> [m.topic for m in collect(TopicFilterOperator(topics=["/a"]), [Message("/a", 0, 1), Message("/b", 1, 2)])]
['/a']
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from streamosr.message import Message
from streamosr.operator import Emit, Operator, Param, Source

__all__ = ["ArraySource", "PassThroughOperator", "TopicFilterOperator", "example_messages"]


def example_messages(n: int = 12) -> list[Message]:
    """Small dict payloads on two topics: the contract cases of the generic operators."""
    return [Message("/a" if i % 3 else "/b", i * 1000, {"i": i, "x": float(i) / 3}) for i in range(n)]


class PassThroughOperator(Operator):
    """Emit every input unchanged (for wiring and benchmarks)."""

    name = "passthrough"

    def process(self, msg: Message, emit: Emit) -> None:
        emit(msg)

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.testing import Case

        return Case({}, example_messages(), stateful=False)


class TopicFilterOperator(Operator):
    """Keep messages whose topic is in ``topics`` (or, with ``prefix``, starts with one)."""

    name = "topic-filter"
    params = {
        "topics": Param(list, items=str, doc="topics (or prefixes) to keep"),
        "prefix": Param(bool, False, doc="match topic prefixes instead of whole topics"),
    }

    def setup(self) -> None:
        self._set = frozenset(self.topics)
        self._prefixes = tuple(self.topics)

    def process(self, msg: Message, emit: Emit) -> None:
        if msg.topic in self._set or (self.prefix and msg.topic.startswith(self._prefixes)):
            emit(msg)

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.testing import Case

        return Case({"topics": ["/a"]}, example_messages(), stateful=False)


class ArraySource(Source):
    """Replay pre-built messages (benchmarks and tests)."""

    name = "array-source"
    params = {
        "messages": Param(list, [], doc="the messages to replay"),
        "chunk": Param(int, 256, interval=(1, None), doc="messages per chunk"),
    }

    def chunks(self) -> Iterator[list[Message]]:
        msgs, k = self.messages, self.chunk
        for i in range(0, len(msgs), k):
            yield msgs[i : i + k]
