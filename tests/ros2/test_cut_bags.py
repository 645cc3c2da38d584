"""A bag cut by a crash (issue #37): a rosbags-written MCAP bag, cut short, with and without its
metadata.yaml, gives every exploration that ended before the cut, flags the one cut mid-way, exits 2
naming the file; ``convert --repair`` writes a finished bag rosbags opens, with the same rows."""

from __future__ import annotations

import math
import random
import shutil
from pathlib import Path

import pytest

from streamosr.cli import main
from streamosr.io.rosbag.meta import resolve
from tests.ros2.bagmaker import session, write_bag
from tests.ros2.conftest import but_input, read_csv

#: the columns each primitive measures (its exploration's part of an object's row)
MEASURES = {"tap": ("restitution",), "indent": ("stiffness", "viscosity"), "slide": ("friction",)}
CUTS = (0.10, 0.20, 0.30, 0.40, 0.50, 0.60, 0.70, 0.80, 0.90, 0.95)
#: the fast tier's cuts (the full tier's no-metadata case cuts at every one of CUTS)
FAST_CUTS = (0.10, 0.40, 0.70, 0.95)
ENDS = "the recording ends inside this trial"


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """A 6-exploration bag (2 objects x tap, indent, slide; short idle), its rows and trials."""
    root = tmp_path_factory.mktemp("cut")
    trials = session(["sponge", "ceramic_mug"], 1, idle_s=0.3)
    assert len(trials) == 6
    bag = write_bag(root / "bag", trials, idle_s=0.3)
    assert main(["estimate", str(bag), "--out", str(root / "whole.csv")]) == 0
    rows = {r["object"]: r for r in read_csv(root / "whole.csv")}
    assert len(rows) == 2 and all(r["valid"] == "True" for r in rows.values())
    return bag, rows, trials


def _cut(bag: Path, dest: Path, fraction: float, *, metadata: bool) -> tuple[Path, Path]:
    dest.mkdir()
    (f,) = bag.glob("*.mcap")
    data = f.read_bytes()
    out = dest / f.name
    out.write_bytes(data[: int(len(data) * fraction)])
    if metadata:
        shutil.copy(bag / "metadata.yaml", dest / "metadata.yaml")
    return dest, out


def _same(a: str, b: str) -> bool:
    return (math.isnan(float(a)) and math.isnan(float(b))) if "nan" in (a.lower(), b.lower()) else a == b


def _check_rows(got: list[dict], whole: dict, trials: list, last_lt: int) -> tuple[int, int]:
    """Each exploration that ended before ``last_lt`` (the last log time read) gives its columns as
    in the whole bag; the one cut mid-way is flagged; (explorations expected, explorations returned)."""
    by = {r["object"]: r for r in got}
    expected = returned = 0
    for tr in trials:
        start, end = int(tr["t_ns"][0]), int(tr["t_ns"][-1])
        row = by.get(tr["object"])
        if end < last_lt:
            expected += 1
            assert row is not None, tr["object"]
            if all(_same(row[k], whole[tr["object"]][k]) for k in MEASURES[tr["primitive"]]):
                returned += 1
        elif start <= last_lt:
            assert row is not None and f"{tr['primitive']}: no end event ({ENDS})" in row["reason"], row
    for obj, row in by.items():  # an object every exploration of which ended before the cut: its whole row
        if all(int(t["t_ns"][-1]) < last_lt for t in trials if t["object"] == obj):
            assert but_input([row]) == but_input([whole[obj]])
    return expected, returned


@pytest.mark.parametrize("metadata", [pytest.param(False, marks=pytest.mark.slow), True],
                         ids=["no-metadata", "metadata"])  # the fast tier: one of the two
def test_a_cut_bag_gives_every_exploration_that_ended_before_the_cut(whole, tmp_path, capsys, metadata):
    bag, rows, trials = whole
    for fraction in (FAST_CUTS if metadata else CUTS):
        folder, f = _cut(bag, tmp_path / f"cut{int(fraction * 100)}", fraction, metadata=metadata)
        info = resolve(str(folder))
        assert set(info.topics) == {"/ft_sensor/wrench", "/tcp_pose", "/trial_events"}
        assert str(f) in info.unfinished
        out = folder / "f.csv"
        assert main(["estimate", str(folder), "--out", str(out)]) == 2, fraction
        err = capsys.readouterr().err
        assert "Traceback" not in err and err.count("\n") == 1
        assert err.startswith("streamosr: error: unfinished bag ") and f"{f}: unfinished bag file" in err
        assert f"of {f.stat().st_size} (the file ends inside a record)" in err and "complete messages read" in err
        last_lt = int(err.rsplit("log time ", 1)[1].split()[0])
        got = read_csv(folder / "f.csv.partial")
        expected, returned = _check_rows(got, rows, trials, last_lt)
        assert returned == expected, fraction
        # the repaired bag: finished, opened by rosbags, the same rows
        fixed = tmp_path / f"fixed{int(fraction * 100)}{'m' if metadata else ''}"
        assert main(["convert", "--repair", str(folder), str(fixed)]) == 0
        assert f"{fixed}: a finished bag" in capsys.readouterr().out
        assert resolve(str(fixed)).unfinished == {} and (fixed / "metadata.yaml").is_file()
        from rosbags.highlevel import AnyReader

        with AnyReader([fixed]) as r:
            assert {c.topic for c in r.connections} == set(info.topics)
            n = sum(1 for _ in r.messages())
        assert n == int(err.split(" complete messages read")[0].rsplit(" ", 1)[1])
        assert main(["estimate", str(fixed), "--out", str(fixed / "f.csv")]) == 0
        capsys.readouterr()
        assert but_input(read_csv(fixed / "f.csv")) == but_input(got)


def test_inspect_names_the_unfinished_file_and_the_repair(whole, tmp_path, capsys):
    bag, _, _ = whole
    folder, f = _cut(bag, tmp_path / "cut", 0.5, metadata=False)
    assert main(["inspect", str(folder)]) == 2
    cap = capsys.readouterr()
    assert f"unfinished: {f}: ends at byte " in cap.out and "no metadata.yaml" in cap.out
    assert f"ros2 bag reindex {folder}" in cap.out and f"streamosr convert --repair {folder} OUT" in cap.out
    assert "/ft_sensor/wrench" in cap.out and ENDS in cap.out
    assert cap.err.startswith("streamosr: error: unfinished bag ") and cap.err.count("\n") == 1


@pytest.mark.slow  # full tier: a sweep of damages (the cut-bag test stays in the fast tier)
def test_damage_sweep_over_a_bag_never_crashes(whole, tmp_path, capsys):
    """Truncations and seeded bit flips of a rosbags-written MCAP bag: never a crash (exit 0 or 2,
    no traceback), an error is one line naming the file, the rows before the damage are kept."""
    bag, _, _ = whole
    (f,) = bag.glob("*.mcap")
    data = f.read_bytes()
    rng = random.Random(37)
    outcomes = {"ok": 0, "error": 0}
    for i in range(16):
        d = bytearray(data)
        if i % 2 == 0:
            d = d[: rng.randrange(16, len(d))]
        else:
            for _ in range(1 + i % 3):
                d[rng.randrange(len(d))] ^= 1 << rng.randrange(8)
        bad = tmp_path / f"bad{i}.mcap"
        bad.write_bytes(bytes(d))
        out = tmp_path / f"f{i}.csv"
        code = main(["estimate", str(bad), "--out", str(out)])
        err = capsys.readouterr().err
        assert code in (0, 2) and "Traceback" not in err, (i, err)
        if code == 2:
            outcomes["error"] += 1
            assert str(bad) in err and err.count("\n") == 1, err
            partial = Path(str(out) + ".partial")
            assert partial.exists() or "not a bag" in err or "topic" in err, err
        else:
            outcomes["ok"] += 1
    assert outcomes["error"] >= 8  # every truncation at least


def test_repair_rewrites_a_sqlite3_bag_in_its_own_storage_with_the_same_rows(tmp_path, capsys):
    bag = write_bag(tmp_path / "sq", session(["sponge"], 1, idle_s=0.3), idle_s=0.3, storage="sqlite3")
    assert main(["convert", "--repair", str(bag), str(tmp_path / "fixed")]) == 0
    assert "a finished bag (rosbag2, sqlite3 storage, metadata.yaml)" in capsys.readouterr().out
    assert resolve(str(tmp_path / "fixed")).storage == "sqlite3"
    for b in (bag, tmp_path / "fixed"):
        assert main(["estimate", str(b), "--out", str(tmp_path / f"{b.name}.csv")]) == 0
    assert but_input(read_csv(tmp_path / "sq.csv")) == but_input(read_csv(tmp_path / "fixed.csv"))


def test_a_damaged_schema_record_skips_its_chunk_not_the_file(whole, tmp_path, capsys):
    bag, _, _ = whole
    (f,) = bag.glob("*.mcap")
    data = bytearray(f.read_bytes())
    at = data.index(b"geometry_msgs/msg/WrenchStamped")  # the first, in the first chunk's schema record
    data[at - 4:at] = b"\xff\xff\xff\x7f"  # its name's length runs past the record
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    assert main(["estimate", str(bad), "--out", str(tmp_path / "f.csv")]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: a damaged schema or channel record in a chunk" in err and err.count("\n") == 1
    assert "reading stopped" not in err
