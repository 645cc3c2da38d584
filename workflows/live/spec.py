"""The live pipeline's spec: recorders, training, and the same spec over recordings (replay).

``streamosr live`` builds every robot's pipeline from one spec (``pipelines/live.toml``);
``replay --train-features`` and :func:`replay` run that same spec over recordings, so live
and replay decide alike. The worker is :mod:`streamosr_haptics.workflows.live.worker`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from streamosr.errors import UserError
from streamosr.message import Message
from streamosr.pipeline import Pipeline
from streamosr.records import RawRecord
from streamosr.registry import resolve
from streamosr.runner import Runner
from streamosr_haptics.operators.recogniser.methods import METHODS
from streamosr_haptics.pipelines import spec_path
from streamosr_haptics.workflows.outcome import small_data_warnings

__all__ = ["DEFAULT_SPEC", "PER_RUN", "RECOGNISER", "TRAINED", "add_method_option", "check_method",
           "check_training", "differences_from_replay", "fit_recogniser", "live_recorder", "method_overrides",
           "live_to_recording", "recording_metadata", "replay", "replay_pipeline", "results_recorder",
           "result_steps", "robot_path", "train_or_drop"]

#: the step holding a whole recognition method's model (the shipped specs' ``recognise``)
RECOGNISER = "open-set-recogniser"
#: the steps trained from ``train_features``: that step, or the paper's method part by part
TRAINED = (RECOGNISER, "novelty-gate", "nb-classifier", "online-clusterer")
#: the steps the worker adds per run (``--record``, ``--out``): their files are the run's own
PER_RUN = ("record", "results")
DEFAULT_SPEC = str(spec_path("live"))


def robot_path(template: str, robot: str, run: int = 1) -> str:
    """The file of ``robot`` (its ``run``-th pipeline run) for a path given once for every robot.

    >>> robot_path("out/raw.mcap", "arm-1")
    'out/raw-arm-1.mcap'
    >>> robot_path("out/{robot}/raw.mcap", "arm-1", run=2)
    'out/arm-1/raw-run2.mcap'
    """
    if "{robot}" in template:
        p = Path(template.replace("{robot}", robot))
    else:
        p = Path(template)
        p = p.with_name(f"{p.stem}-{robot}{p.suffix or '.mcap'}")
    if run > 1:
        p = p.with_name(f"{p.stem}-run{run}{p.suffix}")
    return str(p)


def recording_metadata(robot: str, session: str) -> dict[str, dict[str, str]]:
    """The metadata record of a recording (``recordings/FORMAT.md``) written by a live worker."""
    return {"streamosr": {
        "format": "streamosr-recording", "format_version": "1", "robot": robot, "sample_rate_hz": "1000",
        "units": "force=N,position=m,time=ns", "software": "streamosr live", "session": session,
    }}


def live_recorder(path: str, robot: str = "") -> Any:
    """``--record``: the raw records a robot's pipeline saw, as a recording (``recordings/FORMAT.md``).

    An ``mcap-sink`` that writes raw records only, as they came (a record without a schema name,
    e.g. a zenoh encoding without ``;<schema>``, gets a channel without a schema; one naming a
    format schema gets the format's schema text), with the format's metadata; anything else
    (gap and silence markers) is counted as skipped. The decoder replays it as it saw it live.
    """
    # deferred: the CLI's parser imports this module; the MCAP writer (~4 ms) is for --record
    from streamosr.io.mcap.sink import McapSink

    return McapSink(path=path, raw="only", raw_schemas="streamosr_haptics.operators.codec:RAW_SCHEMA_TEXTS",
                    metadata=recording_metadata(robot, robot))


def results_recorder(path: str, robot: str = "") -> Any:
    """``--out``: a robot's results as JSON messages, each results topic with its schema of
    :mod:`streamosr_haptics.operators.results_schemas` (the replay's), no raw records nor sample batches."""
    # deferred: the CLI's parser imports this module; the MCAP writer (~4 ms) is for --out
    from streamosr.io.mcap.sink import McapSink

    return McapSink(path=path, raw="skip", exclude=["/trial/samples", "/haptics/"],
                    schemas="streamosr_haptics.operators.results_schemas:RESULTS_SCHEMAS",
                    metadata={"streamosr": {"format": "streamosr-results", "software": "streamosr live",
                                            "robot": robot}})


def fit_recogniser(built: Any) -> dict[str, Any]:
    """Fit the recogniser steps of ``built`` (trained from ``train_features``) now, in place;
    returns their snapshots. The worker fits once and restores a copy into every new robot's
    pipeline; :func:`replay` fits the same way, so live and replay stay equal."""
    model: dict[str, Any] = {}
    for name in built.order:
        kind = built.steps[name].operator_name
        if kind not in TRAINED or not built.steps[name].settings.get("train_features"):
            continue
        op = built.operators[name]
        op.fit()  # type: ignore[attr-defined]
        model[name] = op.snapshot()
    return model


def add_method_option(p: Any, what: str | None = None) -> None:
    """``--method {paper,bayes}``: the ``method`` setting of the spec's recogniser step."""
    p.add_argument("--method", default=None, metavar="{" + ",".join(sorted(METHODS, key="paper".__ne__)) + "}",
                   help=what or "the recognition method of the spec's open-set-recogniser step "
                   "(default: the spec's setting; docs/RECOGNISER.md)")


def check_method(method: str | None) -> str | None:
    """``method`` if it is a recognition method (or None); else :class:`UserError` naming the choices.

    >>> check_method("bayes"), check_method(None)
    ('bayes', None)
    >>> check_method("nope")
    Traceback (most recent call last):
    ...
    streamosr.errors.UserError: --method 'nope': expected one of paper, bayes
    """
    if method is not None and method not in METHODS:
        raise UserError(f"--method {method!r}: expected one of {', '.join(sorted(METHODS, key='paper'.__ne__))}")
    return method


def method_overrides(spec: str | Path, method: str | None, overrides: list[str] | None = None) -> list[str]:
    """``overrides`` and, for ``method`` (``--method``), one ``STEP.method=...`` override per
    ``open-set-recogniser`` step of ``spec``: what every command passes to ``Pipeline.from_toml``.

    A spec composing the paper's method part by part (``novelty-gate``, ``nb-classifier``,
    ``online-clusterer``) takes ``--method paper`` only; a spec without a recogniser takes any.
    """
    out = list(overrides or [])
    if check_method(method) is None:
        return out
    p = Pipeline.from_toml(spec, out)
    steps = [s.name for s in p.steps.values() if s.operator == RECOGNISER]
    parts = [s.name for s in p.steps.values() if s.operator in TRAINED[1:]]
    if not steps and parts and method != "paper":
        raise UserError(f"--method {method}: {spec} composes the paper's method part by part (steps "
                        f"{', '.join(parts)}); another method needs an {RECOGNISER!r} step")
    return out + [f'{name}.method="{method}"' for name in steps]


def check_training(train_features: str, spec: str = DEFAULT_SPEC, overrides: list[str] | None = None) -> list[str]:
    """Fit every recogniser step of ``spec`` on ``train_features`` now, before anything opens.

    Raises :class:`UserError` naming the file and why it cannot train (not a
    features CSV, no valid rows, fewer than 2 known classes); returns warnings
    for classes with too few rows to trust (see :func:`small_data_warnings`).
    """
    # deferred: the CLI's parser imports this module; features_io (~2 ms) is for --train-features
    from streamosr_haptics.operators.recogniser.features_io import read_features

    where = f"--train-features {train_features}"
    try:
        table = read_features(train_features)
    except Exception as exc:
        raise UserError(f"{where}: not a usable features CSV: {exc}") from None
    valid = [str(o) for o, v in zip(table.labels, table.valid) if v]
    classes = sorted(set(valid))
    if len(classes) < 2:
        raise UserError(f"{where}: {len(valid)} valid rows of {len(classes)} known class(es) "
                        f"({', '.join(classes) or 'none'}): the recogniser needs at least 2 known classes")
    p = Pipeline.from_toml(spec, overrides or [])
    for step in p.steps.values():
        if step.operator not in TRAINED:
            continue
        settings = {**step.settings, "train_features": step.settings.get("train_features") or train_features}
        try:
            op = resolve(str(step.operator)).build(step.name, settings)
            op.fit()  # type: ignore[attr-defined]
        except Exception as exc:
            raise UserError(f"{where}: cannot train step {step.name!r}: {exc}") from None
    return small_data_warnings(valid)


SINKS = ("zenoh-sink", "jsonl-sink", "csv-sink", "mcap-sink", "memory-sink")


def result_steps(p: Pipeline, source: str) -> list[str]:
    """What ``--out`` records: the inputs of the spec's zenoh sink, else every non-sink step."""
    sinks = [s for s in p.steps.values() if s.operator == "zenoh-sink"]
    if sinks:
        return [i for i in sinks[0].inputs if i in p.steps]
    return [s.name for s in p.steps.values() if s.name not in (source, "record") and s.operator not in SINKS]


def train_or_drop(p: Pipeline, train_features: str | None) -> bool:
    """Give the recogniser steps of ``p`` their training file, or drop them (and the monitor)
    when there is none; returns whether the recogniser stays."""
    trained = [s for s in p.steps.values() if s.operator in TRAINED]
    if train_features:
        for s in trained:
            p.configure(s.name, keep=True, train_features=train_features)
        return bool(trained)
    if trained and all(s.settings.get("train_features") for s in trained):
        return True
    p.remove(*[s.name for s in p.steps.values() if s.operator in (*TRAINED, "recognition-monitor")])
    return False


def live_to_recording(spec: str, recordings: list[str], *, overrides: list[str] | None = None,
                      train_features: str | None = None, out: str | None = None,
                      collect: bool = False) -> Pipeline:
    """The live spec over recordings: ``mcap-source`` instead of its zenoh source, and instead of
    its zenoh sinks an ``mcap-sink`` step ``results`` (``out``, the declared results schemas)
    and/or a ``memory-sink`` step ``collect``; what the sinks get is what the worker publishes."""
    p = Pipeline.from_toml(spec, overrides or [])
    train_or_drop(p, train_features)
    sources = [s for s in p.steps.values() if s.operator == "zenoh-source"]
    if len(sources) != 1:
        raise UserError(f"{spec}: a live pipeline needs exactly one 'zenoh-source' step; found {len(sources)}")
    src = sources[0]
    topic = src.settings.get("topic_format", "/{kind}")
    if "{robot}" in topic:
        raise UserError(f"{spec}: replay needs a topic_format without {{robot}}; got {topic!r}")
    p.replace(src.name, "mcap-source", paths=list(recordings))
    for s in list(p.steps.values()):
        if s.operator == "sensor-decoder" and s.settings.get("coalesce"):
            # a file's chunks are not a worker's backlog: batches cut as a worker keeping up cuts them
            p.configure(s.name, coalesce=False)
    producers = result_steps(p, src.name)
    p.remove(*[s.name for s in p.steps.values() if s.operator == "zenoh-sink"])
    if collect:
        p.add("collect", "memory-sink", inputs=producers)
    if out:
        p.add("results", "mcap-sink", inputs=producers, path=out,
              schemas="streamosr_haptics.operators.results_schemas:RESULTS_SCHEMAS")
    return p


def replay_pipeline(recording: str, spec: str = DEFAULT_SPEC, overrides: list[str] | None = None,
                    train_features: str | None = None) -> Any:
    """The live pipeline over a recording, every result collected by a ``memory-sink`` step
    named ``collect`` (see :func:`live_to_recording`)."""
    return live_to_recording(spec, [recording], overrides=overrides, train_features=train_features,
                             collect=True).build()


def replay(recordings: str | list[str], spec: str = DEFAULT_SPEC, overrides: list[str] | None = None,
           train_features: str | None = None) -> list[Message]:
    """Replay what ``--record`` wrote for one robot, run after run, as the worker ran it.

    Each recording (one per pipeline run: ``raw-<robot>.mcap``, ``raw-<robot>-run2.mcap``, ...)
    goes through :func:`replay_pipeline`; the state after one run's final flush is restored
    into the next, as the worker does. Returns the results (not raw records or sample batches).
    """
    paths = [recordings] if isinstance(recordings, str) else list(recordings)
    out: list[Message] = []
    state: dict[str, Any] | None = None
    for path in paths:
        built = replay_pipeline(path, spec, overrides, train_features)
        runner = Runner(built, handle_signals=False)
        if state is not None:
            src = built.sources[0]
            for name in built.order:
                if name != src and name in state["steps"] and state["steps"][name]:
                    built.operators[name].restore(state["steps"][name])
        elif train_features:
            fit_recogniser(built)  # as the worker does for a new robot
        runner.run()
        state = runner.snapshot()
        out += [m for m in built.operators["collect"].messages
                if not isinstance(m.payload, RawRecord) and not m.topic.startswith("/trial/samples")]
        built.operators["collect"].messages.clear()
    return out


#: running estimates: one per decoder batch, so cut where the worker's batches were cut (a tap's
#: too: a worker behind can take a tap trial's last sample with the batch before it)
RUNNING = ("/estimate/tap", "/estimate/indent", "/estimate/slide")


def differences_from_replay(live: list[tuple[str, int, dict]], replayed: list[tuple[str, int, dict]],
                            running: tuple[str, ...] = RUNNING) -> list[str]:
    """How a worker's results differ from the replay of its recording (empty: they agree).

    Both are ``(topic, log_time, payload as JSON)`` in publication order. Every result must be
    equal, in the same order, except the running estimates (topics ``running``): a worker that fell
    behind took the waiting messages as one batch (the decoder's ``coalesce``), so it published one
    estimate where the replay, cutting batches as a worker keeping up does, published several. Each
    of its estimates must then equal the replay's at the same stamp, and count (``n``) the samples
    of the replay's estimates since the one before.

    >>> est = lambda t, n, k: ("/estimate/indent", t, {"trial_id": "a", "t_ns": t, "n": n, "estimate": {"k": k}})
    >>> replayed = [est(10, 10, 1.0), est(20, 10, 2.0), est(30, 10, 3.0), ("/decisions", 31, {"label": "mug"})]
    >>> differences_from_replay([est(10, 10, 1.0), est(30, 20, 3.0), ("/decisions", 31, {"label": "mug"})], replayed)
    []
    >>> differences_from_replay([est(30, 30, 3.5), ("/decisions", 31, {"label": "mug"})], replayed)
    ["/estimate/indent at 30: {'trial_id': 'a', 't_ns': 30, 'n': 30, 'estimate': {'k': 3.5}} where the replay has \
{'trial_id': 'a', 't_ns': 30, 'n': 10, 'estimate': {'k': 3.0}} (n: 30 of 30)"]
    """
    out: list[str] = []
    others = [r for r in live if r[0] not in running]
    others_replayed = [r for r in replayed if r[0] not in running]
    if others != others_replayed:
        at = next((i for i, (a, b) in enumerate(zip(others, others_replayed)) if a != b),
                  min(len(others), len(others_replayed)))
        out.append(f"result {at} (not a running estimate): {others[at] if at < len(others) else 'none'} where the "
                   f"replay has {others_replayed[at] if at < len(others_replayed) else 'none'}")
    for topic in running:
        mine = [r for r in live if r[0] == topic]
        theirs = iter(r for r in replayed if r[0] == topic)
        bad = False
        for t, lt, doc in mine:
            n = 0
            for _, rlt, rdoc in theirs:
                if rdoc.get("trial_id") != doc.get("trial_id"):
                    # a batch never spans two trials, and each trial's last one is published:
                    # an estimate of another trial on the way is one the worker did not cover
                    out.append(f"{t} at {rlt}: the replay's estimate of trial {rdoc.get('trial_id')!r} is not "
                               f"covered by the worker's (next: {doc.get('trial_id')!r} at {lt})")
                    bad = True
                    break
                n += int(rdoc.get("n") or 0)
                if rlt == lt:
                    break
            else:
                out.append(f"{t} at {lt}: {doc} has no replayed estimate at that time")
                bad = True
            if bad:
                break
            strip = {k: v for k, v in doc.items() if k != "n"}
            if strip != {k: v for k, v in rdoc.items() if k != "n"} or n != doc.get("n"):
                out.append(f"{t} at {lt}: {doc} where the replay has {rdoc} (n: {doc.get('n')} of {n})")
        rest = 0 if bad else sum(1 for _ in theirs)
        if rest:
            out.append(f"{topic}: the replay has {rest} estimate(s) after the worker's last")
    return out
