"""``streamosr decisions RESULTS.mcap``: what the recogniser decided, one row per exploration.

Reads the results file of ``streamosr replay`` or ``streamosr live --out`` (several files are
listed one after the other) and prints a table of every exploration: the robot (or the session
when the file names no robot), when it ended (seconds from the first trial's start), the object (when the recording names it), the
label given, known or novel, the cluster of a novel one, the score ln p(x|Y) and whether the row
was valid (an invalid one is rejected, with the reason). ``--csv`` prints the same rows as CSV,
``--json`` as JSON; both add the log time in nanoseconds.

    streamosr decisions results.mcap
    streamosr decisions results.mcap --csv > decisions.csv

>>> rows = [{"robot": "arm-1", "t_s": 12.0, "object": "", "label": "sponge", "decision": "known",
...          "cluster": None, "score": -2.25, "valid": "valid"}]
>>> print(format_table(rows))
robot  t (s)  object  label   decision  cluster  score  valid / reason
arm-1  12.0           sponge  known              -2.25  valid
>>> summary_line(rows)
'1 exploration: 1 known (sponge 1), 0 novel, 0 rejected'
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from collections import Counter
from datetime import UTC, datetime
from typing import Any

from streamosr.cli import add_common, emit_json
from streamosr.errors import DataError, UserError

__all__ = ["COLUMNS", "add_parser", "format_table", "read_decisions", "summary_line"]

#: the columns of ``--csv`` (and the keys of ``--json``), in order
COLUMNS = ("robot", "session", "index", "log_time_ns", "time_utc", "t_s", "object", "label", "decision",
           "cluster", "score", "valid")
_TOPICS = ["/decisions", "/recognition/rejected"]
_SHOWN = (("robot", "robot"), ("t_s", "t (s)"), ("object", "object"), ("label", "label"),
          ("decision", "decision"), ("cluster", "cluster"), ("score", "score"), ("valid", "valid / reason"))


def read_decisions(path: str) -> list[dict[str, Any]]:
    """Every decided or rejected exploration of a results MCAP, in the order they ended."""
    from mcap.reader import make_reader

    robot = ""
    rows: list[dict[str, Any]] = []
    first: int | None = None
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            for _, channel, message in reader.iter_messages(topics=_TOPICS, log_time_order=True):
                doc = json.loads(message.data)
                rows.append(_row(channel.topic, message.log_time, doc))
            try:
                summary = reader.get_summary()
                if summary is not None and summary.statistics is not None:
                    first = summary.statistics.message_start_time
                for md in reader.iter_metadata():
                    if md.name == "streamosr":
                        robot = md.metadata.get("robot", "") or robot
            except Exception:  # a file cut short has no summary: times from its first decision
                pass
            for _, _, message in reader.iter_messages(topics=["/trial/end"], log_time_order=True):
                start = json.loads(message.data).get("start_ns")  # the first trial's start
                if isinstance(start, int) and (first is None or start < first):
                    first = start
                break
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise DataError(f"{path}: a results file with an unreadable decision ({type(exc).__name__}: {exc})") from None
    except Exception as exc:
        raise UserError(f"{path}: not a results MCAP ({type(exc).__name__}: {exc}); give what "
                        "`streamosr replay --out` or `streamosr live --out` writes") from None
    for r in rows:
        r["robot"] = robot or r["session"]
        r["t_s"] = round((r["log_time_ns"] - (first if first is not None else rows[0]["log_time_ns"])) / 1e9, 3)
    return rows


def _row(topic: str, log_time: int, d: dict[str, Any]) -> dict[str, Any]:
    rejected = topic == "/recognition/rejected"
    cluster = d.get("cluster", -1)
    return {
        "robot": "",
        "session": str(d.get("session") or ""),
        "index": int(d.get("index", -1)),
        "log_time_ns": int(log_time),
        "time_utc": datetime.fromtimestamp(log_time / 1e9, UTC).isoformat(timespec="milliseconds"),
        "t_s": 0.0,
        "object": str((d.get("object") if rejected else d.get("true_label")) or ""),
        "label": "" if rejected else str(d.get("label", "")),
        "decision": "rejected" if rejected else ("known" if d.get("known") else "novel"),
        "cluster": None if rejected or cluster is None or int(cluster) < 0 else int(cluster),
        "score": None if d.get("score") is None else float(d["score"]),
        "valid": str(d.get("reason") or "invalid") if rejected else "valid",
    }


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.1f}" if abs(v) >= 1000 else f"{v:.3g}" if abs(v) < 0.01 and v else f"{v:.2f}"
    return str(v)


def format_table(rows: list[dict[str, Any]]) -> str:
    """The rows as an aligned text table (the columns a person reads)."""
    cells = [[head for _, head in _SHOWN]]
    for r in rows:
        cells.append([f"{r[k]:.1f}" if k == "t_s" else _cell(r[k]) for k, _ in _SHOWN])
    widths = [max(len(c[i]) for c in cells) for i in range(len(_SHOWN))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(line, widths)).rstrip() for line in cells)


def summary_line(rows: list[dict[str, Any]]) -> str:
    """One line: how many explorations, how many known (per label), novel (in how many clusters), rejected."""
    known = Counter(r["label"] for r in rows if r["decision"] == "known")
    novel = [r for r in rows if r["decision"] == "novel"]
    clusters = {r["cluster"] for r in novel if r["cluster"] is not None}
    n = len(rows)
    text = f"{n} exploration{'' if n == 1 else 's'}: {sum(known.values())} known"
    if known:
        text += " (" + ", ".join(f"{k} {v}" for k, v in sorted(known.items(), key=lambda kv: (-kv[1], kv[0]))) + ")"
    text += f", {len(novel)} novel"
    if novel:
        text += f" in {len(clusters)} cluster{'' if len(clusters) == 1 else 's'}"
    return text + f", {sum(r['decision'] == 'rejected' for r in rows)} rejected"


def to_csv(rows: list[dict[str, Any]]) -> str:
    """The rows as CSV with :data:`COLUMNS`."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(COLUMNS), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: "" if r[k] is None else r[k] for k in COLUMNS})
    return buf.getvalue()


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("decisions", help="what the recogniser decided: one row per exploration of a results file",
                       description=__doc__.split("\n\n", 1)[1].split("\n>>>")[0] if __doc__ else None,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", nargs="+", metavar="RESULTS.mcap",
                   help="results file(s) of `streamosr replay` or `streamosr live --out`")
    p.add_argument("--csv", action="store_true", help="print the rows as CSV on stdout")
    add_common(p)
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    if args.csv and args.json:
        raise UserError("--csv and --json: choose one")
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.inputs import classify

    rows: list[dict[str, Any]] = []
    for path in args.results:
        kind, found = classify(path)
        if kind != "results":
            what = found if found.startswith("not a bag") else f"{path}: {found}"  # that one names the path
            raise UserError(f"{what}; `streamosr decisions` reads a results file (what "
                            "`streamosr replay --out` or `streamosr live --out` writes)")
        rows += read_decisions(path)
    if args.json:
        emit_json(rows)
    elif args.csv:
        sys.stdout.write(to_csv(rows))
    else:
        print(format_table(rows))
        print(summary_line(rows))
    return 0
