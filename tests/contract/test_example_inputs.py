"""The package's example inputs (the contract cases' data) are what the real sources deliver.

``streamosr_haptics.operators.example_inputs`` builds in memory what ``mcap-source`` and
``rosbag-source`` emit; here the same data go through files written by the format's own
libraries (mcap's Writer, rosbags' Writer) and the real sources, and the operators that
consume them give the same outputs.
"""

from __future__ import annotations

from mcap.writer import Writer as McapWriter

from streamosr.io.mcap.source import McapSource
from streamosr.io.rosbag.source import resolve
from streamosr.operator import collect
from streamosr.testing import deep_equal
from streamosr_haptics.operators.example_inputs import (
    ROS2_TOPICS,
    recording_messages,
    ros2_messages,
)
from streamosr_haptics.operators.ros2_haptics import Ros2HapticsOperator
from streamosr_haptics.operators.sensor import SensorDecoderOperator
from tests.ros2.bagmaker import bag_messages, tiny_bag


def test_recording_messages_decode_as_the_same_records_read_from_an_mcap_file(tmp_path):
    msgs = recording_messages()
    path = tmp_path / "rec.mcap"
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start()
        ids: dict[str, int] = {}
        for m in msgs:
            ch = m.payload.channel
            if ch.topic not in ids:
                sid = w.register_schema(ch.schema_name, ch.schema_encoding, ch.schema_data)
                ids[ch.topic] = w.register_channel(ch.topic, ch.message_encoding, sid)
            w.add_message(ids[ch.topic], log_time=m.log_time, data=m.payload.data, publish_time=m.log_time)
        w.finish()
    read = [m for c in McapSource(paths=[str(path)]).chunks() for m in c]
    assert len(read) == len(msgs)
    from_file = collect(SensorDecoderOperator(batch_samples=50), read)
    in_memory = collect(SensorDecoderOperator(batch_samples=50), msgs)
    assert len(in_memory) >= 6 and deep_equal(from_file, in_memory)
    ends = [m.payload for m in in_memory if m.topic == "/trial/end"]
    assert [e.valid for e in ends] == [True, False, False]  # a NaN in trial 1, no end event in trial 2


def test_ros2_messages_adapt_as_a_bag_written_by_rosbags(tmp_path):
    for events in (True, False):
        bag = tiny_bag(tmp_path / f"bag-{events}", events=events)
        assert resolve(str(bag)).topics == ROS2_TOPICS
        real = collect(Ros2HapticsOperator(topics=ROS2_TOPICS), bag_messages(bag))
        example = collect(Ros2HapticsOperator(topics=ROS2_TOPICS), ros2_messages(events=events))
        assert len(real) > 5 and deep_equal(example, real)
