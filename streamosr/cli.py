"""The ``streamosr`` command line.

The engine provides ``run`` (any pipeline spec), ``operators`` (what is
registered) and ``bench``; other packages add commands through the
``streamosr.commands`` entry point group (a callable taking the argparse
sub-parsers). A user's mistake is one line on stderr and exit code 2.

(Why this module is over 400 lines: besides the engine's three commands it holds the helpers
every command shares, JSON output, progress, output checks and the exit-code handling of
interrupts; each is small, and every command imports them all.)
"""

from __future__ import annotations

import argparse
import difflib
import gc
import json
import os
import re
import sys
from collections.abc import Callable, Sequence
from importlib.metadata import entry_points
from typing import Any, NoReturn

from streamosr import __version__
from streamosr.errors import DamagedInput, DataError, Interrupted, SpecError, StepError, UserError

__all__ = [
    "add_common",
    "add_print_spec",
    "check_complete",
    "check_outputs",
    "emit_json",
    "json_safe",
    "main",
    "make_progress",
    "outputs_account",
    "run_pipeline",
]

def add_print_spec(p: argparse.ArgumentParser) -> None:
    """``--print-spec``: print the pipeline the command would run, as a spec ``streamosr run`` runs,
    and exit (:meth:`streamosr.pipeline.Pipeline.to_toml`)."""
    p.add_argument("--print-spec", action="store_true",
                   help="print the pipeline that would run (its spec with every parameter filled in and the "
                        "command's rewrites applied, which `streamosr run` runs as it is) and exit")


def add_common(p: argparse.ArgumentParser) -> None:
    """Options every command shares."""
    p.add_argument("--json", action="store_true", help="print a machine-readable result on stdout")


def add_command(sub: argparse._SubParsersAction, name: str, help: str, doc: str | None, *,
                raw: bool = True) -> argparse.ArgumentParser:
    """The parser of command ``name``: its description is the module docstring ``doc`` after its
    first paragraph, kept as written (``raw``) or reflowed."""
    return sub.add_parser(name, help=help, description=doc.split("\n\n", 1)[1] if doc else None,
                          formatter_class=argparse.RawDescriptionHelpFormatter if raw
                          else argparse.HelpFormatter)


def emit_json(obj: Any) -> None:
    """Print ``obj`` as JSON on stdout (NaN as null)."""
    print(json.dumps(json_safe(obj), indent=2, sort_keys=False))


def json_safe(obj: Any) -> Any:
    """``obj`` with NaN and infinities as ``None`` and numpy values as Python ones (for JSON).

    >>> json_safe({"a": float("nan"), "b": [1.5]})
    {'a': None, 'b': [1.5]}
    """
    import math

    if isinstance(obj, float) and (math.isnan(obj) or math.isinf(obj)):
        return None
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    try:
        import numpy as np

        if isinstance(obj, np.generic):
            return json_safe(obj.item())
        if isinstance(obj, np.ndarray):
            return json_safe(obj.tolist())
    except ImportError:  # pragma: no cover
        pass
    return obj


class _Progress:
    """A rich progress bar on a terminal (done / total in ``unit``, elapsed, time left); nothing when
    stderr is not a TTY. A total of ``None`` shows what is done so far and the time elapsed."""

    def __init__(self, description: str, total: float | None, enabled: bool, unit: str = ""):
        self._bar = None
        self.unit = unit
        self._description = description
        if enabled:
            from rich.progress import (
                BarColumn,
                Progress,
                TaskProgressColumn,
                TextColumn,
                TimeElapsedColumn,
            )

            self._bar = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                TaskProgressColumn(),
                _Amount(unit),
                TimeElapsedColumn(),
                _TimeLeft(),
                transient=True,
                console=_stderr_console(),
            )
            self._bar.start()
            self._task = self._bar.add_task(description, total=total)

    def update(self, completed: float, total: float | None = None) -> None:
        if self._bar is not None:
            if total is not None:
                self._bar.update(self._task, completed=completed, total=total)
            else:
                self._bar.update(self._task, completed=completed)

    def describe(self, text: str) -> None:
        """Show ``text`` after the bar's description (e.g. inputs done, failed and left)."""
        if self._bar is not None:
            self._bar.update(self._task, description=f"{self._description}: {text}")

    def advance(self, n: float = 1) -> None:
        if self._bar is not None:
            self._bar.advance(self._task, n)

    def follow(self, built: Any) -> None:
        """Show how far the sources of ``built`` have read their files (sources with ``on_progress``:
        bytes read of the files' total), in MB."""
        if self._bar is None:
            return
        srcs = [built.operators[s] for s in built.sources if hasattr(built.operators[s], "on_progress")]
        seen: dict[int, tuple[int, int | None]] = {}

        def callback(i: int) -> Callable[[int, int | None], None]:
            def fn(done: int, total: int | None) -> None:
                seen[i] = (done, total)
                totals = [t for _, t in seen.values()]
                whole = None if len(seen) < len(srcs) or None in totals else sum(t or 0 for t in totals)
                self.update(sum(d for d, _ in seen.values()) / 1e6, None if whole is None else whole / 1e6)

            return fn

        for i, src in enumerate(srcs):
            src.on_progress(callback(i))

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None

    def __enter__(self) -> _Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _amount(v: float) -> str:
    return f"{v:,.0f}" if float(v).is_integer() or abs(v) >= 100 else f"{v:,.1f}"


def _Amount(unit: str) -> Any:  # noqa: N802 - a rich column, made when rich is imported
    from rich.progress import ProgressColumn
    from rich.text import Text

    class Amount(ProgressColumn):
        """``done/total unit`` (``done unit`` while the total is unknown)."""

        def render(self, task: Any) -> Text:
            done = _amount(task.completed)
            text = f"{done}/{_amount(task.total)}" if task.total is not None else done
            return Text(f"{text} {unit}".rstrip(), style="progress.download")

    return Amount()


def _TimeLeft() -> Any:  # noqa: N802
    from rich.progress import TimeRemainingColumn
    from rich.text import Text

    class TimeLeft(TimeRemainingColumn):
        """``ETA 0:01:02`` once the total is known."""

        def render(self, task: Any) -> Text:
            if task.total is None:
                return Text("")
            return Text("ETA ") + super().render(task)

    return TimeLeft()


def _stderr_console() -> Any:
    from rich.console import Console

    return Console(stderr=True)


def make_progress(description: str, total: float | None = None, *, unit: str = "", quiet: bool = False) -> _Progress:
    """A progress bar shown only when stderr is a terminal (and not ``quiet``); ``unit`` names what is
    counted (``trials``, ``MB`` of input: :meth:`_Progress.follow`)."""
    enabled = not quiet and sys.stderr.isatty() and os.environ.get("STREAMOSR_NO_PROGRESS") is None
    return _Progress(description, total, enabled, unit)


def outputs_account(paths: Sequence[str | None]) -> str:
    """What an interrupted command left on disk: ``wrote f.csv.partial (1.2 kB)``, ...

    Looks for ``PATH.partial`` (what a stopped sink leaves) and ``PATH``.
    """
    # deferred: start-up of every streamosr command; only this one needs it
    from streamosr.io.outfile import PARTIAL_SUFFIX

    parts = []
    for p in paths:
        if not p or p == "-":
            continue
        for cand in (p + PARTIAL_SUFFIX, p):
            if os.path.isfile(cand):
                parts.append(f"{cand} ({os.path.getsize(cand):,} bytes)")
                break
    return ("wrote " + ", ".join(parts)) if parts else "wrote nothing"


def check_complete(result: Any, outputs: Sequence[str | None] = (), *, checkpoint: str | None = None,
                   rows: str = "", json_emitted: bool = False) -> None:
    """Raise :class:`Interrupted` (exit 130/143, one line) if a run was stopped by a signal.

    The line says where the run stopped (log time, messages read, ``rows``),
    what it wrote (the ``.partial`` files the sinks left) and how to resume.
    """
    if getattr(result, "stopped", None) != "signal":
        return
    where = f"after {result.messages_read:,} messages"
    if result.last_log_time is not None:
        where += f" (log time {result.last_log_time} ns)"
    if rows:
        where += f", {rows}"
    account = f"{where}; {outputs_account(outputs)}"
    if checkpoint:
        account += f"; state in {checkpoint} (continue with --resume {checkpoint})"
    raise Interrupted(result.signal or 2, account, details={"messages_read": result.messages_read,
                                                           "last_log_time": result.last_log_time},
                      json_emitted=json_emitted)


def damage_account(exc: DamagedInput, built: Any, also: Sequence[str] = ()) -> DamagedInput:
    """``exc`` (a source met damaged input), saying what the run wrote and how to keep it.

    The sinks of ``built`` keep their ``.partial`` files, holding everything computed from the
    readable input (``also``: files the command wrote from it besides); the same run with the
    source's ``on_damage = "warn"`` writes the same output as the finished file.
    """
    # deferred: start-up of every streamosr command; only this one needs it
    from streamosr.operator import Sink

    ops = built.operators
    paths = [getattr(ops[n], "path", None) for n in built.order if isinstance(ops[n], Sink)]
    paths = [p for p in paths if isinstance(p, str)] + list(also)
    srcs = [n for n in built.sources if "on_damage" in getattr(type(ops[n]), "params", {})]
    keep = " or ".join(f"--set {n}.on_damage=warn" for n in srcs)
    msg = f"{exc}; {outputs_account(paths)}, all that was computed from the readable input"
    if keep and paths:
        msg += f" ({keep} keeps it as the finished output)"
    if exc.hint:
        msg += f"; {exc.hint}"
    out = DamagedInput(msg)
    out.report = exc.report or str(exc)  # the damage alone (a dataset's task reports that)
    out.hint = exc.hint
    return out


def check_outputs(*pairs: tuple[str, str | None]) -> None:
    """Check up front that every output path given can be written: ``("--out", path), ...``."""
    # deferred: start-up of every streamosr command; only this one needs it
    from streamosr.io.outfile import check_writable

    for what, path in pairs:
        if path:
            check_writable(path, what)


def run_pipeline(
    spec: str,
    overrides: Sequence[str] = (),
    *,
    stats: bool = False,
    as_json: bool = False,
    quiet: bool = False,
    max_messages: int | None = None,
    checkpoint: str | None = None,
    checkpoint_every_s: float | None = None,
    resume: str | None = None,
    params: dict[str, Any] | None = None,
) -> Any:
    """Build and run a spec file (``params`` fill its ``[params]``); returns the
    :class:`~streamosr.runner.RunResult`."""
    # deferred: start-up of every streamosr command; only this one needs it
    from streamosr.errors import DataError
    from streamosr.pipeline import Pipeline
    from streamosr.runner import Runner
    from streamosr.state import load_state

    built = Pipeline.from_toml(spec, list(overrides), params=params).build()
    with make_progress(f"{built.name}", unit="MB", quiet=quiet or as_json) as bar:
        bar.follow(built)
        runner = Runner(built, max_messages=max_messages, checkpoint=checkpoint,
                        checkpoint_every_s=checkpoint_every_s)
        if resume:
            try:
                runner.restore(load_state(resume))
            except (ValueError, KeyError, TypeError) as exc:
                raise DataError(f"{resume}: cannot resume from this state file: {exc}") from None
        try:
            result = runner.run()
        except DamagedInput as exc:
            raise damage_account(exc, built) from None
    return result


def _spec_outputs(spec: str, overrides: Sequence[str], params: dict[str, Any] | None = None) -> list[str]:
    """The ``path`` settings of a spec's sink steps (to check and report them)."""
    # deferred: start-up of every streamosr command; only this one needs it
    from streamosr.operator import Sink
    from streamosr.pipeline import Pipeline
    from streamosr.registry import resolve

    p = Pipeline.from_toml(spec, list(overrides), params=params)
    out = []
    for step in p.steps.values():
        path = step.settings.get("path")
        if not isinstance(path, str):
            continue
        try:
            cls = step.operator if isinstance(step.operator, type) else resolve(step.operator)
        except Exception:  # reported by the spec's own validation when it is built
            continue
        if issubclass(cls, Sink):
            out.append(path)
    return out


def _spec_params(given: Sequence[str]) -> dict[str, Any]:
    """``--param NAME=VALUE`` options as a dict (a name given twice: the last wins)."""
    # deferred: start-up of every streamosr command; only this one needs it
    from streamosr.pipeline import parse_param

    return dict(parse_param(text) for text in given)


def _print_params(spec: str) -> int:
    """``run SPEC --help-params``: the spec's parameters, their defaults and docs."""
    # deferred: start-up of every streamosr command; only this one needs it
    from streamosr.pipeline import Pipeline

    declared = Pipeline.declared(spec)
    if not declared:
        print(f"{spec}: no parameters ([params] table)")
        return 0
    print(f"{spec}: parameters (--param NAME=VALUE; the value is TOML, else a string)")
    for par in declared.values():
        default = "required" if par.required else f"default {json.dumps(par.default)}"
        print(f"  {par.name:<16} {default}" + (f"\n  {'':<16} {par.doc}" if par.doc else ""))
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    if args.help_params:
        return _print_params(args.spec)
    params = _spec_params(args.param)
    if args.print_spec:
        # deferred: start-up of every streamosr command; only this one needs it
        from streamosr.pipeline import Pipeline

        p = Pipeline.from_toml(args.spec, list(args.set), params=params)
        p.build()  # a spec that would not run is not printed as one that does
        sys.stdout.write(p.to_toml())
        return 0
    outputs = _spec_outputs(args.spec, args.set, params)
    check_outputs(*((f"output of {args.spec}", o) for o in outputs), ("--stats-json", args.stats_json),
                  ("--checkpoint", args.checkpoint))
    try:
        result = run_pipeline(args.spec, args.set, params=params, stats=args.stats, as_json=args.json,
                              max_messages=args.max_messages, checkpoint=args.checkpoint,
                              checkpoint_every_s=args.checkpoint_every, resume=args.resume)
    except DamagedInput:
        raise  # run_pipeline said what was written
    except DataError as exc:  # other bad input met on the way: say what was kept
        raise DataError(f"{exc}; kept: {outputs_account(outputs).removeprefix('wrote ')}") from None
    if args.json:
        emit_json(result.to_json())
    else:
        if args.stats:
            print(result.format_table(), file=sys.stderr)
    if args.stats_json:
        _write_json(args.stats_json, result.to_json())
    check_complete(result, outputs + [args.stats_json], checkpoint=args.checkpoint, json_emitted=args.json)
    if not args.json:
        print(f"{result.pipeline}: {result.stopped}; "
              f"{sum(s.messages_in for s in result.stats.values())} messages through "
              f"{len(result.stats)} steps in {result.wall_s:.2f} s"
              + (f"; {result.dead_letter_count} dead letters" if result.dead_letter_count else ""))
    if result.error:
        print(f"streamosr: warning: {result.error}", file=sys.stderr)
    return 0 if result.stopped in ("end", "limit") else 1


def _write_json(path: str, obj: Any) -> None:
    try:
        with open(path, "w") as f:
            json.dump(json_safe(obj), f, indent=2)
    except OSError as exc:
        raise UserError(f"{path}: cannot write ({exc.strerror or exc})") from None


def _cmd_operators(args: argparse.Namespace) -> int:
    # deferred: start-up of every streamosr command; only this one needs it
    from streamosr.registry import available, resolve

    rows = []
    for name, target in sorted(available().items()):
        try:
            cls = resolve(name)
            doc = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
            params = {k: {"default": None if repr(v.default) == "REQUIRED" else v.default, "expected": v.expected(), "doc": v.doc} for k, v in cls.params.items()}
            rows.append({"name": name, "path": f"{cls.__module__}:{cls.__qualname__}", "doc": doc, "settings": params})
        except Exception as exc:
            rows.append({"name": name, "path": str(target), "error": f"{type(exc).__name__}: {exc}"})
    if args.json:
        emit_json(rows)
    else:
        for r in rows:
            print(f"{r['name']:<22} {r.get('doc') or r.get('error', '')}")
            if args.verbose and "settings" in r:
                for k, v in r["settings"].items():
                    print(f"    {k:<18} {v['expected']}; default {v['default']!r}. {v['doc']}")
    return 0


def _cpu_latency_arg(value: str) -> int | None:
    """``bench --cpu-latency-us``: parsed by :mod:`streamosr.bench.cpu_latency`, loaded only when given."""
    from streamosr.bench.cpu_latency import (
        parse_cpu_latency,  # deferred: no command but bench loads streamosr.bench
    )

    return parse_cpu_latency(value)


def _benchmarks() -> dict[str, Callable[[argparse.Namespace], dict[str, Any]]]:
    def engine(args: argparse.Namespace) -> dict[str, Any]:
        if getattr(args, "ros2", False):
            raise UserError("bench engine --ros2: engine has no ROS 2 variant")
        if getattr(args, "runs", None) is not None:
            raise UserError("bench engine --runs: engine reports the best of --repeats, not every run")
        from streamosr.bench.engine import (
            bench_engine,  # deferred: no command but bench loads streamosr.bench
        )

        samples = args.samples or 10_000_000
        return bench_engine(samples=samples, batch=args.batch, repeats=args.repeats)

    found: dict[str, Any] = {"engine": engine}
    for ep in entry_points(group="streamosr.benchmarks"):
        try:
            found.update(ep.load())
        except Exception as exc:
            found[ep.name] = _broken(ep.name, exc)
    return found


def _broken(name: str, exc: Exception) -> Callable[[argparse.Namespace], dict[str, Any]]:
    def run(args: argparse.Namespace) -> dict[str, Any]:
        raise UserError(f"benchmark plugin {name!r} failed to load: {type(exc).__name__}: {exc}")

    return run


def _cmd_bench(args: argparse.Namespace) -> int:
    benches = _benchmarks()
    if args.target not in benches:
        raise UserError(f"unknown benchmark {args.target!r}; known: {', '.join(sorted(benches))}")
    result = benches[args.target](args)
    if args.json:
        emit_json(result)
    else:
        from streamosr.bench.report import (
            render,  # deferred: no command but bench loads streamosr.bench
        )

        print(render(result))
    return 0


#: inline markup, matched left to right, each once: what a literal holds stays as written
_MARKUP = re.compile(
    r"``(?P<literal>[^`]+)``"  # ``--json``
    r"|:[a-z]+:`~?(?P<role>[^`]+)`"  # :func:`x`, :mod:`~a.b`
    r"|(?<![\w`])`(?P<code>[^`]+)`(?![\w`])"  # `streamosr live` (Markdown)
    r"|\*\*(?P<strong>[^*\n]+)\*\*"  # **state file**
    r"|(?<![\w*])\*(?P<em>[A-Za-z][^*\n]*?)\*(?![\w*])"  # *emphasis*
)


def _unmark(m: re.Match[str]) -> str:
    if m.group("code") is not None:
        return f"'{m.group('code')}'"
    return next(v for v in m.groups() if v is not None)


def plain_text(text: str) -> str:
    r"""Help text as a terminal shows it: reStructuredText and Markdown markup removed, examples dropped.

    >>> plain_text("writes a **state file**; ``--json`` prints it (see :func:`~a.run`), `streamosr live`::")
    "writes a state file; --json prints it (see a.run), 'streamosr live':"
    >>> plain_text("Intro.\n\n>>> 1 + 1\n2\n\nMore.")
    'Intro.\n\nMore.'
    >>> plain_text("robots (``'*'``, ``'lab-$*'``) and *all* of them")
    "robots ('*', 'lab-$*') and all of them"
    """
    paragraphs = [p for p in text.split("\n\n") if not p.lstrip().startswith(">>>")]
    text = _MARKUP.sub(_unmark, "\n\n".join(paragraphs))
    return re.sub(r"::$", ":", text, flags=re.M)  # a literal block's lead-in


class PlainHelpFormatter(argparse.HelpFormatter):
    """Help reflowed as argparse does, as plain text (:func:`plain_text`)."""

    def _split_lines(self, text: str, width: int) -> list[str]:
        return super()._split_lines(plain_text(text), width)

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        return super()._fill_text(plain_text(text), width, indent)


class PlainRawDescriptionFormatter(PlainHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """A description kept as written (its line breaks and examples), as plain text."""


class _Parser(argparse.ArgumentParser):
    """A parser whose mistakes name the command: an unknown option is reported with the usage of the
    command it was given to (not the top-level one), and a close spelling is suggested."""

    def parse_args(self, args: Sequence[str] | None = None, namespace: Any = None) -> argparse.Namespace:  # type: ignore[override]
        ns, extra = self.parse_known_args(args, namespace)
        if extra:
            sub = getattr(self, "commands", {}).get(getattr(ns, "command", None), self)
            options = [o for a in sub._actions for o in a.option_strings]
            hint = ""
            close = difflib.get_close_matches(extra[0].split("=")[0], options, n=1)
            if close:
                hint = f" (did you mean {close[0]}?)"
            sub.error(f"unrecognized arguments: {' '.join(extra)}{hint}")
        return ns


def _plain(parser: argparse.ArgumentParser) -> None:
    """Give ``parser`` and its commands the plain-text help formatters."""
    for p in [parser, *getattr(parser, "commands", {}).values()]:
        raw = issubclass(p.formatter_class, argparse.RawDescriptionHelpFormatter)
        p.formatter_class = PlainRawDescriptionFormatter if raw else PlainHelpFormatter


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="streamosr",
        description="Streaming open-set haptic object recognition over MCAP logs and zenoh topics.",
    )
    parser.add_argument("--version", action="version", version=f"streamosr {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("run", help="run a pipeline spec (TOML)", description="Run a pipeline spec.")
    p.add_argument("spec", help="pipeline spec, e.g. pipelines/example.toml")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="fill in a parameter of the spec's [params] (value parsed as TOML; repeatable)")
    p.add_argument("--help-params", action="store_true", help="list the spec's parameters and exit")
    add_print_spec(p)
    p.add_argument("--set", action="append", default=[], metavar="STEP.SETTING=VALUE",
                   help="override a step setting (value parsed as TOML; repeatable)")
    p.add_argument("--stats", action="store_true", help="print per-step counters on stderr")
    p.add_argument("--stats-json", metavar="FILE", help="write the per-step counters as JSON to FILE")
    p.add_argument("--max-messages", type=int, default=None, help="stop after this many source messages")
    p.add_argument("--checkpoint", metavar="STATE.npz",
                   help="write every step's state here at the end (before the final flush) and on stop")
    p.add_argument("--checkpoint-every", type=float, metavar="SECONDS", help="also write the checkpoint this often")
    p.add_argument("--resume", metavar="STATE.npz", help="restore every step's state from a checkpoint first")
    add_common(p)
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("operators", help="list registered operators and their settings")
    p.add_argument("-v", "--verbose", action="store_true", help="show every setting")
    add_common(p)
    p.set_defaults(func=_cmd_operators)

    benches = sorted(_benchmarks())
    p = sub.add_parser("bench", help="benchmarks (ratios against a baseline measured in the same run)",
                       description="Benchmarks: " + ", ".join(benches))
    p.add_argument("target", help=f"what to benchmark: {', '.join(benches)}")
    p.add_argument("--samples", type=int, default=None, help="samples to move (engine: default 10 M)")
    p.add_argument("--batch", type=int, default=100, help="samples per message (engine)")
    p.add_argument("--repeats", type=int, default=3, help="repeats; the best is reported")
    p.add_argument("--runs", type=int, default=None, metavar="N",
                   help="independent runs, every one reported (live: the default-priority ramp, each on a "
                   "fresh worker; default 1)")
    p.add_argument("--quick", action="store_true", help="a smaller, faster run")
    p.add_argument("--ros2", action="store_true",
                   help="the ROS 2 variant (live: robots on rmw_zenoh, one message per sample, beside a plain subscriber)")
    p.add_argument("--nice", type=int, default=None, metavar="N",
                   help="nice value of the processes a benchmark measures (live: the workers, default -10 "
                   "where this user may raise a priority, else the current one)")
    p.add_argument("--cpu-latency-us", type=_cpu_latency_arg, default=argparse.SUPPRESS, metavar="N",
                   help="CPU wake-up latency request of the processes a benchmark measures (live: the workers, "
                   "default 0, idle CPUs poll, where this user may make one; 'off': none; docs/LIVE.md, \"Waking up\")")
    add_common(p)
    p.set_defaults(func=_cmd_bench)

    for ep in entry_points(group="streamosr.commands"):
        try:
            register = ep.load()
        except Exception as exc:
            print(f"streamosr: warning: command plugin {ep.name!r} failed to load: {type(exc).__name__}: {exc}",
                  file=sys.stderr)
            continue
        register(sub)
    parser.commands = dict(sub.choices)  # type: ignore[attr-defined]
    _plain(parser)
    return parser


def _raise_interrupted(signum: int, _frame: Any) -> None:
    raise Interrupted(signum)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        # SIGTERM like SIGINT: an exception that unwinds (finally blocks run, files are closed)
        signal.signal(signal.SIGTERM, _raise_interrupted)
        # SIGINT too when it was ignored (a command started in the background by a shell script):
        # Ctrl-C and `kill -INT` stop every command alike, exit 130
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return int(args.func(args) or 0)
    except Interrupted as exc:
        return _interrupted(exc, args)
    except SpecError as exc:
        print(f"streamosr: error: {exc}", file=sys.stderr)
        return 2
    except UserError as exc:
        print(f"streamosr: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except StepError as exc:
        print(f"streamosr: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return _interrupted(Interrupted(2), args)
    except BrokenPipeError:
        return 0


def console() -> NoReturn:
    """The ``streamosr`` program (``[project.scripts]``, ``python -m streamosr``): :func:`main`,
    then the exit.

    Before the interpreter shuts down, what is left is frozen out of the garbage collector's
    sight (``gc.freeze``). Its last collection would take apart, cycle by cycle, what the modules
    leave as they go (numba's typing tables and compiled code among them, some 100,000 objects)
    to free memory that the exit frees anyway: 0.3-0.4 s of every command that loaded the
    estimators. Objects are still finalised by reference counting as the modules go; what is
    skipped is cyclic garbage only, and the commands close their files themselves. (In-process
    callers, tests among them, call :func:`main`, which leaves the collector alone.)
    """
    code = main()
    gc.freeze()
    sys.exit(code)


def _interrupted(exc: Interrupted, args: argparse.Namespace) -> int:
    """One line on stderr (and the same as JSON with --json); exit 128 + signal."""
    text = str(exc)
    if not exc.account:
        text += " before it finished; its outputs are incomplete"
    print(f"streamosr: {text}", file=sys.stderr)
    if getattr(args, "json", False) and not exc.json_emitted:
        # deferred: start-up of every streamosr command; only this one needs it
        from streamosr.errors import signal_name

        try:
            emit_json({"stopped": "signal", "signal": signal_name(exc.signum), "account": text, **exc.details})
        except BrokenPipeError:
            pass
    return exc.exit_code


if __name__ == "__main__":  # pragma: no cover
    console()
