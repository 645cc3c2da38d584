"""``streamosr inspect REC.mcap``: what a recording holds, like ``ros2 bag info``.

The account is computed by replaying the file through the same
``mcap-source`` and ``sensor-decoder`` the pipelines use (damage reported,
not raised): topics and their schemas, duration, sample counts and rates,
trials per object and primitive, invalid trials with their reasons, what was
skipped and any damage. Exit code 0 when the file could be read to its end,
2 when it is damaged, missing or not MCAP (the partial account is still
printed).

>>> import os, tempfile
>>> from mcap.writer import Writer
>>> path = os.path.join(tempfile.mkdtemp(), "x.mcap")
>>> with open(path, "wb") as f:
...     w = Writer(f); w.start()
...     cid = w.register_channel("/example", "json", 0)
...     w.add_message(cid, 1, b"{}", 1); w.finish()
>>> report = inspect_recording([path])
>>> report["account"]
'no streamosr sensor topics; 1 message on unknown topic /example skipped'
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from types import SimpleNamespace
from typing import Any

from streamosr.cli import add_common, check_complete, emit_json, make_progress
from streamosr.errors import UserError
from streamosr.pipeline import Pipeline
from streamosr.runner import Runner
from streamosr_haptics.operators.codec import SCHEMAS, TOPICS
from streamosr_haptics.operators.messages import PRIMITIVES
from streamosr_haptics.workflows.commands.inspect_bag import (
    CollectSink,
    format_bag_report,
    inspect_bag,
)
from streamosr_haptics.workflows.outcome import add_batch_args, failed_inputs
from streamosr_haptics.workflows.ros2_input import add_bag_arguments

__all__ = ["add_parser", "format_report", "inspect_recording"]

_SENSORS = ("force", "position", "command")
#: what inspect describes: recordings, bags, and any other MCAP file (results files included)
INSPECTED = ("recording", "bag", "results", "mcap")


def _plural(n: int, word: str) -> str:
    return f"{n:,} {word}{'' if n == 1 else 's'}"


def inspect_recording(
    paths: list[str],
    *,
    topics: dict[str, str] | None = None,
    max_gap_ms: float = 1.5,
    progress: bool = False,
) -> dict[str, Any]:
    """Replay ``paths`` through source + decoder and describe what they hold."""
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.inputs import resolve_inputs

    paths = resolve_inputs(paths, accept=INSPECTED).paths
    pipe = Pipeline("inspect")
    pipe.add("source", "mcap-source", paths=list(paths), on_damage="warn")
    pipe.add("decoder", "sensor-decoder", inputs=["source"], topics=dict(topics or {}), max_gap_ms=max_gap_ms)
    pipe.add("collect", CollectSink, inputs=["decoder"])
    built = pipe.build()
    src = built.operators["source"]
    dec = built.operators["decoder"]
    col: CollectSink = built.operators["collect"]  # type: ignore[assignment]
    with make_progress("inspect", unit="MB", quiet=not progress) as bar:
        bar.follow(built)
        result = Runner(built, handle_signals=True).run()
    s = src.stats()
    d = dec.stats()
    chans = src.channels()  # type: ignore[attr-defined]
    kind_topic = {**TOPICS, **(topics or {})}
    rates = d.get("sample_rate_hz", {})
    topic_rows = []
    for topic, count in sorted(s["per_topic"].items()):
        ch = chans.get(topic)
        row: dict[str, Any] = {
            "topic": topic,
            "messages": count,
            "schema": ch.schema_name if ch else "",
            "schema_encoding": ch.schema_encoding if ch else "",
            "message_encoding": ch.message_encoding if ch else "",
        }
        # as the decoder reads it: the kind's schema, or none at all with the kind's message encoding
        kind = next((k for k, t in kind_topic.items() if t == topic and ch and (ch.schema_name == SCHEMAS[k] or (
            not ch.schema_name and ch.message_encoding == ("cdr" if k in _SENSORS else "json")))), None)
        row["kind"] = kind
        if kind in _SENSORS:
            n = d.get(f"samples_{kind}", 0)
            row["samples"] = n
            if kind in rates:
                row["rate_hz"] = rates[kind]
        topic_rows.append(row)
    for topic, ch in sorted(chans.items()):
        if topic not in s["per_topic"]:
            topic_rows.append({"topic": topic, "messages": 0, "schema": ch.schema_name,
                               "schema_encoding": ch.schema_encoding, "message_encoding": ch.message_encoding,
                               "kind": None})
    per: dict[str, dict[str, list[int]]] = defaultdict(lambda: {p: [0, 0] for p in PRIMITIVES})
    invalid = []
    durations: dict[str, list[float]] = defaultdict(list)
    for e in col.ends:
        durations[e.trial.primitive].append((e.end_ns - e.trial.start_ns) / 1e9)
        cell = per[e.trial.object or "<unlabelled>"][e.trial.primitive]
        cell[0] += 1
        cell[1] += int(e.valid)
        if not e.valid:
            invalid.append({"trial_id": e.trial.trial_id, "reasons": list(e.reasons)})
    first_last = s["log_time_range"] or (None, None)
    sensor_topics = [r for r in topic_rows if r["kind"] in _SENSORS and r["messages"]]
    report: dict[str, Any] = {
        "paths": list(paths),
        "bytes": s["total_bytes"],
        "messages": s["messages"],
        "start_ns": first_last[0],
        "end_ns": first_last[1],
        "duration_s": (first_last[1] - first_last[0]) / 1e9 if first_last[0] is not None else 0.0,
        "metadata": src.metadata(),  # type: ignore[attr-defined]
        "topics": topic_rows,
        "trials": d["valid_trials"] + d["invalid_trials"],  # ended (a trial open at a stop is not counted)
        "trials_open": d["trials"] - d["valid_trials"] - d["invalid_trials"],
        "valid_trials": d["valid_trials"],
        "invalid_trials": d["invalid_trials"],
        "trials_per_object": {o: {p: {"trials": v[0], "valid": v[1]} for p, v in row.items()} for o, row in sorted(per.items())},
        "invalid": invalid,
        "trial_duration_s": {p: {"mean": sum(v) / len(v), "min": min(v), "max": max(v)}
                             for p, v in durations.items() if v},
        "invalid_reasons": d["invalid_reasons"],
        "samples_emitted": d["samples_emitted"],
        "samples_withheld": d["samples_withheld"],
        "samples_outside_trials": d["samples_outside_trials"],
        "skipped": d["skipped"],
        "hints": d.get("hints", []),
        "decoder": {k: v for k, v in d.items() if k not in ("invalid_trial_detail",)},
        "source": {k: v for k, v in s.items() if k != "damage"},
        "damage": s["damage"],
        "damage_report": src.damage_report(),  # type: ignore[attr-defined]
        "run_error": result.error,
    }
    report["account"] = _account(report, sensor_topics)
    report["ok"] = not s["damage"] and not result.error
    report["stopped"] = result.stopped
    report["signal"] = result.signal
    report["messages_read"] = result.messages_read
    report["last_log_time"] = result.last_log_time
    return report


def _account(r: dict[str, Any], sensor_topics: list[dict[str, Any]]) -> str:
    parts = []
    if r["damage"]:
        d = r["damage"][0]
        more = f" (+{len(r['damage']) - 1} more)" if len(r["damage"]) > 1 else ""
        if d["kind"] == "not an MCAP file":
            parts.append(f"{d['path']}: not an MCAP file{more}")
        else:
            parts.append(f"damaged: {d['path']}: {d['kind']} at byte {d['offset']} after {d['messages']} messages{more}")
    results = any(m.get("metadata", {}).get("format") == "streamosr-results" for m in r["metadata"]) or \
        "/decisions" in {t["topic"] for t in r["topics"]}
    if not r["messages"]:
        parts.append("no messages")
    elif not sensor_topics and not r["trials"] and results:
        paths = " ".join(r["paths"])
        parts.append(f"a results file, not a recording: each exploration's decision with `streamosr decisions {paths}`")
    elif not sensor_topics and not r["trials"]:
        parts.append("no streamosr sensor topics")
    else:
        objects = len(r["trials_per_object"])
        parts.append(
            f"{_plural(r['trials'], 'trial')} ({r['valid_trials']:,} valid) of {_plural(objects, 'object')}, "
            f"{r['samples_emitted']:,} samples over {r['duration_s']:.1f} s"
        )
    other = r["source"]["other_records"]
    if other:
        parts.append(", ".join(_plural(v, k.lower().replace("attachment", "attachment")) for k, v in sorted(other.items())))
    if r["metadata"]:
        parts.append(_plural(len(r["metadata"]), "metadata record"))
    reg = r["source"]["log_time_regressions"]
    if reg:
        parts.append(f"log time goes backwards {_plural(reg, 'time')} (not in log-time order)")
    skipped = sum(r["skipped"].values())
    if skipped:
        unknown = sorted({k.split(" [")[0] for k in r["skipped"]})
        where = ("unknown topic " if len(unknown) == 1 else "unknown topics ") + ", ".join(unknown[:5])
        if len(unknown) > 5:
            where += ", ..."
        parts.append(f"{_plural(skipped, 'message')} on {where} skipped")
    return "; ".join(parts)


def _fmt_rate(row: dict[str, Any]) -> str:
    return f"{row['rate_hz']:.1f} Hz" if row.get("rate_hz") else ""


def format_report(r: dict[str, Any]) -> str:
    """The report as text."""
    lines = []
    size = f"{r['bytes']:,} bytes" if r["bytes"] is not None else "a pipe"
    lines.append(f"files:      {', '.join(r['paths'])} ({size})")
    for h in r["source"]["headers"]:
        lines.append(f"writer:     {h['library'] or '(not named)'}" + (f", profile {h['profile']}" if h["profile"] else ""))
    for m in r["metadata"]:
        lines.append(f"metadata:   {m['name']}: " + ", ".join(f"{k}={v}" for k, v in m["metadata"].items()))
    lines.append(f"messages:   {r['messages']:,}")
    if r["start_ns"] is not None:
        lines.append(f"duration:   {r['duration_s']:.3f} s (log time {r['start_ns']} .. {r['end_ns']} ns)")
    if r["topics"]:
        lines.append("topics:")
        w = max(len(t["topic"]) for t in r["topics"])
        for t in r["topics"]:
            schema = t["schema"] or "(no schema)"
            enc = "/".join(x for x in (t["schema_encoding"], t["message_encoding"]) if x)
            extra = ""
            if "samples" in t:
                extra = f"  {t['samples']:,} samples  {_fmt_rate(t)}"
            tag = "" if t["kind"] else "  [skipped]"
            lines.append(f"  {t['topic']:<{w}}  {t['messages']:>9,} msgs  {schema} ({enc}){extra}{tag}")
    lines.append(f"trials:     {r['trials']:,} ({r['valid_trials']:,} valid, {r['invalid_trials']:,} invalid)"
                 + (f"; {r['trials_open']:,} still open where reading stopped" if r.get("trials_open") else ""))
    if r["trials_per_object"]:
        w = max(12, max(len(o) for o in r["trials_per_object"]))
        lines.append("  " + "object".ljust(w) + "".join(f"{p:>10}" for p in PRIMITIVES) + "   (valid/trials)")
        for o, row in r["trials_per_object"].items():
            cells = "".join(f"{row[p]['valid']}/{row[p]['trials']}".rjust(10) for p in PRIMITIVES)
            lines.append("  " + o.ljust(w) + cells)
    if r["trial_duration_s"]:
        lines.append("durations:  " + ", ".join(
            f"{p} {d['mean']:.2f} s ({d['min']:.2f} - {d['max']:.2f})" for p, d in r["trial_duration_s"].items()))
    lines.append(
        f"samples:    {r['samples_emitted']:,} emitted, {r['samples_withheld']:,} withheld, "
        f"{r['samples_outside_trials']:,} outside any trial"
    )
    if r["invalid"]:
        lines.append("invalid trials:")
        for inv in r["invalid"][:20]:
            lines.append(f"  {inv['trial_id']}: " + "; ".join(inv["reasons"]))
        if len(r["invalid"]) > 20:
            lines.append(f"  ... and {len(r['invalid']) - 20} more (see --json)")
    if r["skipped"]:
        lines.append("skipped:")
        for k, v in r["skipped"].items():
            lines.append(f"  {v:,} x {k}")
    src = r["source"]
    if src["log_time_regressions"]:
        lines.append(f"order:      log time goes backwards {src['log_time_regressions']:,} times (replayed as written)")
    if src["other_records"]:
        lines.append("other:      " + ", ".join(f"{v:,} {k}" for k, v in sorted(src["other_records"].items())))
    for h in r["hints"]:
        lines.append(f"hint:       {h}")
    if r["damage"]:
        lines.append("damage:")
        for d in r["damage"]:
            lines.append(f"  {d['path']}: {d['kind']} at byte {d['offset']}"
                         + (f" of {d['size']}" if d["size"] is not None else "")
                         + f" after {d['messages']} messages ({d['detail']})")
    if r["run_error"]:
        lines.append(f"error:      {r['run_error']}")
    lines.append(f"account:    {r['account']}")
    return "\n".join(lines)


def _parse_topic(text: str) -> tuple[str, str]:
    kind, sep, topic = text.partition("=")
    if not sep or kind not in TOPICS or not topic:
        raise UserError(f"--topic {text!r}: expected KIND=TOPIC with KIND one of {', '.join(TOPICS)}")
    return kind, topic


def _cmd(args: argparse.Namespace) -> int:
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.inputs import resolve_inputs
    from streamosr_haptics.workflows.ros2_input import load_profile
    from streamosr_haptics.workflows.table_input import (
        format_table_report,
        inspect_tables,
        is_table_profile,
        profile_of,
        table_files,
        with_options,
    )

    table = load_profile(args.profile)
    if not is_table_profile(table):  # several inputs, a folder, a pattern, a list file, a URL: a report each
        # deferred: the CLI imports every command module to build its parser
        from streamosr_haptics.workflows.inputs import dataset_inputs

        inputs, dataset = dataset_inputs(args.paths, jobs=args.jobs, scheduler=args.scheduler, accept=INSPECTED)
        if dataset:
            return _cmd_dataset(args, inputs)
        args.paths = inputs  # one input: as given, or the one a pattern or a list names
    elif args.jobs != 1 or args.scheduler:
        raise UserError(f"tables (--profile {args.profile}) run in this process: --jobs and --scheduler are for "
                        "datasets of recordings and bags")
    if is_table_profile(table):  # CSV files through a table profile (docs/TABLES.md)
        table = with_options(table, trials=args.trials, labels=args.labels, profile_path=args.profile)
        prof = profile_of(table, args.profile)
        report = inspect_tables(table_files(args.paths, prof), prof)
        if args.json:
            emit_json(report)
        else:
            print(format_table_report(report))
        if not report["ok"]:
            print(f"streamosr: error: {report['damage_report']}", file=sys.stderr)
            return 2
        return 0
    topics = dict(_parse_topic(t) for t in args.topic)
    bags = resolve_inputs(args.paths, accept=INSPECTED).bags
    if bags is not None:  # ROS 2 bags: read through the robot profile (docs/ROS2.md)
        report = inspect_bag(bags, profile=args.profile, trials=args.trials, labels=args.labels,
                             max_gap_ms=args.max_gap_ms, progress=not args.json)
    else:
        report = inspect_recording(args.paths, topics=topics, max_gap_ms=args.max_gap_ms, progress=not args.json)
    stop = {k: report.get(k) for k in ("stopped", "signal", "messages_read", "last_log_time")}
    result = SimpleNamespace(**{**stop, "messages_read": stop["messages_read"] or 0})
    if result.stopped == "signal":
        report["account"] = "PARTIAL (interrupted): " + report["account"]
    if args.json:
        emit_json(report)
    else:
        print(format_bag_report(report) if bags is not None else format_report(report))
    check_complete(result, [], rows=f"{report.get('trials', 0):,} trials described (the account above is partial)",
                   json_emitted=args.json)
    if not report["ok"]:
        print(f"streamosr: error: {report['damage_report'] or report['run_error']}", file=sys.stderr)
        return 2
    return 0


# -- a dataset: one report per input (streamosr.batch, nothing written) ------------------------------
def _inspect_task(path: str, settings: dict[str, Any]) -> Any:
    """One input's report: runs on a Dask worker or in this process."""
    # deferred: the CLI imports every command module to build its parser
    from streamosr.batch import TaskResult
    from streamosr.cli import json_safe
    from streamosr.errors import Interrupted
    from streamosr.io.remote import local_copy, localise
    from streamosr_haptics.workflows.inputs import resolve_inputs

    try:
        with local_copy(path) as local:  # a URL: read here, on the worker
            try:
                bags = resolve_inputs([local], accept=INSPECTED).bags
                if bags is not None:
                    report = inspect_bag(bags, profile=settings["profile"], trials=settings["trials"],
                                         labels=settings["labels"], max_gap_ms=settings["max_gap_ms"])
                else:
                    report = inspect_recording([local], topics=settings["topics"], max_gap_ms=settings["max_gap_ms"])
            except UserError as exc:
                raise UserError(localise(str(exc), local, path)) from None
            report = localise(json_safe(report), local, path)
    except UserError as exc:  # not readable at all: named, the other inputs go on
        return TaskResult(path, error=str(exc).splitlines()[0], info={"input": path, "message": str(exc)})
    if report.get("stopped") == "signal":  # this process was stopped (inputs run here): stop the dataset
        raise Interrupted(int(report.get("signal") or 2))
    report = {"input": path, "bag": bags is not None, **report}
    error = None if report["ok"] else str(report["damage_report"] or report["run_error"]).splitlines()[0]
    return TaskResult(path, error=error, info=report)


def inspect_dataset(inputs: list[str], args: argparse.Namespace, *, quiet: bool = False) -> dict[str, Any]:
    """Inspect every input on its own (as ``streamosr inspect INPUT`` does); the reports in input order."""
    # deferred: the CLI imports every command module to build its parser
    from streamosr.batch import run_batch

    settings = {"topics": dict(_parse_topic(t) for t in args.topic), "max_gap_ms": args.max_gap_ms,
                "profile": args.profile, "trials": args.trials, "labels": args.labels}
    with make_progress("inspect", unit="inputs", quiet=quiet) as bar:
        done = run_batch(inputs, None, task=_inspect_task, task_args=settings, layout="none", jobs=args.jobs,
                         scheduler=args.scheduler, label="inspect", progress=bar, quiet=quiet)
    return _dataset_reports(done)


def _dataset_reports(done: Any) -> dict[str, Any]:
    reports = [done.info[n] if "paths" in done.info.get(n, {}) or "account" in done.info.get(n, {}) else
               {"input": n, "ok": False, "error": done.failed.get(n), **done.info.get(n, {})}
               for n in done.inputs if n in done.info]
    return {
        "inputs": len(done.inputs),
        "inspected": len(reports),
        "ok": not done.failed and len(reports) == len(done.inputs),
        "failed": done.failed,
        "trials": sum(int(r.get("trials") or 0) for r in reports),
        "valid_trials": sum(int(r.get("valid_trials") or 0) for r in reports),
        "messages": sum(int(r.get("messages") or 0) for r in reports),
        "workers": done.workers,
        "reports": reports,
    }


def format_dataset(s: dict[str, Any]) -> str:
    """The reports one after another, each under its input's name, then the total."""
    lines = []
    for r in s["reports"]:
        lines.append(f"== {r['input']} ==")
        if "account" not in r:
            lines.append(f"error:      {r.get('message') or r.get('error')}")
        else:
            lines.append(format_bag_report(r) if r.get("bag") else format_report(r))
        lines.append("")
    bad = f", {len(s['failed'])} damaged or unreadable ({', '.join(s['failed'])})" if s["failed"] else ""
    lines.append(f"total: {s['inspected']} of {s['inputs']} input(s) inspected{bad}; "
                 f"{s['messages']:,} messages, {s['trials']:,} trials ({s['valid_trials']:,} valid)")
    return "\n".join(lines)


def _cmd_dataset(args: argparse.Namespace, inputs: list[str]) -> int:
    # deferred: the CLI imports every command module to build its parser
    from streamosr.errors import Interrupted

    try:
        s = inspect_dataset(inputs, args, quiet=args.json)
    except Interrupted as exc:  # the reports of the inputs done, marked partial; then exit 130 / 143
        s = _dataset_reports(exc.batch)  # type: ignore[attr-defined]
        s["stopped"] = "signal"
        if args.json:
            emit_json(s)
        else:
            print("PARTIAL (interrupted): the reports of the inputs done\n" + format_dataset(s))
        raise Interrupted(exc.signum, f"{exc.account} (their reports above; the others not inspected)",
                          json_emitted=args.json) from None
    if args.json:
        emit_json(s)
    else:
        print(format_dataset(s))
    if s["failed"]:
        print(f"streamosr: error: {failed_inputs(s['failed'], s['inputs'], 'damaged or unreadable')}",
              file=sys.stderr)
        return 2
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "inspect",
        help="what a recording holds (topics, trials, invalid trials, damage)",
        description="Describe an MCAP recording through the same source and decoder the pipelines use. "
        "Exit code 2 when the file is damaged or unreadable (the partial account is printed). Several inputs "
        "(files, folders of them, glob patterns, a list file LIST.txt, fsspec URLs): one report each "
        "(docs/CLUSTER.md), exit code 2 when any is damaged.",
    )
    p.add_argument("paths", nargs="+", metavar="INPUT",
                   help="recording, bag or other MCAP file; several (files, folders, 'rec/*.mcap', LIST.txt, URLs): "
                        "a report each; '-' reads stdin")
    p.add_argument("--topic", action="append", default=[], metavar="KIND=TOPIC",
                   help=f"read KIND ({', '.join(TOPICS)}) from TOPIC (repeatable)")
    p.add_argument("--max-gap-ms", type=float, default=1.5, help="largest sample step that is not a gap (ms)")
    add_bag_arguments(p)
    add_batch_args(p)
    add_common(p)
    p.set_defaults(func=_cmd)
