"""`streamosr live --rmw-zenoh` end to end: a fake ROS 2 robot (plain zenoh + rosbags, the wire
format of rmw_zenoh 0.2.4+) publishes WrenchStamped + PoseStamped at 1 kHz (stamps; as fast as the
worker takes them) with String trial events; the worker's features equal `estimate` on the same
samples written as a bag, a lost sequence number is a counted gap that flags its trial."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from streamosr.io.zenoh.config import listening_locators, open_session
from streamosr_haptics.workflows.commands.estimate import estimate
from streamosr_haptics.workflows.live.command import Worker
from tests.ros2.bagmaker import session, write_bag
from tests.ros2.conftest import read_csv
from tests.ros2.rmw_robot import FakeRmwRobot, bag_messages, indices_of

ROOT = Path(__file__).resolve().parents[2]
FEATURES = ("stiffness", "viscosity", "restitution", "friction")


@pytest.fixture(scope="module")
def sponge(tmp_path_factory):
    """One exploration (tap, indent, slide) of a sponge, the sensor streaming between trials."""
    trials = session(["sponge"], 1)
    bag = write_bag(tmp_path_factory.mktemp("rmw") / "bag", trials)
    return trials, bag, bag_messages(trials)


def results(path: Path) -> list[tuple[str, dict]]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [(c.topic, json.loads(m.data)) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]


def serve(msgs, tmp_path: Path, *, domain: int, drop: set[int] | None = None, profile: dict | None = None,
          type_hash: dict | None = None, workers: list | None = None) -> tuple[dict, list[tuple[str, dict]]]:
    """A worker (peer, connecting to the robot, as rmw_zenoh's sessions talk peer to peer) serving
    the fake robot until it goes; returns the worker's summary and the robot's results (``workers``
    gets the worker)."""
    robot_session = open_session(mode="peer", listen=["tcp/127.0.0.1:0"], adminspace=True)
    try:
        w = Worker(session=dict(mode="peer", connect=listening_locators(robot_session), listen=[]),
                   exit_when_done=True, rmw_zenoh=True, domain=domain, profile=profile or {},
                   out=str(tmp_path / "res.mcap"), max_wait_s=30)
        if workers is not None:
            workers.append(w)
        ready = threading.Event()
        summary: dict = {}
        t = threading.Thread(target=lambda: summary.update(w.run(ready)), daemon=True)
        t.start()
        assert ready.wait(10)
        robot = FakeRmwRobot(robot_session, msgs.conns, domain=domain, type_hash=type_hash)
        robot.wait_matched()
        robot.publish(msgs.messages, drop=drop)
        robot.close()
        t.join(120)
        assert not t.is_alive()
    finally:
        robot_session.close()
    name = (profile or {}).get("name", "ros2")
    return summary, results(tmp_path / f"res-{name}.mcap")


def test_live_features_equal_estimate_on_the_same_samples_as_a_bag(sponge, tmp_path):
    trials, bag, msgs = sponge
    workers: list = []
    summary, res = serve(msgs, tmp_path, domain=11, workers=workers)
    r = summary["robots"]["ros2"]
    assert (r["errors"], r["gaps"], r["missing"], r["dead_letters"]) == ([], 0, 0, 0)
    assert r["messages"] == len(msgs.messages)  # every message, once
    # where the force lots spent their time: one observation per lot of the wrench topic
    w = workers[0]
    lat = w.robot_metrics(w._robots["ros2"])["latency"]
    forces = sum(1 for t, _, _ in msgs.messages if t == "/ft_sensor/wrench")
    assert 0 < lat["transport"]["n"] == lat["queue"]["n"] == lat["compute"]["n"] < forces
    assert 0 <= lat["queue"]["max_ms"] < 30_000 and lat["transport"]["max_ms"] < 30_000
    assert summary["rmw_zenoh"]["appeared"] == {"ros2": 1} and summary["rmw_zenoh"]["disappeared"] == {"ros2": 1}
    ends = [p for t, p in res if t == "/trial/end"]
    assert [e["primitive"] for e in ends] == ["tap", "indent", "slide"] and all(e["valid"] for e in ends)
    live = [p for t, p in res if t == "/features"]
    estimate([str(bag)], str(tmp_path / "bag.csv"), quiet=True)
    rows = read_csv(tmp_path / "bag.csv")
    assert len(live) == len(rows) == 1 and live[0]["object"] == rows[0]["object"] == "sponge"
    for k in FEATURES:  # the bag tests' tolerance
        assert live[0][k] == pytest.approx(float(rows[0][k]), rel=1e-6, abs=1e-9), k


def test_lost_sequence_numbers_are_a_counted_gap_and_flag_their_trial(sponge, tmp_path):
    trials, _, msgs = sponge
    indent = next(tr for tr in trials if tr["primitive"] == "indent")
    mid = int(indent["t_ns"][len(indent["t_ns"]) // 2])
    lost = set(indices_of(msgs.messages, "/ft_sensor/wrench", (mid, mid + 4_000_000)).tolist())  # 5 force messages
    assert len(lost) == 5
    summary, res = serve(msgs, tmp_path, domain=12, drop=lost)
    r = summary["robots"]["ros2"]
    assert (r["gaps"], r["missing"], r["messages"]) == (1, 5, len(msgs.messages) - 5)
    ends = {p["primitive"]: p for t, p in res if t == "/trial/end"}
    assert not ends["indent"]["valid"] and ends["tap"]["valid"] and ends["slide"]["valid"]
    assert any("5 /ft_sensor/wrench message(s) lost in transport" in x for x in ends["indent"]["reasons"]), ends
    assert [p["valid"] for t, p in res if t == "/features"] == [False]


def test_a_robot_built_with_another_message_definition_is_said_and_dropped(sponge, tmp_path):
    _, _, msgs = sponge
    short = type(msgs)()
    short.conns = msgs.conns
    short.messages = msgs.messages[:3000]
    summary, _ = serve(short, tmp_path, domain=13, type_hash={"/tcp_pose": "RIHS01_" + "ab" * 32})
    r = summary["robots"]["ros2"]
    assert any("topic /tcp_pose: type hash RIHS01_abab" in h and "message definition differs" in h
               for h in r["hints"]), r["hints"]
    poses = sum(t == "/tcp_pose" for t, _, _ in short.messages)
    assert poses > 1000 and (r["messages"], r["missing"]) == (3000 - poses, poses)  # every pose one dropped


def test_cli_options_for_rmw_zenoh_say_what_is_wrong(tmp_path):
    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "streamosr", "live", *args], cwd=ROOT, capture_output=True,
                              text=True, timeout=60, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})

    p = run("--domain", "3")
    assert p.returncode == 2 and "--domain is for ROS 2 robots on rmw_zenoh: add --rmw-zenoh" in p.stderr
    p = run("--rmw-zenoh", "--domain", "300")
    assert p.returncode == 2 and "--domain 300: expected a ROS domain id 0-232" in p.stderr
    bad = tmp_path / "p.toml"
    bad.write_text('name = "a/b"\n')
    p = run("--rmw-zenoh", "--profile", str(bad))
    assert p.returncode == 2 and f"{bad}: setting 'robot profile: name'" in p.stderr, p.stderr


def test_rmw_zenoh_source_on_its_own_takes_the_topics_it_is_given(sponge):
    """``rmw-zenoh-source`` in a spec of one's own: the named topics only, as bag batches, ending
    when the robot goes (``end_when_done``)."""
    import numpy as np

    from streamosr.io.rmw_zenoh.source import RmwZenohSource
    from streamosr.io.rosbag.batch import Ros2Batch

    _, _, msgs = sponge
    robot_session = open_session(mode="peer", listen=["tcp/127.0.0.1:0"], adminspace=True)
    src = RmwZenohSource(domain=14, topics=["/ft_sensor/wrench"], mode="peer", listen=["tcp/127.0.0.1:0"],
                         connect=listening_locators(robot_session), end_when_done=True, linger_s=0.2, max_wait_s=20)
    try:
        src.open()
        robot = FakeRmwRobot(robot_session, msgs.conns, domain=14)
        ft = robot.pubs["/ft_sensor/wrench"][0]
        for _ in range(1000):  # bounded: until the source subscribed to the one topic it takes
            if ft.matching_status.matching:
                break
            threading.Event().wait(0.02)
        part = msgs.messages[:3000]
        robot.publish(part)
        robot.close()
        got = [m for chunk in src.chunks() for m in chunk]
        st = src.stats()
    finally:
        src.close()
        robot_session.close()
    batches = [m.payload for m in got if isinstance(m.payload, Ros2Batch)]
    assert {b.topic for b in batches} == {"/ft_sensor/wrench"} and len(got) == len(batches)
    stamps = np.concatenate([b.columns()["header.stamp"] for b in batches])
    assert stamps.tolist() == [lt for t, lt, _ in part if t == "/ft_sensor/wrench"]
    assert st["discovery"]["unused_topics"] == {"/tcp_pose": "geometry_msgs/msg/PoseStamped",
                                                "/trial_events": "std_msgs/msg/String"}
