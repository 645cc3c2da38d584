"""Partial explorations: a session with only some primitives is recognised on their properties."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from streamosr.cli import main
from streamosr.message import Message
from streamosr.operator import collect
from streamosr_haptics.operators.estimators.steady_state import SteadyState
from streamosr_haptics.operators.messages import (
    PROPERTIES,
    EstimateBatch,
    FeatureRow,
    TrialEnd,
    TrialInfo,
)
from streamosr_haptics.operators.recogniser.features_io import (
    FeatureTable,
    read_features,
    write_features,
)
from streamosr_haptics.operators.recogniser.hierarchical import BayesOpenSet
from streamosr_haptics.operators.recogniser.open_set import OpenSetRecogniser
from streamosr_haptics.operators.recognition.recogniser_op import OpenSetRecogniserOperator
from streamosr_haptics.simulator.writer import write_session

OUTPUT = {"tap": {"restitution": 0.5}, "indent": {"stiffness": 800.0, "viscosity": 4.0},
          "slide": {"friction": 0.3}}


def _trial(ss: SteadyState, session: str, obj: str, prim: str, rep: int) -> list[FeatureRow]:
    t = np.arange(3000, dtype=np.int64) * 1_000_000
    info = TrialInfo(f"{session}/{obj}/{prim}/{rep}", session, obj, prim, rep, 0)
    ss.add(EstimateBatch(info, t, {k: np.full(3000, v) for k, v in OUTPUT[prim].items()}))
    return ss.end_trial(TrialEnd(info, int(t[-1]), 3000))


def test_a_primitive_the_session_never_performed_is_not_measured_one_it_skipped_is_flagged():
    ss = SteadyState()
    assert _trial(ss, "slides", "cup", "slide", 0) == [] and _trial(ss, "slides", "mug", "slide", 0) == []
    for prim in ("tap", "indent", "slide"):
        _trial(ss, "full", "cup", prim, 0)
    _trial(ss, "full", "mug", "tap", 1)  # this exploration's indent and slide never came
    rows = {(r.session, r.object): r for r in ss.flush()}
    slide = rows[("slides", "cup")]
    assert slide.valid and slide.friction == pytest.approx(0.3) and math.isnan(slide.stiffness) and math.isnan(slide.restitution)
    skipped = rows[("full", "mug")]
    assert not skipped.valid and skipped.reason == "indent: no trial; slide: no trial"
    # the state keeps which primitives each session performed
    again = SteadyState.from_state(SteadyState().to_state())
    ss2 = SteadyState()
    _trial(ss2, "full", "cup", "indent", 0)
    _trial(ss2, "full", "mug", "tap", 1)
    restored = SteadyState.from_state(ss2.to_state())
    (mug,) = [r for r in restored.flush() if r.object == "mug"]
    assert not mug.valid and "indent: no trial" in mug.reason and again.flush() == []


def test_a_table_without_a_property_is_recognised_on_the_others_and_says_so(tmp_path):
    X = np.full((4, 4), np.nan)
    X[:, 3] = [0.2, 0.3, 0.25, 0.31]
    labels = np.array(["a", "b", "a", "b"])
    t = FeatureTable(X, labels, np.arange(4), np.full(4, "s"), np.ones(4, bool), np.full(4, ""))
    write_features(tmp_path / "f.csv", t)
    back = read_features(tmp_path / "f.csv")
    assert back.features == ("friction",) and back.valid.all() and back.Xf.shape == (4, 1)
    X[1, 3] = np.nan  # a row lacking a property the others have is flagged
    write_features(tmp_path / "g.csv", FeatureTable(X, labels, np.arange(4), np.full(4, "s"),
                                                    np.ones(4, bool), np.full(4, "")))
    g = read_features(tmp_path / "g.csv")
    assert g.features == ("friction",) and g.valid.tolist() == [True, False, True, True]
    assert g.reason[1] == "friction is not finite"


@pytest.mark.parametrize("model", [BayesOpenSet, OpenSetRecogniser])
def test_a_model_of_some_properties_takes_rows_of_those_and_keeps_them_in_its_state(model):
    rng = np.random.default_rng(0)
    X = np.vstack([rng.normal(m, 0.05 * m, (20, 1)) for m in (0.2, 0.5, 0.9)])
    m = model(seed=0, features=("friction",)).fit(X, np.repeat(["a", "b", "c"], 20))
    assert (m.learn_one(np.array([0.5])).label, m.learn_one(np.array([2.0])).known) == ("b", False)
    assert model.from_state(m.to_state()).predict_one(np.array([0.9])).label == "c"
    with pytest.raises(ValueError, match=r"\(n, 1\) \(friction\)"):
        model(seed=0, features=("friction",)).fit(np.ones((4, 4)), np.array(["a", "a", "b", "b"]))


@pytest.mark.parametrize(("primitives", "features"), [
    ("slide", ["friction"]),
    pytest.param("indent", ["stiffness", "viscosity"], marks=pytest.mark.slow),  # full tier: the slide case is fast
])
def test_a_session_of_one_primitive_is_estimated_and_evaluated_on_its_properties(tmp_path, capsys, primitives,
                                                                                 features):
    rec = tmp_path / "s.mcap"
    write_session(rec, objects=4, trials=5, seed=0, jobs=1, primitives=(primitives,))
    out = tmp_path / "f.csv"
    assert main(["estimate", str(rec), "--out", str(out), "--json"]) == 0
    capsys.readouterr()
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 20 and sum(r["valid"] == "True" for r in rows) >= 15
    for r in rows:
        for p in PROPERTIES:
            assert (r[p] != "") == (p in features), (p, r)
    assert main(["evaluate", str(out), "--repetitions", "2", "--known-classes", "2"]) == 0
    text = capsys.readouterr().out
    assert f"recognised on {', '.join(features)}" in text and "recognition rate (known)" in text
    assert main(["evaluate", str(out), "--repetitions", "2", "--known-classes", "2", "--method", "paper",
                 "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["rows"]["features"] == features and 0 <= got["recognition_rate"]["mean"] <= 1
    assert main(["replay", str(rec), "--out", str(tmp_path / "r.mcap"), "--json"]) == 0  # fits on them too
    got = json.loads(capsys.readouterr().out)
    gate = got["gate"]
    assert gate["features"] == features and gate["known"] + gate["novel"] > 0 and gate["rejected"] == 0


def _live(op: OpenSetRecogniserOperator, x: list[float], i: int) -> list[Message]:
    row = FeatureRow("live", "cup", i, *x)
    return collect(op, [Message("/features", 10 + i, row)], flush=False)


def test_the_recogniser_step_decides_rows_on_the_features_it_was_set_to_and_names_what_a_row_lacks(tmp_path):
    rng = np.random.default_rng(1)
    X = np.abs(np.vstack([rng.normal(m, 0.05 * m, (12, 4)) for m in (1.0, 2.0, 4.0)]))
    y = np.repeat(["a", "b", "c"], 12)
    train = tmp_path / "train.csv"
    write_features(train, FeatureTable(X, y, np.arange(len(y)), np.full(len(y), "s"), np.ones(len(y), bool),
                                       np.full(len(y), "")))
    full = OpenSetRecogniserOperator(method="bayes", train_features=str(train))
    full.setup()
    full.fit()
    out = _live(full, [math.nan, math.nan, math.nan, 2.0], 0)
    assert [m.topic for m in out] == ["/recognition/rejected"]
    assert out[0].payload.row.reason.startswith("no stiffness, viscosity, restitution (the model recognises on "
                                                "stiffness, viscosity, restitution, friction")
    slide = OpenSetRecogniserOperator(method="bayes", train_features=str(train), features=["friction"])
    slide.setup()
    slide.fit()
    out = _live(slide, [math.nan, math.nan, math.nan, 2.0], 0)
    decision = next(m.payload for m in out if m.topic == "/decisions")
    assert decision.known and decision.label == "b" and slide.stats()["features"] == ["friction"]
    restored = OpenSetRecogniserOperator(method="bayes", train_features=str(train), features=["friction"])
    restored.setup()
    restored.restore(slide.snapshot())
    assert next(m.payload for m in _live(restored, [math.nan, math.nan, math.nan, 4.0], 1)
                if m.topic == "/decisions").label == "c"
    partial = train.with_name("slides.csv")
    write_features(partial, FeatureTable(np.where(np.arange(4) == 3, X, np.nan), y, np.arange(len(y)),
                                         np.full(len(y), "s"), np.ones(len(y), bool), np.full(len(y), "")))
    lazy = OpenSetRecogniserOperator(method="bayes", train_features=str(partial))  # fitted at its first row
    lazy.setup()
    assert next(m.payload for m in _live(lazy, [math.nan, math.nan, math.nan, 2.0], 0)
                if m.topic == "/decisions").label == "b"
    wrong = OpenSetRecogniserOperator(method="bayes", train_features=str(partial), features=["stiffness"])
    wrong.setup()
    with pytest.raises(Exception, match=r"have no stiffness \(they have friction\)"):
        wrong.fit()


def test_simulate_names_a_bad_primitives_list(tmp_path, capsys):
    assert main(["simulate", "--out", str(tmp_path / "x.mcap"), "--primitives", "slide,poke"]) == 2
    assert "--primitives must be distinct ones of tap, indent, slide" in capsys.readouterr().err
