"""``streamosr experiment promotion`` / ``conformal`` on a small table; the report hook."""

from __future__ import annotations

import json

import pytest

from streamosr.cli import main
from streamosr_haptics.operators.recogniser.features_io import write_features
from streamosr_haptics.workflows.experiments.sections import append_sections
from tests.recognition import synthetic


@pytest.fixture(scope="module")
def features(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("feats") / "f.csv"
    write_features(path, synthetic.table(objects=10, trials=12, seed=2, spread=0.1))
    return str(path)


# promotion runs both methods' promotion rows and their bounds (about a minute on 2 cores): the
# full tier (marker slow), so that the fast tier stays under 3 minutes
@pytest.mark.parametrize("name", [pytest.param("promotion", marks=pytest.mark.slow), "conformal"])
def test_section_runs_writes_and_reports_json(name, features, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["experiment", name, "--features", features, "--repetitions", "2", "--out", str(out),
                 "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["setup"]["repetitions"] == 2 and got["setup"]["classes"] == 10
    for ext in ("md", "png", "json"):
        assert (out / f"{name}.{ext}").stat().st_size > 0
    rows = got[name]["aggregate"]["rows"]
    if name == "promotion":
        assert set(rows) == {"3", "5", "10", "auto", "bayes-3", "bayes-5", "bayes-10", "bayes-auto"}
        assert 0 <= rows["5"]["promoted_recognition"]["mean"] <= 1
        assert 0 <= rows["5"]["all_samples_recognition"]["mean"] <= 1
        assert 0 <= rows["bayes-5"]["joint_recognition"]["mean"] <= 1
        assert "all_samples_recognition" not in rows["auto"] and "joint_recognition" not in rows["auto"]
    else:
        assert len(rows) == 20 and all(0 <= r["false_novel"]["mean"] <= 1 for r in rows.values())
    md = (out / f"{name}.md").read_text()
    assert md.startswith("## Beyond the paper") and f"![{name}]({name}.png)" in md
    if name == "promotion":  # the bound column and what it says of the 88 % target; where misses go
        assert "learnt from all its stream samples (bound)" in md and "The bound column" in md
        assert "88 % target" in md and "another cluster of the same object" in md
        assert "(joint ceiling)" in md and "The joint-ceiling column" in md
        assert 0 <= rows["bayes-5"]["promoted_in_own_cluster"]["mean"] <= 1


def test_sections_are_appended_to_the_report_with_relative_figure_links(tmp_path):
    report = tmp_path / "docs" / "RESULTS.md"
    report.parent.mkdir()
    report.write_text("# Results\n\nthe paper's tables\n")
    out = tmp_path / "experiments"
    append_sections(report, {"conformal": "## C\n\nFeatures: x\n\n|a|\n\n![conformal](conformal.png)\n"},
                    out)
    text = report.read_text()
    assert text.startswith("# Results\n\nthe paper's tables\n\n## C")
    assert "](../experiments/conformal.png)" in text and "Features: x" not in text


def test_section_errors_are_one_line(features, tmp_path, capsys):
    assert main(["experiment", "conformal", "--features", features, "--repetitions", "0",
                 "--out", str(tmp_path)]) == 2
    assert "--repetitions must be >= 1" in capsys.readouterr().err


@pytest.mark.slow  # every section end to end (about 15 s); each section has its own fast test
def test_experiment_all_runs_every_section(features, tmp_path):
    import argparse

    from streamosr_haptics.workflows.experiments.sections import SECTIONS, run_all

    args = argparse.Namespace(features=features, seed=0, quick=True, jobs=1)
    texts = run_all(args, 1, {}, tmp_path)
    assert set(texts) == set(SECTIONS) and all(t.startswith("## ") for t in texts.values())


@pytest.mark.slow  # full tier: every method on several feature sets (the other sections stay fast)
def test_robustness_quick_runs_every_method_on_the_given_features(features, tmp_path, capsys,
                                                                 monkeypatch):
    from streamosr_haptics.operators.recogniser import methods

    # a second method (the paper's model under another name): its pairs with the paper's are ties
    monkeypatch.setitem(methods.METHODS, "twin", methods.METHODS["paper"])
    out = tmp_path / "out"
    assert main(["experiment", "robustness", "--features", features, "--repetitions", "2", "--quick",
                 "--out", str(out), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)["robustness"]["aggregate"]
    assert list(got) == ["the experiment's features"]
    per = got["the experiment's features"]
    assert set(per) == {"bayes", "paper", "twin"} and per["paper"] == per["twin"]
    assert 0 <= per["paper"]["overall_accuracy"]["mean"] <= 1
    md = (out / "robustness.md").read_text()
    assert "| the experiment's features | twin |" in md
    assert ("twin against the paper's method on the experiment's features (wins/ties/losses per "
            "repetition): overall accuracy 0/2/0, recognition rate 0/2/0, ARI 0/2/0; above it on all "
            "three means: no.") in md
