"""What the haptic commands share about a run's outcome.

Resumable runs (``--checkpoint`` / ``--resume``), the account of a run in which
nothing reached the estimators or the recogniser (naming the topics seen and
skipped, so the user knows why), warnings for data too small to trust, and
text outputs written atomically (a temporary name, then a rename: never a half
file under the final name).

>>> import os, tempfile
>>> path = os.path.join(tempfile.mkdtemp(), "a.md")
>>> write_text(path, "# table\\n")
>>> open(path).read()
'# table\\n'
>>> write_text("/proc/none/a.md", "x")
Traceback (most recent call last):
...
streamosr.errors.UserError: /proc/none/a.md: cannot write (No such file or directory)
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from streamosr.cli import damage_account
from streamosr.errors import DamagedInput, DataError, UserError
from streamosr.io.outfile import write_text
from streamosr.runner import Runner
from streamosr.state import load_state

__all__ = [
    "add_batch_args",
    "add_resume_args",
    "discard",
    "failed_inputs",
    "reason_kinds",
    "nothing_reached",
    "run_resumable",
    "small_data_warnings",
    "write_text",
]


def add_resume_args(p: argparse.ArgumentParser, *, dataset: bool = False) -> None:
    """``--checkpoint FILE``, ``--checkpoint-every SECONDS`` and ``--resume FILE``; with ``dataset``,
    ``--resume`` alone continues a dataset run from ``OUT.partial`` (``streamosr.batch``)."""
    p.add_argument("--checkpoint", metavar="STATE.npz",
                   help="save every step's state here when the run stops (SIGINT/SIGTERM) or ends")
    p.add_argument("--checkpoint-every", type=float, metavar="SECONDS", help="also save the state this often")
    if dataset:
        p.add_argument("--resume", metavar="STATE.npz", nargs="?", const="",
                       help="continue an interrupted run: alone, from OUT.partial and its manifest (the inputs "
                            "done are kept); with a checkpoint from --checkpoint, one recording from where it "
                            "stopped")
    else:
        p.add_argument("--resume", metavar="STATE.npz",
                       help="continue an interrupted run from its checkpoint (same recordings and outputs)")


def failed_inputs(failed: dict[str, str], inputs: int, what: str, more: str = "") -> str:
    """One line for the inputs of a batch that failed: how many, the first and why.

    >>> failed_inputs({"a.mcap": "not an MCAP file"}, 3, "could not be replayed")
    '1 of 3 input(s) could not be replayed: a.mcap: not an MCAP file'
    >>> failed_inputs({"a": "x", "b": "y"}, 2, "damaged", more=": see the summary")
    '2 of 2 input(s) damaged: a: x (and 1 more: see the summary)'
    """
    first, why = next(iter(failed.items()))
    rest = f" (and {len(failed) - 1} more{more})" if len(failed) > 1 else ""
    return f"{len(failed)} of {inputs} input(s) {what}: {first}: {why}{rest}"


def add_batch_args(p: argparse.ArgumentParser) -> None:
    """``--jobs N`` and ``--scheduler tcp://HOST:8786``: where a dataset's inputs run (``streamosr.batch``)."""
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="inputs processed at once: N > 1 runs them as tasks on a local Dask cluster of N worker "
                        "processes (127.0.0.1); 1 (the default) one after another in this process")
    p.add_argument("--scheduler", metavar="tcp://HOST:8786",
                   help="run the inputs as tasks on this existing Dask cluster (docs/CLUSTER.md)")


def run_resumable(built: Any, *, progress: Callable[[int], None] | None = None, checkpoint: str | None = None,
                  resume: str | None = None, checkpoint_every_s: float | None = None,
                  restored: Callable[[], None] | None = None,
                  salvage: Callable[[], Sequence[str]] | None = None) -> Any:
    """Run ``built`` with an optional checkpoint, restored from ``resume`` first (then ``restored()``
    is called: what the steps count at that point is what the interrupted run had done).
    On damaged input, ``salvage()`` writes what the command makes of the steps' results (the
    paths it wrote) before the error names every output."""
    runner = Runner(built, progress=progress, checkpoint=checkpoint, checkpoint_every_s=checkpoint_every_s)
    if resume:
        if not Path(resume).is_file():
            raise UserError(f"--resume {resume}: no such checkpoint file")
        state = load_state(resume)
        try:
            runner.restore(state)
        except DataError:
            raise
        except (ValueError, KeyError, TypeError) as exc:
            raise DataError(f"--resume {resume}: cannot resume this run from it: {exc}") from None
        if restored is not None:
            restored()
    try:
        return runner.run()
    except DamagedInput as exc:
        raise damage_account(exc, built, salvage() if salvage is not None else ()) from None


def _top(counts: dict[str, Any], n: int = 4) -> str:
    items = sorted(((str(k), int(v)) for k, v in counts.items()), key=lambda kv: -kv[1])
    text = ", ".join(f"{k} ({v:,})" for k, v in items[:n])
    return text + (f" and {len(items) - n} more" if len(items) > n else "")


def nothing_reached(result: Any, built: Any, *, what: str, inputs: Sequence[str]) -> str:
    """At most two lines: nothing reached ``what`` from ``inputs``, why, and what was read.

    The first line names the inputs and the reason (no messages; none of the topics is a
    recording's, with the decoder's first hint; or no trial started); the second the topics
    read, with their message counts.
    """
    src: dict[str, Any] = {}
    dec: dict[str, Any] = {}
    for name in built.order:
        op = built.operators[name]
        st = result.operator_stats.get(name) or {}
        if not src and "per_topic" in st:
            src = st
        if not dec and getattr(op, "name", "") == "sensor-decoder":
            dec = st
    head = f"nothing reached {what} from {', '.join(inputs)}"
    per_topic = src.get("per_topic") or {}
    if not per_topic:
        return f"{head}: the input held no messages"
    skipped = dec.get("skipped") or {}
    hints = [str(h) for h in dec.get("hints") or []]
    if skipped and sum(int(v) for v in skipped.values()) >= sum(int(v) for v in per_topic.values()):
        why = "none of its topics is a recording's (recordings/FORMAT.md)"
        if hints:
            why += f": {hints[0]}"
    elif dec and not dec.get("trials"):
        why = ("no trial started: no trial events (recordings/FORMAT.md); --trials auto finds the trials "
               "from the signals")
    else:
        why = "no exploration ended" if dec else "nothing was decoded"
    return f"{head}: {why}\n  topics read: {_top(per_topic)}"


def reason_kinds(reasons: dict[str, int]) -> dict[str, int]:
    """Invalid-row reasons counted by kind (the figures of each dropped), most frequent first.

    >>> reason_kinds({"indent: viscosity unconverged: sd 26% of the estimate (limit 25%)": 2,
    ...               "indent: viscosity unconverged: drifted 12.0% over the window (limit 10%); "
    ...               "indent: non-physical viscosity -0.73": 1})
    {'indent: viscosity unconverged': 3, 'indent: non-physical viscosity': 1}
    """
    import re

    out: dict[str, int] = {}
    for reason, n in reasons.items():
        kinds = []
        for part in str(reason).split("; "):
            kind = ": ".join(part.split(": ")[:2])
            kind = re.sub(r"\s*-?\d[\d.e%+-]*\s*$", "", kind).strip() or part
            if kind not in kinds:
                kinds.append(kind)
        for kind in kinds:
            out[kind] = out.get(kind, 0) + int(n)
    return dict(sorted(out.items(), key=lambda kv: (-kv[1], kv[0])))


def discard(paths: Sequence[str | None]) -> None:
    """Remove outputs a run wrote although it produced nothing (it failed as a user's mistake)."""
    for path in paths:
        if path and path != "-":
            Path(path).unlink(missing_ok=True)


def small_data_warnings(labels: Sequence[Any], *, minimum: int = 10) -> list[str]:
    """Warnings for classes with too few rows to trust a threshold fitted on them.

    >>> small_data_warnings(["a"] * 5 + ["b"] * 20)
    ['5 training rows for class a (fewer than 10): tau_nov and the class statistics are unreliable']
    """
    from collections import Counter

    out = []
    for cls, n in sorted(Counter(map(str, labels)).items()):
        if n < minimum:
            out.append(f"{n} training rows for class {cls} (fewer than {minimum}): "
                       "tau_nov and the class statistics are unreliable")
    return out


