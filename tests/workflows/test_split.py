"""``streamosr split``: a training set without some objects."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from streamosr.cli import main

HEADER = "object,repetition,stiffness,viscosity,restitution,friction,valid,reason,session\n"


@pytest.fixture
def features(tmp_path) -> Path:
    rows = [f"{o},{r},1,1,0.5,0.5,{v},{'' if v == 'True' else 'tap aborted'},s\n"
            for o in ("sponge", "mug", "box") for r, v in ((0, "True"), (1, "False"))]
    p = tmp_path / "f.csv"
    p.write_text(HEADER + "".join(rows))
    return p


def _read(p: Path) -> list[dict[str, str]]:
    with open(p, newline="") as f:
        return list(csv.DictReader(f))


def test_hold_out_and_known_write_the_rows_as_they_are(tmp_path, features, capsys):
    out, held = tmp_path / "known.csv", tmp_path / "held.csv"
    assert main(["split", str(features), "--hold-out", "sponge", "--out", str(out), "--held-out", str(held)]) == 0
    assert out.read_text().splitlines()[0] + "\n" == HEADER
    assert [r["object"] for r in _read(out)] == ["mug", "mug", "box", "box"]  # invalid rows kept too
    assert [r["object"] for r in _read(held)] == ["sponge", "sponge"]
    text = capsys.readouterr().out
    assert f"{out}: 4 rows of 2 objects to train on (box, mug)" in text and "held out: 2 rows of 1 object (sponge)" in text
    assert main(["split", str(features), "--known", "box, mug", "--out", str(tmp_path / "k2.csv")]) == 0
    assert _read(tmp_path / "k2.csv") == _read(out)


@pytest.mark.parametrize("argv, message", [
    (["--hold-out", "pan"], "--hold-out pan: not an object of {f} (its objects: box, mug, sponge)"),
    (["--hold-out", ","], "--hold-out: expected object names separated by commas"),
    (["--hold-out", "sponge,mug"], "--hold-out sponge,mug: 1 object(s) with valid rows would be left to train on (box)"),
    (["--known", "box"], "--known box: 1 object(s) with valid rows would be left"),
])
def test_mistakes_are_one_line(tmp_path, features, capsys, argv, message):
    assert main(["split", str(features), *argv, "--out", str(tmp_path / "k.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message.format(f=features) in err
    assert not (tmp_path / "k.csv").exists()


def test_not_a_features_csv(tmp_path, capsys):
    p = tmp_path / "x.csv"
    p.write_text("a,b\n1,2\n")
    assert main(["split", str(p), "--hold-out", "a"]) == 2
    assert "no 'object' column (columns: a, b)" in capsys.readouterr().err
    assert main(["split", str(tmp_path / "none.csv"), "--hold-out", "a"]) == 2
    assert "none.csv: no such features CSV" in capsys.readouterr().err
