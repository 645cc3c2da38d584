"""Every bag: rosbag2 in MCAP or sqlite3 storage and ROS 1 bags (plain, bz2, lz4), written with
rosbags' writers, read the same way; a file's kind told from its magic; damaged .db3 and .bag
files reported naming the file, with what came before the damage kept."""

from __future__ import annotations

import json
import math
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from streamosr.cli import main
from streamosr.errors import DataError, UserError
from streamosr.io.rosbag.meta import resolve
from streamosr.io.rosbag.source import RosbagSource
from streamosr_haptics.workflows.commands.estimate import estimate
from tests.ros2.bagmaker import TS, TS1, pose, session, wrench, write_bag
from tests.ros2.conftest import read_csv, table_bytes

pytestmark = pytest.mark.xdist_group("bag-kinds")  # one worker writes the bags of the module fixture once

KINDS = [("mcap", "", "mcap"), ("sqlite3", "", "sqlite3"), ("ros1", "", "ros1.bag"), ("ros1", "bz2", "bz2.bag"),
         ("ros1", "lz4", "lz4.bag")]


@pytest.fixture(scope="module")
def every(tmp_path_factory, trials) -> dict[str, Path]:
    """The conftest session (two objects, trial events) written once per storage."""
    root = tmp_path_factory.mktemp("every")
    return {name: write_bag(root / name, trials, storage=st, compression=comp) for st, comp, name in KINDS}


@pytest.mark.slow  # the fast tier under 3 minutes: CI's full tier runs it
def test_the_same_session_gives_identical_rows_from_every_kind_of_bag(every, truth, tmp_path):
    want = None
    paths = {**every, "bare.db3": next(every["sqlite3"].glob("*.db3")),
             "metadata.yaml": every["sqlite3"] / "metadata.yaml"}
    for name, bag in paths.items():
        out = tmp_path / f"{name}.csv"
        s = estimate([str(bag)], str(out), quiet=True)
        assert s["valid"] == 2, name
        if want is None:
            want = table_bytes(out)
            rows = read_csv(out)
            assert [r["object"] for r in rows] == ["sponge", "ceramic_mug"]
            for r, key in zip(rows, truth):
                assert float(r["stiffness"]) == pytest.approx(truth[key]["stiffness"], rel=1e-6)
        assert table_bytes(out) == want, name
    assert {k: resolve(str(v)).storage for k, v in paths.items()} == {
        "mcap": "mcap", "sqlite3": "sqlite3", "ros1.bag": "ros1", "bz2.bag": "ros1", "lz4.bag": "ros1",
        "bare.db3": "sqlite3", "metadata.yaml": "sqlite3"}


def test_batches_hold_the_same_cdr_bytes_in_every_kind(every):
    def batches(path: Path) -> dict[str, list[bytes]]:
        out: dict[str, list[bytes]] = {}
        for chunk in RosbagSource(paths=[str(path)], batch=300).chunks():
            for m in chunk:
                b = m.payload
                out.setdefault(m.topic, []).extend(b.messages.data(i) for i in range(len(b)))
        return out

    want = batches(every["mcap"])
    assert sum(map(len, want.values())) == 120_000
    for name in ("sqlite3", "ros1.bag", "lz4.bag"):
        assert batches(every[name]) == want, name  # ROS 1: rosbags' ros1_to_cdr gives back the very bytes


@pytest.mark.slow  # full tier: five commands over every kind (identical rows stay in the fast tier)
@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the recogniser on one training row per class
def test_inspect_replay_convert_and_run_read_every_kind(every, tmp_path, capsys):
    from tests.ros2.test_cli import ROOT

    decisions = {}
    for name in ("mcap", "sqlite3", "lz4.bag"):  # the other ROS 1 kinds differ only in chunk compression
        bag = every[name]
        assert main(["inspect", str(bag), "--json"]) == 0
        rep = json.loads(capsys.readouterr().out)
        assert (rep["trials"], rep["valid_trials"], rep["messages"]) == (6, 6, 120_000), name
        assert rep["storage"] == resolve(str(bag)).storage
        assert rep["topics"]["/ft_sensor/wrench"]["use"] == "force"
        rec = tmp_path / f"{name}.rec.mcap"
        assert main(["convert", str(bag), str(rec), "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["messages"]["force"] > 0
        res = tmp_path / f"{name}.res.mcap"
        assert main(["replay", str(bag), "--out", str(res), "--json"]) == 0
        capsys.readouterr()
        with open(res, "rb") as f:
            decisions[name] = [m.data for _, _, m in make_reader(f).iter_messages(topics=["/decisions"])]
        assert main(["run", str(ROOT / "pipelines" / "ros2_estimate.toml"), "--set", f'source.paths=["{bag}"]',
                     "--set", f'out.path="{tmp_path / (name + ".run.csv")}"']) == 0
        capsys.readouterr()
        assert read_csv(tmp_path / f"{name}.run.csv") == read_csv(tmp_path / "mcap.run.csv"), name
    assert all(d == decisions["mcap"] for d in decisions.values())
    rows = {n: (tmp_path / f"{n}.csv", estimate([str(tmp_path / f"{n}.rec.mcap")], str(tmp_path / f"{n}.csv"),
                                                quiet=True)) for n in decisions}
    assert len({table_bytes(p) for p, _ in rows.values()}) == 1


# -- a ROS 1 bag as a lab has it -----------------------------------------------------------------
GRIPPER = "lab_msgs/msg/GripperStatus"
GRIPPER_DEF = "Header header\nfloat64 width\nuint8 state\nstring mode\n"
NOTE = "lab_msgs/msg/Annotation"
NOTE_DEF = "time stamp\nlab_msgs/Label label\n"  # lab_msgs/Label is defined nowhere


def _lab_bag(path: Path, trials: list[dict]) -> Path:
    """/netft_data WrenchStamped at 100 Hz, /tip_pose PoseStamped at 80 Hz (no trial events), and
    beside them a custom type the bag defines (/gripper/status) and one it defines incompletely
    (/annotations: its Label type is not in the bag), plus /rosout; bz2 chunks."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import get_types_from_msg

    ts1 = TS1
    if GRIPPER not in ts1.types:
        ts1.register(get_types_from_msg(GRIPPER_DEF, GRIPPER))
    t_all = np.concatenate([tr["t_ns"] for tr in trials])
    fn = np.concatenate([tr["force_n"] for tr in trials])
    ft = np.concatenate([tr["force_t"] for tr in trials])
    pn = np.concatenate([tr["pos_n"] for tr in trials])
    pt = np.concatenate([tr["pos_t"] for tr in trials])
    t0, t1 = int(t_all[0]), int(t_all[-1])
    G = ts1.types[GRIPPER]
    H1 = ts1.types["std_msgs/msg/Header"]
    Time = ts1.types["builtin_interfaces/msg/Time"]
    rows = []
    for t in range(t0, t1, 10_000_000):  # 100 Hz
        k = min(int(np.searchsorted(t_all, t)), t_all.size - 1)
        rows.append((t, "f", TS.cdr_to_ros1(wrench(t, ft[k], fn[k], "netft"), "geometry_msgs/msg/WrenchStamped")))
    for t in range(t0 + 3_000_000, t1, 12_500_000):  # 80 Hz
        k = min(int(np.searchsorted(t_all, t)), t_all.size - 1)
        rows.append((t, "p", TS.cdr_to_ros1(pose(t, pt[k], pn[k]), "geometry_msgs/msg/PoseStamped")))
    for i, t in enumerate(range(t0, t1, 200_000_000)):
        rows.append((t, "g", ts1.serialize_ros1(G(H1(i, Time(t // 10**9, t % 10**9), "gripper"), 0.04, 1, "open"),
                                                GRIPPER)))
        rows.append((t + 1, "a", b"\x00" * 16))
    rows.sort(key=lambda r: r[0])
    w = Writer(path)
    w.set_compression(Writer.CompressionFormat.BZ2)
    with w:
        conns = {"f": w.add_connection("/netft_data", "geometry_msgs/msg/WrenchStamped", typestore=ts1),
                 "p": w.add_connection("/tip_pose", "geometry_msgs/msg/PoseStamped", typestore=ts1),
                 "g": w.add_connection("/gripper/status", GRIPPER, typestore=ts1),
                 "a": w.add_connection("/annotations", NOTE, msgdef=NOTE_DEF, md5sum="0" * 32)}
        log = w.add_connection("/rosout", "rosgraph_msgs/msg/Log", typestore=ts1)
        L = ts1.types["rosgraph_msgs/msg/Log"]
        w.write(log, t0, ts1.serialize_ros1(L(H1(0, Time(t0 // 10**9, 0), ""), 2, "/netft", "started", "", "", 0,
                                               []), "rosgraph_msgs/msg/Log"))
        for t, k, data in rows:
            w.write(conns[k], t, bytes(data))
    return path


def test_a_lab_ros1_bag_inspect_lists_every_topic_and_estimate_maps_them(tmp_path, capsys):
    bag = _lab_bag(tmp_path / "lab_2019-03-07.bag", session(["sponge"], 1))
    prof = tmp_path / "netft.toml"
    prof.write_text((Path(__file__).resolve().parents[2] / "examples" / "profiles" / "ros1_netft.toml").read_text())
    assert main(["inspect", str(bag), "--profile", str(prof), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["kind"] == "ros1-bag" and rep["storage"] == "ros1"
    uses = {t: d["use"] for t, d in rep["topics"].items()}
    assert uses["/netft_data"] == "force" and uses["/tip_pose"] == "position"
    assert uses["/gripper/status"] == uses["/rosout"] == "not used"
    assert uses["/annotations"].startswith("not decodable: its definition in the bag refers to types it does not "
                                           "define: 'lab_msgs/msg/Label'")
    assert rep["topics"]["/gripper/status"]["type"] == GRIPPER
    assert rep["robots"] == [{"robot": "netft-lab", "force": "/netft_data", "position": "/tip_pose", "trials": "auto"}]
    assert main(["inspect", str(bag), "--profile", str(prof)]) == 0
    text = capsys.readouterr().out
    assert "(ROS 1 bag, 1 file)" in text and "/annotations" in text and "not decodable" in text
    out = tmp_path / "f.csv"
    # a 100 Hz force stream (80 Hz positions): the decoder and the estimators take the rate from the
    # stamps (issue #33 item 3), so the row is valid without widening any limit
    assert main(["estimate", str(bag), "--profile", str(prof), "--out", str(out)]) == 0
    capsys.readouterr()
    (row,) = read_csv(out)
    assert (row["object"], row["session"], row["valid"], row["reason"]) == ("", "lab_2019-03-07.bag", "True", "")
    assert all(math.isfinite(float(row[k])) for k in ("stiffness", "viscosity", "restitution", "friction"))
    # the custom type the bag defines decodes; the one it does not is named when a profile uses it
    src = RosbagSource(paths=[str(bag)], topics=["/gripper/status", "/annotations"])
    got = {m.topic: m.payload for c in src.chunks() for m in c}
    assert got["/gripper/status"].columns()["width"][0] == 0.04
    with pytest.raises(DataError, match=r"topic '/annotations' \(lab_msgs/msg/Annotation\) of a ROS 1 bag cannot "
                                        r"be decoded: its definition in the bag refers to types"):
        got["/annotations"].columns()
    prof.write_text('[force]\ntopic = "/annotations"\nnormal = { field = "stamp" }\ntangential = { field = "stamp" }\n[position]\ntopic = "/tip_pose"\n')
    assert main(["estimate", str(bag), "--profile", str(prof), "--out", str(out)]) == 2
    assert "force topic '/annotations' cannot be decoded: its definition in the bag refers" in capsys.readouterr().err


# -- kind from the magic ---------------------------------------------------------------------------
def test_each_kind_of_file_gets_its_one_line(tmp_path, every, capsys):
    from tests.ros2.test_cli import _cli

    text = tmp_path / "notes.bag"
    text.write_text("notes of the session\nsponge first\n")
    noise = tmp_path / "noise.mcap"
    noise.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    db = tmp_path / "app.db3"
    import sqlite3

    con = sqlite3.connect(db)
    con.execute("CREATE TABLE people (name TEXT)")
    con.commit()
    con.close()
    r = _cli("inspect", str(every["lz4.bag"]))
    assert r.returncode == 0 and "(ROS 1 bag, 1 file)" in r.stdout, r.stderr
    r = _cli("inspect", str(next(every["sqlite3"].glob("*.db3"))))
    assert r.returncode == 0 and "(ROS 2, sqlite3 storage, 1 file)" in r.stdout, r.stderr
    for path, line in ((noise, rf"not a bag or MCAP file: {noise} starts with bytes [0-9a-f ]+ \(binary\); "),
                       (text, rf"not a bag or MCAP file: {text} starts with 'notes of the session' \(text\); "),
                       (db, rf"{db}: an SQLite database, but not a ROS 2 bag's \(no such table: topics; ")):
        for cmd in ("inspect", "estimate"):
            r = _cli(cmd, str(path))
            assert r.returncode == 2, (cmd, path, r.stderr)
            (msg,) = r.stderr.strip().splitlines()
            assert re.match(r"streamosr: error: " + line, msg), msg
            assert "MCAP input" not in msg and "damaged" not in msg
    # the recording spec (mcap-source) given a bag says which source reads it
    from streamosr.pipeline import Pipeline
    from streamosr.runner import Runner
    from tests.ros2.test_cli import ROOT

    p = Pipeline.from_toml(ROOT / "pipelines" / "estimate.toml",
                           [f'source.paths=["{every["ros1.bag"]}"]', f'out.path="{tmp_path / "f.csv"}"'])
    with pytest.raises(UserError, match=r"ros1\.bag: a ROS 1 bag, expected an MCAP file: a bag is read by rosbag-source"):
        Runner(p.build(), handle_signals=False).run()


# -- damage -----------------------------------------------------------------------------------------
def _replayed(path: Path) -> tuple[int, str]:
    src = RosbagSource(paths=[str(path)])
    got = 0
    with pytest.raises(DataError) as err:
        for chunk in src.chunks():
            got += sum(len(m.payload) for m in chunk)
    assert got == src.stats()["messages"]
    return got, str(err.value)


def test_a_damaged_db3_replays_what_comes_before_the_damage(every, tmp_path, capsys):
    db = next(every["sqlite3"].glob("*.db3"))
    data = db.read_bytes()
    bad = tmp_path / "bad.db3"
    mid = len(data) // 2 // 4096 * 4096
    bad.write_bytes(data[:mid] + b"\xff" * 3 * 4096 + data[mid + 3 * 4096:])  # three pages overwritten
    got, msg = _replayed(bad)
    assert 10_000 < got < 120_000
    assert f"{bad}: damaged SQLite database at message {got + 1} (DatabaseError: database disk image is malformed)" \
        in msg and f"reading stopped after {got} messages of this file" in msg
    assert main(["estimate", str(bad), "--out", str(tmp_path / "f.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("streamosr: error: damaged bag input (everything readable was replayed): ") and "\n" not in err
    # and how to mend it, naming the bag
    assert err.endswith(f"; `streamosr convert --repair {bad} OUT` rewrites it as a finished bag from every "
                        "complete message")
    rows = read_csv(tmp_path / "f.csv.partial")  # as for a damaged MCAP file: the rows before the damage
    assert rows[0]["object"] == "sponge" and rows[0]["valid"] == "True"
    cut = tmp_path / "cut.db3"
    cut.write_bytes(data[: len(data) * 6 // 10])
    assert main(["estimate", str(cut), "--out", str(tmp_path / "g.csv")]) == 2  # read as far as SQLite can
    err = capsys.readouterr().err
    assert err.startswith(f"streamosr: error: unfinished bag (everything readable was replayed): {cut}: unfinished "
                          "bag file (the recorder did not close it: the file is cut short: ") and err.count("\n") == 1
    assert read_csv(tmp_path / "g.csv.partial")[0]["valid"] == "True"  # more in tests/ros2/test_cut_db3_ros1.py


def test_a_damaged_ros1_bag_replays_what_comes_before_the_damage(every, tmp_path, capsys):
    from rosbags.rosbag1 import Reader

    src = every["lz4.bag"]
    with Reader(src) as r:
        chunks = sorted(c.pos for c in r.chunk_infos)
    assert len(chunks) > 3
    data = bytearray(src.read_bytes())
    at = chunks[2] + 200  # inside the third chunk's lz4 data
    data[at:at + 64] = b"\xa5" * 64
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(data))
    got, msg = _replayed(bad)
    assert 0 < got < 120_000
    assert msg.startswith(f"damaged bag input (everything readable was replayed): {bad}: damaged ROS 1 bag after "
                          f"message {got} (")
    cut = tmp_path / "cut.bag"
    cut.write_bytes(src.read_bytes()[: os.path.getsize(src) * 6 // 10])
    assert main(["inspect", str(cut)]) == 2  # walked record by record: tests/ros2/test_cut_db3_ros1.py
    err = capsys.readouterr().err
    assert err.startswith(f"streamosr: error: unfinished bag (everything readable was replayed): {cut}: unfinished "
                          "bag file (no index records") and err.count("\n") == 1


def test_a_folder_of_ros1_bags_is_one_bag_in_name_order(every, tmp_path):
    d = tmp_path / "split"
    d.mkdir()
    shutil.copy(every["ros1.bag"], d / "run_0.bag")
    info = resolve(str(d))
    assert (info.storage, [Path(f).name for f in info.files]) == ("ros1", ["run_0.bag"])
    (d / "run_1.mcap").write_bytes(b"")
    with pytest.raises(UserError, match="not a bag or MCAP file"):
        resolve(str(d))


# -- the source's contract, the same over every kind ---------------------------------------------
@pytest.mark.parametrize("name", [k[2] for k in KINDS])
def test_the_source_contract_holds_for_every_kind(every, name):
    """Batches in log-time order, at most ``batch`` messages, each topic's stamps in order, watermarks
    that never promise a message still to come, and a resumed run giving the rest exactly."""
    path = str(every[name])
    src = RosbagSource(paths=[path], batch=300)
    batches = [m.payload for c in src.chunks() for m in c]
    assert all(len(b) <= 300 for b in batches)
    ends = [int(b.log_time[-1]) for b in batches]
    assert ends == sorted(ends)
    firsts = np.array([int(b.log_time[0]) for b in batches])
    for i, b in enumerate(batches):  # nothing before a batch's watermark comes after it
        assert b.watermark <= firsts[i + 1:].min(initial=2**62)
        if name != "mcap":  # rosbags' readers: windows cut only where the log time changes, so exact
            assert b.watermark < firsts[i + 1:].min(initial=2**62)
    marks = [b.watermark for b in batches]
    assert marks == sorted(marks) and marks[-1] == ends[-1]
    per = src.stats()["per_topic"]
    assert per == {"/ft_sensor/wrench": 59_994, "/tcp_pose": 59_994, "/trial_events": 12}
    full = [(m.topic, m.log_time) for c in RosbagSource(paths=[path]).chunks() for m in c]
    first = RosbagSource(paths=[path])
    it = first.chunks()
    head = [(m.topic, m.log_time) for m in next(it)]
    again = RosbagSource(paths=[path])
    again.restore(first.snapshot())
    assert head + [(m.topic, m.log_time) for c in again.chunks() for m in c] == full
