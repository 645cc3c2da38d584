"""``streamosr replay REC.mcap``: a recording through the whole recogniser, with results.

Runs ``pipelines/replay.toml``: MCAP source -> sensor decoder -> per-primitive
estimators -> steady state (one feature row per exploration) -> open-set split
-> open-set recogniser (``--method``: ``paper``, the paper's novelty gate,
classifier and online clusterer; ``bayes``, the hierarchical Bayesian method;
default: the spec's) -> recognition monitor, and writes every estimate, feature
row, decision and running metric to a results MCAP (JSON with jsonschema per
topic: Foxglove-readable).

The recogniser is trained and evaluated with the paper's protocol: the split
step buffers the feature rows and, at the end of the recording, draws the known
classes (repetition ``--repetition`` of ``--seed``, exactly as ``streamosr
evaluate`` does), trains on 3/4 of their rows and streams the rest plus every
novel row. The ARI curve (ARI against the number of samples fed, the paper's
Fig. 5) is printed as a text plot and, with ``--plot``, saved as a PNG.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

from streamosr.cli import (
    add_command,
    add_common,
    add_print_spec,
    check_complete,
    check_outputs,
    emit_json,
    make_progress,
)
from streamosr.errors import DataError, UserError
from streamosr.io.outfile import PARTIAL_SUFFIX
from streamosr_haptics.operators.messages import PROPERTIES
from streamosr_haptics.pipelines import spec_path
from streamosr_haptics.workflows.commands.curve_plot import save_plot, text_plot
from streamosr_haptics.workflows.live.spec import add_method_option
from streamosr_haptics.workflows.outcome import (
    add_batch_args,
    add_resume_args,
    discard,
    failed_inputs,
    nothing_reached,
    reason_kinds,
    run_resumable,
)
from streamosr_haptics.workflows.ros2_input import add_bag_arguments

__all__ = ["add_parser", "format_summary", "replay", "save_plot", "text_plot"]

DEFAULT_SPEC = spec_path("replay")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "replay",
                    "replay a recording through estimators and the recogniser", __doc__, raw=False)
    p.add_argument("recordings", nargs="+", metavar="INPUT",
                   help="recording or bag to replay; several (files, folders of them, glob patterns ('rec/*.mcap'), "
                        "a list file LIST.txt, fsspec URLs): each replayed on its own into the --out folder "
                        "(docs/CLUSTER.md); '-': standard input")
    p.add_argument("--train-features", metavar="FEATURES.csv", default=None,
                   help="train the recogniser on these feature rows (as `streamosr live` does) and decide each "
                   "exploration when it ends, writing the decision then; without it, the paper's protocol")
    p.add_argument("--seed", type=int, default=0, help="protocol seed (as `evaluate --seed`)")
    p.add_argument("--repetition", type=int, default=0,
                   help="which repetition of the protocol's splits (default 0)")
    p.add_argument("--known-classes", type=int, default=None,
                   help="known classes drawn (default: 60 %% of the recording's objects, the paper's 12 of 20)")
    p.add_argument("--out", default=None,
                   help="results MCAP (default results.mcap); of several inputs: the folder of their results files "
                        "(default results), with FOLDER.manifest.json beside it")
    p.add_argument("--features-out", metavar="CSV", help="also write the feature rows as CSV")
    p.add_argument("--plot", metavar="PNG", help="save the ARI curve as a PNG")
    p.add_argument("--spec", default=str(DEFAULT_SPEC), help="pipeline spec (default pipelines/replay.toml)")
    p.add_argument("--set", action="append", default=[], metavar="STEP.SETTING=VALUE",
                   help="override a step setting, e.g. recognise.settings.clusterer_settings.alpha=0.5 "
                   "(repeatable)")
    add_method_option(p)
    add_bag_arguments(p)
    add_batch_args(p)
    add_resume_args(p, dataset=True)
    add_print_spec(p)
    add_common(p)
    p.set_defaults(func=_cmd)


def replay(
    recordings: list[str],
    *,
    seed: int = 0,
    repetition: int = 0,
    known_classes: int | None = None,
    out: str | None = "results.mcap",
    features_out: str | None = None,
    spec: str | Path = DEFAULT_SPEC,
    overrides: list[str] | None = None,
    quiet: bool = False,
    profile: str | None = None,
    trials: str | None = None,
    labels: str | None = None,
    checkpoint: str | None = None,
    resume: str | None = None,
    checkpoint_every_s: float | None = None,
    method: str | None = None,
    print_spec: bool = False,
) -> dict[str, Any]:
    """Run the replay pipeline; returns the summary (metrics, counts, curve, timing).

    ``method`` (``paper``, ``bayes``) sets the recogniser step's method (None: the spec's).
    ``print_spec``: write the pipeline that would run as a spec to standard output, return ``{}``.

    ``known_classes=None`` draws 60 % of the recording's objects (the paper's
    12 of 20). ROS 2 bags are read through ``profile`` (docs/ROS2.md);
    ``trials``/``labels`` as for estimate. Raises
    :class:`~streamosr.errors.Interrupted` after SIGINT / SIGTERM, once the
    feature rows completed so far are written (``features_out``); the protocol
    itself needs the whole recording.
    """
    # deferred: the CLI imports every command module to build its parser
    from streamosr.pipeline import Pipeline
    from streamosr_haptics.operators.recogniser.features_io import write_features
    from streamosr_haptics.operators.recogniser.protocol import split_seed
    from streamosr_haptics.workflows.inputs import resolve_inputs
    from streamosr_haptics.workflows.live.spec import method_overrides
    from streamosr_haptics.workflows.ros2_input import (
        estimated_wrench,
        load_profile,
        spec_params,
        wire_input,
    )

    overrides = method_overrides(spec, method, overrides)
    inputs = resolve_inputs(recordings)
    recordings, bags = inputs.paths, inputs.bags
    check_outputs(("--out", out), ("--features-out", features_out), ("--checkpoint", checkpoint))
    if known_classes is not None and known_classes < 1:
        raise UserError(f"--known-classes must be >= 1; got {known_classes}")
    if seed < 0 or repetition < 0:
        raise UserError(f"--seed and --repetition must be >= 0; got {seed} and {repetition}")
    params = {"recordings": list(recordings), "out": out or "results.mcap", "write_results": bool(out),
              "seed": seed, "repetition": repetition, "known_classes": known_classes or 0}
    p = Pipeline.from_toml(spec, params=spec_params(spec, params, estimated_wrench(load_profile(profile), profile)))
    for step in ("source", "split", "monitor"):
        if step not in p.steps:
            raise UserError(f"{spec}: the replay spec needs a step named {step!r}")
    seeded = [s for s in p.steps.values() if s.operator in SEEDED]
    if not seeded:
        raise UserError(f"{spec}: the replay spec needs a recogniser: an 'open-set-recogniser' step (or the "
                        "paper's 'novelty-gate', 'nb-classifier' and 'online-clusterer')")
    rs = split_seed(seed, repetition)
    wire_input(p, bags, profile=profile, trials=trials, labels=labels)
    for s in seeded:  # the recogniser is seeded with the split's seed, as `streamosr evaluate` seeds it
        p.configure(s.name, seed=rs)
    for ov in overrides or []:
        p.set(ov)
    built = p.build()
    if print_spec:
        sys.stdout.write(p.to_toml())
        return {}
    ops = built.operators
    split, monitor = ops["split"], ops["monitor"]

    def keep_rows(suffix: str = "") -> list[str]:
        """The feature rows completed so far, kept whatever happened next (``suffix``
        ``.partial``: from a stopped, failed or damaged run, never under a finished table's name)."""
        table = split.table()
        if not (features_out and len(table)):
            return []
        write_features(features_out + suffix, table)
        if not suffix:  # what an earlier run of damaged input left is stale now
            Path(features_out + PARTIAL_SUFFIX).unlink(missing_ok=True)
        return [features_out + suffix]

    t0 = time.perf_counter()
    with make_progress("replay", unit="MB", quiet=quiet) as bar:
        bar.follow(built)
        result = run_resumable(built, checkpoint=checkpoint, resume=resume,
                               checkpoint_every_s=checkpoint_every_s,
                               salvage=lambda: keep_rows(PARTIAL_SUFFIX))
    wall = time.perf_counter() - t0
    table = split.table()
    finished = result.stopped not in ("signal", "error") and not result.error
    keep_rows("" if finished else PARTIAL_SUFFIX)  # a stopped or failed run's table never looks finished
    results = out if out and "results" in built.steps else None
    check_complete(result, [results, features_out if len(table) else None], checkpoint=checkpoint,
                   rows=f"{len(table):,} explorations completed (the protocol's decisions need the whole "
                        "recording: none made)")
    if result.stopped == "error" or result.error:
        kept = f" (feature rows so far in {features_out}{PARTIAL_SUFFIX})" if features_out and len(table) else ""
        msg = str(result.error)
        if "known_classes" in msg:
            msg += "; choose fewer with --known-classes"
        raise DataError(f"replay of {', '.join(recordings)} failed: {msg}{kept}")
    if len(table) == 0:
        discard([results])  # an empty results file must not look like a finished replay
        raise UserError(nothing_reached(result, built, what="the recogniser", inputs=recordings))
    metrics = monitor.stats()
    curve = monitor.curve()
    used, gate, clusterer = recogniser_stats(built)
    summary = {
        "recordings": list(recordings),
        "method": used,
        "seed": seed,
        "repetition": repetition,
        "known_classes": list(getattr(split, "known_", [])),
        "rows": {"explorations": len(table), "valid": int(table.valid.sum()),
                 "invalid": int((~table.valid).sum()), "invalid_reasons": table.invalid_reasons()},
        "split": split.stats(),
        "gate": gate,
        "clusterer": clusterer,
        "metrics": metrics,
        "curve": {"n": curve["n"].tolist(), "ari": curve["ari"].tolist()},
        "results": results,
        "decided": decided(results),
        "features_csv": features_out,
        "wall_s": wall,
        "stopped": result.stopped,
        "warning": result.error,
        "warnings": _warnings(split, table, known_classes),
        "steps": {k: v.to_json() for k, v in result.stats.items()},
    }
    return summary


#: the steps replay seeds with the protocol's seed (the recogniser, or the paper's seeded parts)
SEEDED = ("open-set-recogniser", "novelty-gate", "online-clusterer")
def _on(features: list[str] | None) -> str:
    """What a model of some properties recognises on (nothing for all four)."""
    if not features or len(features) == len(PROPERTIES):
        return ""
    return f"; recognised on {', '.join(features)}{' alone' if len(features) == 1 else ''}"


#: what the summary's "gate" and "clusterer" hold (the paper's steps' stats)
GATE_STATS = ("known", "novel", "rejected", "tau_nov", "promotions", "features")
CLUSTERER_STATS = ("clustered", "clusters", "outliers_removed", "promoted")


def recogniser_stats(built: Any) -> tuple[str | None, dict[str, Any], dict[str, Any]]:
    """(method, the gate's stats, the clusterer's stats) of a built pipeline's recogniser: its
    ``open-set-recogniser`` step's (any method), or the paper's ``novelty-gate`` and
    ``online-clusterer`` steps' (method ``paper``); ``(None, {}, {})`` without a recogniser."""
    ops = built.operators
    for name in built.order:
        if ops[name].name == "open-set-recogniser":
            st = ops[name].stats()
            return (st["method"], {k: st[k] for k in GATE_STATS if k in st},
                    {k: st[k] for k in CLUSTERER_STATS if k in st})
    gate = next((ops[n].stats() for n in built.order if ops[n].name == "novelty-gate"), None)
    clusterer = next((ops[n].stats() for n in built.order if ops[n].name == "online-clusterer"), {})
    return ("paper" if gate is not None else None), gate or {}, clusterer


def _warnings(split: Any, table: Any, asked: int | None) -> list[str]:
    out = []
    used = getattr(split, "known_classes_used_", None)
    if asked is None and used is not None:
        n = len(set(map(str, table.labels)))
        out.append(f"note: {used} of the recording's {n} objects drawn as known classes ({100 * used / n:.0f} %; "
                   "by default 60 % of them, rounded, as the paper's 12 of 20; --known-classes to choose)")
    known = list(getattr(split, "known_", []))
    n_train = int(split.stats().get("train", 0))
    if known and n_train:
        per = n_train / len(known)
        if per < 10:
            out.append(f"{per:.1f} training rows per known class (fewer than 10): tau_nov and the "
                       "class statistics are unreliable")
    return out


#: a replay that decided at most this many explorations prints each of them
TABLE_ROWS = 20


def decided(results: str | None) -> dict[str, Any] | None:
    """What the replay decided, read back from its results file (as ``streamosr decisions`` reads it):
    the counts, the known labels, and the rows themselves."""
    if not results or not Path(results).is_file():
        return None
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.commands.decisions import read_decisions, summary_line

    rows = read_decisions(results)
    return {"known": sum(r["decision"] == "known" for r in rows), "novel": sum(r["decision"] == "novel" for r in rows),
            "rejected": sum(r["decision"] == "rejected" for r in rows),
            "labels": dict(Counter(r["label"] for r in rows if r["label"])),
            "ground_truth": any(r["object"] for r in rows), "summary": summary_line(rows), "rows": rows}


def format_decided(d: dict[str, Any] | None, results: str | None) -> list[str]:
    """The decisions part of a replay's text summary: one line, then each exploration (or where they are)."""
    if d is None:
        return []
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.commands.decisions import format_table

    lines = [f"decided: {d['summary']}"]
    if len(d["rows"]) <= TABLE_ROWS:
        lines += ["  " + line for line in format_table(d["rows"]).splitlines()]
    else:
        lines.append(f"  each exploration: streamosr decisions {results}")
    return lines


def _pct(v: float) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:6.2f} %"


def format_summary(s: dict[str, Any]) -> str:
    """The replay summary as text, with the ARI curve."""
    m, rows, sp = s["metrics"], s["rows"], s["split"]
    lines = [
        f"replay of {', '.join(s['recordings'])}: {rows['explorations']} explorations, "
        f"{rows['valid']} valid, {rows['invalid']} invalid (excluded) in {s['wall_s']:.1f} s",
    ]
    for reason, n in reason_kinds(rows["invalid_reasons"]).items():
        lines.append(f"  invalid: {n} x {reason}")
    lines += [
        f"split (seed {s['seed']}, repetition {s['repetition']}): {len(s['known_classes'])} known "
        f"classes, {sp.get('train', 0)} training rows, {sp.get('test', 0)} streamed",
        f"  known: {', '.join(s['known_classes'])}",
        f"method {s.get('method')}: tau_nov = {s['gate'].get('tau_nov') or float('nan'):.3f}; "
        f"{s['gate'].get('known', 0)} called known, {s['gate'].get('novel', 0)} novel"
        + _on(s["gate"].get("features")),
        *format_decided(s.get("decided"), s.get("results")),
        f"known accuracy   {_pct(m['known_accuracy'])}     novel accuracy   {_pct(m['novel_accuracy'])}",
        f"overall accuracy {_pct(m['overall_accuracy'])}     recognition rate {_pct(m['recognition_rate'])}",
        f"ARI online {_num(_last(s['curve']['ari']))} over {_samples(m['n_routed'])} routed to the clusterer "
        f"(where the curve below ends); after removing {m['n_removed']} outliers at the end "
        f"{_num(m['ari'])} over {m['n_routed'] - m['n_removed']} ({s['clusterer'].get('clusters', 0)} clusters kept)",
    ]
    if s.get("results"):
        lines.append(f"results: {s['results']}")
    lines.append("")
    lines.append(text_plot(s["curve"]["n"], s["curve"]["ari"],
                           title="online ARI against the number of testing samples fed"))
    return "\n".join(lines)


def _samples(n: int) -> str:
    """>>> _samples(1), _samples(2)
    ('1 sample', '2 samples')
    """
    return f"{n:,} sample{'' if n == 1 else 's'}"


def _last(v: list[float]) -> float:
    return float(v[-1]) if len(v) else math.nan


def _num(v: float) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.3f}"


def _cmd(args: argparse.Namespace) -> int:
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.inputs import dataset_inputs

    check_outputs(("--plot", args.plot))
    if args.print_spec:  # a dataset's inputs each run alone, through the pipeline of its first one
        return _print_spec(args, dataset_inputs(args.recordings, jobs=1, scheduler=None, resume=False)[0][:1])
    one_pipeline = bool(args.checkpoint) or bool(args.resume)
    if one_pipeline and (args.jobs != 1 or args.scheduler):
        raise UserError("--checkpoint / --resume STATE.npz runs in this process: --jobs and --scheduler are for "
                        "datasets of recordings and bags")
    if not one_pipeline:
        inputs, dataset = dataset_inputs(args.recordings, jobs=args.jobs, scheduler=args.scheduler,
                                         resume=args.resume == "")
        if dataset:
            return _cmd_dataset(args, inputs)
        args.recordings = inputs  # one input: as given, or the one a pattern or a list names
    if args.resume == "":
        raise UserError("--resume alone continues an interrupted run of a dataset; for one recording give "
                        "the checkpoint: --resume STATE.npz")
    args.out = args.out or "results.mcap"
    if args.train_features:
        return _cmd_streaming(args)
    s = replay(args.recordings, seed=args.seed, repetition=args.repetition,
               known_classes=args.known_classes, out=args.out, features_out=args.features_out,
               spec=args.spec, overrides=args.set, quiet=args.json, profile=args.profile,
               trials=args.trials, labels=args.labels, checkpoint=args.checkpoint,
               resume=args.resume, checkpoint_every_s=args.checkpoint_every, method=args.method)
    return _report(s, args, format_summary, f"seed {s['seed']}")


def _print_spec(args: argparse.Namespace, recordings: list[str]) -> int:
    """``--print-spec``: the pipeline replay would run over ``recordings``, as a spec."""
    out = args.out or "results.mcap"
    if args.train_features:
        replay_streaming(recordings, args.train_features, out=out, features_out=args.features_out,
                         spec=None if args.spec == str(DEFAULT_SPEC) else args.spec, overrides=args.set, quiet=True,
                         profile=args.profile, trials=args.trials, labels=args.labels, method=args.method,
                         print_spec=True)
    else:
        replay(recordings, seed=args.seed, repetition=args.repetition, known_classes=args.known_classes, out=out,
               features_out=args.features_out, spec=args.spec, overrides=args.set, quiet=True, profile=args.profile,
               trials=args.trials, labels=args.labels, method=args.method, print_spec=True)
    return 0


def _report(s: dict[str, Any], args: argparse.Namespace, fmt: Any, what: str) -> int:
    """Warnings on stderr, the plot, then the summary (text or ``--json``)."""
    for w in s.get("warnings", []):
        print(f"streamosr: {'' if w.startswith('note:') else 'warning: '}{w}", file=sys.stderr)
    if args.plot:
        save_plot(s["curve"], args.plot, title=f"{', '.join(s['recordings'])}, {what}")
        s["plot"] = args.plot
    if args.json:
        d = s.get("decided")  # each exploration: `streamosr decisions --json`
        emit_json({**s, "decided": {k: v for k, v in d.items() if k != "rows"} if d else d})
    else:
        print(fmt(s))
        if args.plot:
            print(f"ARI curve: {args.plot}")
    if s.get("warning"):
        print(f"streamosr: warning: {s['warning']}", file=sys.stderr)
    return 0


# -- streaming replay: a trained model, each decision when its exploration ends, as live -------------
def replay_streaming(
    recordings: list[str],
    train_features: str,
    *,
    out: str | None = "results.mcap",
    features_out: str | None = None,
    spec: str | None = None,
    overrides: list[str] | None = None,
    quiet: bool = False,
    checkpoint: str | None = None,
    resume: str | None = None,
    checkpoint_every_s: float | None = None,
    profile: str | None = None,
    trials: str | None = None,
    labels: str | None = None,
    method: str | None = None,
    print_spec: bool = False,
) -> dict[str, Any]:
    """The live pipeline over recordings: the recogniser trained on ``train_features`` up front.

    Every exploration is decided the moment its last trial ends (its decision's
    log time is that of its feature row), exactly as a live worker decides it:
    the same spec (``pipelines/live.toml``), the same operators, fitted the same
    way; only the zenoh source and sink become ``mcap-source`` and ``mcap-sink``.
    ROS 2 bags are read as :func:`replay` reads them (``profile``, ``trials``, ``labels``);
    ``method`` and ``print_spec`` as for :func:`replay`.
    """
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.inputs import resolve_inputs
    from streamosr_haptics.workflows.live.command import DEFAULT_SPEC as LIVE_SPEC
    from streamosr_haptics.workflows.live.command import (
        check_training,
        fit_recogniser,
        live_to_recording,
    )
    from streamosr_haptics.workflows.live.spec import method_overrides
    from streamosr_haptics.workflows.ros2_input import estimated_wrench, load_profile, wire_input

    spec = spec or LIVE_SPEC
    if estimated_wrench(load_profile(profile), profile):
        raise UserError(f"{profile}: force.estimated = true: the live spec has no offset compensation "
                        "(wrench-offset); replay without --train-features, or estimate the features first")
    overrides = method_overrides(spec, method, overrides)
    inputs = resolve_inputs(recordings)
    recordings, bags = inputs.paths, inputs.bags
    check_outputs(("--out", out), ("--features-out", features_out), ("--checkpoint", checkpoint))
    if not Path(train_features).is_file():
        raise UserError(f"--train-features {train_features}: no such file")
    warnings = check_training(train_features, spec, overrides)
    p = live_to_recording(spec, recordings, overrides=overrides, train_features=train_features, out=out)
    wire_input(p, bags, profile=profile, trials=trials, labels=labels)
    if features_out:
        # deferred: the CLI imports every command module to build its parser
        from streamosr_haptics.workflows.commands.estimate import BASE_COLUMNS

        p.add("features_csv", "csv-sink", inputs=["steady"], path=features_out, topics=["/features"],
              columns=BASE_COLUMNS + ["session"])
    built = p.build()
    if print_spec:
        sys.stdout.write(p.to_toml())
        return {}
    if not resume:
        fit_recogniser(built)  # once, up front, as the worker fits it for a new robot
    t0 = time.perf_counter()
    with make_progress("replay", unit="MB", quiet=quiet) as bar:
        bar.follow(built)
        result = run_resumable(built, checkpoint=checkpoint, resume=resume,
                               checkpoint_every_s=checkpoint_every_s)
    wall = time.perf_counter() - t0
    ops = built.operators
    monitor = next((ops[n] for n in built.order if ops[n].name == "recognition-monitor"), None)
    steady = next((ops[n] for n in built.order if ops[n].name == "steady-state"), None)
    rows = int(steady.stats().get("rows", 0)) if steady is not None else 0
    check_complete(result, [out, features_out], checkpoint=checkpoint,
                   rows=f"{rows:,} explorations decided")
    if result.stopped == "error":
        raise DataError(f"replay of {', '.join(recordings)} failed: {result.error}")
    if rows == 0:
        discard([out, features_out])  # empty outputs must not look like a finished replay
        raise UserError(nothing_reached(result, built, what="the recogniser", inputs=recordings))
    used, gate, clusterer = recogniser_stats(built)
    metrics = monitor.stats() if monitor is not None else {}
    curve = monitor.curve() if monitor is not None else {"n": [], "ari": []}
    return {
        "recordings": list(recordings),
        "mode": "streaming",
        "method": used,
        "train_features": train_features,
        "explorations": rows,
        "decisions": int(gate.get("known", 0)) + int(gate.get("novel", 0)),
        "rejected": int(gate.get("rejected", 0)),
        "with_ground_truth": int(metrics.get("n", 0)),
        "decided": decided(out),
        "gate": gate,
        "clusterer": clusterer,
        "metrics": metrics,
        "curve": {"n": list(map(float, curve["n"])), "ari": list(map(float, curve["ari"]))},
        "results": out,
        "features_csv": features_out,
        "wall_s": wall,
        "stopped": result.stopped,
        "warning": result.error,
        "warnings": warnings,
        "steps": {k: v.to_json() for k, v in result.stats.items()},
    }


def format_streaming(s: dict[str, Any]) -> str:
    """The streaming replay's summary as text: what was decided, then how well (with ground truth)."""
    m = s["metrics"]
    lines = [
        f"replay of {', '.join(s['recordings'])} with the recogniser trained on {s['train_features']}: "
        f"{s['explorations']} explorations, {s['decisions']} decided as each ended"
        + (f", {s['rejected']} rejected" if s.get("rejected") else "") + f", in {s['wall_s']:.1f} s",
        f"method {s.get('method')}: tau_nov = {s['gate'].get('tau_nov') or float('nan'):.3f}; "
        f"{s['gate'].get('known', 0)} called known, {s['gate'].get('novel', 0)} novel"
        + _on(s["gate"].get("features")),
        *format_decided(s.get("decided"), s.get("results")),
    ]
    if not s.get("with_ground_truth"):
        lines.append("no ground truth (the recording does not name its objects): no accuracy or ARI")
        if s.get("results"):
            lines.append(f"results: {s['results']}")
        return "\n".join(lines)
    lines += [
        f"known accuracy   {_pct(m.get('known_accuracy'))}     novel accuracy   {_pct(m.get('novel_accuracy'))}",
        f"overall accuracy {_pct(m.get('overall_accuracy'))}     recognition rate {_pct(m.get('recognition_rate'))}",
        f"ARI online {_num(_last(s['curve']['ari']))} over {_samples(m.get('n_routed', 0))} routed to the "
        "clusterer (where the curve below ends)",
    ]
    if s.get("results"):
        lines.append(f"results: {s['results']}")
    lines += ["", text_plot(s["curve"]["n"], s["curve"]["ari"],
                            title="online ARI against the number of explorations decided")]
    return "\n".join(lines)


def _cmd_streaming(args: argparse.Namespace) -> int:
    s = replay_streaming(args.recordings, args.train_features, out=args.out, features_out=args.features_out,
                         spec=None if args.spec == str(DEFAULT_SPEC) else args.spec, overrides=args.set,
                         quiet=args.json, checkpoint=args.checkpoint, resume=args.resume,
                         checkpoint_every_s=args.checkpoint_every, profile=args.profile, trials=args.trials,
                         labels=args.labels, method=args.method)
    return _report(s, args, format_streaming, "streaming")


# -- a dataset: every input replayed on its own, one results file each (streamosr.batch) -------------
#: each input's results file in the output folder: NAME.results.mcap (workflows.inputs.output_names)
RESULTS_SUFFIX = ".results.mcap"
DATASET_OUT = "results"


def _dataset_config(args: argparse.Namespace) -> dict[str, Any]:
    """What besides an input's bytes decides its results (a manifest made otherwise reuses nothing)."""
    # deferred: the CLI imports every command module to build its parser
    import streamosr
    from streamosr.batch import digest

    spec = args.spec
    if args.train_features and spec == str(DEFAULT_SPEC):
        # deferred: the CLI imports every command module to build its parser
        from streamosr_haptics.workflows.live.command import DEFAULT_SPEC as LIVE_SPEC

        spec = str(LIVE_SPEC)

    def file(path: str | None) -> dict[str, str] | None:
        return None if not path else {"path": path, "sha256": digest(path)}

    return {
        "command": "replay",
        "streamosr_version": streamosr.__version__,
        "pipeline": {"spec": str(spec), "sha256": digest(str(spec)), "overrides": list(args.set)},
        "method": args.method,
        "train_features": file(args.train_features),
        "seed": args.seed, "repetition": args.repetition, "known_classes": args.known_classes,
        "robot_profile": file(args.profile),
        "trials": args.trials,
        "labels": file(args.labels),
    }


def _replay_task(path: str, settings: dict[str, Any]) -> Any:
    """One input's results file and summary: runs on a Dask worker or in this process."""
    # deferred: the CLI imports every command module to build its parser
    import tempfile

    # deferred: the CLI imports every command module to build its parser
    from streamosr.batch import TaskResult
    from streamosr.cli import json_safe
    from streamosr.io.remote import local_copy, localise

    name = settings["names"][path]
    with tempfile.TemporaryDirectory(prefix="streamosr-replay-") as tmp:
        out = str(Path(tmp) / name)
        try:
            with local_copy(path) as local:  # a URL: read here, on the worker
                try:
                    if settings["train_features"]:
                        s = replay_streaming([local], settings["train_features"], out=out, spec=settings["spec"],
                                             overrides=settings["overrides"], quiet=True,
                                             profile=settings["profile"], trials=settings["trials"],
                                             labels=settings["labels"], method=settings["method"])
                    else:
                        s = replay([local], seed=settings["seed"], repetition=settings["repetition"],
                                   known_classes=settings["known_classes"], out=out, spec=settings["spec"],
                                   overrides=settings["overrides"], quiet=True, profile=settings["profile"],
                                   trials=settings["trials"], labels=settings["labels"], method=settings["method"])
                except UserError as exc:  # a damaged input: the damage, not the task's temporary files
                    raise UserError(localise(getattr(exc, "report", "") or str(exc), local, path)) from None
                s = localise(json_safe(s), local, path)
        except UserError as exc:  # a damaged input: named, the other inputs go on
            why = str(exc).splitlines()[0].split("; streamosr reads ")[0].removeprefix(f"{path}: ")
            return TaskResult(path, error=why, info={"input": path, "message": str(exc)})
        data = Path(out).read_bytes() if Path(out).is_file() else b""
    s.pop("steps", None)
    s.pop("curve", None)
    if s.get("decided"):
        s["decided"] = {k: v for k, v in s["decided"].items() if k != "rows"}
    s["recordings"] = [path]
    s["results"] = str(Path(settings["out"]) / name) if data else None
    warning = "; ".join(w for w in s.get("warnings", []) if not w.startswith("note:")) or s.get("warning")
    return TaskResult(path, files={name: data} if data else {}, warning=warning or None,
                      info={"input": path, **s})


def replay_dataset(inputs: list[str], out: str, args: argparse.Namespace, *, quiet: bool = False) -> dict[str, Any]:
    """Replay every input on its own (as ``streamosr replay INPUT`` replays it) into ``out/`` (one
    ``NAME.results.mcap`` each, :data:`RESULTS_SUFFIX`), with ``out.manifest.json`` beside it; inputs
    unchanged since are not replayed again. Raises :class:`~streamosr.errors.Interrupted` after
    SIGINT / SIGTERM (``out.partial/`` and its manifest hold the inputs done; ``--resume`` continues).
    """
    # deferred: the CLI imports every command module to build its parser
    from streamosr.batch import run_batch
    from streamosr_haptics.workflows.inputs import check_folder, output_names

    check_folder(out, inputs)
    names = output_names(inputs, RESULTS_SUFFIX)
    spec = None if args.train_features and args.spec == str(DEFAULT_SPEC) else args.spec
    if args.train_features and not Path(args.train_features).is_file():
        raise UserError(f"--train-features {args.train_features}: no such file")
    settings = {"names": names, "out": out, "train_features": args.train_features, "spec": spec,
                "overrides": list(args.set), "seed": args.seed, "repetition": args.repetition,
                "known_classes": args.known_classes, "profile": args.profile, "trials": args.trials,
                "labels": args.labels, "method": args.method}
    if args.known_classes is not None and args.known_classes < 1:
        raise UserError(f"--known-classes must be >= 1; got {args.known_classes}")
    if args.seed < 0 or args.repetition < 0:
        raise UserError(f"--seed and --repetition must be >= 0; got {args.seed} and {args.repetition}")
    t0 = time.perf_counter()
    with make_progress("replay", unit="inputs", quiet=quiet) as bar:
        done = run_batch(inputs, out, task=_replay_task, task_args=settings, config=_dataset_config(args),
                         layout="files", names_of=lambda n: [names[n]], jobs=args.jobs, scheduler=args.scheduler,
                         resume=args.resume == "", label="replay", progress=bar, quiet=quiet)
    return _dataset_summary(done, out, time.perf_counter() - t0)


def _dataset_summary(done: Any, out: str, wall: float) -> dict[str, Any]:
    per = []
    for name in done.inputs:
        info = dict(done.info.get(name) or {"input": name})
        info["status"] = "failed" if name in done.failed else "ok"
        info["reused"] = name in done.reused_inputs
        if name in done.failed:
            info["reason"] = done.failed[name]
        per.append(info)
    ok = [p for p in per if p["status"] == "ok"]

    def total(*keys: str) -> int:
        n = 0
        for p in ok:
            v: Any = p
            for k in keys:
                v = v.get(k) if isinstance(v, dict) else None
            n += int(v or 0)
        return n

    explorations = total("rows", "explorations") + total("explorations")
    return {
        "out": out,
        **done.figures(),
        "explorations": explorations,
        "valid": total("rows", "valid") if any("rows" in p for p in ok) else None,
        "decided": {k: total("decided", k) for k in ("known", "novel", "rejected")},
        "wall_s": wall,
        "replays": per,
    }


def format_dataset(s: dict[str, Any]) -> str:
    """A dataset replay's text summary: a line per input, then the total."""
    lines = []
    for p in s["replays"]:
        name = p["input"]
        if p["status"] == "failed":
            lines.append(f"{name}: failed: {p.get('reason')}")
            continue
        if "rows" in p:  # the paper's protocol
            r = p["rows"]
            what = f"{r['explorations']} explorations ({r['valid']} valid, {r['invalid']} invalid)"
        else:
            what = f"{p.get('explorations', 0)} explorations, {p.get('decisions', 0)} decided as each ended"
        d = p.get("decided") or {}
        if d.get("summary"):
            what += f"; decided: {d['summary']}"
        m = p.get("metrics") or {}
        if m.get("known_accuracy") is not None or m.get("novel_accuracy") is not None:
            what += (f"; known accuracy {_pct(m.get('known_accuracy')).strip()}, novel accuracy "
                     f"{_pct(m.get('novel_accuracy')).strip()}")
        if "ari" in m and "rows" in p:
            what += f", ARI {_num(m.get('ari'))}"
        where = p.get("results") or "no results file"
        lines.append(f"{name}: {what} -> {where}" + (" (unchanged: kept)" if p.get("reused") else ""))
    dec = s["decided"]
    valid = f" ({s['valid']} valid)" if s.get("valid") is not None else ""
    reused = f", {s['reused']} unchanged reused" if s["reused"] else ""
    failed = f", {len(s['failed'])} failed" if s["failed"] else ""
    lines.append(f"total: {s['inputs']} input(s), {s['processed']} replayed{reused}{failed}; "
                 f"{s['explorations']} explorations{valid}; {dec['known']} called known, {dec['novel']} novel, "
                 f"{dec['rejected']} rejected; in {s['wall_s']:.1f} s")
    lines.append(f"results: {s['out']}/ (manifest {s['manifest']})")
    return "\n".join(lines)


def _cmd_dataset(args: argparse.Namespace, inputs: list[str]) -> int:
    if args.plot or args.features_out:
        which = "--plot" if args.plot else "--features-out"
        raise UserError(f"{which} is for one input; a dataset writes each input's results file into --out "
                        "(the features of a dataset: `streamosr estimate`)")
    out = (args.out or DATASET_OUT).rstrip("/") or "."
    s = replay_dataset(inputs, out, args, quiet=args.json)
    for p in s["replays"]:
        if p["status"] == "ok" and not p["reused"]:
            for w in p.get("warnings") or []:
                if not w.startswith("note:"):
                    print(f"streamosr: warning: {p['input']}: {w}", file=sys.stderr)
    if args.json:
        emit_json(s)
    else:
        print(format_dataset(s))
    if s["failed"]:
        raise UserError(f"{failed_inputs(s['failed'], s['inputs'], 'could not be replayed', ': see the summary')}; "
                        f"the other inputs' results are in {out}/")
    return 0
