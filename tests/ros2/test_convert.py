"""streamosr convert: bag -> recording -> bag, read back by rosbags and by mcap's reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from streamosr.errors import UserError
from streamosr_haptics.workflows.commands.convert import bag_to_recording, recording_to_bag
from streamosr_haptics.workflows.commands.estimate import estimate
from tests.ros2.bagmaker import TS
from tests.ros2.conftest import read_csv

SAMPLE = Path(__file__).resolve().parents[2] / "recordings" / "sample.mcap"


@pytest.fixture(scope="module")
def sample_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("conv") / "sample_bag"
    s = recording_to_bag([str(SAMPLE)], str(out))
    return out, s


def test_recording_to_bag_is_read_by_rosbags(sample_bag):
    bag, s = sample_bag
    assert s["messages"]["force"] == s["messages"]["position"] == 216_000
    with AnyReader([bag], default_typestore=TS) as r:
        assert {c.topic: c.msgtype for c in r.connections} == {
            "/haptics/force": "geometry_msgs/msg/WrenchStamped", "/haptics/position": "geometry_msgs/msg/PoseStamped",
            "/haptics/trial": "std_msgs/msg/String", "/haptics/ground_truth": "std_msgs/msg/String"}
        last = -1
        for k, (conn, t, raw) in enumerate(r.messages()):
            assert t >= last
            last = t
            if k >= 20_000:
                break
            if conn.msgtype.endswith("WrenchStamped"):
                m = r.deserialize(raw, conn.msgtype)
                assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == t
                assert np.isfinite(m.wrench.force.z)


def test_recording_to_bag_is_read_by_mcaps_reader(sample_bag):
    bag, _ = sample_bag
    (f,) = bag.glob("*.mcap")
    with open(f, "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        n = 0
        for schema, channel, msg in reader.iter_messages(topics=["/haptics/trial"]):
            assert channel.message_encoding == "cdr"
            text = TS.deserialize_cdr(msg.data, schema.name).data
            assert '"event"' in text
            n += 1
        assert n == 48


def test_round_trip_gives_the_same_features(sample_bag, tmp_path):
    bag, _ = sample_bag
    estimate([str(SAMPLE)], str(tmp_path / "rec.csv"), quiet=True)
    estimate([str(bag)], str(tmp_path / "bag.csv"), quiet=True)
    rec, from_bag = read_csv(tmp_path / "rec.csv"), read_csv(tmp_path / "bag.csv")
    keys = ("object", "repetition", "stiffness", "viscosity", "restitution", "friction", "valid",
            "true_stiffness", "true_viscosity", "true_restitution", "true_friction")
    assert [[r[k] for k in keys] for r in from_bag] == [[r[k] for k in keys] for r in rec]
    back = tmp_path / "back.mcap"
    bag_to_recording([str(bag)], str(back))
    estimate([str(back)], str(tmp_path / "back.csv"), quiet=True)
    assert [[r[k] for k in keys] for r in read_csv(tmp_path / "back.csv")] == [[r[k] for k in keys] for r in rec]


def test_convert_refuses_an_existing_output_folder(sample_bag):
    bag, _ = sample_bag
    with pytest.raises(UserError, match=r"exists already"):
        recording_to_bag([str(SAMPLE)], str(bag))
