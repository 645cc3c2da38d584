r"""Table profiles: how the columns of CSV files map to the sensor streams and the trials.

A table profile is a TOML table (``docs/TABLES.md``, ``examples/profiles/table.toml``) with a
``[table]`` section; it is parsed and validated here (errors name the key, what was expected and
what came).

>>> p = parse_table_profile({"table": {"time": {"column": "t", "unit": "ms"}},
...                          "force": {"normal": {"column": "fz", "unit": "mN"}, "tangential": {"column": "fx"}},
...                          "position": {"normal": {"column": "z", "unit": "mm"}, "tangential": {"column": "x"}},
...                          "trials": {"pattern": r"_(?P<primitive>tap|indent|slide)\.csv$"}})
>>> p.time_unit, p.force.normal.scale, p.position.normal.scale, p.trials.per
('ms', 0.001, 0.001, 'file')
>>> parse_table_profile({"table": {"time": {"column": "t"}}, "trials": {"per": "auto"},
...                      "force": {"normal": {"column": "fz", "unit": "lbf"}}})
Traceback (most recent call last):
...
streamosr.errors.UserError: table profile: force.normal.unit must be one of 'N', 'mN', 'kN'; got 'lbf'
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

from streamosr.errors import UserError

__all__ = ["FORCE_UNITS", "POSITION_UNITS", "Column", "TableProfile", "TableStreams", "TableTrials",
           "is_table_profile", "parse_table_profile"]

#: the value of one unit in N (force) and m (position)
FORCE_UNITS = {"N": 1.0, "mN": 1e-3, "kN": 1e3}
POSITION_UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "cm": 1e-2}
#: the units of the time column (``table-source``'s ``time_unit``)
TIME_UNITS = ("s", "ms", "us", "ns")
#: the fields a file name pattern or a labels CSV may give
LABEL_FIELDS = ("object", "primitive", "repetition", "session")

_TOP = {"table", "name", "session", "object", "force", "position", "trials"}
_TABLE = {"files", "delimiter", "time"}
_TIME = {"column", "unit", "origin", "gap_s"}
_STREAM = {"normal", "tangential", "estimated"}
_AXIS = {"column", "unit", "sign"}
_TRIALS = {"per", "column", "value_pattern", "pattern", "labels", "session", "object"}


@dataclass(frozen=True)
class Column:
    """One axis: ``value = sign * scale * row[column]`` (``scale``: the unit in N or m)."""

    column: str
    scale: float = 1.0
    sign: float = 1.0


@dataclass(frozen=True)
class TableStreams:
    normal: Column
    tangential: Column
    estimated: bool = False


@dataclass(frozen=True)
class TableTrials:
    """Where trials come from: a trial per ``file``, runs of a ``column``'s value, or ``auto``."""

    per: str = "file"
    column: str = ""
    value_pattern: str = ""
    pattern: str = ""  # regex with named groups matched against each file's name
    labels: str = ""  # CSV: file, object[, primitive, repetition, session]
    session: str = ""
    object: str = ""


@dataclass(frozen=True)
class TableProfile:
    time_column: str
    time_unit: str
    force: TableStreams
    position: TableStreams
    trials: TableTrials = TableTrials()
    time_origin: str = "absolute"
    gap_s: float = 1.0
    files: str = "*.csv"
    delimiter: str = ","
    name: str = ""
    extra: dict[str, Any] = field(default_factory=dict, compare=False)

    def numeric_columns(self) -> list[str]:
        """The columns read as numbers (besides the time), each once."""
        cols = [self.force.normal.column, self.force.tangential.column,
                self.position.normal.column, self.position.tangential.column]
        return list(dict.fromkeys(cols))

    def text_columns(self) -> list[str]:
        return [self.trials.column] if self.trials.per == "column" else []

    def used(self) -> dict[str, str]:
        """column -> what it is used for."""
        out = {self.time_column: f"time ({self.time_unit})"}
        for kind in ("force", "position"):
            s: TableStreams = getattr(self, kind)
            for ax in ("normal", "tangential"):
                c: Column = getattr(s, ax)
                out.setdefault(c.column, f"{kind}.{ax}")
        if self.trials.per == "column":
            out[self.trials.column] = "trials"
        return out


def _bad(key: str, expected: str, got: Any) -> UserError:
    return UserError(f"table profile: {key} must be {expected}; got {got!r}")


def _unknown(t: dict[str, Any], known: set[str], where: str) -> None:
    extra = sorted(set(t) - known)
    if extra:
        raise UserError(f"table profile: unknown key {where + extra[0]!r} (known: {', '.join(sorted(known))})")


def _table(t: Any, key: str) -> dict[str, Any]:
    if not isinstance(t, dict):
        raise _bad(key, "a table", t)
    return t


def _str(t: dict[str, Any], k: str, where: str, default: str | None = None,
         choices: tuple[str, ...] = ()) -> str:
    if k not in t and default is None:
        raise UserError(f"table profile: {where + k} is needed" + (f" (one of {', '.join(map(repr, choices))})"
                                                                   if choices else ""))
    v = t.get(k, default)
    if not isinstance(v, str) or (choices and v not in choices):
        raise _bad(where + k, "one of " + ", ".join(repr(c) for c in choices) if choices else "a string", v)
    return v


def _axis(t: Any, where: str, units: dict[str, float], default_unit: str) -> Column:
    t = _table(t, where.rstrip("."))
    _unknown(t, _AXIS, where)
    col = _str(t, "column", where)
    if not col:
        raise _bad(where + "column", "a column name", col)
    unit = _str(t, "unit", where, default_unit, tuple(units))
    sign = t.get("sign", 1)
    if sign not in (1, -1) or isinstance(sign, bool):
        raise _bad(where + "sign", "1 or -1", sign)
    return Column(col, units[unit], float(sign))


def _streams(t: Any, kind: str, units: dict[str, float], default_unit: str) -> TableStreams:
    t = _table(t, kind)
    _unknown(t, _STREAM, kind + ".")
    est = t.get("estimated", False)
    if not isinstance(est, bool):
        raise _bad(f"{kind}.estimated", "true or false", est)
    if est and kind != "force":
        raise _bad(f"{kind}.estimated", "left out (only force can be estimated)", est)
    axes = []
    for ax in ("normal", "tangential"):
        if ax not in t:
            raise UserError(f"table profile: {kind}.{ax} is needed (a table: column, unit, sign)")
        axes.append(_axis(t[ax], f"{kind}.{ax}.", units, default_unit))
    return TableStreams(axes[0], axes[1], est)


def _regex(v: str, key: str) -> str:
    if v:
        try:
            groups = set(re.compile(v).groupindex)
        except re.error as exc:
            raise _bad(key, f"a regular expression ({exc})", v) from None
        if not groups:
            raise _bad(key, f"a regular expression with named groups ({', '.join(LABEL_FIELDS)})", v)
    return v


def is_table_profile(table: dict[str, Any]) -> bool:
    """Whether a profile table is a table profile (it has a ``[table]`` section)."""
    return isinstance(table, dict) and "table" in table


def parse_table_profile(table: dict[str, Any]) -> TableProfile:
    """The table profile of a TOML table; errors name the key."""
    table = _table(table, "(top level)")
    _unknown(table, _TOP, "")
    tab = _table(table.get("table"), "table")
    _unknown(tab, _TABLE, "table.")
    time = _table(tab.get("time", {}), "table.time")
    _unknown(time, _TIME, "table.time.")
    gap = time.get("gap_s", 1.0)
    if isinstance(gap, bool) or not isinstance(gap, (int, float)) or gap < 0:
        raise _bad("table.time.gap_s", "a number >= 0", gap)
    delim = _str(tab, "delimiter", "table.", ",")
    if len(delim) != 1:
        raise _bad("table.delimiter", "one character", delim)
    tr = _table(table.get("trials", {}), "trials")
    _unknown(tr, _TRIALS, "trials.")
    per = _str(tr, "per", "trials.", "column" if "column" in tr else "file", ("file", "column", "auto"))
    column = _str(tr, "column", "trials.", "")
    if per == "column" and not column:
        raise UserError("table profile: trials.column is needed with trials.per = \"column\" "
                        "(the column naming each row's primitive or trial)")
    pattern = _regex(_str(tr, "pattern", "trials.", ""), "trials.pattern")
    if per == "file" and not tr.get("labels") and "primitive" not in re.compile(pattern).groupindex:
        raise UserError("table profile: with a trial per file, each file's primitive comes from its name or a "
                        "labels CSV: give trials.pattern a (?P<primitive>...) group, or trials.labels")
    trials = TableTrials(per, column, _regex(_str(tr, "value_pattern", "trials.", ""), "trials.value_pattern"),
                         pattern,
                         _str(tr, "labels", "trials.", ""),
                         _str(tr, "session", "trials.", _str(table, "session", "", "")),
                         _str(tr, "object", "trials.", _str(table, "object", "", "")))
    return TableProfile(
        time_column=_str(time, "column", "table.time."),
        time_unit=_str(time, "unit", "table.time.", "s", tuple(TIME_UNITS)),
        force=_streams(table.get("force", {}), "force", FORCE_UNITS, "N"),
        position=_streams(table.get("position", {}), "position", POSITION_UNITS, "m"),
        trials=trials,
        time_origin=_str(time, "origin", "table.time.", "absolute", ("absolute", "file")),
        gap_s=float(gap),
        files=_str(tab, "files", "table.", "*.csv"),
        delimiter=delim,
        name=_str(table, "name", "", ""),
    )
