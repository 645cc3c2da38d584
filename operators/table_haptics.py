r"""Tables to the decoder's input: the ``table-haptics`` adapter.

Consumes the table batches of ``table-source`` (``TableBatch``: numpy columns of one file's rows) and emits, through
a table profile (:mod:`streamosr_haptics.operators.table_profile`), exactly what ``sensor-decoder``
reads from a recording (``recordings/FORMAT.md``): force and position batches (``normal`` /
``tangential`` = sign x unit x the profile's column, in N and m, stamped by the table's time
column) and trial events, in stamp order (:class:`~streamosr_haptics.operators.stamp_merge.StampMerger`).

Trials: one per file (``trials.per = "file"``: from the file's first row, less one sample period,
to its last), or one per run of rows with the same value in ``trials.column`` (a primitive's name,
or a value ``trials.value_pattern`` reads; an empty value is no trial), or found from the signals
(``"auto"``: a :class:`~streamosr_haptics.operators.trial_finder.TrialFinderOperator` inside). A
trial's object, primitive, repetition and session come from the file's labels (its name's pattern
or the labels CSV: the batch's ``meta``), else the profile's ``trials.object`` / ``trials.session``;
without a repetition the trials of one object and primitive are numbered in order. A file whose
reading stopped (its last batch's ``error``) ends its open trial as aborted, with that reason.

>>> import numpy as np
>>> from streamosr_haptics.operators.example_inputs import TableRows
>>> from streamosr.message import Message
>>> from streamosr.operator import collect
>>> prof = {"table": {"time": {"column": "t"}}, "trials": {"pattern": r"_(?P<primitive>[a-z]+)\.csv$"},
...         "force": {"normal": {"column": "fz"}, "tangential": {"column": "fx"}},
...         "position": {"normal": {"column": "z", "unit": "mm"}, "tangential": {"column": "x", "unit": "mm"}}}
>>> t = np.arange(1, 4, dtype=np.int64) * 1_000_000
>>> cols = {c: np.ones(3) for c in ("fz", "fx", "z", "x")}
>>> b = TableRows("a.csv", 0, t, cols, {}, {"object": "cup", "primitive": "tap"}, last=True)
>>> [m.topic for m in collect(TableHapticsOperator(profile=prof), [Message("/table", 3_000_000, b)])]
['/haptics/trial', '/haptics/force', '/haptics/position', '/haptics/trial']
"""

from __future__ import annotations

import json
import re
from collections import Counter
from typing import Any

import numpy as np

from streamosr.errors import ConfigError, DataError
from streamosr.message import Message
from streamosr.operator import Emit, Operator, Param
from streamosr_haptics.operators.messages import PRIMITIVES
from streamosr_haptics.operators.stamp_merge import StampMerger
from streamosr_haptics.operators.table_profile import TableProfile, parse_table_profile
from streamosr_haptics.operators.trial_finder import TrialFinderOperator, through_finder

__all__ = ["TableHapticsOperator"]

_IDLE = {"", "idle", "none", "-", "nan"}


class TableHapticsOperator(Operator):
    """Map table rows (force, position, time columns) to recording records and trial events."""

    name = "table-haptics"
    params = {
        "profile": Param(dict, doc="the table profile (docs/TABLES.md)"),
        "session": Param(str, "table", doc="the session of trials whose labels and profile name none"),
        "prefix": Param(str, "", doc="prefix of the output topics"),
        "find_trials": Param(dict, {}, doc="settings of the trial finder with trials.per = 'auto' (trial-finder)"),
    }

    def validate(self) -> None:
        parse_table_profile(self.profile)

    def setup(self) -> None:
        self._p: TableProfile = parse_table_profile(self.profile)
        self._value_re = re.compile(self._p.trials.value_pattern) if self._p.trials.value_pattern else None
        self._finder: TrialFinderOperator | None = None
        if self._p.trials.per == "auto":
            settings = {"prefix": self.prefix, "session": self._p.trials.session or self.session,
                        "object": self._p.trials.object, **self.find_trials}
            try:
                self._finder = TrialFinderOperator(**settings)
            except ConfigError as exc:
                raise ConfigError(f"find_trials.{exc.setting}", exc.expected, exc.got) from None
        self._reset()

    def _reset(self) -> None:
        self._merger = StampMerger(("force", "position"), prefix=self.prefix)
        self._file = -1
        self._open: dict[str, Any] | None = None  # the open trial: its start event fields and value
        self._last_stamp = -1
        self._reps: Counter = Counter()
        self._c: Counter = Counter()
        self._errors: list[str] = []

    # -- data path ---------------------------------------------------------------------------
    def process(self, msg: Message, emit: Emit) -> None:
        b = msg.payload
        if not hasattr(b, "meta") or not hasattr(b, "columns"):
            self._c["skipped_messages"] += 1
            return
        if b.file_index != self._file:
            self._close("ok", "")  # a file without a last batch (never from table-source)
            self._file = b.file_index
            self._c["files"] += 1
        if len(b):
            self._rows(b)
        if b.last:
            if b.error:
                self._close("aborted", b.error)
                self._c["files_stopped"] += 1
            else:
                self._close("ok", "")
        self._merger.drain(through_finder(self._finder, emit))

    def _rows(self, b: Any) -> None:
        p = self._p
        cols = b.columns()
        t = np.asarray(b.log_time, np.int64)
        vals = {}
        for kind in ("force", "position"):
            s = getattr(p, kind)
            vals[kind] = [s.normal.sign * s.normal.scale * cols[s.normal.column],
                          s.tangential.sign * s.tangential.scale * cols[s.tangential.column]]
        if p.trials.per == "file" and self._open is None:
            self._start(b, t, 0, None)
        elif p.trials.per == "column":
            self._runs(b, t)
        for kind, v in vals.items():
            self._merger.add_samples(kind, t, v)
        self._c["rows"] += int(t.size)
        self._last_stamp = int(t[-1])

    def _runs(self, b: Any, t: np.ndarray) -> None:
        """Trial events at the changes of the trial column's value (batch boundaries included)."""
        v = b.text[self._p.trials.column]
        prev = self._open["value"] if self._open is not None else None
        change = np.flatnonzero(v[1:] != v[:-1]) + 1
        starts = [0, *change.tolist()]
        for i, a in enumerate(starts):
            value = str(v[a])
            if i == 0 and self._open is not None and value == prev:
                continue  # the open trial goes on
            if self._open is not None:
                self._end(int(t[a - 1]) if a > 0 else self._last_stamp, "ok", "")
            if value.lower() not in _IDLE:
                self._start(b, t, a, value)

    def _labels(self, b: Any, value: str | None) -> dict[str, Any] | None:
        """The trial's identity (object, primitive, repetition, session), or None (an error noted)."""
        p = self._p
        meta = dict(b.meta)
        if value is not None:
            if value in PRIMITIVES:
                meta["primitive"] = value
            elif self._value_re is not None and (m := self._value_re.search(value)) is not None:
                meta.update({k: x for k, x in m.groupdict().items() if x is not None})
            else:
                self._note(f"{b.file}: column {p.trials.column!r}: expected one of {', '.join(PRIMITIVES)}"
                           f"{' or a value trials.value_pattern matches' if self._value_re else ''}; got {value!r}")
                return None
        prim = meta.get("primitive", "")
        if prim not in PRIMITIVES:
            self._note(f"{b.file}: no primitive for its trial (expected one of {', '.join(PRIMITIVES)} from the "
                       f"file name's pattern, the labels file or the trial column; got {prim!r})")
            return None
        session = meta.get("session") or p.trials.session or self.session
        obj = meta.get("object") or p.trials.object
        rep = meta.get("repetition", "")
        if rep:
            try:
                r = int(rep)
            except ValueError:
                self._note(f"{b.file}: repetition must be an integer >= 0; got {rep!r}")
                return None
        else:
            r = self._reps[(session, obj, prim)]
        self._reps[(session, obj, prim)] = max(self._reps[(session, obj, prim)], r + 1)
        return {"session": session, "object": obj, "primitive": prim, "repetition": r,
                "trial_id": f"{session}/{obj}/{prim}/{r}"}

    def _start(self, b: Any, t: np.ndarray, a: int, value: str | None) -> None:
        ident = self._labels(b, value)
        if ident is None:
            self._open = {"value": value, "ident": None}
            return
        dt = int(t[a + 1] - t[a]) if a + 1 < t.size else 1_000_000
        stamp = int(t[a]) - max(dt, 1)  # one sample period before the first sample, as a recording's
        if stamp <= self._last_stamp:
            stamp = int(t[a])
        self._merger.add_event(stamp, "start", json.dumps({"event": "start", "stamp_ns": stamp, **ident}).encode())
        self._open = {"value": value, "ident": ident}
        self._c["trials"] += 1

    def _end(self, stamp: int, status: str, reason: str) -> None:
        op, self._open = self._open, None
        if op is None or op["ident"] is None:
            return
        ev = {"event": "end", "stamp_ns": stamp, "status": status, **op["ident"]}
        if reason:
            ev["reason"] = reason
            self._c["trials_aborted"] += 1
        self._merger.add_event(stamp, "end", json.dumps(ev).encode())

    def _close(self, status: str, reason: str) -> None:
        if self._open is not None:
            self._end(self._last_stamp, status, reason)
        self._open = None

    def _note(self, text: str) -> None:
        self._c["unlabelled_trials"] += 1
        if text not in self._errors:
            self._errors.append(text)

    def flush(self, emit: Emit) -> None:
        self._close("ok", "")
        self._merger.drain(through_finder(self._finder, emit), final=True)
        if self._finder is not None:
            self._finder.flush(emit)
        if self._errors:
            raise DataError(f"table labels: {len(self._errors)} problem(s) (those trials were left out): "
                            + "; ".join(self._errors))

    # -- state and reporting -----------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        return {"merger": self._merger.to_state(), "file": self._file, "open": json.dumps(self._open),
                "last": self._last_stamp, "reps": json.dumps([[list(k), v] for k, v in self._reps.items()]),
                "counts": dict(self._c), "errors": list(self._errors),
                "finder": self._finder.snapshot() if self._finder is not None else {}}

    def restore(self, state: dict[str, Any]) -> None:
        if not state:
            return
        self._reset()
        self._merger = StampMerger.from_state(state["merger"], ("force", "position"), prefix=self.prefix)
        self._file = int(state["file"])
        self._open = json.loads(state["open"])
        self._last_stamp = int(state["last"])
        self._reps = Counter({tuple(k): int(v) for k, v in json.loads(state["reps"])})
        self._c = Counter(state["counts"])
        self._errors = list(state["errors"])
        if self._finder is not None and state["finder"]:
            self._finder.restore(state["finder"])

    def stats(self) -> dict[str, Any]:
        return {**dict(self._c), "samples_out": dict(self._merger.emitted_samples),
                "events_out": self._merger.emitted_events, "problems": list(self._errors),
                **({"trial_finder": self._finder.stats()} if self._finder is not None else {})}

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        """Two small trial files as table-source delivers them (batches of 300 rows)."""
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.testing import Case
        from streamosr_haptics.operators.example_inputs import TABLE_PROFILE, table_messages

        return Case({"profile": TABLE_PROFILE}, table_messages())
