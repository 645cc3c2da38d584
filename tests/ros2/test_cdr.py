"""The vectorised CDR path equals rosbags' deserialisation; the bag source's batches."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from streamosr.errors import DataError, UserError
from streamosr.io.rosbag.cdr import MessageBatch, decode_columns
from streamosr.io.rosbag.source import RosbagSource
from streamosr_haptics.operators.ros2_profile import parse_profile, resolve_profile
from streamosr_haptics.operators.table_profile import parse_table_profile
from tests.ros2.bagmaker import TS, T, joints, pose, wrench

finite = st.floats(-1e6, 1e6, allow_nan=False)


@settings(max_examples=40, derandomize=True, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2**40), finite, finite, st.text(max_size=9)), min_size=1, max_size=20))
def test_wrench_fast_path_equals_rosbags(rows):
    data = [wrench(t, x, z, frame) for t, x, z, frame in rows]
    batch = MessageBatch.from_list(data)
    fast = decode_columns("geometry_msgs/msg/WrenchStamped", batch)
    ref = decode_columns("geometry_msgs/msg/WrenchStamped", batch, fast=False)
    for k, v in fast.items():
        np.testing.assert_array_equal(v, ref[k], err_msg=k)
    assert fast["header.stamp"].tolist() == [t for t, *_ in rows]


def test_pose_and_joint_state_fast_paths_equal_rosbags():
    t = [1_700_000_000_000_000_000 + k * 1_000_000 for k in range(7)]
    pb = MessageBatch.from_list([pose(s, 0.1 * k, -0.2 * k) for k, s in enumerate(t)])
    fast, ref = (decode_columns("geometry_msgs/msg/PoseStamped", pb, fast=f) for f in (True, False))
    for k, v in fast.items():
        np.testing.assert_array_equal(v, ref[k], err_msg=k)
    jb = MessageBatch.from_list([joints(s, 0.1 * k, -0.2 * k) for k, s in enumerate(t)])
    fast, ref = (decode_columns("sensor_msgs/msg/JointState", jb, fast=f) for f in (True, False))
    assert fast["name"] == ref["name"][0] == ["shoulder", "z_axis", "x_axis"]
    np.testing.assert_array_equal(fast["position"], ref["position"])
    assert np.isnan(fast["velocity"]).all() and ref["velocity"].shape == (7, 0)  # empty arrays: no padding
    np.testing.assert_array_equal(fast["header.stamp"], ref["header.stamp"])


def test_joint_names_that_change_fall_back_to_rosbags():
    J = T["sensor_msgs/msg/JointState"]
    msgs = [TS.serialize_cdr(J(T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](1, k), ""), names,
                                np.array([1.0 * k, 2.0]), np.zeros(2), np.zeros(2)), J.__msgtype__)
            for k, names in enumerate((["a", "b"], ["b", "a"]))]
    cols = decode_columns("sensor_msgs/msg/JointState", MessageBatch.from_list(msgs))
    assert cols["name"] == [["a", "b"], ["b", "a"]]


def test_truncated_message_names_the_topic():
    data = wrench(5, 1.0, 2.0)[:-8]
    with pytest.raises(DataError, match=r"topic '/ft': message 0 has 68 bytes, geometry_msgs/msg/WrenchStamped needs 76"):
        decode_columns("geometry_msgs/msg/WrenchStamped", MessageBatch.from_list([data]), what="topic '/ft'")


def test_source_batches_hold_every_message_in_order(bags):
    src = RosbagSource(paths=[str(bags["markers"])], batch=300)
    seen: dict[str, list[int]] = {}
    last = -1
    for chunk in src.chunks():
        for m in chunk:
            assert m.log_time >= last
            last = m.log_time
            assert len(m.payload) <= 300 and m.log_time == int(m.payload.log_time[-1])
            seen.setdefault(m.topic, []).extend(m.payload.log_time.tolist())
    st_ = src.stats()
    assert {k: len(v) for k, v in seen.items()} == st_["per_topic"]
    assert all(np.all(np.diff(v) >= 0) for v in seen.values())
    assert st_["damage"] == []


def test_source_resumes_after_a_checkpoint(bags):
    full = [m.log_time for c in RosbagSource(paths=[str(bags["markers"])]).chunks() for m in c]
    src = RosbagSource(paths=[str(bags["markers"])])
    it = src.chunks()
    head = [m.log_time for m in next(it)]
    state = src.snapshot()
    again = RosbagSource(paths=[str(bags["markers"])])
    again.restore(state)
    assert head + [m.log_time for c in again.chunks() for m in c] == full


def test_example_profiles_parse_and_resolve():
    root = Path(__file__).resolve().parents[2] / "examples" / "profiles"
    files = sorted(root.glob("*.toml"))
    assert len(files) >= 3
    for f in files:
        table = tomllib.loads(f.read_text())
        if "table" in table:  # a table profile (docs/TABLES.md), for CSV files
            assert parse_table_profile(table)
            continue
        assert parse_profile(table)
    two = parse_profile(tomllib.loads((root / "two_robots.toml").read_text()))
    topics = {f"/{s}/{n}": t for s in ("left", "right") for n, t in (
        ("wrench", "geometry_msgs/msg/WrenchStamped"), ("tcp_pose", "geometry_msgs/msg/PoseStamped"))}
    topics["/left/trials"] = "std_msgs/msg/String"
    left, right = resolve_profile(two, topics)
    assert (left.trials, right.trials, right.force.normal.sign) == ("/left/trials", "", -1.0)


def test_profile_topic_not_in_the_bag():
    with pytest.raises(UserError, match=r"force.topic '/nope' is not in the bag"):
        resolve_profile(parse_profile({"force": {"topic": "/nope"}}), {"/ft": "geometry_msgs/msg/WrenchStamped"})


def test_a_truncated_bag_replays_what_it_holds_then_names_the_damage(bags, tmp_path):
    import os
    import shutil

    bag = tmp_path / "cut"
    shutil.copytree(bags["markers"], bag)
    (f,) = bag.glob("*.mcap")
    os.truncate(f, int(f.stat().st_size * 0.6))
    src = RosbagSource(paths=[str(bag)])
    got = 0
    with pytest.raises(DataError, match=r"cut/markers\.mcap: unfinished bag file .*: the last complete record ends at "
                                        r"byte \d+ of \d+ \(the file ends inside a record\); \d+ complete messages "
                                        r"read, the last at log time \d+ ns"):
        for chunk in src.chunks():
            got += sum(len(m.payload) for m in chunk)
    assert 0 < got == src.stats()["messages"]


def test_generic_messages_and_log_time_stamps(tmp_path):
    """A force from a non-stamped Twist (rosbags' typestore path), stamped by the log time."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from streamosr_haptics.operators.ros2_haptics import Ros2HapticsOperator

    v = T["geometry_msgs/msg/Vector3"]
    with Writer(tmp_path / "b", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/effort", "geometry_msgs/msg/Twist", typestore=TS)
        for k in range(5):
            w.write(c, 100 + k, TS.serialize_cdr(T["geometry_msgs/msg/Twist"](v(k, 0.0, 0.0), v(0.0, 0.0, 2.0 * k)),
                                                 "geometry_msgs/msg/Twist"))
    prof = {"stamp": "log", "force": {"topic": "/effort", "normal": {"field": "angular.z", "scale": 0.5},
                                      "tangential": {"field": "linear.x"}},
            "position": {"topic": "/effort", "normal": {"field": "linear.y"}, "tangential": {"field": "linear.z"}}}
    op = Ros2HapticsOperator(profile=prof, topics={"/effort": "geometry_msgs/msg/Twist"})
    out = []
    for chunk in RosbagSource(paths=[str(tmp_path / "b")]).chunks():
        op.process_batch(chunk, out.append)
    op.flush(out.append)
    from streamosr_haptics.operators.codec import decode_batch

    (force,) = [m for m in out if m.topic == "/haptics/force"]
    t, (n, tg) = decode_batch(force.payload.data, 2)
    assert t.tolist() == [100, 101, 102, 103, 104] and n.tolist() == [0, 1, 2, 3, 4] and tg.tolist() == [0, 1, 2, 3, 4]
    with pytest.raises(UserError, match=r"normal.field 'angular.q': topic '/effort' .* has no such field"):
        bad = Ros2HapticsOperator(profile={**prof, "force": {**prof["force"], "normal": {"field": "angular.q"}}},
                          topics={"/effort": "geometry_msgs/msg/Twist"})
        for chunk in RosbagSource(paths=[str(tmp_path / "b")]).chunks():
            bad.process_batch(chunk, out.append)


def test_warm_up_compiles_what_a_live_batch_needs():
    """After ``warm_up`` (a worker's, before it subscribes) neither a live source's read-only
    batch nor a writable one compiles anything at its first JointState."""
    from streamosr.io.rmw_zenoh.source import RmwZenohSource
    from streamosr.io.rosbag import cdr as ros2_cdr

    RmwZenohSource().warm_up()
    kernel = ros2_cdr._joint_kernel()
    compiled = len(kernel.signatures)
    assert compiled >= 2
    t = [1_700_000_000_000_000_000 + k * 1_000_000 for k in range(3)]
    live = MessageBatch.from_list([joints(s, 0.1 * k, -0.2 * k) for k, s in enumerate(t)])
    assert not live.buf.flags.writeable
    for batch in (live, MessageBatch(live.buf.copy(), live.offsets, live.sizes)):
        cols = decode_columns("sensor_msgs/msg/JointState", batch)
        assert cols["name"] == ["shoulder", "z_axis", "x_axis"]  # the compiled path, not the fallback
    assert len(kernel.signatures) == compiled
