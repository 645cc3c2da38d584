"""Live end to end: simulated robots, workers, a router; replay equality; faults."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from streamosr.io.payload import to_jsonable
from streamosr.io.zenoh.config import open_session
from streamosr_haptics.operators.messages import PROPERTIES
from streamosr_haptics.simulator.session import GAP_NS
from streamosr_haptics.workflows.commands.monitor import MonitorState, watch
from streamosr_haptics.workflows.live.command import Worker, replay
from streamosr_haptics.workflows.live.sim_robot import publish_session, session_messages
from streamosr_haptics.workflows.live.spec import differences_from_replay

from .conftest import wait_for

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "STREAMOSR_NO_PROGRESS": "1", "PYTHONPATH": str(ROOT)}


def cli(*args: str, nice: int | None = None) -> subprocess.Popen:
    """``streamosr ARGS``; ``nice``: at that nice value, set by the host as systemd ``Nice=`` does."""
    return subprocess.Popen([sys.executable, "-m", "streamosr", *args], cwd=ROOT, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=None if nice is None else lambda: os.setpriority(os.PRIO_PROCESS, 0, nice))


def finish(p: subprocess.Popen, timeout: float = 90) -> dict:
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        raise AssertionError(f"timed out: {err[-2000:]}") from None
    assert p.returncode == 0, err[-3000:]
    return json.loads(out)


def results(path: Path) -> list[tuple[str, int, dict]]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [(c.topic, m.log_time, json.loads(m.data))
                for _, c, m in make_reader(f).iter_messages(log_time_order=False)]


def as_results(msgs) -> list[tuple[str, int, dict]]:
    return [(m.topic, m.log_time, json.loads(json.dumps(to_jsonable(m.payload)))) for m in msgs]


def expected_trials(robot: str, seed: int, objects: int = 1, trials: int = 1) -> dict[str, int]:
    """trial id -> samples, from the session the simulated robot publishes."""
    out: dict[str, int] = {}
    start = 0
    for kind, _, data in session_messages(objects, trials, seed, start_ns=0, short=True,
                                          session=f"{robot}-s{seed}"):
        if kind == "trial":
            ev = json.loads(data)
            if ev["event"] == "end":
                out[ev["trial_id"]] = (ev["stamp_ns"] - start) // 1_000_000
            else:
                start = ev["stamp_ns"]
    return out


@pytest.fixture(scope="module")
def train_csv(tmp_path_factory) -> str:
    """Training features for the live recogniser: the simulator's true features (20 objects)."""
    from streamosr_haptics.simulator.truth import true_features, write_features_csv

    path = tmp_path_factory.mktemp("train") / "train.csv"
    write_features_csv(true_features(20, 5, seed=100), path)
    return str(path)


# exact: live and replay run the same operators on the same samples in the same per-robot order
@pytest.mark.exact
def test_four_robots_two_workers_lossless_once_and_replay_equal(router, tmp_path, train_csv):
    """Acceptance: 4 robots at 1 kHz, 2 workers split by key expression through a router."""
    ep = router[0]
    common = ["--mode", "client", "--connect", ep, "--listen", "none", "--exit-when-done",
              "--train-features", train_csv, "--method", "paper",  # (compared with the paper's model below)
              "--expect-robots", "2", "--json", "--record", str(tmp_path / "raw-{robot}.mcap"),
              "--out", str(tmp_path / "res-{robot}.mcap")]
    wa = cli("live", "--robots", "a-$*", "--worker-id", "wa", *common)
    base_nice = os.getpriority(os.PRIO_PROCESS, 0)
    # wb at a lower priority (always allowed): its summary and metrics say so
    wb = cli("live", "--robots", "b-$*", "--worker-id", "wb", *common, nice=min(19, base_nice + 1))
    monitor_session = open_session(mode="client", connect=router)
    state = MonitorState()
    subs = watch(monitor_session, state, ["*"])
    robots = ["a-0", "a-1", "b-0", "b-1"]
    sim = cli("sim-robot", *sum((["--robot", r] for r in robots), []), "--objects", "1", "--trials", "1",
              "--short", "--realtime", "--wait-s", "30", "--mode", "client", "--connect", ep, "--json")
    sent = {r["robot"]: r for r in finish(sim)["robots"]}
    sa, sb = finish(wa), finish(wb)
    assert sorted(sa["robots"]) == ["a-0", "a-1"] and sorted(sb["robots"]) == ["b-0", "b-1"]
    assert (sa["nice"], sb["nice"]) == (base_nice, min(19, base_nice + 1))
    served = {**sa["robots"], **sb["robots"]}
    for i, robot in enumerate(robots):
        got = served[robot]
        assert got["errors"] == [] and got["runs"] == 1
        assert (got["gaps"], got["missing"], got["dropped_messages"], got["dead_letters"]) == (0, 0, 0, 0)
        assert got["messages"] == sent[robot]["messages"]  # no message lost
        live = results(tmp_path / f"res-{robot}.mcap")
        ends = [p for t, _, p in live if t == "/trial/end"]
        want = expected_trials(robot, seed=i)
        assert sorted(e["trial_id"] for e in ends) == sorted(want)  # every trial exactly once
        assert all(e["valid"] for e in ends), [e["reasons"] for e in ends]
        assert {e["trial_id"]: e["n_samples"] for e in ends} == want  # no sample lost
        decisions = [p for t, _, p in live if t == "/decisions"]
        assert len(decisions) == 1 and decisions[0]["true_label"] == "sponge"  # one exploration
        assert [p["object"] for t, _, p in live if t == "/features"] == ["sponge"]
        # the recorded session replays to exactly the same results
        assert differences_from_replay(live, as_results(replay(str(tmp_path / f"raw-{robot}.mcap"),
                                                               train_features=train_csv,
                                                               overrides=['recognise.method="paper"']))) == []
        # and the recogniser's plain model (evaluate's path) decides its feature row alike
        row = next(p for t, _, p in live if t == "/features")
        step = _model(train_csv).learn_one(np.array([row[k] for k in PROPERTIES], float))
        assert (step.known, step.label, step.score) == \
            (decisions[0]["known"], decisions[0]["label"], decisions[0]["score"])
    snap = state.to_json()
    assert all(snap[r]["trials"] == 3 and snap[r]["decisions"] == 1 for r in robots), snap
    for s in subs:
        s.undeclare()
    monitor_session.close()


def _model(train_csv: str):
    """The paper's recogniser fitted on the training CSV as a live worker fits it."""
    from streamosr_haptics.operators.recogniser.open_set import OpenSetRecogniser
    from streamosr_haptics.operators.recognition.rows import load_training

    table = load_training(train_csv, "model", ("stiffness", "viscosity"))
    return OpenSetRecogniser(seed=0).fit(table.X, table.labels)


def test_four_rmw_zenoh_robots_two_workers_lossless_once_and_replay_equal(router, tmp_path, train_csv):
    """The acceptance test with ROS 2 robots on rmw_zenoh: each a fake rmw_zenoh robot (plain zenoh,
    rosbags' CDR, zenoh-ext attachments, liveliness tokens; tests/ros2/rmw_robot.py) publishing the
    same simulated session as sim-robot, one WrenchStamped / PoseStamped per sample at 1 kHz."""
    from tests.ros2.rmw_robot import FakeRmwRobot, sim_messages

    ep = router[0]
    robots = ["a_0", "a_1", "b_0", "b_1"]  # ROS names: no '-'
    fleet = tmp_path / "fleet.toml"
    fleet.write_text("".join(f'[robots.{r}]\nforce.topic = "/{r}/ft_sensor/wrench"\n'
                             f'position.topic = "/{r}/tcp_pose"\n' for r in robots))
    common = ["--rmw-zenoh", "--domain", "21", "--profile", str(fleet), "--mode", "client", "--connect", ep,
              "--listen", "none", "--exit-when-done", "--train-features", train_csv, "--expect-robots", "2",
              "--json", "--record", str(tmp_path / "raw-{robot}.mcap"), "--out", str(tmp_path / "res-{robot}.mcap")]
    wa = cli("live", "--robots", "a_$*", "--worker-id", "wa", *common)
    wb = cli("live", "--robots", "b_$*", "--worker-id", "wb", *common)
    monitor_session = open_session(mode="client", connect=router)
    state = MonitorState()
    subs = watch(monitor_session, state, ["*"])
    sessions = [open_session(mode="client", connect=router) for _ in robots]
    msgs = {r: sim_messages(r, i, f"/{r}") for i, r in enumerate(robots)}
    fakes = {r: FakeRmwRobot(s, msgs[r].conns, domain=21, namespace=f"/{r}") for s, r in zip(sessions, robots)}
    sent: dict[str, int] = {}
    try:
        for f in fakes.values():
            f.wait_matched(60)
        pubs = [threading.Thread(target=lambda r=r: sent.update({r: fakes[r].publish(msgs[r].messages, realtime=True)}))
                for r in robots]
        for t in pubs:
            t.start()
        for t in pubs:
            t.join(120)
        for f in fakes.values():
            f.close()
        sa, sb = finish(wa), finish(wb)
    finally:
        for w in (wa, wb):  # a failure above leaves no worker behind
            if w.poll() is None:
                w.kill()
                w.communicate()
        for s in sessions:
            s.close()
    assert sorted(sa["robots"]) == ["a_0", "a_1"] and sorted(sb["robots"]) == ["b_0", "b_1"]
    assert sa["rmw_zenoh"]["appeared"] == {"a_0": 1, "a_1": 1} and sb["rmw_zenoh"]["disappeared"] == {"b_0": 1, "b_1": 1}
    served = {**sa["robots"], **sb["robots"]}
    for i, robot in enumerate(robots):
        got = served[robot]
        assert got["errors"] == [] and got["runs"] == 1
        assert (got["gaps"], got["missing"], got["dropped_messages"], got["dead_letters"]) == (0, 0, 0, 0)
        assert got["messages"] == sent[robot] == len(msgs[robot].messages)  # no message lost
        live = results(tmp_path / f"res-{robot}.mcap")
        ends = [p for t, _, p in live if t == "/trial/end"]
        want = expected_trials(robot, seed=i)
        assert sorted(e["trial_id"] for e in ends) == sorted(want)  # every trial exactly once
        assert all(e["valid"] for e in ends), [e["reasons"] for e in ends]
        assert {e["trial_id"]: e["n_samples"] for e in ends} == want  # no sample lost
        decisions = [p for t, _, p in live if t == "/decisions"]
        assert len(decisions) == 1 and decisions[0]["true_label"] == "sponge"  # one exploration
        assert [p["object"] for t, _, p in live if t == "/features"] == ["sponge"]
        # what the decoder saw (the adapter's output, recorded) replays to exactly the same results
        assert differences_from_replay(live, as_results(replay(str(tmp_path / f"raw-{robot}.mcap"),
                                                               train_features=train_csv))) == []
    snap = state.to_json()
    assert all(snap[r]["trials"] == 3 and snap[r]["decisions"] == 1 for r in robots), snap
    for s in subs:
        s.undeclare()
    monitor_session.close()


def _worker(router, **kw) -> tuple[Worker, threading.Thread, dict]:
    w = Worker(session=dict(mode="client", connect=router, listen=[]), exit_when_done=True, **kw)
    ready = threading.Event()
    out: dict = {}
    t = threading.Thread(target=lambda: out.update(w.run(ready)), daemon=True)
    t.start()
    assert ready.wait(10)
    return w, t, out


def test_publisher_killed_mid_trial_then_next_session_processed(router, tmp_path):
    ep = router[0]
    said: list[str] = []
    # silent for longer than the robot's idle between two trials (GAP_NS), so only the kill ends the run
    silence_s = GAP_NS / 1e9 + 0.5
    w, t, summary = _worker(router, robots=["kill-1"], out=str(tmp_path / "res.mcap"),
                            state_dir=str(tmp_path / "state"), overrides=[f"source.silence_s={silence_s:g}"],
                            log=said.append)
    s = open_session(mode="client", connect=router)
    starts: list[dict] = []
    sub = s.declare_subscriber("streamosr/kill-1/trial", lambda x: starts.append(json.loads(x.payload.to_bytes())))
    sim = cli("sim-robot", "--robot", "kill-1", "--objects", "1", "--short", "--realtime",
              "--mode", "client", "--connect", ep, "--wait-s", "30")
    assert wait_for(lambda: any(e["primitive"] == "indent" for e in starts), 30)
    time.sleep(0.5)
    sim.send_signal(signal.SIGKILL)  # mid-indentation
    sim.wait(10)
    assert wait_for(lambda: w._robots["kill-1"].runs == 1 and not w._robots["kill-1"].running, 15)
    # the robot comes back with its next session: processed from the saved state
    publish_session(s, "kill-1", objects=1, trials=1, seed=5, realtime=False, short=True)
    t.join(30)
    sub.undeclare()
    s.close()
    first = results(tmp_path / "res-kill-1.mcap")
    second = results(tmp_path / "res-kill-1-run2.mcap")
    ends1 = [p for tp, _, p in first if tp == "/trial/end"]
    assert [e["primitive"] for e in ends1] == ["tap", "indent"]
    assert ends1[0]["valid"] and not ends1[1]["valid"]
    assert any("no end event" in r for r in ends1[1]["reasons"])
    ends2 = [p for tp, _, p in second if tp == "/trial/end"]
    assert [e["primitive"] for e in ends2] == ["tap", "indent", "slide"] and all(e["valid"] for e in ends2)
    assert summary["robots"]["kill-1"]["runs"] == 2 and summary["robots"]["kill-1"]["resumed"] == 1
    # the worker's lines: the robot appeared, its cut exploration, gone; back (resumed), its exploration, gone
    assert said[0] == "kill-1: robot appeared (pipeline run 1)"
    assert said[1].startswith("kill-1: exploration (sponge) ended: ") and "(invalid: " in said[1]
    assert said[2].startswith("kill-1: robot went (")
    assert said[3] == "kill-1: robot resumed from its saved state (pipeline run 2)"
    assert said[4].startswith("kill-1: exploration (sponge) ended: stiffness ") and said[4].endswith("(valid)")
    assert said[5].startswith("kill-1: robot went (") and len(said) == 6, said


def test_worker_restarted_resumes_from_its_snapshot(router, tmp_path):
    ep = router[0]
    state_dir = tmp_path / "state"
    args = ["live", "--robots", "rs-1", "--mode", "client", "--connect", ep, "--listen", "none",
            "--state-dir", str(state_dir), "--snapshot-every-s", "0.2", "--exit-when-done", "--json"]
    w1 = cli(*args, "--out", str(tmp_path / "a.mcap"))
    s = open_session(mode="client", connect=router)
    ends: list[dict] = []
    sub = s.declare_subscriber("streamosr/rs-1/out/trial/end", lambda x: ends.append(json.loads(x.payload.to_bytes())))
    stop = threading.Event()
    pub = threading.Thread(target=publish_session, args=(s, "rs-1"),
                           kwargs=dict(objects=1, trials=1, realtime=True, short=True, wait_s=30, stop=stop))
    pub.start()
    assert wait_for(lambda: len(ends) == 1, 30)  # the tap trial is decided
    time.sleep(0.6)  # a snapshot after it
    w1.send_signal(signal.SIGKILL)
    w1.wait(10)
    assert (state_dir / "rs-1.npz").exists()
    time.sleep(0.5)  # the robot goes on publishing: nobody hears it, its cache keeps it
    w2 = cli(*args, "--out", str(tmp_path / "b.mcap"))
    pub.join(30)
    out = finish(w2)
    sub.undeclare()
    s.close()
    r = out["robots"]["rs-1"]
    # what the robot published while no worker ran came back from its publisher's cache
    assert r["resumed"] == 1 and r["gaps"] == 0 and r["missing"] == 0
    ids = [e["trial_id"] for e in ends]
    assert len(ids) == len(set(ids)) == 3  # tap (worker 1), indent and slide (worker 2), each once
    assert all(e["valid"] for e in ends), [e["reasons"] for e in ends]


def test_malformed_payloads_counted_never_a_crash(router, tmp_path):
    from streamosr.io.zenoh.streams import RobotPublisher
    from streamosr_haptics.operators.codec import SCHEMAS

    w, t, summary = _worker(router, robots=["mal-1"], out=str(tmp_path / "res.mcap"))
    s = open_session(mode="client", connect=router)
    pub = RobotPublisher(s, "mal-1")
    msgs = list(session_messages(1, 1, 0, start_ns=10**18, short=True, session="mal-1-s0"))
    assert wait_for(lambda: pub._publisher("force").matching_status.matching, 10)
    n_force = 0
    for kind, lt, data in msgs:
        enc = "json" if kind in ("trial", "ground_truth") else "cdr"
        if kind == "force":
            n_force += 1
            if n_force == 20:  # in the tap trial: garbage CDR, garbage JSON, no attachment
                pub.put("force", b"\x00\x01\x00\x00garbage", lt, schema=SCHEMAS["force"])
                pub.put("trial", b"{not json", lt, schema=SCHEMAS["trial"], encoding="json")
                s.put("streamosr/mal-1/position", b"no attachment")
        pub.put(kind, data, lt, schema=SCHEMAS[kind], encoding=enc)
    pub.close()
    t.join(30)
    s.close()
    ends = [p for tp, _, p in results(tmp_path / "res-mal-1.mcap") if tp == "/trial/end"]
    assert [e["primitive"] for e in ends] == ["tap", "indent", "slide"]
    assert not ends[0]["valid"] and ends[1]["valid"] and ends[2]["valid"]
    reasons = " ".join(ends[0]["reasons"])
    assert "malformed force" in reasons and "malformed trial event" in reasons
    r = summary["robots"]["mal-1"]
    assert r["errors"] == [] and r["gaps"] == 1 and r["runs"] == 1


def test_cli_errors_are_one_line(tmp_path):
    p = cli("live", "--robots", "a/b", "--listen", "none", "--max-wait-s", "0.1")
    _, err = p.communicate(timeout=60)
    assert p.returncode == 2 and "setting 'robots' must be robot-id key expressions" in err
    assert "Traceback" not in err
    p = cli("sim-robot", "--robot", "x", "--objects", "0")
    _, err = p.communicate(timeout=60)
    assert p.returncode == 2 and "--objects must be in 1..20" in err
    p = cli("live", "--zenoh-config", str(tmp_path / "none.json5"))
    _, err = p.communicate(timeout=60)
    assert p.returncode == 2 and "zenoh config file not found" in err


@pytest.mark.parametrize("n", [1])
def test_monitor_cli_snapshot(router, n):
    p = cli("monitor", "--mode", "client", "--connect", router[0], "--duration-s", "0.5", "--json")
    assert finish(p, 60) == {}
