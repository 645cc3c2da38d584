"""Bags cut by a crash in sqlite3 storage and ROS 1 bags (issue #37), written with rosbags' writers.

sqlite3: the ``.db3`` of a finished bag cut short (mid-page), with and without metadata.yaml, and
the files a killed recorder leaves when it records as rosbag2's ``resilient`` preset does (journal
mode WAL, one transaction per batch): the ``.db3`` with its ``-wal`` and ``-shm`` beside it, no
metadata.yaml. ROS 1: a finished ``.bag`` cut short (its index gone), and a ``.bag.active`` as
``rosbag record`` leaves it when killed (no index position in the bag header, the last chunk
still open: its header gives size 0). Each at ten points from 10 % to 95 %: ``estimate`` gives
every exploration that ended before the cut with the whole bag's columns, flags the one the cut
falls in, exits 2 naming the file and where it ends; ``convert --repair`` writes a finished bag of
the same storage that rosbags opens, with the same rows. A seeded sweep of truncations and bit
flips of each: never a crash."""

from __future__ import annotations

import random
import re
import shutil
from pathlib import Path
from typing import Any

import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from streamosr.cli import main
from streamosr.io.rosbag.meta import resolve
from tests.ros2.bagmaker import _robot, session, write_bag
from tests.ros2.conftest import but_input
from tests.ros2.conftest import read_csv as read_table
from tests.ros2.test_cut_bags import CUTS, ENDS, _check_rows

pytestmark = pytest.mark.xdist_group("cut-db3-ros1")  # the module's bags are written once, on one worker


def read_csv(path: Path) -> list[dict]:
    """A features CSV's rows without their ``input`` column (it names the file: a cut, a repaired copy)."""
    return but_input(read_table(path))


TOPICS = {"/ft_sensor/wrench", "/tcp_pose", "/trial_events"}


class _KilledRecorder:
    """rosbags' sqlite3 writer recording as rosbag2's ``resilient`` preset does (journal mode WAL,
    a commit per ``batch`` messages); at each of ``at`` (message counts) the folder's files are
    copied (the ``.db3``, its ``-wal`` and ``-shm``; no metadata.yaml, which rosbag2 writes when it
    stops), as a recorder killed then leaves them. Closed normally, it is the whole bag."""

    def __init__(self, path: Path, at: dict[int, Path], batch: int = 1000, journal: str = "wal", cache: int = 0):
        self.w = Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3)
        self.path, self.at, self.batch, self.n, self.journal, self.cache = path, at, batch, 0, journal, cache

    def __enter__(self) -> _KilledRecorder:
        self.w.open()
        con = self.w.storage.conn  # rosbags' sqlite3 connection (Python's sqlite3)
        con.commit()
        assert con.execute(f"PRAGMA journal_mode={self.journal}").fetchone() == (self.journal,)
        if self.cache:  # a small page cache: SQLite writes pages of the open transaction to the .db3
            con.execute(f"PRAGMA cache_size={self.cache}")
        return self

    def __exit__(self, *exc: object) -> None:
        self.w.close()

    def add_connection(self, *a: Any, **kw: Any) -> Any:
        return self.w.add_connection(*a, **kw)

    def write(self, conn: Any, t: int, data: bytes) -> None:
        self.w.write(conn, t, data)
        self.n += 1
        if self.n % self.batch == 0:
            self.w.storage.conn.commit()
        if self.n in self.at:
            dest = self.at[self.n]
            dest.mkdir()
            for f in self.path.iterdir():
                shutil.copy(f, dest / f.name)


@pytest.fixture(scope="module")
def trials():
    out = session(["sponge", "ceramic_mug"], 1, idle_s=0.3)
    assert len(out) == 6
    return out


@pytest.fixture(scope="module")
def db3(tmp_path_factory, trials):
    """The whole bag (sqlite3), its rows, and the recorder's files killed at each cut."""
    root = tmp_path_factory.mktemp("db3")
    total = 111_600  # the messages _robot writes for these trials (checked below)
    at = {int(total * f): root / f"killed{int(f * 100)}" for f in CUTS}
    with _KilledRecorder(root / "bag", at) as w:
        _robot(w, trials, "", idle_s=0.3)
    assert w.n == total, w.n
    bag = root / "bag"
    assert not list(bag.glob("*-wal")) and resolve(str(bag)).unfinished == {}
    return bag, _whole_rows(bag, root), {f: at[int(total * f)] for f in CUTS}


@pytest.fixture(scope="module")
def ros1(tmp_path_factory, trials):
    root = tmp_path_factory.mktemp("ros1")
    bag = write_bag(root / "run.bag", trials, idle_s=0.3, storage="ros1")
    return bag, _whole_rows(bag, root)


def _whole_rows(bag: Path, root: Path) -> dict[str, dict]:
    assert main(["estimate", str(bag), "--out", str(root / "whole.csv")]) == 0
    rows = {r["object"]: r for r in read_csv(root / "whole.csv")}
    assert len(rows) == 2 and all(r["valid"] == "True" for r in rows.values())
    return rows


def _truncate(src: Path, dest: Path, fraction: float) -> Path:
    data = src.read_bytes()
    dest.write_bytes(data[: int(len(data) * fraction)])
    return dest


def _active(src: Path, dest: Path, fraction: float) -> Path:
    """``src`` as a killed ``rosbag record`` leaves it at ``fraction`` of its length: no index position
    in the bag header, the chunk the cut falls in still open (sizes 0), nothing after the cut."""
    from rosbags.rosbag1 import Reader

    with Reader(src) as r:
        chunks = sorted(c.pos for c in r.chunk_infos)
    data = bytearray(src.read_bytes()[: int(src.stat().st_size * fraction)])
    at = data.index(b"index_pos=") + 10
    data[at:at + 8] = bytes(8)
    last = max(p for p in chunks if p < len(data))
    hlen = int.from_bytes(data[last:last + 4], "little")
    head = bytes(data[last + 4:last + 4 + hlen])
    size = last + 4 + head.index(b"size=") + 5
    data[size:size + 4] = bytes(4)
    data[last + 4 + hlen:last + 8 + hlen] = bytes(4)
    dest.write_bytes(bytes(data))
    return dest


def _cut_sqlite3(bag: Path, killed: dict[float, Path], dest: Path, fraction: float, variant: str) -> tuple[Path, Path]:
    if variant == "wal":
        folder = killed[fraction]
        (f,) = folder.glob("*.db3")
        assert (folder / (f.name + "-wal")).exists() and not (folder / "metadata.yaml").exists()
        return folder, f
    dest.mkdir()
    (f,) = bag.glob("*.db3")
    out = _truncate(f, dest / f.name, fraction)
    if variant == "metadata":
        shutil.copy(bag / "metadata.yaml", dest / "metadata.yaml")
    return dest, out


def _estimate_cut(path: Path, f: Path, out: Path, capsys) -> tuple[str, int, int]:
    """estimate on a cut bag: exit 2, one line naming ``f`` as unfinished; (that line, messages read,
    the last log time read)."""
    assert main(["estimate", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert err.startswith("streamosr: error: unfinished bag ") and f"{f}: unfinished bag file" in err, err
    n = int(re.search(r"(\d+) complete messages read", err).group(1))
    last_lt = int(err.rsplit("log time ", 1)[1].split()[0]) if n else -1
    return err, n, last_lt


def _repaired(folder: Path, fixed: Path, n: int, written: str, capsys) -> list[dict]:
    """``convert --repair``: a finished bag of ``written`` storage rosbags opens, holding the ``n``
    messages read; its rows (exit 0)."""
    from rosbags.highlevel import AnyReader

    assert main(["convert", "--repair", str(folder), str(fixed)]) == 0
    out = capsys.readouterr().out
    assert f"{fixed}: a finished bag ({written}" in out and f" of {n:,} messages " in out, out
    info = resolve(str(fixed))
    assert info.unfinished == {}
    with AnyReader([fixed]) as r:
        assert {c.topic for c in r.connections} <= TOPICS
        assert sum(1 for _ in r.messages()) == n
    if not n:
        return []
    assert main(["estimate", str(fixed), "--out", str(fixed.parent / (fixed.name + ".csv"))]) == 0
    capsys.readouterr()
    return read_csv(fixed.parent / (fixed.name + ".csv"))


def _sweep(cases: list[tuple[str, float]], trials: list, whole: dict, cut: Any, written: str, tmp_path: Path,
           capsys) -> dict[str, int]:
    """Each (variant, fraction): estimate and repair as the module's docstring says; the figures."""
    fig = {"cuts": 0, "correct": 0, "repaired": 0, "explorations": 0, "returned": 0}
    for variant, fraction in cases:
        name = f"{variant}{int(fraction * 100)}"
        folder, f = cut(tmp_path / name, fraction, variant)
        err, n, last_lt = _estimate_cut(folder, f, tmp_path / f"{name}.csv", capsys)
        partial = tmp_path / f"{name}.csv.partial"
        got = read_csv(partial) if partial.exists() else []
        if any(int(t["t_ns"][-1]) == last_lt for t in trials) and not any(ENDS in r["reason"] for r in got):
            last_lt += 1  # the cut right after a trial's last sample, before its end event: complete it is
        expected, returned = _check_rows(got, whole, trials, last_lt)
        fig["cuts"] += 1
        fig["explorations"] += expected
        fig["returned"] += returned
        fig["correct"] += int(returned == expected)
        assert returned == expected, (name, err)
        fixed = tmp_path / (f"fixed-{name}" + (".bag" if written.startswith("ROS 1") else ""))
        if _repaired(folder, fixed, n, written, capsys) == got:
            fig["repaired"] += 1
    return fig


def _sweep_db3(db3: tuple, trials: list, cases: list[tuple[str, float]], tmp_path: Path, capsys) -> dict[str, int]:
    bag, whole, killed = db3
    return _sweep(cases, trials, whole, lambda dest, fr, v: _cut_sqlite3(bag, killed, dest, fr, v),
                  "rosbag2, sqlite3 storage", tmp_path, capsys)


def _sweep_ros1(ros1: tuple, trials: list, cases: list[tuple[str, float]], tmp_path: Path, capsys) -> dict[str, int]:
    bag, whole = ros1

    def cut(dest: Path, fraction: float, v: str) -> tuple[Path, Path]:
        f = (_truncate if v == "cut" else _active)(bag, dest.with_suffix(".bag" if v == "cut" else ".bag.active"),
                                                 fraction)
        return f, f

    return _sweep(cases, trials, whole, cut, "ROS 1 bag with its index", tmp_path, capsys)


@pytest.mark.parametrize("fraction", [pytest.param(0.1, marks=pytest.mark.slow), 0.3,
                                      pytest.param(0.6, marks=pytest.mark.slow)])
def test_a_db3_cut_short_gives_the_rows_its_leaf_pages_hold(db3, tmp_path, capsys, fraction):
    """SQLite reaches a table's rows through interior pages rosbag2 rewrites near the end of the
    file: a cut at 10 % left SQLite nothing. The rows are read from the leaf pages instead: about
    as many messages as the cut kept of the file (the messages fill it evenly), in order."""
    bag, _, killed = db3
    folder, f = _cut_sqlite3(bag, killed, tmp_path / "cut", fraction, "no-metadata")
    err, n, _ = _estimate_cut(folder, f, tmp_path / "f.csv", capsys)
    assert n >= 0.8 * fraction * 111_600, (n, err)
    assert "read from its table leaf pages (" in err, err


@pytest.mark.slow  # full tier (CI): the fast tier keeps a shorter case of the same path
def test_a_cut_db3_and_ros1_bag_give_every_exploration_that_ended_before_the_cut(db3, ros1, trials, tmp_path, capsys):
    """The fast tier: each variant once (the ten cuts of each are the slow tests below)."""
    sq = _sweep_db3(db3, trials, [("no-metadata", 0.3), ("metadata", 0.6), ("wal", 0.95)], tmp_path, capsys)
    r1 = _sweep_ros1(ros1, trials, [("active", 0.6)], tmp_path, capsys)
    assert (sq["correct"], sq["repaired"], r1["correct"], r1["repaired"]) == (3, 3, 1, 1), (sq, r1)


@pytest.mark.slow  # ten cuts, each estimated, repaired and estimated again: about 10 s
@pytest.mark.parametrize("variant", ["no-metadata", "metadata", "wal"])
def test_a_db3_cut_at_ten_points_gives_every_exploration_that_ended_before_the_cut(db3, trials, tmp_path, capsys,
                                                                                   variant):
    fig = _sweep_db3(db3, trials, [(variant, f) for f in CUTS], tmp_path, capsys)
    print(f"sqlite3 {variant}: {fig}")
    assert fig["correct"] == fig["repaired"] == len(CUTS), fig
    if variant == "wal":  # every committed batch is read: explorations up to the cut, nothing lost
        assert fig["returned"] >= len(CUTS) * 2, fig


@pytest.mark.slow  # ten cuts, each estimated, repaired and estimated again: about 25 s
@pytest.mark.parametrize("variant", ["cut", "active"])
def test_a_ros1_bag_cut_at_ten_points_gives_every_exploration_that_ended_before_the_cut(ros1, trials, tmp_path,
                                                                                        capsys, variant):
    fig = _sweep_ros1(ros1, trials, [(variant, f) for f in CUTS], tmp_path, capsys)
    print(f"ROS 1 {variant}: {fig}")
    assert fig["correct"] == fig["repaired"] == len(CUTS), fig


def test_inspect_says_how_a_db3_and_a_ros1_bag_end_and_what_reindex_needs(db3, ros1, tmp_path, capsys):
    bag, _, killed = db3
    folder = killed[0.5]
    before = {f.name: (f.stat().st_size, f.stat().st_mtime_ns) for f in folder.iterdir()}
    assert main(["inspect", str(folder)]) == 2
    cap = capsys.readouterr()
    (f,) = folder.glob("*.db3")
    assert f"unfinished: {f}: " in cap.out and "rows up to id " in cap.out and f"{f.name}-wal" in cap.out
    assert "no metadata.yaml" in cap.out and ENDS in cap.out
    assert f"ros2 bag reindex {folder}" in cap.out and f"streamosr convert --repair {folder} OUT" in cap.out
    assert cap.err.startswith("streamosr: error: unfinished bag ") and cap.err.count("\n") == 1
    assert {f.name: (f.stat().st_size, f.stat().st_mtime_ns) for f in folder.iterdir()} == before  # left as it was
    active = _active(ros1[0], tmp_path / "run.bag.active", 0.65)
    assert main(["inspect", str(active)]) == 2
    cap = capsys.readouterr()
    assert f"unfinished: {active}: ends at byte " in cap.out and "(no index records)" in cap.out
    assert f"rosbag reindex {active}" in cap.out and f"streamosr convert --repair {active} OUT.bag" in cap.out
    assert "/ft_sensor/wrench" in cap.out and ENDS in cap.out


@pytest.mark.parametrize("cache", [0, 8], ids=["journal-not-synced", "hot-journal"])
def test_a_db3_killed_with_its_rollback_journal_gives_the_committed_messages(trials, tmp_path, capsys, cache):
    """rosbags' writer in journal mode DELETE (Python's default), killed inside a transaction: the
    ``.db3`` and its ``-journal``. Never synced, SQLite ignores it (the ``.db3`` holds the last
    commit); hot (a small cache made SQLite write pages of the open transaction into the ``.db3``),
    SQLite rolls the transaction back on a copy. Either way the committed messages are read."""
    from streamosr.io.rosbag.db3 import _HOT_JOURNAL, sqlite3_state

    killed = tmp_path / "killed"
    with _KilledRecorder(tmp_path / "bag", {2500: killed}, journal="delete", cache=cache) as w:
        _robot(w, trials[:1], "", idle_s=0.3)
    (f,) = killed.glob("*.db3")
    assert "its rollback journal bag.db3-journal (" in sqlite3_state(str(f))
    assert ((killed / "bag.db3-journal").read_bytes()[:8] == _HOT_JOURNAL) == bool(cache)
    err, n, _ = _estimate_cut(killed, f, tmp_path / "f.csv", capsys)
    assert n == 2000 and "every row of its messages table was read" in err, err  # the two batches committed
    got = read_csv(tmp_path / "f.csv.partial")
    assert got[0]["object"] == "sponge" and ENDS in got[0]["reason"]
    assert _repaired(killed, tmp_path / "fixed", n, "rosbag2, sqlite3 storage", capsys) == got


def _damage_sweep(src: Path, suffix: str, tmp_path: Path, capsys, seed: int, cases: int = 12) -> dict[str, int]:
    """Truncations and seeded bit flips of ``src``: exit 0 or 2, no traceback, an error one line naming
    the file; (outcomes)."""
    data = src.read_bytes()
    rng = random.Random(seed)
    outcomes = {"ok": 0, "error": 0, "crash": 0}
    for i in range(cases):
        d = bytearray(data)
        if i % 2 == 0:
            d = d[: rng.randrange(16, len(d))]
        else:
            for _ in range(1 + i % 3):
                d[rng.randrange(len(d))] ^= 1 << rng.randrange(8)
        bad = tmp_path / f"bad{i}{suffix}"
        bad.write_bytes(bytes(d))
        code = main(["estimate", str(bad), "--out", str(tmp_path / f"f{i}.csv")])
        err = capsys.readouterr().err
        if code not in (0, 2) or "Traceback" in err:
            outcomes["crash"] += 1
            continue
        if code == 2:
            outcomes["error"] += 1
            assert str(bad) in err and err.count("\n") == 1, err
        else:
            outcomes["ok"] += 1
    assert outcomes["crash"] == 0, outcomes
    return outcomes


@pytest.mark.slow  # full tier: a sweep of damages (the cut db3 / ROS 1 test stays in the fast tier)
def test_damage_sweep_over_a_small_db3_and_ros1_bag_never_crashes(trials, tmp_path, capsys):
    """The fast tier: 6 truncations and flips each of a two-exploration bag (32 each of the whole
    bag in the slow test below)."""
    sq = write_bag(tmp_path / "sq", trials[:2], idle_s=0.3, storage="sqlite3")
    r1 = write_bag(tmp_path / "small.bag", trials[:2], idle_s=0.3, storage="ros1")
    a = _damage_sweep(next(sq.glob("*.db3")), ".db3", tmp_path, capsys, seed=37, cases=6)
    b = _damage_sweep(r1, ".bag", tmp_path, capsys, seed=38, cases=6)
    assert a["error"] >= 3 and b["error"] >= 3, (a, b)  # every truncation at least


@pytest.mark.slow  # 64 runs of estimate on damaged copies: a minute or more
def test_damage_sweep_over_a_db3_and_a_ros1_bag_never_crashes(db3, ros1, tmp_path, capsys):
    (f,) = db3[0].glob("*.db3")
    sq = _damage_sweep(f, ".db3", tmp_path, capsys, seed=37, cases=32)
    r1 = _damage_sweep(ros1[0], ".bag", tmp_path, capsys, seed=38, cases=32)
    assert sq["error"] >= 16 and r1["error"] >= 16, (sq, r1)  # every truncation at least
    print(f"damage sweep: sqlite3 {sq}, ROS 1 {r1}")
