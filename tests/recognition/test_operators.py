import numpy as np
import pytest

from streamosr import Message
from streamosr.errors import ConfigError, DataError, SpecError
from streamosr.io.sinks import MemorySink
from streamosr.operator import Param, Source
from streamosr.pipeline import Pipeline
from streamosr.runner import Runner
from streamosr.state import dumps_state, loads_state
from streamosr_haptics.operators.messages import FeatureRow
from streamosr_haptics.operators.recogniser.protocol import run_stream, split_at
from streamosr_haptics.operators.recognition.operators import (
    RT,
    NBClassifierOperator,
    NoveltyGateOperator,
    OnlineClustererOperator,
    OpenSetSplitOperator,
    RecognitionMonitorOperator,
)
from tests.recognition import synthetic

TABLE = synthetic.table(objects=10, trials=12, seed=0, spread=0.2)
KNOWN = 7


class RowSource(Source):
    """Feature rows of the synthetic table on /features (tests only)."""

    name = "row-source"
    params = {"invalid_every": Param(int, 0)}

    def chunks(self):
        rows = synthetic.rows(TABLE)
        if self.invalid_every:
            for r in rows[:: self.invalid_every]:
                r.valid, r.reason = False, "indent: not converged"
        yield [Message(RT["features"], r.t_ns, r) for r in rows]


def _pipeline(seed_gate=0, seed_cl=0, invalid_every=0):
    p = Pipeline("rec")
    p.add("src", RowSource, invalid_every=invalid_every)
    p.add("split", "open-set-split", inputs=["src"], known_classes=KNOWN, repetition=2, seed=3)
    p.add("gate", "novelty-gate", inputs=["split"], seed=seed_gate)
    p.add("clf", "nb-classifier", inputs=["gate"])
    p.add("clu", "online-clusterer", inputs=["gate"], seed=seed_cl, tau_out=2, tau_update=4)
    p.add("mon", "recognition-monitor", inputs=["clf", "clu"])
    p.add("out", MemorySink, inputs=["mon", "clf", "clu", "split"])
    return p.build()


# exact: both paths call the same model code on the same rows in the same order (no BLAS in the decision code: operators/recogniser/exact_linalg.py)
@pytest.mark.exact
def test_pipeline_equals_the_protocol_run():
    split = split_at(TABLE.labels, repetition=2, known_classes=KNOWN, seed=3)
    built = _pipeline(split.seed, split.seed)
    res = Runner(built, handle_signals=False).run()
    assert res.stopped == "end", res.error
    msgs = built.operators["out"].messages
    decisions = sorted((m.payload for m in msgs if m.topic == RT["decisions"]), key=lambda d: d.index)
    ref = run_stream(TABLE.X, TABLE.labels, split,
                     settings={"clusterer_settings": {"tau_out": 2, "tau_update": 4}})
    assert 0 < ref.metrics["ari"] < 1 and ref.metrics["outliers_removed"] > 0
    assert [d.index for d in decisions] == list(range(len(split.test)))
    assert [d.true_label for d in decisions] == TABLE.labels[split.test].tolist()
    assert [d.known for d in decisions] == ref.known.tolist()
    got = [d.label for d in decisions]
    want = [lab if not ref.outlier[k] else f"novel-{ref.cluster[k]}" for k, lab in enumerate(ref.label)]
    assert got == want
    np.testing.assert_allclose([d.score for d in decisions], ref.score)
    summary = [m.payload for m in msgs if m.topic == RT["summary"]]
    assert len(summary) == 1
    for key in ("known_accuracy", "novel_accuracy", "recognition_rate", "ari"):
        assert summary[0][key] == pytest.approx(ref.metrics[key], abs=1e-12), key
    metrics = [m.payload for m in msgs if m.topic == RT["metrics"] and m.payload["index"] >= 0]
    assert len(metrics) == len(split.test)
    np.testing.assert_allclose([m["ari"] for m in metrics], ref.curve["ari"], equal_nan=True)


def test_invalid_rows_are_rejected_and_counted_not_streamed():
    built = _pipeline(invalid_every=7)
    Runner(built, handle_signals=False).run()
    msgs = built.operators["out"].messages
    rejected = [m.payload for m in msgs if m.topic == RT["rejected"]]
    assert len(rejected) == len(range(0, len(TABLE), 7))
    assert all(r.row.reason == "indent: not converged" for r in rejected)
    streamed = {m.payload.index for m in msgs if m.topic == RT["decisions"]}
    assert built.operators["split"].stats()["rejected"] == len(rejected)
    assert built.operators["split"].stats()["test"] == len(streamed)


def _chain():
    return [NoveltyGateOperator(seed=1), NBClassifierOperator(), OnlineClustererOperator(seed=1, tau_update=4),
            RecognitionMonitorOperator()]


def _drive(ops, msgs, flush=True):
    """gate -> (classifier, clusterer) -> monitor by hand; returns every emitted message."""
    gate, clf, clu, mon = ops
    out = []
    for m in msgs:
        g = []
        gate.process(m, g.append)
        dec = []
        for x in g:
            clf.process(x, dec.append)
            clu.process(x, dec.append)
        for d in dec:
            mon.process(d, out.append)
        out += g + dec
    if flush:
        tail = []
        for op in (gate, clf, clu):
            op.flush(tail.append)
        for t in tail:
            mon.process(t, out.append)
        mon.flush(out.append)
        out += tail
    return out


def _split_messages():
    split = OpenSetSplitOperator(known_classes=KNOWN, repetition=1, seed=2)
    for r in synthetic.rows(TABLE):
        split.process(Message(RT["features"], r.t_ns, r), lambda m: None)
    msgs = []
    split.flush(msgs.append)
    return msgs


# exact: the restored run repeats the same element-wise operations in the same order on the bits the state kept (no BLAS in this code: operators/recogniser/exact_linalg.py)
@pytest.mark.exact
def test_interrupted_after_any_sample_and_restored_gives_the_same_decisions():
    msgs = _split_messages()
    want = _drive(_chain(), msgs)
    for cut in range(len(msgs) + 1):
        first = _chain()
        got = _drive(first, msgs[:cut], flush=False)
        second = _chain()
        for a, b in zip(first, second):
            b.restore(loads_state(dumps_state(a.snapshot())))
        got += _drive(second, msgs[cut:])
        assert [(m.topic, m.log_time, _key(m.payload)) for m in got] == \
            [(m.topic, m.log_time, _key(m.payload)) for m in want], f"cut {cut}"


def _key(p):
    if hasattr(p, "label"):
        return (p.index, p.known, p.label, p.cluster, p.score)
    if hasattr(p, "row"):
        return (p.index, p.role, p.known, p.score)
    return tuple(sorted((k, str(v)) for k, v in p.items()))


def test_split_is_the_protocol_split():
    msgs = _split_messages()
    split = split_at(TABLE.labels, repetition=1, known_classes=KNOWN, seed=2)
    test_rows = [m.payload for m in msgs if m.topic == RT["test"]]
    assert [r.row.object for r in test_rows] == TABLE.labels[split.test].tolist()
    assert [r.truth_known for r in test_rows] == [lab in split.known for lab in TABLE.labels[split.test]]
    times = [m.log_time for m in msgs]
    assert times == sorted(times) and len(set(times)) == len(times)


def test_live_mode_trains_from_a_csv(tmp_path):
    from streamosr_haptics.operators.recogniser.features_io import write_features

    path = tmp_path / "train.csv"
    write_features(path, TABLE.subset(np.isin(TABLE.labels, ["obj00", "obj01", "obj02"])))
    ops = [NoveltyGateOperator(train_features=str(path)), NBClassifierOperator(train_features=str(path)),
           OnlineClustererOperator(train_features=str(path)), RecognitionMonitorOperator()]
    rows = synthetic.rows(TABLE)
    out = _drive(ops, [Message(RT["features"], r.t_ns, r) for r in rows])
    dec = [m.payload for m in out if m.topic == RT["decisions"]]
    assert len(dec) == len(rows)
    known = {d.true_label for d in dec if d.known}
    assert known <= {"obj00", "obj01", "obj02"}
    assert [d.extra["truth_known"] for d in dec] == [r.object in {"obj00", "obj01", "obj02"} for r in rows]
    metrics = [m.payload for m in out if m.topic == RT["metrics"]]
    assert metrics[-1]["n"] == len(rows) and metrics[-1]["known_accuracy"] > 0.5


def test_errors():
    with pytest.raises(ConfigError, match=r"setting 'alpha' must be a float in \[0.0, 1.0\]; got 2"):
        OnlineClustererOperator(alpha=2)
    with pytest.raises(ConfigError, match="setting 'score' must be one of 'mixture', 'max'"):
        NoveltyGateOperator(score="mean")
    gate = NoveltyGateOperator()
    row = synthetic.rows(TABLE)[0]
    from streamosr_haptics.operators.recognition.operators import RecognitionRow

    with pytest.raises(DataError, match="a test row arrived before any training row"):
        gate.process(Message(RT["test"], 0, RecognitionRow(0, "test", row, True)), lambda m: None)
    with pytest.raises(TypeError, match="expected a FeatureRow on '/features'; got dict"):
        OpenSetSplitOperator().process(Message(RT["features"], 0, {"x": 1}), lambda m: None)
    split = OpenSetSplitOperator(known_classes=10)
    for r in synthetic.rows(TABLE):
        split.process(Message(RT["features"], r.t_ns, r), lambda m: None)
    with pytest.raises(DataError, match="needs more objects than known_classes=10"):
        split.flush(lambda m: None)


def test_spec_validation_names_the_step():
    p = Pipeline("bad")
    p.add("src", RowSource)
    p.add("clu", "online-clusterer", inputs=["src"], tau_update=0)
    with pytest.raises(SpecError, match=r"step 'clu': setting 'tau_update' must be an integer >= 1; got 0"):
        p.build()


def test_feature_row_payload_keeps_types():
    r = FeatureRow("s", "o", 0, 1.0, 2.0, 0.5, 0.5)
    assert r.x.tolist() == [1.0, 2.0, 0.5, 0.5]
