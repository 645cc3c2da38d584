import json

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from streamosr.cli import main
from streamosr_haptics.operators.recogniser.features_io import write_features
from streamosr_haptics.operators.recogniser.open_set import OpenSetRecogniser, Step
from streamosr_haptics.operators.recogniser.protocol import evaluate, run_stream, split_at, splits
from tests.recognition import synthetic

T = synthetic.table(objects=10, trials=12, seed=0, spread=0.2)


def test_splits_follow_the_protocol():
    reps = list(splits(T.labels, repetitions=6, known_classes=7, seed=1))
    for s in reps:
        assert len(s.known) == 7
        assert set(T.labels[s.train]) == set(s.known)
        assert not set(s.train) & set(s.test)
        assert set(s.train) | set(s.test) == set(range(len(T)))  # every row used once
        for c in s.known:
            assert (T.labels[s.train] == c).sum() == 9  # round(3/4 * 12)
    assert len({s.known for s in reps}) > 1  # known classes drawn per repetition
    again = list(splits(T.labels, repetitions=6, known_classes=7, seed=1))
    assert all((a.test == b.test).all() and a.known == b.known for a, b in zip(reps, again))
    assert (split_at(T.labels, repetition=4, known_classes=7, seed=1).test == reps[4].test).all()
    other = next(splits(T.labels, repetitions=1, known_classes=7, seed=2))
    assert not (other.test == reps[0].test).all()


def test_split_errors():
    with pytest.raises(ValueError, match=r"known_classes must be in \[1, 10\]"):
        next(splits(T.labels, known_classes=11))
    with pytest.raises(ValueError, match="repetitions must be >= 1"):
        next(splits(T.labels, repetitions=0))


def test_run_stream_metrics_by_recount():
    s = split_at(T.labels, repetition=0, known_classes=7, seed=0)
    r = run_stream(T.X, T.labels, s)
    truth = T.labels[s.test]
    tk = np.isin(truth, s.known)
    assert (r.truth_known == tk).all()
    assert r.metrics["known_accuracy"] == pytest.approx(np.mean(r.known[tk]))
    assert r.metrics["novel_accuracy"] == pytest.approx(np.mean(~r.known[~tk]))
    assert r.metrics["overall_accuracy"] == pytest.approx(np.mean(r.known == tk))
    assert r.metrics["recognition_rate"] == pytest.approx(np.mean(r.known[tk] & (r.label[tk] == truth[tk])))
    routed = ~r.known
    kept = routed & ~r.outlier
    assert r.metrics["ari"] == pytest.approx(adjusted_rand_score(truth[kept], r.label[kept]), abs=1e-12)
    assert r.curve["ari"][-1] == r.metrics["ari_before_removal"]
    assert r.metrics["outliers_removed"] == r.outlier.sum()


class _AllNovel:
    """A pluggable gate that calls everything novel."""

    def fit(self, Z, y):
        return self

    def is_known(self, Z):
        return np.zeros(len(Z), bool)


class _OneCluster:
    def fit(self, Z, y):
        return self

    def learn_one(self, z):
        return 0


def test_pluggable_parts():
    s = split_at(T.labels, repetition=0, known_classes=7, seed=0)
    rec = OpenSetRecogniser(gate=_AllNovel(), clusterer=_OneCluster())
    r = run_stream(T.X, T.labels, s, rec)
    assert r.metrics["known_accuracy"] == 0.0 and r.metrics["novel_accuracy"] == 1.0
    assert r.metrics["ari"] == 0.0 and set(r.label) == {"novel-0"} and np.isnan(r.score).all()


def test_custom_recogniser_interface():
    class Fixed:
        def fit(self, X, y):
            return self

        def learn_one(self, x):
            return Step(True, "obj00", 0.0)

        def finish(self):
            return []

    s = split_at(T.labels, repetition=0, known_classes=7, seed=0)
    r = run_stream(T.X, T.labels, s, Fixed())
    assert r.metrics["known_accuracy"] == 1.0 and r.metrics["novel_accuracy"] == 0.0


def test_evaluate_excludes_and_counts_invalid_rows():
    t = T.flag(np.arange(len(T)) % 11 == 0, "tap aborted")
    X = t.X.copy()
    X[5, 0] = -1.0  # cannot be log-scaled
    t2 = type(t)(X, t.labels, t.repetition, t.session, t.valid, t.reason, "x")
    res = evaluate(t2, repetitions=3, known_classes=7, seed=0)
    assert res["rows"]["invalid"] == 12
    assert res["rows"]["invalid_reasons"] == {"tap aborted": 11,
                                              "stiffness or viscosity <= 0 (cannot be log-scaled)": 1}
    assert set(res["summary"]) >= {"known_accuracy", "novel_accuracy", "overall_accuracy",
                                   "recognition_rate", "ari"}
    assert len(res["summary"]["ari"]["values"]) == 3
    assert evaluate(t2, repetitions=3, known_classes=7, seed=0)["summary"] == res["summary"]


@pytest.mark.slow  # the fast tier under 3 minutes: CI's full tier runs it
def test_evaluate_cli_json(tmp_path, capsys):
    path = tmp_path / "f.csv"
    write_features(path, T)
    assert main(["evaluate", str(path), "--repetitions", "2", "--known-classes", "7", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for k in ("known_accuracy", "novel_accuracy", "overall_accuracy", "recognition_rate", "ari"):
        assert set(out[k]) == {"mean", "std"} and 0.0 <= out[k]["mean"] <= 1.0
    assert len(out["per_repetition"]) == 2
    assert main(["evaluate", str(path), "--repetitions", "1", "--known-classes", "7"]) == 0
    text = capsys.readouterr().out
    assert "recognition rate" in text and "95.58" in text


def test_evaluate_draws_60_percent_of_the_objects_by_default(tmp_path, capsys):
    path = tmp_path / "f.csv"
    write_features(path, T)
    n = len(set(T.labels[T.valid].tolist()))
    assert main(["evaluate", str(path), "--repetitions", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["setup"]["known_classes"] == round(0.6 * n)


@pytest.mark.parametrize("args,match", [
    (["--known-classes", "10"], r"--known-classes must be in \[1, 9\]"),
    (["--repetitions", "0"], "--repetitions must be >= 1"),
    (["--method", "paper", "--alpha", "2"], r"invalid recogniser option: .*setting 'alpha' must be a float in \[0.0, 1.0\]; got 2.0"),
])
def test_evaluate_cli_errors(tmp_path, capsys, args, match):
    path = tmp_path / "f.csv"
    write_features(path, T)
    assert main(["evaluate", str(path), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert pytest.importorskip("re").search(match, err)


@pytest.mark.slow  # full tier (CI): the fast tier keeps a shorter case of the same path
def test_evaluate_method_bayes_is_the_default_and_a_method_is_named(tmp_path, capsys, monkeypatch):
    path = tmp_path / "f.csv"
    write_features(path, T)
    base = ["evaluate", str(path), "--repetitions", "2", "--known-classes", "7", "--json"]
    assert main(base) == 0
    default = json.loads(capsys.readouterr().out)
    assert default["setup"]["method"] == "bayes"
    assert main([*base, "--method", "paper"]) == 0
    paper = json.loads(capsys.readouterr().out)
    assert paper["setup"]["method"] == "paper" and paper["per_repetition"] != default["per_repetition"]
    assert main([*base, "--alpha", "0.5"]) == 2  # the paper's options name the paper's method
    assert "--alpha sets the paper's recogniser; --method bayes runs at its own defaults" in \
        capsys.readouterr().err
    assert main([*base, "--method", "nope"]) == 2  # one line naming the option and the choices
    assert capsys.readouterr().err == "streamosr: error: --method 'nope': expected one of paper, bayes\n"
    # a method other than the paper's refuses the paper's options (a second method, as plugged in)
    from streamosr_haptics.operators.recogniser import methods

    monkeypatch.setitem(methods.METHODS, "other", methods.METHODS["paper"])
    monkeypatch.setattr("streamosr_haptics.workflows.commands.evaluate._method_names", lambda: sorted(methods.METHODS))
    assert main([*base, "--method", "other", "--alpha", "0.5"]) == 2
    assert "--alpha sets the paper's recogniser; --method other runs at its own defaults" in \
        capsys.readouterr().err


def test_evaluate_cli_missing_file(capsys):
    assert main(["evaluate", "/no/such.csv"]) == 2
    assert "features file not found" in capsys.readouterr().err


def test_bench_quick_reports_ratios():
    import argparse

    from streamosr_haptics.operators.recogniser.bench import bench

    r = bench(argparse.Namespace(quick=True, repeats=1))
    assert {"ari_growth_ratio", "ari_speedup_vs_sklearn", "decision_us_p50",
            "decision_vs_sklearn_nb_predict"} <= set(r)
    assert all(v > 0 for v in r.values())


def test_the_pipeline_steps_are_adapters_over_the_recognisers_parts():
    """One implementation: each registered step of the replay pipeline holds the same plain model
    class as the recogniser's part in its role, and the recogniser routes as the gate does."""
    from streamosr.registry import resolve

    rec = OpenSetRecogniser(seed=0)
    for role, name in (("gate", "novelty-gate"), ("classifier", "nb-classifier"),
                       ("clusterer", "online-clusterer")):
        assert type(resolve(name).build(name, {}).model) is type(getattr(rec, role))
    s = split_at(T.labels, repetition=0, known_classes=7, seed=0)
    r = run_stream(T.X, T.labels, s, rec)
    # the clusterer saw exactly the rows the gate called novel, in stream order
    assert rec.routed_ == np.flatnonzero(~r.known).tolist()


def test_plugged_parts_cannot_be_saved_or_promote():
    from streamosr_haptics.operators.recogniser.promotion import promote

    s = split_at(T.labels, repetition=0, known_classes=7, seed=0)
    rec = OpenSetRecogniser(gate=_AllNovel(), clusterer=_OneCluster())
    run_stream(T.X, T.labels, s, rec)
    with pytest.raises(TypeError, match="the plugged gate _AllNovel has no state format"):
        rec.to_state()
    with pytest.raises(TypeError, match="clusterer _OneCluster cannot promote"):
        promote(rec, 0, "mug")


def test_fit_names_the_expected_shape():
    with pytest.raises(ValueError, match=r"X of shape \(n, 4\)"):
        OpenSetRecogniser().fit(np.zeros((3, 2)), ["a", "b", "c"])
