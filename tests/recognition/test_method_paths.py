"""The recognition method (``--method``) through every path a decision is made on.

One stream of feature rows through (a) the plain model, (b) the pipeline ``replay
--train-features`` builds, (c) a live worker's per-robot pipeline (its build, its fit-once model,
its zenoh sink; a fake zenoh session records what it publishes) and (d) the recogniser service's
core gives the same decisions, for every method (issue #31: "the four paths"). With ``method =
"paper"`` the one ``open-set-recogniser`` step of the shipped specs gives what the paper's three
steps gave: the same results file, message for message.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from streamosr.cli import main
from streamosr.message import Message
from streamosr.runner import Runner
from streamosr.state import dumps_state, loads_state
from streamosr_haptics.operators.messages import PROPERTIES, FeatureRow
from streamosr_haptics.operators.recogniser import methods
from streamosr_haptics.operators.recognition.rows import load_training
from streamosr_haptics.workflows.live.spec import DEFAULT_SPEC as LIVE_SPEC
from streamosr_haptics.workflows.live.spec import (
    fit_recogniser,
    live_to_recording,
    method_overrides,
)

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "recordings" / "sample.mcap"
METHODS = ("paper", "bayes")
NOVEL = ("obj-4", "obj-5")


# -- one stream of feature rows ------------------------------------------------------------------
@pytest.fixture(scope="module")
def stream(tmp_path_factory) -> tuple[str, list[FeatureRow]]:
    """(training CSV of four objects, a stream of rows of six: two novel, one row invalid)."""
    from streamosr_haptics.simulator.truth import true_features, write_features_csv

    rows = true_features(6, 8, seed=3)
    names = sorted({r["object"] for r in rows})
    rename = {n: f"obj-{i}" for i, n in enumerate(names)}
    for r in rows:
        r["object"] = rename[r["object"]]
    train = [r for r in rows if r["object"] not in NOVEL and r["repetition"] < 5]
    path = tmp_path_factory.mktemp("paths") / "train.csv"
    write_features_csv(train, path)
    rest = [r for r in rows if r not in train]
    order = np.random.default_rng(7).permutation(len(rest))
    live = [FeatureRow("s", r["object"], int(r["repetition"]), *(float(r[k]) for k in PROPERTIES),
                       t_ns=(k + 1) * 10**9) for k, r in enumerate(rest[i] for i in order)]
    bad = live[4]
    live[4] = FeatureRow(bad.session, bad.object, bad.repetition, bad.stiffness, math.nan, bad.restitution,
                         bad.friction, valid=False, reason="no viscosity", t_ns=bad.t_ns)
    return str(path), live


def _key(d: Any) -> tuple:
    """What a decision says (a Decision or its published JSON)."""
    if not isinstance(d, dict):
        d = {"index": d.index, "known": d.known, "label": d.label, "cluster": d.cluster, "score": d.score,
             "probability": d.extra["probability"]}
    p = d["probability"]
    return d["index"], d["known"], d["label"], d["cluster"], d["score"], None if p is None or p != p else p


def _plain(method: str, train: str, rows: list[FeatureRow]) -> list[tuple]:
    """(a) the model itself, fitted on the training CSV as every path fits it."""
    table = load_training(train, "model", ("stiffness", "viscosity"))
    model = methods.make(method, seed=0, settings={"log_columns": ("stiffness", "viscosity")})
    model.fit(table.X, table.labels)
    out = []
    for i, r in enumerate(rows):
        if r.valid and np.isfinite(r.x).all():
            s = model.learn_one(r.x)
            out.append((i, s.known, s.label, s.cluster, s.score, None if s.probability != s.probability
                        else s.probability))
    return out


def _feed(runner: Runner, step: str, rows: list[FeatureRow]) -> None:
    runner.start(open_sources=False)
    for r in rows:  # one row at a time, as the steady state emits them
        runner.emit_from(step, [Message("/features", r.t_ns, r)])


def _replay(method: str, train: str, rows: list[FeatureRow]) -> list[tuple]:
    """(b) the pipeline `replay --train-features` runs (the live spec over recordings), fitted as it fits."""
    p = live_to_recording(LIVE_SPEC, [str(SAMPLE)], overrides=method_overrides(LIVE_SPEC, method),
                          train_features=train, collect=True)
    built = p.build()
    fit_recogniser(built)
    runner = Runner(built, handle_signals=False)
    _feed(runner, "steady", rows)
    runner.finish()
    return [_key(m.payload) for m in built.operators["collect"].messages if m.topic == "/decisions"]


class _Publisher:
    def __init__(self, key: str, heard: list):
        self.key, self.heard = key, heard

    def put(self, data: Any, attachment: Any = None) -> None:
        self.heard.append((self.key, json.loads(data if isinstance(data, str) else bytes(data))))

    def undeclare(self) -> None:
        pass


class _Session:
    """What a zenoh sink uses of a session: its publishers, whose puts are recorded."""

    def __init__(self) -> None:
        self.heard: list[tuple[str, Any]] = []

    def declare_publisher(self, key: str, **_kw: Any) -> _Publisher:
        return _Publisher(key, self.heard)


class _Hub:
    def __init__(self) -> None:
        self.session = _Session()


def _worker(method: str, train: str, rows: list[FeatureRow], cut: int | None = None) -> list[tuple]:
    """(c) a live worker's pipeline for one robot, as the worker builds and starts it (its model fitted
    once and restored, `live --method` as an override); the zenoh sink publishes to a recording
    session. With ``cut``, the pipeline is snapshotted after ``cut`` rows and a new one resumes."""
    from streamosr.io.zenoh.hub import ZenohHub
    from streamosr_haptics.workflows.live.worker import Worker

    worker = Worker(LIVE_SPEC, overrides=method_overrides(LIVE_SPEC, method), train_features=train,
                    worker_id=f"paths-{method}")
    hub = _Hub()
    ZenohHub.register(hub, worker.hub_name)  # type: ignore[arg-type]
    try:
        runner = Runner(worker.build("arm-1"), handle_signals=False)
        worker._restore_model(runner)
        assert worker._model not in (None, False), worker._model_error
        if cut is None:
            _feed(runner, "steady", rows)
        else:
            _feed(runner, "steady", rows[:cut])
            state = loads_state(dumps_state(runner.snapshot()))
            runner.finish()
            runner = Runner(worker.build("arm-1"), handle_signals=False)
            worker._restore(runner, state, per_run=True)
            runner.start(open_sources=False)
            for r in rows[cut:]:
                runner.emit_from("steady", [Message("/features", r.t_ns, r)])
        runner.finish()
    finally:
        with ZenohHub._registry_lock:
            ZenohHub._registry.pop(worker.hub_name, None)
    return [_key(d) for key, d in hub.session.heard if key == "streamosr/arm-1/out/decisions"]


def _service(method: str, train: str, rows: list[FeatureRow]) -> list[tuple]:
    """(d) the recogniser service's core over the rows as robots publish them (JSON, robot, log time)."""
    from streamosr_haptics.workflows.service.core import SERVICE_SPEC, replay_service

    published = [("arm-1", r.t_ns, r.to_json()) for r in rows]
    out = replay_service(published, train_features=train, overrides=method_overrides(SERVICE_SPEC, method))
    return [_key(p) for _, topic, _, p in out if topic == "/decisions"]


# exact: every path calls the same model's fit and learn_one on the same rows in the same order
@pytest.mark.exact
@pytest.mark.parametrize("method", METHODS)
def test_the_four_paths_decide_alike(stream, method):
    train, rows = stream
    want = _plain(method, train, rows)
    assert len(want) == len(rows) - 1  # the invalid row is rejected by every path, not decided
    assert {k for _, k, *_ in want} == {True, False}  # known and novel rows both
    assert any(label == "novel-0" for _, _, label, *_ in want)
    assert _replay(method, train, rows) == want
    assert _worker(method, train, rows) == want
    assert _service(method, train, rows) == want


# exact: the state holds every array the model decides with, restored bit for bit
@pytest.mark.exact
@pytest.mark.parametrize("method", METHODS)
def test_a_resumed_worker_pipeline_decides_as_an_uninterrupted_one(stream, method):
    train, rows = stream
    assert _worker(method, train, rows, cut=len(rows) // 2) == _plain(method, train, rows)


def test_a_state_of_one_method_is_not_resumed_by_another(stream):
    from streamosr.errors import DataError
    from streamosr_haptics.operators.recognition.recogniser_op import OpenSetRecogniserOperator

    train, rows = stream
    op = OpenSetRecogniserOperator.build("recognise", {"method": "bayes", "train_features": train})
    op.process(Message("/features", 1, rows[0]), lambda m: None)
    with pytest.raises(DataError, match="step 'recognise': the state holds a model of method 'bayes'; "
                                        "this step runs method 'paper'"):
        OpenSetRecogniserOperator.build("recognise", {"train_features": train}).restore(op.snapshot())


# -- paper: the one step is the three steps --------------------------------------------------------
THREE = """[steps.gate]
operator = "novelty-gate"
inputs = ["{into}"]

[steps.classify]
operator = "nb-classifier"
inputs = ["gate"]

[steps.cluster]
operator = "online-clusterer"
inputs = ["gate"]
"""


def _three_steps(spec: Path, into: str, out: Path) -> str:
    """``spec`` with its ``recognise`` step replaced by the paper's three steps (today's operators)."""
    text = spec.read_text().replace('base = ".."', f'base = "{spec.parent.parent}"')
    head, _, tail = text.partition("[steps.recognise]")
    tail = tail.split("\n\n", 1)[1]  # the step's own lines
    tail = tail.replace('inputs = ["recognise"]', 'inputs = ["classify", "cluster"]')
    tail = tail.replace('"recognise", "monitor"]', '"gate", "classify", "cluster", "monitor"]')
    out.write_text(head + THREE.format(into=into) + "\n" + tail)
    return str(out)


def _messages(path: Path) -> list[tuple[str, int, dict]]:
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, json.loads(m.data)) for _, c, m in make_reader(f).iter_messages(
            log_time_order=False)]


# exact: the one step and the three steps call the same parts' methods on the same rows
@pytest.mark.exact
@pytest.mark.parametrize("seed,known", [(1, 2), (2, 3)])
def test_paper_replay_in_one_step_writes_what_the_three_steps_wrote(tmp_path, seed, known):
    from streamosr_haptics.workflows.commands.replay import DEFAULT_SPEC, replay

    spec = _three_steps(Path(DEFAULT_SPEC), "split", tmp_path / "three.toml")
    one = replay([str(SAMPLE)], seed=seed, known_classes=known, out=str(tmp_path / "one.mcap"), quiet=True,
                 method="paper")
    three = replay([str(SAMPLE)], seed=seed, known_classes=known, out=str(tmp_path / "three.mcap"),
                   spec=spec, quiet=True)
    a, b = _messages(tmp_path / "one.mcap"), _messages(tmp_path / "three.mcap")
    assert any(t == "/decisions" for t, _, _ in a) and a == b
    assert (one["method"], three["method"]) == ("paper", "paper")
    for key in ("gate", "clusterer", "metrics", "curve", "decided", "split", "known_classes", "rows"):
        assert json.dumps(one[key]) == json.dumps(three[key]), key  # (NaN metrics compare as text)


# exact: as above, over the live spec (replay --train-features) with a promotion in the results,
# and with rows all called known (the clusterer, fitted up front as live, removes no outlier)
@pytest.mark.exact
@pytest.mark.parametrize("case", ["promotion", "known only"])
def test_paper_live_spec_in_one_step_publishes_what_the_three_steps_published(tmp_path, stream, case):
    from streamosr_haptics.workflows.live.spec import replay_pipeline

    train, rows = stream
    if case == "known only":
        known = {i for i, k, *_ in _plain("paper", train, rows) if k}
        rows = [r for i, r in enumerate(rows) if i in known][:20]
    three = _three_steps(Path(LIVE_SPEC), "steady", tmp_path / "three.toml")
    got = {}
    for name, spec in (("one", LIVE_SPEC), ("three", three)):
        built = replay_pipeline(str(SAMPLE), spec, method_overrides(spec, "paper"), train_features=train)
        fit_recogniser(built)
        runner = Runner(built, handle_signals=False)
        _feed(runner, "steady", rows[:20])
        from streamosr_haptics.operators.recogniser.promotion import LabelCommand
        from streamosr_haptics.operators.recognition.labels import apply_label, label_step

        if case == "promotion":
            out = [m for m in apply_label(built.operators, LabelCommand(0, "found"))
                   if m.topic != "/recognition/label"]
            runner.emit_from(label_step(built.operators), out)
        for r in rows[20:]:
            runner.emit_from("steady", [Message("/features", r.t_ns, r)])
        runner.finish()
        got[name] = [(m.topic, m.log_time, json.dumps(_jsonable(m.payload), sort_keys=True))
                     for m in built.operators["collect"].messages]
    topics = {t for t, _, _ in got["one"]}
    if case == "promotion":
        assert {"/decisions", "/recognition/known", "/recognition/novel", "/recognition/rejected",
                "/recognition/promoted", "/recognition/outliers", "/metrics"} <= topics
    else:
        assert "/recognition/known" in topics and "/recognition/novel" not in topics
    assert got["one"] == got["three"]


def _jsonable(payload: Any) -> Any:
    from streamosr.io.payload import to_jsonable

    return to_jsonable(payload)


# -- the commands' --method -------------------------------------------------------------------------
@pytest.mark.parametrize("command", [["replay", str(SAMPLE)], ["live"], ["recogniser-service"],
                                     ["label", str(SAMPLE)], ["evaluate", "features.csv"]])
def test_an_unknown_method_is_one_line_naming_the_option_and_the_choices(capsys, command):
    assert main([*command, "--method", "nope"]) == 2
    err = capsys.readouterr().err
    assert err == "streamosr: error: --method 'nope': expected one of paper, bayes\n"


def test_live_with_the_service_takes_no_method(capsys):
    assert main(["live", "--recogniser", "service", "--method", "bayes"]) == 2
    assert "give --method to `streamosr recogniser-service`" in capsys.readouterr().err


def test_another_method_needs_the_one_step(tmp_path):
    from streamosr.errors import UserError

    spec = _three_steps(Path(LIVE_SPEC), "steady", tmp_path / "three.toml")
    assert method_overrides(spec, "paper") == []
    with pytest.raises(UserError, match="composes the paper's method part by part .* needs an "
                                        "'open-set-recogniser' step"):
        method_overrides(spec, "bayes")
    assert method_overrides(LIVE_SPEC, "bayes", ["decode.command=true"]) == ["decode.command=true", 'recognise.method="bayes"']


@pytest.mark.parametrize("method", METHODS)
def test_replay_says_its_method_and_counts_as_the_three_steps(tmp_path, capsys, method):
    assert main(["replay", str(SAMPLE), "--seed", "1", "--known-classes", "2", "--method", method,
                 "--out", str(tmp_path / "r.mcap"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["method"] == method
    assert set(s["gate"]) == {"known", "novel", "rejected", "tau_nov", "promotions"}
    assert set(s["clusterer"]) == {"clustered", "clusters", "outliers_removed", "promoted"}
    assert s["gate"]["known"] + s["gate"]["novel"] == s["split"]["test"] == s["clusterer"]["clustered"] \
        + s["gate"]["known"]


# -- streamosr label on a state of either method ---------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
def test_label_lists_and_promotes_in_a_state_of_either_method(tmp_path, capsys, stream, method):
    from streamosr.state import load_state, save_state

    train, rows = stream
    built = replay_pipeline_for(method, train)
    runner = Runner(built, handle_signals=False)
    _feed(runner, "steady", rows)
    path = tmp_path / "s.npz"
    save_state(path, runner.snapshot())
    assert main(["label", str(path), "--json"]) == 0
    listing = json.loads(capsys.readouterr().out)
    assert listing["method"] == method and listing["clusters"] and listing["promoted"] == []
    big = max(listing["clusters"], key=lambda c: (c["n"], -c["cluster"]))
    other = "bayes" if method == "paper" else "paper"
    assert main(["label", str(path), "--cluster", str(big["cluster"]), "--name", "x", "--method", other]) == 2
    assert f"holds a recogniser of method '{method}'" in capsys.readouterr().err
    assert main(["label", str(path), "--cluster", str(big["cluster"]), "--name", "teapot", "--method", method,
                 "--json"]) == 0
    event = json.loads(capsys.readouterr().out)["promotions"][0]
    assert (event["name"], event["n"], event["indices"]) == ("teapot", big["n"], big["indices"])
    assert main(["label", str(path), "--cluster", "999", "--name", "x"]) == 2
    assert "no cluster 999" in capsys.readouterr().err
    # the promoted state resumes: rows of the promoted cluster's object are now known as "teapot"
    resumed = replay_pipeline_for(method, train)
    r2 = Runner(resumed, handle_signals=False)
    r2.restore(load_state(path))
    _feed(r2, "steady", rows)
    named = [m.payload for m in resumed.operators["collect"].messages
             if m.topic == "/decisions" and m.payload.label == "teapot"]
    assert named and all(d.known for d in named)


def replay_pipeline_for(method: str, train: str) -> Any:
    built = live_to_recording(LIVE_SPEC, [str(SAMPLE)], overrides=method_overrides(LIVE_SPEC, method),
                              train_features=train, collect=True).build()
    fit_recogniser(built)
    return built


# the commands end to end: replay --train-features --method bayes, then the service over its results
@pytest.mark.exact
def test_replay_and_the_service_commands_decide_with_the_method_given(tmp_path, capsys, stream):
    from streamosr_haptics.workflows.live.spec import results_recorder

    train, _ = stream
    res = tmp_path / "res.mcap"
    assert main(["replay", str(SAMPLE), "--train-features", train, "--method", "bayes", "--out", str(res),
                 "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["method"] == "bayes" and s["decisions"] == 8
    decided = [d for t, _, d in _messages(res) if t == "/decisions"]
    features = [(t, r) for topic, t, r in _messages(res) if topic == "/features"]
    rows = [FeatureRow(r["session"], r["object"], int(r["repetition"]), *(float(r[k]) for k in PROPERTIES),
                       t_ns=t) for t, r in features]
    assert [_key(d) for d in decided] == _plain("bayes", train, rows)
    robot = tmp_path / "res-arm-1.mcap"  # the rows as a worker's results file (`live --recogniser service`)
    sink = results_recorder(str(robot), "arm-1")
    for r in rows:
        sink.process(Message("/features", r.t_ns, r), lambda m: None)
    sink.flush(lambda m: None)  # the run ended: the file is complete
    sink.close()
    assert main(["recogniser-service", "--replay", str(robot), "--train-features", train, "--method", "bayes"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [_key(x["payload"]) for x in lines if x["topic"] == "/decisions"] == _plain("bayes", train, rows)
