"""The experiment command end to end on a small table (a reduced --quick run)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from streamosr.cli import main
from streamosr.errors import UserError
from streamosr_haptics.operators.recogniser.features_io import read_features
from streamosr_haptics.operators.recogniser.protocol import splits
from streamosr_haptics.workflows.commands.experiment import EXPERIMENTS, run
from streamosr_haptics.workflows.experiments.methods import BUDGET, GRIDS
from streamosr_haptics.workflows.experiments.tasks import tables_task


@pytest.fixture(scope="module")
def small_csv(tmp_path_factory):
    from streamosr_haptics.simulator.truth import true_features, write_features_csv

    path = tmp_path_factory.mktemp("exp") / "small.csv"
    write_features_csv(true_features(objects=10, trials=8, seed=0), path)
    return str(path)


def test_a_table_too_small_for_any_clustering_gets_nan_figures_not_a_crash(tmp_path, capsys):
    """7 objects x 4 explorations: in these splits no sample reaches the clusterer, so every
    online ARI curve is empty; the update-threshold table and the report's summary say n/a
    (an IndexError and an empty-array minimum before)."""
    from streamosr_haptics.simulator.truth import true_features, write_features_csv
    from streamosr_haptics.workflows.experiments.results_doc import _summary

    path = tmp_path / "t7.csv"
    write_features_csv(true_features(objects=7, trials=4, seed=0), path)
    assert main(["experiment", "update-threshold", "--quick", "--repetitions", "2", "--features", str(path),
                 "--out", str(tmp_path / "o"), "--json"]) == 0
    capsys.readouterr()
    res = run(["update-threshold"], features=str(path), repetitions=2, quick=True, quiet=True)
    ut = res["update-threshold"]
    assert all(len(r[t]["curve"]) == 0 for r in ut["per_repetition"] for t in r)
    assert all(r["online_final"]["n"] == 0 for r in ut["aggregate"]["rows"].values())
    (line,) = _summary(res)
    assert "spans n/a" in line and "no sample reached the clusterer" in line


@pytest.mark.slow  # the whole quick experiment (tables, figures, JSON, report)
def test_quick_all_writes_tables_figures_json_and_report(small_csv, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("STREAMOSR_NO_PROGRESS", "1")
    out = tmp_path / "o"
    code = main(["experiment", "all", "--quick", "--repetitions", "1", "--features", small_csv,
                 "--out", str(out), "--json"])
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    for name in EXPERIMENTS:
        for ext in ("md", "png", "json"):
            assert (out / f"{name}.{ext}").stat().st_size > 0, (name, ext)
        assert name in res
    report = (out / "RESULTS.md").read_text()
    assert "Table I" in report and "Fig. 5" in report and "](./update-threshold.png)" in report
    rows = res["novelty"]["aggregate"]["rows"]
    assert set(rows) == {"Isolation Forest", "GMM", "NNO", "ours", "ours (defaults)",
                         "hierarchical Bayes", "hierarchical Bayes (defaults)"}
    for r in rows.values():
        assert 0.0 <= r["overall_accuracy"]["mean"] <= 1.0
    for r in res["clustering"]["aggregate"]["rows"].values():
        assert -1.0 <= r["ari_all"]["mean"] <= 1.0
    assert res["setup"]["rows_used"] == 80 and res["setup"]["classes"] == 10
    assert "Where ours wins and loses" in report and "true mean and variance" in report
    tun = res["tuning"]["aggregate"]
    assert set(tun["rows"]) == {"novelty", "classification", "clustering"}
    for methods in tun["rows"].values():
        assert list(methods)[0] == "ours" and len(methods) == 3
        for per_budget in methods.values():
            assert set(per_budget) == {"6", "12"}
    assert tun["verdict"]["better"] in ("grid", "tpe")
    rows = res["clustering"]["aggregate"]["rows"]
    assert {"ours, improved", "ours, but random (paper values)", "ours (paper values)",
            "hierarchical Bayes", "hierarchical Bayes (defaults)",
            "hierarchical Bayes (defaults), own gate"} <= set(rows)
    assert "hierarchical Bayes (defaults)" in res["oracle"]["aggregate"]["rows"]
    assert all("ari_hindsight" in r for r in rows.values())


# exact: each repetition is seeded from SeedSequence([seed, r]) and runs with one BLAS thread (threadpool_limits) in whichever process
@pytest.mark.exact
@pytest.mark.slow  # a LocalCluster of 2 worker processes (make test-kernels runs it under every arithmetic path)
def test_results_do_not_depend_on_jobs(small_csv):
    names = ["clustering", "hyperparameters", "update-threshold"]
    a = run(names, features=small_csv, repetitions=2, quick=True, jobs=1, quiet=True)
    b = run(names, features=small_csv, repetitions=2, quick=True, jobs=2, quiet=True)
    for name in names:  # through JSON: NaN (an empty ARI) equals NaN there
        assert (json.dumps(a[name]["per_repetition"], sort_keys=True)
                == json.dumps(b[name]["per_repetition"], sort_keys=True))


def test_tuning_never_sees_test_rows(small_csv):
    t = read_features(small_csv)
    X, labels = t.X.copy(), t.labels.astype(str).copy()
    split = next(splits(labels, repetitions=1, known_classes=6, seed=3))
    first = tables_task(X, labels, split, folds=1, vae_epochs=5)
    rng = np.random.default_rng(0)
    X[split.test] = X[split.test][rng.permutation(len(split.test))] * 1.7
    labels[split.test] = labels[split.test][rng.permutation(len(split.test))]
    second = tables_task(X, labels, split, folds=1, vae_epochs=5)
    assert first["chosen"] == second["chosen"]
    assert first["novelty"] != second["novelty"]  # the test rows did change


def test_the_tuning_study_reuses_the_tables_validation_scores(small_csv, monkeypatch):
    """Same results as evaluating everything again, with the tables' configurations not refitted."""
    from streamosr_haptics.workflows.experiments import tuning
    from streamosr_haptics.workflows.experiments.tuner_study import tuning_task

    t = read_features(small_csv)
    X, labels = t.X, t.labels.astype(str)
    split = next(splits(labels, repetitions=1, known_classes=6, seed=3))
    tables = tables_task(X, labels, split, folds=1, vae_epochs=5)
    fits = []
    real = tuning.make_classifier
    monkeypatch.setattr(tuning, "make_classifier", lambda *a, **k: fits.append(a[0]) or real(*a, **k))
    methods = {"classification": ["ours", "ours, but SVM"], "clustering": ["ours", "K-means"]}
    fresh = tuning_task(X, labels, split, methods=methods, budgets=(6, 12), folds=1)
    n_fresh = len(fits)
    reused = tuning_task(X, labels, split, methods=methods, budgets=(6, 12), folds=1,
                         known=tables["chosen"])
    assert json.dumps(reused, sort_keys=True) == json.dumps(fresh, sort_keys=True)
    # the grid of budget 12 is the tables' own: only TPE's other proposals are fitted
    assert 0 < len(fits) - n_fresh < n_fresh


def test_every_method_gets_the_same_budget():
    for task, grids in GRIDS.items():
        for method, grid in grids.items():
            assert len(grid) == BUDGET, (task, method)


def test_tpe_tuner_chooses_within_the_spaces_deterministically(small_csv):
    from streamosr_haptics.workflows.experiments.methods import SPACES
    from streamosr_haptics.workflows.experiments.tuning import inner_splits, tune_clusterers

    t = read_features(small_csv)
    X, y = t.X, t.labels.astype(str)
    inner = inner_splits(y, seed=4, folds=1, novel_share=0.4)
    a = tune_clusterers(X, y, inner, 4, ("ours", "DBSCAN"), tuner="tpe")
    assert a == tune_clusterers(X, y, inner, 4, ("ours", "DBSCAN"), tuner="tpe")
    for method, c in a.items():
        for k, axis in SPACES["clustering"][method].items():
            if axis[0] in ("float", "int"):
                assert axis[1] <= c["config"][k] <= axis[2], (method, k)


@pytest.mark.parametrize(("argv", "message"), [
    (["--repetitions", "0"], "--repetitions must be >= 1"),
    (["--jobs", "0"], "--jobs must be >= 1"),
    (["--features", "/nonexistent/f.csv"], "no such file"),
    (["--report", "r.md"], "--report is only for `experiment all`"),
])
def test_user_errors_are_one_line(argv, message, small_csv, capsys, tmp_path):
    if "--features" not in argv:
        argv = [*argv, "--features", small_csv]
    code = main(["experiment", "novelty", "--out", str(tmp_path), *argv])
    assert code == 2
    assert message in capsys.readouterr().err


def test_unknown_tuner_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["experiment", "novelty", "--tuner", "random"])
    assert exc.value.code == 2
    assert "invalid choice: 'random'" in capsys.readouterr().err
    with pytest.raises(UserError, match="--tuner must be one of grid, tpe; got 'random'"):
        run(["novelty"], tuner="random")


def test_too_few_classes(tmp_path, capsys):
    from streamosr_haptics.simulator.truth import true_features, write_features_csv

    path = tmp_path / "tiny.csv"
    write_features_csv(true_features(objects=5, trials=6, seed=0), path)
    assert main(["experiment", "novelty", "--features", str(path), "--out", str(tmp_path)]) == 2
    assert "need at least 7 object classes" in capsys.readouterr().err
