"""Tables (CSV files) as batches of numpy columns: ``table-source``.

Each file is read in chunks of ``batch`` lines, each parsed by numpy's ``loadtxt`` (the ``csv``
module reads a chunk with quotes, blank or ragged lines, and finds the place of an error); every
chunk becomes one :class:`TableBatch` (numpy columns, never one Python object per sample
downstream), stamped by the ``time_column`` converted to nanoseconds (``time_unit``, decimal text
converted exactly). A batch never spans two files; the
last batch of a file has ``last = True``, so a consumer knows where a file ends.

Per file, ``meta`` holds fields read from the file's name (the named groups of ``name_pattern``)
and from a CSV keyed by file name (``labels``: a ``file`` column, the others are the fields).
The source knows nothing of what the columns mean: a mapping operator does.

Files are replayed in the order of their first time stamp (``time_origin = "absolute"``), or, when
each file's clock starts at its own zero (``"file"``), in name order, laid end to end (each file
starts ``gap_s`` after the previous one ends).

Bad input (a missing column, a value that is not a number, a name the pattern does not match)
stops that file only: its last batch carries the ``error`` (one line naming the file, the line and
column, what was expected and what came), the other files are read, and at the end the source
raises one :class:`~streamosr.errors.DataError` naming every bad file (exit code 2).

>>> import os, tempfile
>>> d = tempfile.mkdtemp()
>>> p = os.path.join(d, "sponge_tap_0.csv")
>>> _ = open(p, "w").write("t_ms,fz\\n1,0.5\\n2,0.75\\n")
>>> src = TableSource(paths=[p], time_column="t_ms", time_unit="ms", columns=["fz"],
...                   name_pattern=r"(?P<object>[a-z]+)_(?P<primitive>[a-z]+)_\\d+")
>>> (m,) = [m for c in src.chunks() for m in c]
>>> m.log_time, m.payload.columns()["fz"].tolist(), m.payload.meta["object"], m.payload.last
(2000000, [0.5, 0.75], 'sponge', True)
"""

from __future__ import annotations

import csv
import io
import itertools
import os
import re
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from streamosr.errors import ConfigError, DataError, UserError
from streamosr.message import Message
from streamosr.operator import Param, Source

__all__ = ["TIME_UNITS", "TableBatch", "TableSource", "file_header", "read_labels"]

#: nanoseconds per unit of the time column
TIME_UNITS = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}


class TableBatch:
    """Consecutive rows of one table file: stamps (ns), numpy columns, the file's ``meta``.

    ``text`` holds the text columns (numpy string arrays); ``last`` is True on a file's last
    batch; ``error`` is the one-line reason a file's reading stopped ('' when it did not).
    """

    __slots__ = ("file", "file_index", "log_time", "cols", "text", "meta", "last", "error", "first_line",
                 "watermark")

    def __init__(self, file: str, file_index: int, log_time: np.ndarray, cols: dict[str, np.ndarray],
                 text: dict[str, np.ndarray], meta: dict[str, str], *, last: bool = False, error: str = "",
                 first_line: int = 2):
        self.file = file
        self.file_index = file_index
        self.log_time = log_time
        self.cols = cols
        self.text = text
        self.meta = meta
        self.last = last
        self.error = error
        self.first_line = first_line
        self.watermark = int(log_time[-1]) if log_time.size else -1

    def __len__(self) -> int:
        return int(self.log_time.size)

    def columns(self) -> dict[str, np.ndarray]:
        return self.cols

    def to_json(self) -> dict[str, Any]:
        return {"file": self.file, "rows": len(self), "last": self.last, "error": self.error}

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TableBatch):
            return NotImplemented
        return (self.file == other.file and self.last == other.last and self.error == other.error
                and self.meta == other.meta and np.array_equal(self.log_time, other.log_time)
                and self.cols.keys() == other.cols.keys()
                and all(np.array_equal(v, other.cols[k], equal_nan=True) for k, v in self.cols.items())
                and self.text.keys() == other.text.keys()
                and all(np.array_equal(v, other.text[k]) for k, v in self.text.items()))

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"TableBatch({self.file!r}, {len(self)} rows{', last' if self.last else ''})"


def file_header(path: str, delimiter: str = ",") -> list[str]:
    """The column names of a table file (its first row); a UserError naming the file if unreadable."""
    try:
        with open(path, newline="") as f:
            head = next(csv.reader(f, delimiter=delimiter), None)
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read ({getattr(exc, 'strerror', None) or exc})") from None
    return [h.strip() for h in head or []]


def read_labels(path: str) -> dict[str, dict[str, str]]:
    """A labels CSV: a ``file`` column (a file's name) and one column per field; ``{name: fields}``."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except FileNotFoundError:
        raise UserError(f"{path}: labels file not found") from None
    if not rows or "file" not in rows[0]:
        got = ", ".join(rows[0]) if rows else "no rows"
        raise UserError(f"{path}: a labels CSV needs a 'file' column and one column per label; got {got}")
    out: dict[str, dict[str, str]] = {}
    for i, r in enumerate(rows, start=2):
        name = (r.pop("file") or "").strip()
        if not name:
            raise UserError(f"{path}, line {i}: column 'file' is empty; expected a file name")
        out[os.path.basename(name)] = {k.strip(): (v or "").strip() for k, v in r.items() if k}
    return out


def _to_ns(values: np.ndarray, unit: str) -> np.ndarray:
    """Text times in ``unit`` to int64 nanoseconds, exactly for decimal text (no float rounding
    of a large integer part; a value in exponent notation goes through float64)."""
    scale = TIME_UNITS[unit]
    v = np.char.strip(np.asarray(values, dtype=str))
    try:
        return v.astype(np.int64) * scale
    except ValueError:
        pass
    out = np.empty(v.shape, np.int64)
    expo = np.char.find(np.char.lower(v), "e") >= 0
    if expo.any():
        out[expo] = np.round(v[expo].astype(np.float64) * scale).astype(np.int64)
    d = v[~expo]
    parts = np.char.partition(d, ".")
    whole, frac = parts[..., 0], parts[..., 2]
    neg = np.char.startswith(whole, "-")
    whole = np.where((whole == "-") | (whole == "") | (whole == "+"), "0", whole)
    if not np.all(np.char.isdigit(np.where(frac == "", "0", frac))):
        raise ValueError("not a decimal number")
    f = np.char.add("0.", np.where(frac == "", "0", frac)).astype(np.float64)
    out[~expo] = whole.astype(np.int64) * scale + np.where(neg, -1, 1) * np.round(f * scale).astype(np.int64)
    return out


class TableSource(Source):
    """Replay CSV files as :class:`TableBatch` messages (numpy columns stamped in nanoseconds)."""

    name = "table-source"
    params = {
        "paths": Param(list, items=str, path=True, doc="CSV files (a trial or a session each)"),
        "time_column": Param(str, doc="the column of the sample times"),
        "time_unit": Param(str, "s", choices=tuple(TIME_UNITS), doc="unit of the time column"),
        "time_origin": Param(str, "absolute", choices=("absolute", "file"),
                             doc="'absolute': times are one clock (files in time order); 'file': each file's "
                             "clock starts at its own zero (files in name order, laid end to end)"),
        "gap_s": Param(float, 1.0, interval=(0.0, None), doc="with time_origin 'file': time between two files"),
        "columns": Param(list, [], items=str, doc="numeric columns to read (float64)"),
        "text_columns": Param(list, [], items=str, doc="columns read as text"),
        "delimiter": Param(str, ",", doc="the field delimiter (one character)"),
        "name_pattern": Param(str, "", doc="a regex with named groups matched against each file's name: "
                              "the groups are the file's meta fields ('' = none)"),
        "labels": Param(str, "", path=True, doc="a CSV of per-file fields: a 'file' column and one column per "
                        "field ('' = none)"),
        "topic": Param(str, "/table", doc="topic of the messages"),
        "batch": Param(int, 4096, interval=(1, None), doc="most rows in one batch"),
        "chunk": Param(int, 16, interval=(1, None), doc="batches per chunk handed to the pipeline"),
    }

    def validate(self) -> None:
        if not self.paths:
            raise ConfigError("paths", "a non-empty list of CSV files", self.paths)
        if len(self.delimiter) != 1:
            raise ConfigError("delimiter", "one character", self.delimiter)
        if self.name_pattern:
            try:
                re.compile(self.name_pattern)
            except re.error as exc:
                raise ConfigError("name_pattern", f"a regular expression ({exc})", self.name_pattern) from None

    def setup(self) -> None:
        self._pattern = re.compile(self.name_pattern) if self.name_pattern else None
        self._skip = 0
        self._reset()

    def _reset(self) -> None:
        self._order: list[str] = []  # the files, in replay order
        self._labels: dict[str, dict[str, str]] = {}
        self._errors: list[str] = []
        self._batches = 0
        self._rows = 0
        self._files_done = 0
        self._last_lt = -(2**63)
        self._end_of_file: int | None = None  # the last time of the files read so far

    # -- opening -------------------------------------------------------------------------------
    def open(self) -> None:
        self._reset()
        self._labels = read_labels(self.labels) if self.labels else {}
        firsts = []
        for p in self.paths:
            if not os.path.isfile(p):
                raise UserError(f"{p}: no such table file")
            firsts.append(self._first_time(p))
        if self.time_origin == "absolute":
            # files in time order (a file whose first time cannot be read goes first: its error is reported)
            order = sorted(range(len(self.paths)), key=lambda i: (firsts[i] is not None, firsts[i] or 0,
                                                                  self.paths[i]))
            self._order = [self.paths[i] for i in order]
        else:
            self._order = sorted(self.paths)  # each file's time offset: found while reading

    def _first_time(self, path: str) -> int | None:
        try:
            with open(path, newline="") as f:
                r = csv.reader(f, delimiter=self.delimiter)
                head = [h.strip() for h in next(r, [])]
                row = next((x for x in r if x), None)
            if row is None or self.time_column not in head:
                return None
            return int(_to_ns(np.array([row[head.index(self.time_column)]]), self.time_unit)[0])
        except (OSError, UnicodeDecodeError, ValueError, IndexError):
            return None

    def files(self) -> list[str]:
        """The files in the order they are replayed (after :meth:`open`)."""
        return list(self._order)

    # -- reading -------------------------------------------------------------------------------
    def _meta(self, path: str) -> dict[str, str]:
        name = os.path.basename(path)
        meta: dict[str, str] = {"file": name, "stem": Path(path).stem}
        if self._pattern is not None:
            m = self._pattern.search(name)
            if m is None:
                raise _FileError(f"{path}: the file name does not match name_pattern {self.name_pattern!r}")
            meta.update({k: v for k, v in m.groupdict().items() if v is not None})
        if self.labels:
            row = self._labels.get(name)
            if row is None:
                raise _FileError(f"{path}: no row for file {name!r} in the labels file {self.labels}")
            meta.update(row)
        return meta

    def _file(self, index: int, path: str) -> Iterator[TableBatch]:
        """The batches of one file; the last one has ``last`` (and ``error`` if reading stopped)."""
        prev: TableBatch | None = None
        try:
            meta = self._meta(path)
            for b in self._parse(index, path, meta):
                if prev is not None:
                    yield prev
                prev = b
        except _FileError as exc:
            self._errors.append(str(exc))
            lt = prev.log_time[-1:] if prev is not None else np.zeros(0, np.int64)
            if prev is not None:
                yield prev
            yield TableBatch(path, index, lt[:0], {}, {}, prev.meta if prev is not None else {}, last=True,
                             error=str(exc))
            return
        if prev is None:
            self._errors.append(f"{path}: no rows (expected a header row and at least one row of values)")
            yield TableBatch(path, index, np.zeros(0, np.int64), {}, {}, meta, last=True,
                             error=self._errors[-1])
            return
        prev.last = True
        yield prev

    def _parse(self, index: int, path: str, meta: dict[str, str]) -> Iterator[TableBatch]:
        try:
            f = open(path, newline="")  # noqa: SIM115 - closed below
        except OSError as exc:
            raise _FileError(f"{path}: cannot read ({exc.strerror or exc})") from None
        with f:
            try:
                header = [h.strip() for h in next(csv.reader([f.readline()], delimiter=self.delimiter), [])]
            except (csv.Error, UnicodeDecodeError) as exc:
                raise _FileError(f"{path}, line 1: not a CSV header ({exc})") from None
            where = {h: i for i, h in enumerate(header)}
            for c in [self.time_column, *self.columns, *self.text_columns]:
                if c not in where:
                    raise _FileError(f"{path}: no column {c!r} (expected a header naming it; columns: "
                                     f"{', '.join(header) or 'none'})")
            line = 2
            last_t: int | None = None
            offset: int | None = None
            while True:
                try:
                    chunk = list(itertools.islice(f, self.batch))
                except UnicodeDecodeError as exc:
                    raise _FileError(f"{path}, after line {line - 1}: not text ({exc})") from None
                if not chunk:
                    return
                first_line = line
                line += len(chunk)
                fast = self._fast(chunk, where, len(header))
                if fast is not None:
                    t = fast[0]
                    if self.time_origin == "file" and offset is None:
                        offset = self._file_offset(int(t[0]))
                    t = t + (offset or 0)
                    if not ((last_t is not None and t[0] < last_t) or np.any(np.diff(t) < 0)):
                        self._end_of_file = last_t = int(t[-1])
                        yield TableBatch(path, index, t, fast[1], fast[2], meta, first_line=first_line)
                        continue
                # the careful path (the csv module): quoting, blank lines, and the place of an error
                try:
                    rows = list(csv.reader(chunk, delimiter=self.delimiter))
                except csv.Error as exc:
                    raise _FileError(f"{path}, line {first_line}: not CSV ({exc})") from None
                lines = np.arange(first_line, first_line + len(rows))
                keep = [i for i, r in enumerate(rows) if r]
                if len(keep) < len(rows):
                    lines = lines[keep]
                    rows = [rows[i] for i in keep]
                    if not rows:
                        continue
                n = len(header)
                bad = next((i for i, r in enumerate(rows) if len(r) != n), None)
                if bad is not None:
                    raise _FileError(f"{path}, line {lines[bad]}: expected {n} fields ({', '.join(header)}); "
                                     f"got {len(rows[bad])}")
                arr = np.array(rows, dtype=str)
                try:
                    got = self._batch(index, path, meta, arr, where, lines, offset, last_t, first_line)
                except _FileError as exc:
                    if exc.keep:  # the rows before the bad one go on: the trial they belong to ends there
                        yield self._batch(index, path, meta, arr[:exc.keep], where, lines, offset, last_t,
                                          first_line)[0]
                    raise
                batch, offset = got
                last_t = int(batch.log_time[-1])
                yield batch

    def _fast(self, chunk: list[str], where: dict[str, int], fields: int
              ) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]] | None:
        """The chunk's times (ns, before any offset), numeric and text columns, parsed by numpy's
        ``loadtxt``; None when it is not that simple (a quote, a blank or ragged line, a value that
        does not parse): the csv module then reads it and names the place of an error."""
        text = "".join(chunk)
        if '"' in text:
            return None
        if np.any(np.char.count(np.asarray(chunk, dtype=str), self.delimiter) != fields - 1):
            return None

        def load(cols: list[str], dtype: Any) -> np.ndarray:
            return np.loadtxt(io.StringIO(text), delimiter=self.delimiter, usecols=[where[c] for c in cols],
                              dtype=dtype, ndmin=2, comments=None)

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                if self.time_unit == "ns":
                    t = load([self.time_column], np.int64)[:, 0]
                else:
                    t = _to_ns(load([self.time_column], str)[:, 0], self.time_unit)
                vals = load(list(self.columns), np.float64) if self.columns else np.zeros((t.size, 0))
                words = load(list(self.text_columns), str) if self.text_columns else np.zeros((t.size, 0), str)
        except (ValueError, UserWarning):
            return None
        if vals.shape[0] != t.size or words.shape[0] != t.size or not t.size:
            return None
        cols = {c: np.ascontiguousarray(vals[:, i]) for i, c in enumerate(self.columns)}
        return t, cols, {c: np.char.strip(words[:, i]) for i, c in enumerate(self.text_columns)}

    def _batch(self, index: int, path: str, meta: dict[str, str], arr: np.ndarray, where: dict[str, int],
               lines: np.ndarray, offset: int | None, last_t: int | None,
               first_line: int) -> tuple[TableBatch, int | None]:
        """One batch of text rows ``arr``, converted (and the file's time offset)."""
        t = self._convert(path, arr[:, where[self.time_column]], self.time_column, lines, time=True)
        if self.time_origin == "file":
            if offset is None:
                offset = self._file_offset(int(t[0]))
            t = t + offset
        if last_t is not None and t[0] < last_t or np.any(np.diff(t) < 0):
            d = np.flatnonzero(np.diff(np.concatenate([[last_t if last_t is not None else t[0]], t])) < 0)
            raise _FileError(f"{path}, line {lines[int(d[0])]}, column {self.time_column!r}: expected "
                             "times that do not go backwards; got a time before the previous row's",
                             keep=int(d[0]))
        cols = {c: self._convert(path, arr[:, where[c]], c, lines) for c in self.columns}
        text = {c: np.char.strip(arr[:, where[c]]) for c in self.text_columns}
        self._end_of_file = int(t[-1])
        return TableBatch(path, index, t, cols, text, meta, first_line=first_line), offset

    def _file_offset(self, first: int) -> int:
        """With ``time_origin = "file"``: the offset that starts this file ``gap_s`` after the last."""
        prev = self._end_of_file
        start = 0 if prev is None else prev + int(round(self.gap_s * 1e9))
        return start - first

    def _convert(self, path: str, values: np.ndarray, column: str, lines: np.ndarray, *,
                 time: bool = False) -> np.ndarray:
        try:
            return _to_ns(values, self.time_unit) if time else np.char.strip(values).astype(np.float64)
        except ValueError:
            pass
        for i, v in enumerate(values.tolist()):  # the error path only: find the first bad value
            try:
                _to_ns(np.array([v]), self.time_unit) if time else float(v)
            except ValueError:
                what = f"a time in {self.time_unit}" if time else "a number"
                raise _FileError(f"{path}, line {lines[i]}, column {column!r}: expected {what}; got {v!r}",
                                 keep=i) from None
        raise _FileError(f"{path}, column {column!r}: expected numbers")  # pragma: no cover - unreachable

    def chunks(self) -> Iterator[list[Message]]:
        if not self._order:
            self.open()
        self._end_of_file = None
        buf: list[Message] = []
        for index, path in enumerate(self._order):
            for b in self._file(index, path):
                self._batches += 1
                if self._batches <= self._skip:
                    continue
                self._rows += len(b)
                lt = int(b.log_time[-1]) if len(b) else max(self._last_lt, 0)
                self._last_lt = max(self._last_lt, lt)
                b.watermark = self._last_lt
                buf.append(Message(self.topic, self._last_lt, b))
                if len(buf) >= self.chunk:
                    yield buf
                    buf = []
            self._files_done += 1
        if buf:
            yield buf
        if self._errors:
            raise DataError(self.error_report())

    def error_report(self) -> str:
        """One line naming every file whose reading stopped ('' when none did)."""
        if not self._errors:
            return ""
        return (f"bad table input in {len(self._errors)} file(s) (the other files were read): "
                + "; ".join(self._errors))

    # -- state and reporting -----------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """The resume point: how many batches were emitted (batching is deterministic)."""
        return {"batches": max(self._batches, self._skip)}

    def restore(self, state: dict[str, Any]) -> None:
        if state:
            try:
                self._skip = int(state["batches"])
            except (KeyError, TypeError, ValueError):
                raise ValueError(f"table-source state needs an integer 'batches'; got {state!r}") from None

    def position(self) -> dict[str, Any]:
        return {"batches": self._batches, "log_time": self._last_lt}

    def stats(self) -> dict[str, Any]:
        return {"files": len(self._order), "files_read": self._files_done, "rows": self._rows,
                "batches": self._batches, "errors": list(self._errors)}


class _FileError(Exception):
    """Reading one file stopped (its message names the file and place); ``keep`` rows of the
    batch being read came before the bad one."""

    def __init__(self, text: str, keep: int = 0):
        super().__init__(text)
        self.keep = keep
