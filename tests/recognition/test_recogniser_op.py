"""The ``open-set-recogniser`` step: a whole method's model in one step, deciding as the model
run directly (the protocol) and, for the paper's method, as the three steps do."""

import numpy as np
import pytest

from streamosr.errors import ConfigError, DataError
from streamosr.io.sinks import MemorySink
from streamosr.message import Message
from streamosr.pipeline import Pipeline
from streamosr.runner import Runner
from streamosr.state import dumps_state, loads_state
from streamosr_haptics.operators.recogniser.promotion import LabelCommand
from streamosr_haptics.operators.recogniser.protocol import run_stream, split_at
from streamosr_haptics.operators.recognition.operators import RT
from streamosr_haptics.operators.recognition.recogniser_op import OpenSetRecogniserOperator
from tests.recognition.test_operators import KNOWN, TABLE, RowSource, _pipeline

SETTINGS = {"clusterer_settings": {"tau_out": 2, "tau_update": 4}}


def _one_step(seed: int) -> Pipeline:
    p = Pipeline("rec1")
    p.add("src", RowSource)
    p.add("split", "open-set-split", inputs=["src"], known_classes=KNOWN, repetition=2, seed=3)
    p.add("rec", "open-set-recogniser", inputs=["split"], seed=seed, settings=SETTINGS)
    p.add("mon", "recognition-monitor", inputs=["rec"])
    p.add("out", MemorySink, inputs=["mon", "rec", "split"])
    return p.build()


def _decisions(built) -> list:
    msgs = built.operators["out"].messages
    return sorted((m.payload for m in msgs if m.topic == RT["decisions"]), key=lambda d: d.index)


def _key(d) -> tuple:
    return (d.index, d.known, d.label, d.cluster, d.score, d.extra["probability"])


# exact: the step, the three steps and the protocol call the same model methods on the same rows
@pytest.mark.exact
def test_one_step_decides_as_the_three_steps_and_the_protocol():
    split = split_at(TABLE.labels, repetition=2, known_classes=KNOWN, seed=3)
    one, three = _one_step(split.seed), _pipeline(split.seed, split.seed)
    for built in (one, three):
        assert Runner(built, handle_signals=False).run().stopped == "end"
    a, b = _decisions(one), _decisions(three)
    assert [_key(d) for d in a] == [_key(d) for d in b] and len(a) == len(split.test)
    ref = run_stream(TABLE.X, TABLE.labels, split, settings=SETTINGS)
    assert [d.known for d in a] == ref.known.tolist()
    assert [d.score for d in a] == ref.score.tolist()
    msgs = {n: [m.payload for m in built.operators["out"].messages if m.topic == RT["outliers"]]
            for n, built in (("one", one), ("three", three))}
    assert msgs["one"][0]["indices"] == msgs["three"][0]["indices"] and msgs["one"][0]["indices"]
    summary = [m.payload for m in one.operators["out"].messages if m.topic == RT["summary"]][0]
    assert summary["ari"] == pytest.approx(ref.metrics["ari"], abs=1e-12)


def _rows():
    split = Pipeline("s")
    split.add("src", RowSource)
    split.add("split", "open-set-split", inputs=["src"], known_classes=KNOWN, repetition=2, seed=3)
    split.add("out", MemorySink, inputs=["split"])
    built = split.build()
    Runner(built, handle_signals=False).run()
    return [m for m in built.operators["out"].messages if m.topic in (RT["train"], RT["test"])]


# exact: the state holds every array the model decides with, restored bit for bit
@pytest.mark.exact
@pytest.mark.parametrize("cut", [5, 29, 31, 50])
def test_snapshot_restore_then_label_gives_the_same_decisions(cut):
    msgs = _rows()
    n_train = sum(m.topic == RT["train"] for m in msgs)
    cut = n_train + cut if n_train + cut < len(msgs) else len(msgs) - 1

    def run(ops_from=None):
        op = OpenSetRecogniserOperator(seed=1, settings=SETTINGS)
        out: list = []
        for k, m in enumerate(msgs):
            if ops_from is not None and k == cut:
                state = loads_state(dumps_state(op.snapshot()))
                op = OpenSetRecogniserOperator(seed=1, settings=SETTINGS)
                op.restore(state)
            if k == n_train + 30:
                live = op.model.clusterer.clusters_
                if live:
                    op.process(Message(RT["label"], m.log_time, {"cluster": live[0].id, "name": "new"}),
                               out.append)
            op.process(m, out.append)
        op.flush(out.append)
        return [(x.topic, repr(x.payload)) for x in out]

    assert run(ops_from=True) == run()


def test_a_label_promotes_and_later_rows_are_known_by_that_name():
    msgs = _rows()
    op = OpenSetRecogniserOperator(seed=1, settings=SETTINGS)
    out: list = []
    n_train = sum(m.topic == RT["train"] for m in msgs)
    for m in msgs[: n_train + 30]:
        op.process(m, out.append)
    big = max(op.model.clusterer.clusters_, key=lambda c: c.n_real)
    op.process(Message(RT["label"], 1, LabelCommand(big.id, "mug")), out.append)
    promoted = [m.payload for m in out if m.topic == RT["promoted"]]
    assert promoted and promoted[0]["name"] == "mug" and promoted[0]["n"] == big.n_real
    assert "mug" in op.model.gate.classes_.tolist() and op.stats()["promotions"] == 1
    later = []
    for m in msgs[n_train + 30:]:
        op.process(m, later.append)
    named = [d.payload for d in later if d.topic == RT["decisions"] and d.payload.label == "mug"]
    assert named and all(d.known for d in named)
    with pytest.raises(DataError, match=r"no cluster 999 .*live clusters"):
        op.process(Message(RT["label"], 1, {"cluster": 999, "name": "x"}), out.append)


def test_errors_name_the_step_and_what_came():
    with pytest.raises(ConfigError, match="step 'rec': setting 'method' must be one of 'bayes', 'paper'; got 'nope'"):
        OpenSetRecogniserOperator.build("rec", {"method": "nope"})
    op = OpenSetRecogniserOperator()
    with pytest.raises(DataError, match="before any training row"):
        op.process(_rows()[-1], lambda m: None)
    with pytest.raises(DataError, match="before the model was fitted"):
        op.process(Message(RT["label"], 1, {"cluster": 0, "name": "x"}), lambda m: None)
    with pytest.raises(DataError, match="'cluster' must be an integer"):
        op.process(Message(RT["label"], 1, {"cluster": "a", "name": "x"}), lambda m: None)
    assert np.isfinite(TABLE.X).all()


# exact: the step calls the model's own verbs on the same rows; its state is the model's to_state
@pytest.mark.exact
def test_the_bayes_method_in_the_step_decides_as_its_model_and_resumes_exactly():
    from streamosr_haptics.operators.recogniser.hierarchical import BayesOpenSet

    msgs = _rows()
    train = [m.payload for m in msgs if m.topic == RT["train"]]
    test = [m for m in msgs if m.topic == RT["test"]]
    model = BayesOpenSet(seed=4).fit(np.array([r.row.x for r in train]),
                                     np.array([r.row.object for r in train]))
    want = [model.learn_one(m.payload.row.x) for m in test]

    def run(cut=None):
        op = OpenSetRecogniserOperator(method="bayes", seed=4)
        out: list = []
        for k, m in enumerate(msgs):
            if k == cut:
                state = loads_state(dumps_state(op.snapshot()))
                op = OpenSetRecogniserOperator(method="bayes", seed=4)
                op.restore(state)
            op.process(m, out.append)
        op.flush(out.append)
        return out

    out = run()
    got = [m.payload for m in out if m.topic == RT["decisions"]]
    assert [(d.known, d.label, d.score) for d in got] == [(s.known, s.label, s.score) for s in want]
    assert any(not d.known for d in got) and any(d.known for d in got)
    cut = len(train) + len(test) // 2
    assert [(m.topic, repr(m.payload)) for m in run(cut)] == [(m.topic, repr(m.payload)) for m in out]
