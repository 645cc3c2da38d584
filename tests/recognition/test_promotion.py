"""Promotion of a novel cluster to a known class (operators/recogniser/promotion.py)."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.naive_bayes import GaussianNB

from streamosr import Message
from streamosr.errors import DataError
from streamosr.state import dumps_state, loads_state
from streamosr_haptics.operators.recogniser.bayes import NaiveBayesClassifier
from streamosr_haptics.operators.recogniser.clusterer import OnlineClusterer
from streamosr_haptics.operators.recogniser.gate import GaussianClasses, NoveltyGate
from streamosr_haptics.operators.recogniser.open_set import OpenSetRecogniser
from streamosr_haptics.operators.recogniser.promotion import AutoPromotion, LabelCommand, promote
from streamosr_haptics.operators.recogniser.protocol import prepare_table, run_stream, splits
from streamosr_haptics.operators.recogniser.regression import ClusterRegression
from streamosr_haptics.operators.recognition.labels import apply_label, recogniser_steps
from streamosr_haptics.operators.recognition.operators import (
    RT,
    NBClassifierOperator,
    NoveltyGateOperator,
    OnlineClustererOperator,
    OpenSetSplitOperator,
)
from tests.recognition import synthetic

_TABLE = synthetic.table(objects=12, trials=12, seed=2, spread=0.1)
_KNOWN = 7  # with split seed 3: obj00, obj07, obj08 (novel) form clusters, obj09/obj10 scatter


def _union(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    X = np.vstack([rng.normal(m, s, (n, 3)) for m, s, n in ((0, 1, 30), (5, 0.5, 20), (9, 2, 7))])
    return X, np.array(["a"] * 30 + ["b"] * 20 + ["c"] * 7)


@pytest.mark.parametrize("name", ["c", "b"])
def test_class_sums_give_what_a_refit_on_the_union_gives(name):
    X, y = _union(np.random.default_rng(0))
    new = y == "c"
    g = GaussianClasses(var_smoothing=0.0).fit(X[~new], y[~new]).add_samples(X[new], name)
    yy = np.where(new, name, y)
    ref = GaussianNB(var_smoothing=0.0).fit(X, yy)
    assert g.classes_.tolist() == ref.classes_.tolist()
    np.testing.assert_allclose(g.theta_, ref.theta_, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(g.var_, ref.var_, rtol=1e-10)
    np.testing.assert_allclose(np.exp(g.log_prior_), ref.class_prior_, rtol=1e-12)


def test_prior_count_widens_only_a_new_class_towards_the_widest_known_spread():
    X, y = _union(np.random.default_rng(1))
    base = GaussianClasses(var_smoothing=0.0).fit(X[:50], y[:50])
    plain = GaussianClasses.from_state(base.to_state()).add_samples(X[50:], "c")
    shrunk = GaussianClasses.from_state(base.to_state()).add_samples(X[50:], "c", prior_count=7)
    widest = base.var_.max(axis=0)
    np.testing.assert_allclose(shrunk.var_[2], (7 * plain.var_[2] + 7 * widest) / 14)
    merged = GaussianClasses.from_state(base.to_state()).add_samples(X[50:], "b", prior_count=7)
    again = GaussianClasses.from_state(base.to_state()).add_samples(X[50:], "b")
    np.testing.assert_array_equal(merged.var_, again.var_)


def test_a_promoted_class_gets_the_mean_weight_not_its_sample_count():
    X, y = _union(np.random.default_rng(4))
    base = GaussianClasses(var_smoothing=0.0).fit(X[:50], y[:50])  # a: 30, b: 20
    g = GaussianClasses.from_state(base.to_state()).add_samples(X[50:], "c", weight="mean")
    np.testing.assert_allclose(np.exp(g.log_prior_), [30 / 75, 20 / 75, 25 / 75], rtol=1e-12)
    # merged samples move the class's statistics, not its weight
    g.add_samples(X[50:52], "b", weight="mean")
    np.testing.assert_allclose(np.exp(g.log_prior_), [30 / 75, 20 / 75, 25 / 75], rtol=1e-12)
    assert g.class_count_.tolist() == [30.0, 22.0, 7.0]
    back = GaussianClasses.from_state(loads_state(dumps_state(g.to_state())))
    np.testing.assert_array_equal(back.log_prior_, g.log_prior_)
    back.add_samples(X[:1], "d", weight="mean")
    np.testing.assert_allclose(np.exp(back.log_prior_[-1]), 25 / 100, rtol=1e-12)
    with pytest.raises(ValueError, match="weight must be 'count' or 'mean'; got 'even'"):
        g.add_samples(X[:1], "e", weight="even")


def test_states_from_before_class_weights_weigh_by_counts():
    X, y = _union(np.random.default_rng(5))
    s = GaussianClasses(var_smoothing=0.0).fit(X[:50], y[:50]).to_state()
    del s["weight"]
    g = GaussianClasses.from_state(s).add_samples(X[50:], "c", weight="count")
    ref = GaussianNB(var_smoothing=0.0).fit(X, y)
    np.testing.assert_allclose(np.exp(g.log_prior_), ref.class_prior_, rtol=1e-12)


def test_the_gate_and_classifier_promote_with_the_mean_weight_by_default():
    X, y = _union(np.random.default_rng(6))
    new = y == "c"
    gate = NoveltyGate(seed=0).fit(X[~new], y[~new]).promote(X[new], "c")
    clf = NaiveBayesClassifier().fit(X[~new], y[~new]).promote(X[new], "c")
    for m in (gate.model_, clf.model_):
        np.testing.assert_allclose(np.exp(m.log_prior_), [30 / 75, 20 / 75, 25 / 75], rtol=1e-12)
    counted = NoveltyGate(seed=0, promotion_weight="count").fit(X[~new], y[~new]).promote(X[new], "c")
    np.testing.assert_allclose(np.exp(counted.model_.log_prior_), [30 / 57, 20 / 57, 7 / 57],
                               rtol=1e-12)


# exact tier: a stated tolerance (the fast path and filterpy are different arithmetic; see the test)
@pytest.mark.exact
def test_regression_refit_from_sums_equals_a_fit_on_all_classes():
    X, y = _union(np.random.default_rng(2))
    X = np.hstack([X, X[:, :1] ** 2])  # 4 features, as the paper's
    new = y == "c"
    inc = ClusterRegression().fit(X[~new], y[~new]).add_class(X[new], "c")
    ref = ClusterRegression().fit(X, y)
    np.testing.assert_allclose(inc.W_mu_, ref.W_mu_, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(inc.W_sigma2_, ref.W_sigma2_, rtol=1e-9, atol=1e-12)
    back = ClusterRegression.from_state(loads_state(dumps_state(inc.to_state())))
    np.testing.assert_array_equal(back.W_mu_, inc.W_mu_)


def test_states_from_before_promotion_refuse_it_clearly():
    X, y = _union(np.random.default_rng(3))
    s = GaussianClasses().fit(X, y).to_state()
    del s["class_count"]
    with pytest.raises(ValueError, match="saved without class counts"):
        GaussianClasses.from_state(s).add_samples(X[:2], "d")
    r = ClusterRegression().fit(np.hstack([X, X[:, :1]]), y).to_state()
    del r["gram"]
    with pytest.raises(ValueError, match="saved without its sums"):
        ClusterRegression.from_state(r).add_class(np.zeros((2, 4)), "d")


def _split():
    t = prepare_table(_TABLE).valid_rows()
    return t, next(splits(t.labels, repetitions=1, known_classes=_KNOWN, seed=3))


def _fitted_recogniser() -> tuple[OpenSetRecogniser, np.ndarray, np.ndarray, np.ndarray]:
    t, split = _split()
    known = np.zeros(len(t.labels), bool)
    known[split.train] = True
    rec = OpenSetRecogniser(seed=0).fit(t.X[known], t.labels[known])
    return rec, t.X, t.labels, known


def test_a_promoted_object_is_known_by_its_name_and_leaves_the_clusterer():
    rec, X, labels, known = _fitted_recogniser()
    rows = np.flatnonzero(labels == "obj07")
    steps = [rec.learn_one(X[i]) for i in rows[:6]]
    assert not any(s.known for s in steps)
    c = max(rec.clusterer.clusters_, key=lambda k: k.n_real).id
    tau = rec.gate.tau_nov_
    p = promote(rec, c, "obj07")
    assert p.new_class and p.n == 5 and p.tau_before == tau
    assert c not in [k.id for k in rec.clusterer.clusters_]
    assert "obj07" in rec.gate.classes_ and "obj07" in rec.classifier.classes_
    assert "obj07" in rec.clusterer.regression_.classes_
    later = [rec.learn_one(X[i]) for i in rows[6:]]
    assert np.mean([s.known and s.label == "obj07" for s in later]) >= 0.8
    with pytest.raises(KeyError, match=rf"no cluster {c} \(promoted\)"):
        rec.clusterer.cluster(c)


def test_the_split_calibration_keeps_a_promoted_class_held_out_share_out_of_the_model():
    rec, X, labels, known = _fitted_recogniser()
    gate = NoveltyGate(calibration="split", threshold="conformal", epsilon=0.2, seed=0)
    gate.fit(rec.scaler.transform(X[known]), labels[known])
    assert gate.model_.class_count_.sum() < known.sum()
    Z = rec.scaler.transform(X[labels == "obj07"][:8])
    gate.promote(Z, "obj07")
    k = gate.classes_.tolist().index("obj07")
    assert gate.model_.class_count_[k] == 6  # 2 of 8 held out for calibration
    assert len(gate.calibration_scores_) == len(gate.train_y_) - gate.model_.class_count_.sum()


def test_protocol_promotion_mode_names_clusters_by_their_majority_true_label():
    t, split = _split()
    res = run_stream(t.X, t.labels, split, promote_after=4)
    assert res.promotions, "some cluster must reach 4 samples"
    novel = set(t.labels.tolist()) - set(split.known)
    for p in res.promotions:
        assert p["n"] >= 4 and p["name"] in set(t.labels.tolist())
    first = {}
    for p in res.promotions:
        first.setdefault(p["name"], p["after"])
    test_labels = t.labels[split.test]
    later = [res.known[k] and res.label[k] == lab for k, lab in enumerate(test_labels)
             if lab in novel and lab in first and k > first[lab]]
    assert later and np.mean(later) >= 0.75
    plain = run_stream(t.X, t.labels, split)
    assert not plain.promotions


def test_auto_promotion_needs_size_and_compactness():
    rec, X, labels, _ = _fitted_recogniser()
    for i in np.flatnonzero(labels == "obj07")[:6]:
        rec.learn_one(X[i])
    assert AutoPromotion().candidates(rec.clusterer) == []  # off by default
    big = max(rec.clusterer.clusters_, key=lambda k: k.n_real)
    assert big.id in AutoPromotion(min_samples=big.n_real).candidates(rec.clusterer)
    assert AutoPromotion(min_samples=big.n_real + 1).candidates(rec.clusterer) == []
    assert AutoPromotion(min_samples=2, max_spread=1e-6).candidates(rec.clusterer) == []
    with pytest.raises(ValueError, match="setting 'min_samples' must be an integer >= 0; got -1"):
        AutoPromotion(min_samples=-1)
    t, split = _split()
    res = run_stream(t.X, t.labels, split, auto_promotion=AutoPromotion(min_samples=5))
    assert res.promotions and all(p["name"].startswith("auto-") for p in res.promotions)


def test_label_command_parsing_errors_name_the_field():
    with pytest.raises(ValueError, match="'name' must be a non-empty class name"):
        LabelCommand.from_json({"cluster": 1, "name": ""})
    with pytest.raises(ValueError, match="reserved"):
        LabelCommand.from_json({"cluster": 1, "name": "novel-3"})
    with pytest.raises(ValueError, match="expected a JSON object"):
        LabelCommand.from_json([1, "x"])
    cmd = LabelCommand.from_json({"cluster": 2, "name": "cup", "samples": [[1, 2, 3, 4]],
                                  "indices": [7]})
    assert cmd.resolved and LabelCommand.from_json(cmd.to_json()).indices == (7,)


# -- the operators: a stream with label commands, snapshot / resume ------------------------------
def _stream() -> list[Message]:
    split = OpenSetSplitOperator(known_classes=_KNOWN, seed=3)
    for r in synthetic.rows(_TABLE):
        split.process(Message(RT["features"], r.t_ns, r), lambda _: None)
    out: list[Message] = []
    split.flush(out.append)
    return out


def _ops() -> dict[str, object]:
    return {"gate": NoveltyGateOperator(), "classify": NBClassifierOperator(),
            "cluster": OnlineClustererOperator(tau_out=2)}


def _feed(ops: dict, msgs: list[Message], labels: dict[int, str], out: list) -> None:
    """Stream ``msgs`` through gate -> classifier | clusterer; before message i in ``labels``,
    promote the largest live cluster with that name."""

    def record(d: Message) -> None:
        out.append(d.payload.to_json())

    for i, m in enumerate(msgs):
        if i in labels:
            live = ops["cluster"].clusters()
            big = max(live, key=lambda c: (c["n"], -c["cluster"]))
            emitted = apply_label(ops, LabelCommand(big["cluster"], labels[i]), m.log_time)
            out += [e.payload for e in emitted if e.topic == RT["promoted"]]
        gated: list[Message] = []
        ops["gate"].process(m, gated.append)
        for g in gated:
            for step in ("classify", "cluster"):
                ops[step].process(g, record)


def _restored(ops: dict) -> dict:
    fresh = _ops()
    for name, op in ops.items():
        fresh[name].restore(loads_state(dumps_state(op.snapshot())))  # npz + JSON, no pickle
    return fresh


# exact: the restored run repeats the same element-wise operations in the same order on the bits the state kept (no BLAS in this code: operators/recogniser/exact_linalg.py)
@pytest.mark.exact
def test_same_stream_and_label_commands_give_the_same_decisions_and_resume_exactly():
    msgs = _stream()
    n_train = sum(m.topic == RT["train"] for m in msgs)
    labels = {n_train + 40: "alpha", n_train + 60: "beta"}
    a: list = []
    _feed(ops_a := _ops(), msgs, labels, a)
    b: list = []
    _feed(_ops(), msgs, labels, b)
    assert a == b
    promoted = [p for p in a if "tau_nov_after" in p]
    assert [p["name"] for p in promoted] == ["alpha", "beta"]
    assert any(d.get("label") == "alpha" and d.get("known") for d in a if "label" in d)
    # stop after the first label command, save, restore into new operators, go on
    cut = n_train + 50
    c: list = []
    ops_c = _ops()
    _feed(ops_c, msgs[:cut], labels, c)
    ops_c = _restored(ops_c)
    _feed(ops_c, msgs[cut:], {k - cut: v for k, v in labels.items() if k >= cut}, c)
    assert c == a
    for name in ops_a:
        sa, sc = dumps_state(ops_a[name].snapshot()), dumps_state(ops_c[name].snapshot())
        assert loads_state(sa).keys() == loads_state(sc).keys()
    assert ops_a["gate"].stats()["promotions"] == 2 and ops_a["cluster"].stats()["promoted"] == 2


def test_unresolved_or_stale_label_commands_are_refused():
    msgs = _stream()
    ops = _ops()
    n_train = sum(m.topic == RT["train"] for m in msgs)
    _feed(ops, msgs[: n_train + 40], {}, [])
    with pytest.raises(DataError, match="carries no samples: resolve it"):
        ops["gate"].process(Message(RT["label"], 1, {"cluster": 0, "name": "x"}), lambda _: None)
    with pytest.raises(ValueError, match="live clusters"):
        apply_label(ops, LabelCommand(999, "x"))
    live = ops["cluster"].clusters()[0]
    stale = LabelCommand(live["cluster"], "x", np.zeros((live["n"], 4)), tuple(live["indices"]))
    with pytest.raises(DataError, match="resolved against another state"):
        ops["cluster"].process(Message(RT["label"], 1, stale), lambda _: None)
    with pytest.raises(ValueError, match="exactly one 'novelty-gate' step"):
        recogniser_steps({"cluster": ops["cluster"]})


def test_clusterer_promote_refits_the_regression_and_keeps_the_floor():
    rng = np.random.default_rng(1)
    X = np.vstack([rng.normal(m, 0.1, (20, 4)) for m in (-1.0, 0.0, 1.0)])
    cl = OnlineClusterer(seed=0).fit(X, np.repeat(["a", "b", "c"], 20))
    floor = cl.var_floor_.copy()
    for x in rng.normal(3.0, 0.05, (5, 4)):
        cl.learn_one(x)
    c = cl.clusters_[0]
    Z = cl.promote(c.id, "d")
    assert len(Z) == c.n_real and cl.regression_.classes_.tolist() == ["a", "b", "c", "d"]
    np.testing.assert_array_equal(cl.var_floor_, floor)
    back = OnlineClusterer.from_state(loads_state(dumps_state(cl.to_state())))
    assert back.promoted_ == [(c.id, "d")]


def test_protocol_promotion_skips_a_cluster_the_repair_merged_away():
    """With repair on, the sample that founds a cluster can see it merged at once (the older id
    stays): the promotion protocol then has nothing to promote, and the model names why."""
    from streamosr_haptics.operators.recogniser.hierarchical import BayesOpenSet
    from streamosr_haptics.operators.recogniser.protocol import _promotions_now

    rng = np.random.default_rng(0)
    X = np.vstack([rng.normal(m, 0.05 * m, (20, 4)) for m in (1.0, 2.0, 4.0)])
    rec = BayesOpenSet(seed=0, repair=True, merge_threshold=-1e9).fit(X, np.repeat(["a", "b", "c"], 20))
    steps = [rec.learn_one(np.full(4, v)) for v in (9.0, 0.3)]
    assert steps[1].cluster == 1 and rec.cluster_ids() == [0] and rec.merges_ == [(1, 0, 1)]
    with pytest.raises(KeyError, match=r"no cluster 1 \(merged into another cluster\)"):
        rec.cluster_size(1)
    split = type("S", (), {"test": np.arange(2)})()
    assert _promotions_now(rec, 1, 1, split, np.array(["x", "x"]), 1, None) == []


@pytest.mark.parametrize("bayes", [True, False])
def test_joint_ceiling_hands_each_novel_object_over_at_its_nth_sample(bayes, monkeypatch):
    """The joint ceiling of the promotion experiment: classes apart by far more than their spread
    are recognised after their perfect clusters are promoted (nearly all); with their labels
    rotated after the n-th sample (each object's later samples are another object's), next to
    none is."""
    from streamosr_haptics.workflows.experiments import promotion

    t = prepare_table(synthetic.table(objects=10, trials=12, seed=2, spread=0.02)).valid_rows()
    X, labels = t.X, t.labels
    split = next(iter(splits(labels, repetitions=1, known_classes=6, seed=0)))
    assert promotion._joint(split, X, labels, 5, bayes=bayes) >= 0.9
    # the labels of the novel objects' later samples rotated: promoted, but scored as another object
    novel = sorted(set(labels[split.test].tolist()) - set(split.known))
    rotate = dict(zip(novel, novel[1:] + novel[:1]))
    seen: dict[str, int] = {}
    wrong = labels.copy()
    for i in split.test:
        lab = str(labels[i])
        if lab in rotate:
            seen[lab] = seen.get(lab, 0) + 1
            if seen[lab] > 5:
                wrong[i] = rotate[lab]
    assert promotion._joint(split, X, wrong, 5, bayes=bayes) < 0.2
