"""``streamosr split FEATURES.csv --hold-out sponge,mug``: a training set without some objects.

The recogniser knows the objects it was trained on; every other object should come out novel.
To see that on your own objects, hold some of them out of training: this writes the rows of
the other objects to ``--out`` (the training set: give it to ``replay --train-features`` or
``live --train-features``) and, with ``--held-out FILE``, the rows held out. Rows are copied
as they are (every column, invalid rows included). ``--known`` names the objects to keep
instead.

    streamosr split features.csv --hold-out sponge,ceramic_mug --out known.csv
    streamosr split features.csv --known wooden_block,rubber_ball,foam_block --out known.csv
"""

from __future__ import annotations

import argparse
import csv
import io
from collections import Counter
from typing import Any

from streamosr.cli import add_command, add_common, check_outputs, emit_json
from streamosr.errors import UserError

__all__ = ["add_parser", "split_features"]


def _names(text: str | None, option: str) -> list[str]:
    names = [n.strip() for n in (text or "").split(",") if n.strip()]
    if text is not None and not names:
        raise UserError(f"{option}: expected object names separated by commas, e.g. sponge,ceramic_mug; got {text!r}")
    return names


def split_features(path: str, *, hold_out: list[str] | None = None, known: list[str] | None = None
                   ) -> tuple[list[str], list[dict[str, str]], list[dict[str, str]]]:
    """(the CSV's columns, the rows kept, the rows held out) of a features CSV.

    >>> import os, tempfile
    >>> p = os.path.join(tempfile.mkdtemp(), "f.csv")
    >>> _ = open(p, "w").write("object,repetition,valid\\nmug,0,True\\ncup,0,True\\nbox,0,True\\n")
    >>> cols, kept, held = split_features(p, hold_out=["mug"])
    >>> [r["object"] for r in kept], [r["object"] for r in held]
    (['cup', 'box'], ['mug'])
    >>> split_features(p, hold_out=["pan"])
    Traceback (most recent call last):
    ...
    streamosr.errors.UserError: --hold-out pan: not an object of ...f.csv (its objects: box, cup, mug)
    """
    if bool(hold_out) == bool(known):
        raise UserError("give the objects to hold out (--hold-out A,B) or to keep (--known A,B), one of the two")
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            columns = list(reader.fieldnames or [])
            rows = list(reader)
    except FileNotFoundError:
        raise UserError(f"{path}: no such features CSV") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise UserError(f"{path}: cannot read it as a features CSV ({exc})") from None
    if "object" not in columns:
        raise UserError(f"{path}: no 'object' column (columns: {', '.join(columns) or 'none'}); expected what "
                        "`streamosr estimate` writes")
    objects = sorted({r["object"] for r in rows})
    option, names = ("--hold-out", hold_out) if hold_out else ("--known", known)
    unknown = [n for n in names or [] if n not in objects]
    if unknown:
        raise UserError(f"{option} {','.join(unknown)}: not an object of {path} (its objects: "
                        f"{', '.join(objects) or 'none'})")
    keep = (lambda o: o not in hold_out) if hold_out else (lambda o: o in (known or []))
    kept = [r for r in rows if keep(r["object"])]
    held = [r for r in rows if not keep(r["object"])]
    classes = {r["object"] for r in kept if r.get("valid", "True") == "True"}
    if len(classes) < 2:
        raise UserError(f"{option} {','.join(names or [])}: {len(classes)} object(s) with valid rows would be left "
                        f"to train on ({', '.join(sorted(classes)) or 'none'}); the recogniser needs at least 2")
    return columns, kept, held


def _write(path: str, columns: list[str], rows: list[dict[str, Any]]) -> None:
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.outcome import write_text

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    write_text(path, buf.getvalue())


def _account(rows: list[dict[str, str]]) -> str:
    counts = Counter(r["object"] for r in rows)
    return f"{len(rows)} rows of {len(counts)} object{'' if len(counts) == 1 else 's'}"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "split",
                    "a training set without some objects (they then come out novel)", __doc__)
    p.add_argument("features", metavar="FEATURES.csv", help="a features CSV (what `streamosr estimate` writes)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--hold-out", metavar="A,B", help="objects to leave out of the training set")
    g.add_argument("--known", metavar="A,B", help="objects to keep (every other one is held out)")
    p.add_argument("--out", default="known.csv", help="the training set to write (default known.csv)")
    p.add_argument("--held-out", metavar="FILE.csv", help="also write the rows held out")
    add_common(p)
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    check_outputs(("--out", args.out), ("--held-out", args.held_out))
    columns, kept, held = split_features(args.features, hold_out=_names(args.hold_out, "--hold-out"),
                                         known=_names(args.known, "--known"))
    _write(args.out, columns, kept)
    if args.held_out:
        _write(args.held_out, columns, held)
    known = sorted({r["object"] for r in kept})
    out = sorted({r["object"] for r in held})
    if args.json:
        emit_json({"out": args.out, "held_out_csv": args.held_out, "known": known, "held_out": out,
                   "rows": len(kept), "held_out_rows": len(held)})
    else:
        print(f"{args.out}: {_account(kept)} to train on ({', '.join(known)})")
        print(f"held out: {_account(held)} ({', '.join(out)})" + (f", in {args.held_out}" if args.held_out else ""))
    return 0
