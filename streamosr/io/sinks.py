"""Generic file sinks: JSON lines, CSV, and an in-memory sink for tests.

>>> from streamosr.message import Message
>>> from streamosr.operator import collect
>>> s = MemorySink()
>>> _ = collect(s, [Message("/a", 1, {"x": 1})])
>>> [m.payload for m in s.messages]
[{'x': 1}]
"""

from __future__ import annotations

import csv
import io
import json
import os
from typing import Any

from streamosr.errors import DataError
from streamosr.io.outfile import OutFile
from streamosr.io.payload import to_jsonable
from streamosr.message import Message
from streamosr.operator import Emit, Param, Sink

__all__ = ["CsvSink", "JsonlSink", "MemorySink"]


class _FileSink(Sink):
    """Common part of the file sinks: ``PATH.partial`` until the run completes.

    The file is created on the first row (a run that writes nothing leaves no
    file), renamed to ``PATH`` when the run reaches the end of its input
    (:meth:`flush` marks that; :meth:`close` renames), and left as
    ``PATH.partial`` after a stop or a failure. The snapshot holds the bytes
    and rows written, so a resumed run continues the same file.
    """

    def setup(self) -> None:
        self._out: OutFile | None = None
        self._stdout: Any = None
        self._n = 0
        self._complete = False

    def _outfile(self) -> OutFile:
        if self._out is None:
            self._out = OutFile(self.path, step=self.step_name or self.name)
        return self._out

    def _write(self, data: bytes) -> None:
        if self.path == "-":
            if self._stdout is None:
                self._stdout = os.fdopen(os.dup(1), "wb")
            self._stdout.write(data)
        else:
            self._outfile().open().write(data)

    def flush(self, emit: Emit) -> None:
        self._complete = True
        if self._stdout is not None:
            self._stdout.flush()

    def close(self) -> None:
        if self._stdout is not None:
            self._stdout.close()
            self._stdout = None
        if self._out is not None:
            self._out.finish(self._complete)

    def _extra_state(self) -> dict[str, Any]:
        return {}

    def _restore_extra(self, state: dict[str, Any]) -> None:
        pass

    def snapshot(self) -> dict[str, Any]:
        pos = self._outfile().position() if self.path != "-" else 0
        return {"path": self.path, "bytes": pos, "rows": self._n, **self._extra_state()}

    def restore(self, state: dict[str, Any]) -> None:
        if not state:
            return
        if state.get("path") != self.path and self.path == "-":
            raise DataError(f"step {self.step_name or self.name!r}: the checkpoint was written for "
                            f"{state.get('path')!r}, not standard output")
        if self.path != "-":
            self._outfile().check_same(state.get("path"))
        if self.path != "-":
            self._outfile().resume(int(state.get("bytes", 0)))
        self._n = int(state.get("rows", 0))
        self._restore_extra(state)

    def stats(self) -> dict[str, Any]:
        return {"written": self._n}


class JsonlSink(_FileSink):
    """Write each message as one JSON line ``{"topic", "log_time", "payload"}``."""

    name = "jsonl-sink"
    params = {
        "path": Param(str, path=True, doc="output file ('-' for stdout); written as PATH.partial until the run completes"),
        "topics": Param(list, [], items=str, doc="only these topics (empty: all)"),
    }

    def process(self, msg: Message, emit: Emit) -> None:
        if self.topics and msg.topic not in self.topics:
            return
        line = json.dumps({"topic": msg.topic, "log_time": msg.log_time, "payload": to_jsonable(msg.payload)})
        self._write(line.encode() + b"\n")
        self._n += 1

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.builtins import example_messages
        from streamosr.testing import Case

        return Case({"path": str(tmp_path / "o.jsonl")}, example_messages(), sink=True)


class CsvSink(_FileSink):
    """Write dict-like payloads as CSV rows; ``columns`` fixes the header order.

    Without ``columns`` the first row's keys make the header; a later row with
    other keys is an error naming the keys.
    """

    name = "csv-sink"
    params = {
        "path": Param(str, path=True, doc="output CSV file; written as PATH.partial until the run completes"),
        "columns": Param(list, [], items=str, doc="column order (empty: keys of the first row)"),
        "topics": Param(list, [], items=str, doc="only these topics (empty: all)"),
        "float_format": Param(str, ".9g", doc="format spec for floats"),
        "fill": Param(dict, {}, doc="constant columns {column: value}, written where a row has none "
                                    "(e.g. the input every row came from)"),
    }

    def setup(self) -> None:
        super().setup()
        self._cols: list[str] = list(self.columns)
        self._header = False

    def _line(self, values: list[Any]) -> bytes:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(values)
        return buf.getvalue().encode()

    def process(self, msg: Message, emit: Emit) -> None:
        if self.topics and msg.topic not in self.topics:
            return
        row = to_jsonable(msg.payload)
        if not isinstance(row, dict):
            raise TypeError(f"csv-sink needs dict-like payloads; got {type(msg.payload).__name__} on {msg.topic!r}")
        if self.fill:
            row = {**row, **{k: v for k, v in self.fill.items() if row.get(k) is None}}
        if not self._header:
            if not self._cols:
                self._cols = list(row)
            self._write(self._line(self._cols))
            self._header = True
        extra = sorted(set(row) - set(self._cols))
        if extra and not self.columns:
            raise ValueError(f"row on {msg.topic!r} has keys {extra} not in the CSV header {self._cols}")
        fmt = self.float_format
        self._write(self._line(["" if row.get(c) is None else (format(row[c], fmt) if isinstance(row[c], float)
                                                                else row[c]) for c in self._cols]))
        self._n += 1

    def _extra_state(self) -> dict[str, Any]:
        return {"header": self._header, "header_columns": list(self._cols)}

    def _restore_extra(self, state: dict[str, Any]) -> None:
        self._header = bool(state.get("header", False))
        if state.get("header_columns"):
            self._cols = list(state["header_columns"])

    def stats(self) -> dict[str, Any]:
        return {"rows": self._n}

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.builtins import example_messages
        from streamosr.testing import Case

        return Case({"path": str(tmp_path / "o.csv")}, example_messages(), sink=True)


class MemorySink(Sink):
    """Keep every message in ``messages`` (tests, notebooks); optionally re-emit."""

    name = "memory-sink"
    params = {"forward": Param(bool, False, doc="also emit every message downstream")}

    def setup(self) -> None:
        self.messages: list[Message] = []

    def process(self, msg: Message, emit: Emit) -> None:
        self.messages.append(msg)
        if self.forward:
            emit(msg)

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.builtins import example_messages
        from streamosr.testing import Case

        return Case({"forward": True}, example_messages(), stateful=False)

