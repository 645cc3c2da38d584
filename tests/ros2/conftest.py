"""Bags written once per test session with rosbags' Writer (small: two objects, one exploration)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.ros2.bagmaker import reference_rows, session, write_bag


@pytest.fixture(scope="session")
def trials() -> list:
    return session(["sponge", "ceramic_mug"], 1)


@pytest.fixture(scope="session")
def truth(trials) -> dict:
    """The features the estimators give on the bag's trials with no file format (see bagmaker)."""
    return reference_rows(trials)


@pytest.fixture(scope="session")
def bags(tmp_path_factory, trials) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("bags")
    return {
        "markers": write_bag(root / "markers", trials),
        "joints": write_bag(root / "joints", trials, position="joints", upside_down=True),
    }


def but_input(rows: list[dict]) -> list[dict]:
    """Rows without their ``input`` column (it names the file: the same session from two files)."""
    return [{k: v for k, v in r.items() if k != "input"} for r in rows]


def table_bytes(path) -> bytes:
    """A features table's bytes without its last column, ``input`` (no comma in the test paths)."""
    lines = Path(path).read_bytes().splitlines(keepends=True)
    assert lines and lines[0].rstrip(b"\n").endswith(b",input"), lines[:1]
    return b"".join(line.rstrip(b"\n").rsplit(b",", 1)[0] + b"\n" for line in lines)


def read_csv(path) -> list[dict]:
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f))

