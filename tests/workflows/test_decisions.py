"""``streamosr decisions`` and the replay's account of what it decided, with or without ground truth."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest

from streamosr.cli import main
from streamosr_haptics.workflows.commands.decisions import COLUMNS, read_decisions

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "recordings" / "sample.mcap"
pytestmark = pytest.mark.xdist_group("decisions")  # one worker replays the module fixture once


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    """A trained replay of the sample recording (with ground truth) and of its bag found without
    trial events (no ground truth: the objects are not named)."""
    from streamosr_haptics.workflows.commands.convert import recording_to_bag

    tmp = tmp_path_factory.mktemp("decisions")
    train = tmp / "features.csv"
    assert main(["estimate", str(SAMPLE), "--out", str(train), "--json"]) == 0
    rec = tmp / "rec.mcap"
    assert main(["replay", str(SAMPLE), "--train-features", str(train), "--out", str(rec), "--json"]) == 0
    bag = tmp / "bag"
    recording_to_bag([str(SAMPLE)], str(bag))
    nogt = tmp / "nogt.mcap"
    assert main(["replay", str(bag), "--trials", "auto", "--train-features", str(train), "--out", str(nogt),
                 "--json"]) == 0
    return tmp, train, rec, bag, nogt


def test_every_exploration_is_a_row(replayed):
    _, _, rec, _, nogt = replayed
    rows = read_decisions(str(rec))
    assert len(rows) == 8 and [r["index"] for r in rows] == list(range(8))
    assert {r["decision"] for r in rows} <= {"known", "novel", "rejected"}
    assert rows[0]["object"] == "sponge" and rows[0]["robot"] == "sim-0" and rows[0]["valid"] == "valid"
    assert all(r["t_s"] > 0 for r in rows) and rows == sorted(rows, key=lambda r: r["log_time_ns"])
    blind = read_decisions(str(nogt))
    assert [r["label"] for r in blind] == [r["label"] for r in rows]  # the same decisions, unnamed objects
    assert all(r["object"] == "" for r in blind)


def test_text_csv_and_json(replayed, capsys):
    _, _, rec, _, _ = replayed
    assert main(["decisions", str(rec)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split() == ["robot", "t", "(s)", "object", "label", "decision", "cluster", "score", "valid", "/",
                              "reason"]
    assert len(out) == 10 and out[-1].startswith("8 explorations: ")
    assert main(["decisions", str(rec), "--csv"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert list(rows[0]) == list(COLUMNS) and len(rows) == 8
    assert main(["decisions", str(rec), "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)) == 8


def test_not_a_results_file_is_one_line(replayed, capsys):
    _, train, _, _, _ = replayed
    assert main(["decisions", str(train)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{train}: a features CSV" in err and "reads a results file" in err
    assert main(["decisions", str(SAMPLE)]) == 2
    assert f"{SAMPLE}: a recording; `streamosr decisions` reads a results file" in capsys.readouterr().err


def test_replay_prints_what_it_decided_without_ground_truth(replayed, capsys):
    tmp, train, _, bag, _ = replayed
    out = tmp / "again.mcap"
    assert main(["replay", str(bag), "--trials", "auto", "--train-features", str(train), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "8 explorations, 8 decided as each ended" in text
    assert "decided: 8 explorations: " in text and "no ground truth" in text and "known accuracy" not in text
    table = [line for line in text.splitlines() if line.startswith("  bag ")]
    assert len(table) == 8
    assert main(["replay", str(bag), "--trials", "auto", "--train-features", str(train), "--out", str(out),
                 "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["decisions"] == 8 and s["with_ground_truth"] == 0 and "rows" not in s["decided"]
    assert s["decided"]["known"] + s["decided"]["novel"] == 8


def test_the_protocol_replay_prints_its_decisions_too(tmp_path, capsys):
    out = tmp_path / "r.mcap"
    assert main(["replay", str(SAMPLE), "--known-classes", "2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    line = next(x for x in text.splitlines() if x.startswith("decided: "))
    assert line.startswith(f"decided: {len(read_decisions(str(out)))} explorations: ")
