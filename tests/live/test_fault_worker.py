"""A worker killed with SIGKILL (mid-indentation, mid-decision, during a snapshot write) and
restarted within the publishers' cache window loses nothing and decides once: every trial
complete, each trial end, feature row and decision published (twice at most, only when the kill
came within a round trip of its put) and written once to the continued results MCAP, all equal to
a replay of the robot's recording."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from .fault_harness import (
    DECIDED,
    Heard,
    Robot,
    finish,
    kill,
    mcap_results,
    replayed,
    wait_for,
    worker,
    write_recording,
)


@pytest.fixture(scope="module")
def train_csv(tmp_path_factory) -> str:
    from streamosr_haptics.simulator.truth import true_features, write_features_csv

    path = tmp_path_factory.mktemp("train") / "train.csv"
    write_features_csv(true_features(20, 5, seed=100), path)
    return str(path)


def run_with_kill(ep: str, tmp_path: Path, train_csv: str, robot_id: str, seed: int,
                  moment: Callable[[Heard, Path], bool], *, snapshot_s: str = "0.5",
                  method: str | None = None) -> None:
    """One robot's session; the worker (``live --method``) killed once at ``moment`` and restarted 1 s later."""
    state = tmp_path / "state"
    out = ["--out", str(tmp_path / "res-{robot}.mcap"), "--snapshot-every-s", snapshot_s,
           *(["--method", method] if method else [])]
    heard = Heard(ep, robot_id)
    w1 = w2 = worker(ep, robot_id, state, train_csv, *out)
    robot = Robot(ep, robot_id, seed=seed)
    try:
        # polled every 5 ms: a snapshot write lasts a few tens of ms on a fast machine
        assert wait_for(lambda: moment(heard, state), 60, step_s=0.005), "the moment to kill never came"
        kill(w1)
        time.sleep(1.0)  # the robot goes on: nobody hears it, its publisher's cache keeps it
        w2 = worker(ep, robot_id, state, train_csv, *out)
        # the robot stays up (its cache with it) until the restarted worker is done: that worker
        # ends its run after silence_s without data, however long it took to start
        summary = finish(w2)
        robot.release()
        robot.join()
    finally:  # nothing left running when an assertion fails
        for p in (w1, w2):
            if p.poll() is None:
                kill(p)
        heard.close()
        robot.close()
    r = summary["robots"][robot_id]
    assert r["resumed"] == 1 and (r["gaps"], r["missing"], r["errors"]) == (0, 0, [])
    write_recording(tmp_path / "robot.mcap", robot_id, seed, robot.start_ns)
    want = replayed(tmp_path / "robot.mcap", train_csv, method)
    assert [e["primitive"] for e in want["/trial/end"]] == ["tap", "indent", "slide"]
    assert all(e["valid"] for e in want["/trial/end"]) and len(want["/decisions"]) == 1
    written = mcap_results(tmp_path / f"res-{robot_id}.mcap")
    for topic in DECIDED:  # none lost, none different; once in the continued results file, as the replay
        got = heard.of(robot_id, topic)
        once = [json.loads(k) for k in dict.fromkeys(json.dumps(p, sort_keys=True) for p in got)]
        assert once == [json.loads(json.dumps(p, sort_keys=True)) for p in want[topic]], topic
        # on zenoh a result comes twice only when the kill fell within a round trip of its put
        # (the router had it, the fence's reply had not come back): docs/LIVE_RECOVERY.md
        assert len(got) <= 2 * len(once), (topic, len(got), len(once))
        assert written[topic] == want[topic], topic


def test_worker_sigkill_mid_indentation(router, tmp_path, train_csv):
    def mid_indentation(heard: Heard, _state: Path) -> bool:
        ends = heard.of("wk-1", "/trial/end")
        return len(ends) == 1 and len(heard.of("wk-1", "/estimate/indent")) >= 150  # 1.5 s into it

    run_with_kill(router[0], tmp_path, train_csv, "wk-1", 3, mid_indentation)


@pytest.mark.parametrize("method", [None, "bayes"])
def test_worker_sigkill_mid_decision(router, tmp_path, train_csv, method):
    robot = "wk-2" if method is None else f"wk-2-{method}"

    def mid_decision(heard: Heard, _state: Path) -> bool:  # the feature row is out, the decision next
        return bool(heard.of(robot, "/features"))

    run_with_kill(router[0], tmp_path, train_csv, robot, 4, mid_decision, method=method)


def test_worker_sigkill_during_a_snapshot_write(router, tmp_path, train_csv):
    def writing(heard: Heard, state: Path) -> bool:  # the next state is being written aside
        return (state / "wk-3.npz.tmp").exists() and bool(heard.of("wk-3", "/trial/end"))

    run_with_kill(router[0], tmp_path, train_csv, "wk-3", 5, writing, snapshot_s="0.05")
