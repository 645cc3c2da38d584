"""The table example runs as its profile's comment says: examples/tables through examples/profiles/table.toml."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from streamosr.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_the_table_example_gives_a_valid_row_near_the_values_it_was_made_with(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    out = tmp_path / "f.csv"
    assert main(["estimate", "examples/tables", "--profile", "examples/profiles/table.toml", "--out", str(out)]) == 0
    with open(out, newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert (row["object"], row["repetition"], row["session"], row["valid"]) == ("cup", "0", "example", "True")
    # made with the estimators' own contact laws (operators/estimators/testsignals.py, seed 7):
    # stiffness 800 N/m, viscosity 4 N s/m, restitution 0.594, friction 0.4
    assert float(row["stiffness"]) == pytest.approx(800.0, rel=0.01)
    assert float(row["viscosity"]) == pytest.approx(4.0, rel=0.05)
    assert float(row["restitution"]) == pytest.approx(0.594, abs=0.03)
    assert float(row["friction"]) == pytest.approx(0.4, abs=0.01)
    assert main(["inspect", "examples/tables", "--profile", "examples/profiles/table.toml"]) == 0
    assert "3 table file(s); trials: file; force measured" in capsys.readouterr().out
