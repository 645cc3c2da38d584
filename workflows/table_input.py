"""Tables (CSV files of force and position) as input of ``estimate`` and ``inspect``.

A table profile (a robot profile with a ``[table]`` section, ``docs/TABLES.md``) says which
columns hold the time, force and position, their units, and where trials and labels come from.
:func:`table_files` turns the paths given (folders, globs, files) into the CSV files to read;
:func:`wire_table` rewrites a recording pipeline (``source`` -> ``decode`` -> ...) for them:
``table-source`` -> ``table-haptics`` -> ``decode`` -> the rest unchanged.
:func:`inspect_tables` lists the files, their columns and which the profile uses.
"""

from __future__ import annotations

import glob
import os
from pathlib import Path
from typing import Any

from streamosr.errors import UserError
from streamosr.io.table import file_header
from streamosr_haptics.operators.table_profile import (
    TableProfile,
    is_table_profile,
    parse_table_profile,
)

__all__ = ["format_table_report", "inspect_tables", "is_table_profile", "profile_of", "table_files",
           "wire_table", "with_options"]


def profile_of(table: dict[str, Any], path: str | None) -> TableProfile:
    """The table profile of a profile file's table; errors name the file."""
    try:
        return parse_table_profile(table)
    except UserError as exc:
        raise UserError(f"{path}: {exc}" if path else str(exc)) from None


def table_files(paths: list[str], prof: TableProfile) -> list[str]:
    """The CSV files of ``paths``: a folder stands for its files matching ``table.files``, a glob
    for its matches, a file for itself; in name order, each once."""
    out: list[str] = []
    for p in paths:
        if os.path.isdir(p):
            found = sorted(glob.glob(os.path.join(glob.escape(p), prof.files)))
            if not found:
                raise UserError(f"{p}: a folder with no file matching {prof.files!r} (the table profile's "
                                "table.files); streamosr reads the CSV files a table profile describes")
            out += found
        elif os.path.isfile(p):
            out.append(p)
        elif glob.has_magic(p):
            found = sorted(glob.glob(p))
            if not found:
                raise UserError(f"{p}: no file matches this pattern")
            out += found
        else:
            raise UserError(f"{p}: no such file or folder")
    return [f for f in dict.fromkeys(out) if os.path.isfile(f)]


def _relative(path: str, profile_path: str | None) -> str:
    """A path written in a profile: relative to the profile's folder."""
    if not path or os.path.isabs(path) or not profile_path:
        return path
    return str(Path(profile_path).resolve().parent / path)


def with_options(table: dict[str, Any], *, trials: str | None = None, labels: str | None = None,
                 profile_path: str | None = None) -> dict[str, Any]:
    """The profile table with the command's options: ``--trials auto`` finds the trials from the
    signals (``markers`` is for recordings and bags: tables have no trial events); ``--labels`` is
    the labels CSV of the files (with ``trials.per = "auto"``: the trial finder's intervals)."""
    if trials == "markers":
        raise UserError(f"--trials markers: tables have no trial events; their trials come from the table "
                        f"profile{' ' + profile_path if profile_path else ''} (trials.per: file, column or auto)")
    tr = dict(table.get("trials", {})) if isinstance(table.get("trials", {}), dict) else table["trials"]
    if trials == "auto":
        tr["per"] = "auto"
    if labels and tr.get("per") != "auto":
        tr["labels"] = os.path.abspath(labels)
    return {**table, "trials": tr}


def wire_table(p: Any, files: list[str], table: dict[str, Any], *, profile_path: str | None = None,
               intervals: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """Rewrite pipeline ``p`` (steps ``source`` and ``decode``) to read the table ``files``
    (``intervals``: the labels of the trials found with ``trials.per = "auto"``).
    Returns what was chosen (columns, trials) for the command's report.
    """
    prof = profile_of(table, profile_path)
    for step in ("source", "decode"):
        if step not in p.steps:
            raise UserError(f"the pipeline needs a step named {step!r} to read tables")
    label_file = _relative(prof.trials.labels, profile_path)
    p.replace("source", "table-source", paths=list(files), time_column=prof.time_column,
              time_unit=prof.time_unit, time_origin=prof.time_origin, gap_s=prof.gap_s,
              columns=prof.numeric_columns(), text_columns=prof.text_columns(), delimiter=prof.delimiter,
              name_pattern=prof.trials.pattern, labels=label_file)
    if p.steps["decode"].inputs != ["source"]:
        raise UserError(f"the pipeline's 'decode' step must read 'source' alone to read tables; it reads "
                        f"{p.steps['decode'].inputs}")
    find: dict[str, Any] = {"intervals": intervals} if intervals else {}
    session = prof.trials.session or (Path(files[0]).resolve().parent.name if files else "table")
    p.insert_before("decode", "adapt", "table-haptics", profile=table, session=session, find_trials=find)
    return {"profile": profile_path or "(table profile)", "files": len(files), "columns": prof.used(),
            "trials": prof.trials.per, "force_estimated": prof.force.estimated}


def inspect_tables(files: list[str], prof: TableProfile) -> dict[str, Any]:
    """Per file: its columns and which the profile uses (and the ones it needs but lacks)."""
    used = prof.used()
    rows = []
    for f in files:
        cols = file_header(f, prof.delimiter)
        rows.append({"file": f, "columns": cols, "used": {c: used[c] for c in cols if c in used},
                     "missing": [c for c in used if c not in cols]})
    bad = [r for r in rows if r["missing"]]
    return {"files": rows, "used": used, "ok": not bad, "trials": prof.trials.per,
            "force_estimated": prof.force.estimated,
            "damage_report": "; ".join(f"{r['file']}: no column {', '.join(map(repr, r['missing']))} (the table "
                                       "profile uses it)" for r in bad), "run_error": ""}


def format_table_report(r: dict[str, Any]) -> str:
    """The report of :func:`inspect_tables` as text."""
    lines = [f"{len(r['files'])} table file(s); trials: {r['trials']}; force "
             f"{'estimated (offset and drift compensated)' if r['force_estimated'] else 'measured'}",
             "used columns: " + ", ".join(f"{c} = {what}" for c, what in r["used"].items())]
    for f in r["files"]:
        cols = ", ".join(f"{c} [{f['used'][c]}]" if c in f["used"] else c for c in f["columns"])
        lines.append(f"  {f['file']}: {cols}" + (f"; MISSING {', '.join(f['missing'])}" if f["missing"] else ""))
    return "\n".join(lines)
