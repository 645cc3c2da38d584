"""``streamosr estimate REC.mcap [...] --out features.csv``: recordings to feature rows.

Runs ``pipelines/estimate.toml`` through the engine: MCAP source -> sensor
decoder -> tap / indent / slide Kalman estimators -> steady state -> CSV, one
row per exploration (columns in ``recordings/FORMAT.md``, "Features CSV"; the
``true_*`` columns only when the recordings hold ground truth). Invalid rows are
written with ``valid=False`` and the reason, never dropped. With ``--accuracy
FILE.md`` it also writes the per-object accuracy table against the ground truth
(median relative error of stiffness and viscosity, median absolute error of
restitution and friction, with the targets of ``docs/ESTIMATORS.md``).
"""

# This module also provides ``streamosr bench estimators`` (:func:`bench`, at the end).

from __future__ import annotations

import argparse
import csv
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from streamosr.cli import (
    add_command,
    add_common,
    add_print_spec,
    check_complete,
    check_outputs,
    emit_json,
    make_progress,
)
from streamosr.errors import UserError
from streamosr_haptics.pipelines import spec_path
from streamosr_haptics.workflows.outcome import (
    add_resume_args,
    discard,
    failed_inputs,
    nothing_reached,
    reason_kinds,
    run_resumable,
    write_text,
)
from streamosr_haptics.workflows.ros2_input import add_bag_arguments

__all__ = [
    "TARGETS",
    "accuracy",
    "accuracy_markdown",
    "add_parser",
    "estimate",
    "estimate_dataset",
    "expand_inputs",
    "has_ground_truth",
]

DEFAULT_SPEC = spec_path("estimate")
BASE_COLUMNS = ["object", "repetition", "stiffness", "viscosity", "restitution", "friction", "valid", "reason"]
TRUE_COLUMNS = ["true_stiffness", "true_viscosity", "true_restitution", "true_friction"]

#: acceptance targets: (kind, limit); "rel" = median |est / true - 1|, "abs" = median |est - true|
TARGETS: dict[str, tuple[str, float]] = {
    "stiffness": ("rel", 0.05),
    "viscosity": ("rel", 0.15),
    "restitution": ("abs", 0.05),
    "friction": ("abs", 0.03),
}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "estimate",
                    "estimate mechanical properties: recordings -> features.csv", __doc__, raw=False)
    p.add_argument("recordings", nargs="+", metavar="INPUT",
                   help="recording(s) or bag(s) to read: files, folders of them, glob patterns ('rec/*.mcap') or "
                        "a list file (LIST.txt, one input a line); '-': standard input")
    p.add_argument("--out", default="features.csv", help="features CSV to write (default features.csv)")
    p.add_argument("--accuracy", metavar="FILE.md",
                   help="also write the per-object accuracy table against the ground truth (Markdown)")
    p.add_argument("--spec", default=str(DEFAULT_SPEC), help="pipeline spec (default pipelines/estimate.toml)")
    p.add_argument("--set", action="append", default=[], metavar="STEP.SETTING=VALUE",
                   help="override a step setting, e.g. indent.accel_noise=3e-4 (repeatable)")
    p.add_argument("--stats", action="store_true", help="print per-step counters on stderr")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="inputs processed at once: N > 1 runs them as tasks on a local Dask cluster of N worker "
                        "processes (127.0.0.1); 1 (the default) one after another in this process")
    p.add_argument("--scheduler", metavar="tcp://HOST:8786",
                   help="run the inputs as tasks on this existing Dask cluster (docs/CLUSTER.md)")
    add_bag_arguments(p)
    add_resume_args(p, dataset=True)
    add_print_spec(p)
    add_common(p)
    p.set_defaults(func=_cmd)


def has_ground_truth(path: str) -> bool:
    """Whether an MCAP file has a ground-truth channel (from its summary; else by scanning)."""
    from mcap.reader import make_reader

    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.operators.codec import SCHEMAS, TOPICS

    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is not None:
                for ch in summary.channels.values():
                    sch = summary.schemas.get(ch.schema_id)
                    if ch.topic == TOPICS["ground_truth"] or (sch is not None and sch.name == SCHEMAS["ground_truth"]):
                        return True
                return False
            for sch, ch, _ in reader.iter_messages():
                if ch.topic == TOPICS["ground_truth"] or (sch is not None and sch.name == SCHEMAS["ground_truth"]):
                    return True
    except OSError as exc:
        raise UserError(f"{path}: cannot read recording ({exc.strerror or exc})") from None
    except Exception:
        return True  # damaged: let the pipeline's source report it; keep the columns
    return False


def estimate(recordings: list[str], out: str, *, spec: str | Path = DEFAULT_SPEC,
             overrides: list[str] | None = None, quiet: bool = False, profile: str | None = None,
             trials: str | None = None, labels: str | None = None,
             checkpoint: str | None = None, resume: str | None = None,
             checkpoint_every_s: float | None = None, fill: dict[str, str] | None = None,
             print_spec: bool = False, threads: int | None = None) -> dict[str, Any]:
    """Run the estimate pipeline; returns a summary (rows, reasons, timing, per-step counters).

    ROS 2 bags (folders or .mcap) are read through ``profile`` (docs/ROS2.md); ``trials="auto"``
    finds trials from the signals (also in a recording of ours), ``labels`` names their objects.
    With ``checkpoint`` every step's state (sources' positions, open explorations, the CSV's
    position) is saved there when the run stops (and every ``checkpoint_every_s``); ``resume``
    continues from such a file, so that an interrupted and resumed run writes the same CSV as an
    uninterrupted one. ``fill`` gives constant columns (default: the ``input`` column names the
    recording when there is one). ``print_spec``: write the pipeline that would run to standard
    output as a spec (``streamosr run`` runs it as it is) and return ``{}`` without running. Raises :class:`~streamosr.errors.Interrupted` after SIGINT / SIGTERM (the
    rows completed before the stop are in ``OUT.partial``) and :class:`~streamosr.errors.UserError`
    when no sample reached the estimators.
    """
    # deferred: the CLI imports every command module to build its parser
    from streamosr.pipeline import Pipeline
    from streamosr_haptics.workflows.inputs import resolve_inputs
    from streamosr_haptics.workflows.ros2_input import (
        bag_has_ground_truth,
        estimated_wrench,
        load_intervals,
        load_profile,
        spec_params,
        wire_input,
    )
    from streamosr_haptics.workflows.table_input import (
        is_table_profile,
        profile_of,
        table_files,
        wire_table,
        with_options,
    )

    table = load_profile(profile)
    tables = is_table_profile(table)
    given = list(recordings)
    if tables:  # CSV files described by a table profile (docs/TABLES.md)
        table = with_options(table, trials=trials, labels=labels, profile_path=profile)
        recordings, bags = table_files(list(recordings), profile_of(table, profile)), None
        truth = False
    else:
        inputs = resolve_inputs(recordings)
        recordings, bags = inputs.paths, inputs.bags
    check_outputs(("--out", out), ("--checkpoint", checkpoint))
    if not tables:
        # standard input cannot be looked into beforehand: keep the truth columns (empty without truth)
        truth = (bag_has_ground_truth(bags) if bags is not None
                 else any(r == "-" or has_ground_truth(r) for r in recordings))
    columns = BASE_COLUMNS + (TRUE_COLUMNS if truth else []) + ["session", "input"]
    if fill is None:  # one input (a recording, a bag, a table folder) names every row
        named = given if tables else inputs.paths
        fill = {"input": named[0]} if len(named) == 1 else {}
    params = spec_params(spec, {"recordings": list(recordings), "out": out, "columns": columns,
                                "fill": dict(fill)}, estimated_wrench(table, profile))
    p = Pipeline.from_toml(spec, params=params)
    for step in ("source", "out"):
        if step not in p.steps:
            raise UserError(f"{spec}: the estimate spec needs a step named {step!r}")
    if tables:
        auto = profile_of(table, profile).trials.per == "auto"
        wire_table(p, list(recordings), table, profile_path=profile, intervals=load_intervals(labels) if auto else None)
    else:
        wire_input(p, bags, profile=profile, trials=trials, labels=labels)
    if threads is not None:  # before the overrides: a --set of a step's threads still wins
        for name, step in p.steps.items():
            try:
                params = step.operator_class().params
            except LookupError:  # an unknown operator: build() reports it with the spec's other problems
                continue
            if "threads" in params:
                p.set(f"{name}.threads={threads}")
    for ov in overrides or []:
        p.set(ov)
    built = p.build()
    if print_spec:
        sys.stdout.write(p.to_toml())
        return {}

    def samples_done() -> int:
        return sum(int(built.operators[s].stats().get("samples", 0)) for s in built.order if s in ("tap", "indent", "slide"))

    before = [0]  # samples the interrupted run had estimated (resumed)
    t0 = time.perf_counter()
    with make_progress("estimate", unit="MB", quiet=quiet) as bar:
        bar.follow(built)
        result = run_resumable(built, checkpoint=checkpoint, resume=resume,
                               checkpoint_every_s=checkpoint_every_s,
                               restored=lambda: before.__setitem__(0, samples_done()))
    wall = time.perf_counter() - t0
    if result.stopped == "error":
        raise UserError(f"estimate failed: {result.error} (rows completed before the failure: {out}.partial)")
    written = int(built.operators["out"].stats().get("rows", 0))
    check_complete(result, [out], checkpoint=checkpoint, rows=f"{written:,} feature rows written")
    samples = samples_done()
    now = samples - before[0]  # estimated by this run
    steady = built.operators["steady"].stats() if "steady" in built.operators else {}
    if samples == 0 or written == 0:
        raise UserError(nothing_reached(result, built, what="the estimators" if samples == 0 else
                                        "the features CSV", inputs=recordings))
    rows, valid, reasons = _row_counts(out) if Path(out).is_file() else (0, 0, {})
    return {
        "recordings": list(recordings),
        "out": out,
        "ground_truth": truth,
        "rows": rows,
        "valid": valid,
        "invalid": rows - valid,
        "invalid_reasons": dict(sorted(reasons.items(), key=lambda kv: -kv[1])),
        "samples": samples,
        "samples_resumed": before[0],
        "wall_s": wall,
        "samples_per_s": now / wall if wall > 0 else math.nan,
        "real_time_factor": now / 1000.0 / wall if wall > 0 else math.nan,
        "steady_state": steady,
        "stopped": result.stopped,
        "warning": result.error,
        "steps": {k: v.to_json() for k, v in result.stats.items()},
        "_result": result,
    }

def expand_inputs(paths: list[str], *, members: bool = False) -> list[str]:
    """The inputs of a dataset (:func:`streamosr_haptics.workflows.inputs.expand_inputs`)."""
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.inputs import expand_inputs as expand

    return expand(paths, members=members)


def _config(*, spec: str | Path, overrides: list[str], profile: str | None,
            trials: str | None, labels: str | None) -> dict[str, Any]:
    """What besides an input's bytes decides its rows (a manifest made otherwise reuses nothing)."""
    # deferred: the CLI imports every command module to build its parser
    import streamosr
    from streamosr.batch import digest

    return {
        "command": "estimate",
        "streamosr_version": streamosr.__version__,
        "pipeline": {"spec": str(spec), "sha256": digest(str(spec)), "overrides": list(overrides)},
        "robot_profile": None if not profile else {"path": profile, "sha256": digest(profile)},
        "trials": trials,
        "labels": None if not labels else {"path": labels, "sha256": digest(labels)},
    }


def _estimate_task(path: str, settings: dict[str, Any]) -> Any:
    """One input's rows (in ``settings["columns"]``): runs on a Dask worker or in this process."""
    # deferred: the CLI imports every command module to build its parser
    from streamosr.batch import TaskResult
    from streamosr.io.remote import local_copy, localise

    columns = settings["columns"]
    with tempfile.TemporaryDirectory(prefix="streamosr-estimate-") as tmp:
        out = str(Path(tmp) / "features.csv")
        try:
            with local_copy(path) as local:  # a URL: read here, on the worker
                try:
                    summary = estimate([local], out, spec=settings["spec"], overrides=settings["overrides"],
                                       quiet=True, profile=settings["profile"], trials=settings["trials"],
                                       labels=settings["labels"], fill={"input": path},
                                       threads=settings.get("threads"))
                except UserError as exc:  # a damaged input: the damage, not the task's temporary files
                    raise UserError(localise(getattr(exc, "report", "") or str(exc), local, path)) from None
        except UserError as exc:  # a damaged input: its rows say why; the other inputs go on
            why = str(exc).splitlines()[0].split("; streamosr reads ")[0].removeprefix(f"{path}: ")
            return TaskResult(path, rows=_flagged(Path(out + ".partial"), columns, why), error=why,
                              info={"message": str(exc)})
        with open(out, newline="") as f:
            rows = [[row.get(c) or "" for c in columns] for row in csv.DictReader(f)]
    result = summary.pop("_result")
    info = {"samples": summary["samples"], "wall_s": summary["wall_s"],
            "stats": result.format_table() if settings.get("stats") else None}
    return TaskResult(path, rows=rows, warning=summary["warning"], info=info)


def _flagged(partial: Path, columns: list[str], why: str) -> list[list[str]]:
    """The rows a failed input's run completed before the failure, each flagged with its reason."""
    if not partial.is_file():
        return []
    with open(partial, newline="") as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        row["valid"], row["reason"] = "False", "; ".join(r for r in (f"input: {why}", row.get("reason")) if r)
    return [[row.get(c) or "" for c in columns] for row in rows]


def _flag(columns: list[str]) -> Any:
    def flag(path: str, reason: str) -> list[str]:
        row = dict.fromkeys(columns, "")
        row.update(valid="False", reason=f"input: {reason}", input=path)
        return [row[c] for c in columns]

    return flag


def estimate_dataset(recordings: list[str], out: str, *, spec: str | Path = DEFAULT_SPEC,
                     overrides: list[str] | None = None, quiet: bool = False, profile: str | None = None,
                     trials: str | None = None, labels: str | None = None, jobs: int = 1,
                     scheduler: str | None = None, resume: bool = False, stats: bool = False) -> dict[str, Any]:
    """Estimate a dataset: every input (:func:`expand_inputs`) on its own, as tasks (``streamosr.batch``).

    The table is the concatenation, in input order, of what :func:`estimate` writes for each input
    alone, with ``OUT.manifest.json`` beside it; inputs unchanged since the manifest was written are
    not processed again. A damaged input gets one row with ``valid=False`` and the reason (and
    ``failed`` in the summary names it). ``jobs`` > 1 runs a local Dask cluster; ``scheduler`` uses
    an existing one. Raises :class:`~streamosr.errors.Interrupted` after SIGINT / SIGTERM
    (``OUT.partial`` holds the inputs done; ``resume=True`` continues).
    """
    # deferred: the CLI imports every command module to build its parser
    from streamosr.batch import run_batch
    from streamosr.io.remote import is_url, local_copy
    from streamosr_haptics.workflows.inputs import classify
    from streamosr_haptics.workflows.ros2_input import bag_has_ground_truth

    if jobs < 1:
        raise UserError(f"--jobs must be an integer >= 1; got {jobs}")
    check_outputs(("--out", out))
    inputs = expand_inputs(recordings)
    overrides = list(overrides or [])

    def truth_of(path: str) -> bool:
        if is_url(path):  # read here as the workers read it (the digest reads it here too)
            try:
                with local_copy(path) as local:
                    return truth_of(local)
            except UserError:
                return True  # unreadable: its task says why; keep the columns
        kind = classify(path)[0]
        if kind == "bag":
            try:
                return bag_has_ground_truth([path])
            except UserError:
                return False
        return kind != "recording" or has_ground_truth(path)

    truth = any(truth_of(i) for i in inputs)
    columns = BASE_COLUMNS + (TRUE_COLUMNS if truth else []) + ["session", "input"]
    # inputs at once on workers of their own: one thread per input (the cores are the workers');
    # one input at a time here: the spec's threads. Not in the manifest: the table is the same.
    settings = {"columns": columns, "spec": str(spec), "overrides": overrides, "profile": profile,
                "trials": trials, "labels": labels, "stats": stats,
                "threads": 1 if jobs > 1 or scheduler else None}
    config = _config(spec=spec, overrides=overrides, profile=profile, trials=trials, labels=labels)
    t0 = time.perf_counter()
    with make_progress("estimate", unit="inputs", quiet=quiet) as bar:
        done = run_batch(inputs, out, task=_estimate_task, task_args=settings, columns=columns, config=config,
                         key="input", flag=_flag(columns), jobs=jobs, scheduler=scheduler, resume=resume,
                         label="estimate", progress=bar, quiet=quiet)
    wall = time.perf_counter() - t0
    if len(inputs) == 1 and done.failed:  # one input: its error as a run of it alone tells it
        discard([out, done.manifest])
        raise UserError(done.info[inputs[0]].get("message") or done.failed[inputs[0]])
    rows, valid, reasons = _row_counts(out)
    samples = sum(int(i.get("samples", 0)) for i in done.info.values())
    return {
        "recordings": done.inputs,
        "out": out,
        "ground_truth": truth,
        **done.figures(),
        "rows": rows,
        "valid": valid,
        "invalid": rows - valid,
        "invalid_reasons": dict(sorted(reasons.items(), key=lambda kv: -kv[1])),
        "samples": samples,
        "samples_resumed": 0,
        "wall_s": wall,
        "samples_per_s": samples / wall if wall > 0 else math.nan,
        "real_time_factor": samples / 1000.0 / wall if wall > 0 else math.nan,
        "inputs_per_s": done.processed / wall if wall > 0 else math.nan,
        # the inputs' own run times added up: over wall_s, how many ran at once on average
        "task_s": sum(float(i.get("wall_s", 0.0)) for i in done.info.values()),
        "stopped": "end",
        "warning": "; ".join(f"{k}: {v}" for k, v in done.warnings.items()) or None,
        "stats": {k: v.get("stats") for k, v in done.info.items() if v.get("stats")},
    }


def accuracy(path: str | Path) -> dict[str, Any]:
    """Per-object accuracy of a features CSV with ``true_*`` columns (valid rows only)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or not all(c in rows[0] for c in TRUE_COLUMNS):
        raise UserError(f"{path}: no ground truth columns ({', '.join(TRUE_COLUMNS)}): accuracy needs a "
                        "recording with ground truth")
    by_obj: dict[str, dict[str, list[float]]] = {}
    counts: dict[str, list[int]] = {}
    for r in rows:
        obj = r["object"]
        c = counts.setdefault(obj, [0, 0])
        c[0] += 1
        if r.get("valid") != "True":
            continue
        c[1] += 1
        d = by_obj.setdefault(obj, {k: [] for k in TARGETS})
        for k, (kind, _) in TARGETS.items():
            est, tru = float(r[k]), float(r[f"true_{k}"])
            err = abs(est / tru - 1.0) if kind == "rel" else abs(est - tru)
            d[k].append(err)
    table = {}
    for obj in counts:
        errs = by_obj.get(obj, {k: [] for k in TARGETS})
        table[obj] = {"rows": counts[obj][0], "valid": counts[obj][1],
                      **{k: float(np.median(v)) if v else math.nan for k, v in errs.items()}}
    worst = {k: max((t[k] for t in table.values() if not math.isnan(t[k])), default=math.nan) for k in TARGETS}
    allv = {k: float(np.median([e for o in by_obj.values() for e in o[k]])) if by_obj else math.nan
            for k in TARGETS}
    passed = {k: bool(worst[k] <= TARGETS[k][1]) for k in TARGETS}
    return {"objects": table, "worst": worst, "overall_median": allv, "passed": passed}


def accuracy_markdown(acc: dict[str, Any], *, source: str, command: str) -> str:
    """The accuracy table as Markdown."""

    def fmt(k: str, v: float) -> str:
        if math.isnan(v):
            return "n/a"
        return f"{v * 100:.2f} %" if TARGETS[k][0] == "rel" else f"{v:.4f}"

    head = ["object", "rows", "valid", "stiffness (rel)", "viscosity (rel)", "restitution (abs)", "friction (abs)"]
    lines = [
        "# Estimator accuracy",
        "",
        f"Generated by `{command}` on `{source}` (valid rows only; median over each object's",
        "explorations of the error against the recording's ground truth).",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "|".join("---" for _ in head) + "|",
    ]
    for obj, t in acc["objects"].items():
        lines.append(f"| {obj} | {t['rows']} | {t['valid']} | " + " | ".join(fmt(k, t[k]) for k in TARGETS) + " |")
    lines.append("| **worst object** | | | " + " | ".join(f"**{fmt(k, acc['worst'][k])}**" for k in TARGETS) + " |")
    lines.append("| all explorations | | | " + " | ".join(fmt(k, acc["overall_median"][k]) for k in TARGETS) + " |")
    lines.append("| target | | | " + " | ".join(
        f"<= {fmt(k, TARGETS[k][1])}" for k in TARGETS) + " |")
    lines.append("| met | | | " + " | ".join("yes" if acc["passed"][k] else "**no**" for k in TARGETS) + " |")
    lines.append("")
    return "\n".join(lines)


def _row_counts(path: str) -> tuple[int, int, dict[str, int]]:
    """(rows, valid rows, invalid rows per reason) of a features CSV."""
    reasons: dict[str, int] = {}
    rows = valid = 0
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            rows += 1
            if row.get("valid") == "True":
                valid += 1
            else:
                key = row.get("reason") or "unknown"
                reasons[key] = reasons.get(key, 0) + 1
    return rows, valid, reasons


def _is_table_profile(profile: str | None) -> bool:
    """Whether ``--profile`` names a table profile (CSV files, docs/TABLES.md)."""
    if not profile:
        return False
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.ros2_input import load_profile
    from streamosr_haptics.workflows.table_input import is_table_profile

    return is_table_profile(load_profile(profile))


def _cmd(args: argparse.Namespace) -> int:
    check_outputs(("--accuracy", args.accuracy))
    tables = _is_table_profile(args.profile)  # the files a table profile names: one pipeline reads them all
    one_pipeline = args.recordings == ["-"] or bool(args.checkpoint) or bool(args.resume) or tables
    if one_pipeline and (args.jobs != 1 or args.scheduler):
        what = ("standard input" if args.recordings == ["-"] else f"tables (--profile {args.profile})" if tables
                else "--checkpoint / --resume STATE.npz")
        raise UserError(f"{what} runs in this process: --jobs and --scheduler are for datasets of recordings and bags")
    if args.print_spec:  # a dataset's inputs each run alone, through the pipeline of its first one
        first = args.recordings if one_pipeline else expand_inputs(args.recordings)[:1]
        estimate(first, args.out, spec=args.spec, overrides=args.set, quiet=True, profile=args.profile,
                 trials=args.trials, labels=args.labels, print_spec=True)
        return 0
    single = None  # one input, here: run as always (its .partial on damage), then its manifest
    if not one_pipeline and args.jobs == 1 and not args.scheduler and args.resume is None:
        # deferred: the CLI imports every command module to build its parser
        from streamosr.io.remote import is_url

        found = expand_inputs(args.recordings)
        single = found if len(found) == 1 and not is_url(found[0]) else None  # a URL: read as a task
    if one_pipeline or single:
        summary = estimate(single or args.recordings, args.out, spec=args.spec, overrides=args.set,
                           quiet=args.json, profile=args.profile, trials=args.trials, labels=args.labels,
                           checkpoint=args.checkpoint, resume=args.resume, checkpoint_every_s=args.checkpoint_every)
        result = summary.pop("_result")
        if args.stats:
            print(result.format_table(), file=sys.stderr)
        if single:
            # deferred: the CLI imports every command module to build its parser
            from streamosr.batch import record_table

            with open(args.out, newline="") as f:
                columns = next(csv.reader(f))
            record_table(args.out, single, columns=columns, key="input",
                         config=_config(spec=args.spec, overrides=list(args.set), profile=args.profile,
                                        trials=args.trials, labels=args.labels))
    else:
        summary = estimate_dataset(args.recordings, args.out, spec=args.spec, overrides=args.set, quiet=args.json,
                                   profile=args.profile, trials=args.trials, labels=args.labels, jobs=args.jobs,
                                   scheduler=args.scheduler, resume=args.resume == "", stats=args.stats)
        for name, table in summary.pop("stats").items():
            print(f"{name}:\n{table}", file=sys.stderr)
    if args.accuracy:
        acc = accuracy(args.out)
        cmd = "streamosr estimate " + " ".join(args.recordings) + f" --out {args.out} --accuracy {args.accuracy}"
        write_text(args.accuracy, accuracy_markdown(acc, source=", ".join(args.recordings), command=cmd))
        summary["accuracy"] = acc
    if args.json:
        emit_json(summary)
    else:
        resumed = summary["samples_resumed"]
        done = (f"{summary['samples']:,} samples ({resumed:,} before the resume, {summary['samples'] - resumed:,} "
                "in this run)" if resumed else f"{summary['samples']:,} samples")
        if "processed" in summary and (summary["inputs"] > 1 or summary["reused"]):
            reused = f", {summary['reused']} unchanged ones reused" if summary['reused'] else ""
            done += f" of {summary['processed']} input(s) processed{reused}"
        print(f"{summary['out']}: {summary['rows']} rows ({summary['valid']} valid, {summary['invalid']} invalid) "
              f"from {done} in {summary['wall_s']:.2f} s "
              f"({summary['samples_per_s'] / 1e6:.2f} M samples/s, {summary['real_time_factor']:.0f}x real time)")
        kinds = reason_kinds(summary["invalid_reasons"])
        for reason, n in kinds.items():
            print(f"  invalid: {n} x {reason}")
        if kinds:
            print(f"  (each row's reason, with its figures: the reason column of {summary['out']})")
        if args.accuracy:
            acc = summary["accuracy"]
            print(f"{args.accuracy}: worst-object median errors: " + ", ".join(
                f"{k} {acc['worst'][k] * (100 if TARGETS[k][0] == 'rel' else 1):.3g}"
                f"{' %' if TARGETS[k][0] == 'rel' else ''} ({'ok' if acc['passed'][k] else 'MISSED'})"
                for k in TARGETS))
    if summary["warning"]:
        print(f"streamosr: warning: {summary['warning']}", file=sys.stderr)
    failed = summary.get("failed") or {}
    if failed:
        more = ": the rows with reason 'input: ...'"
        raise UserError(f"{failed_inputs(failed, summary['inputs'], 'could not be processed', more)}; "
                        f"the other inputs' rows are in {summary['out']}")
    return 0
