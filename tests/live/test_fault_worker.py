"""A worker killed with SIGKILL and restarted within the publishers' cache window loses nothing:
every trial complete, the results equal to a replay of the robot's recording."""

from __future__ import annotations

import time

import pytest

from .fault_harness import (
    DECIDED,
    Heard,
    Robot,
    finish,
    kill,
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


def test_worker_sigkill_mid_indentation_recovers_every_sample(router, tmp_path, train_csv):
    ep = router[0]
    state = tmp_path / "state"
    heard = Heard(ep, "wk-1")
    w1 = worker(ep, "wk-1", state, train_csv)
    robot = Robot(ep, "wk-1", seed=3)
    # the tap trial is over (its end published) and the indentation runs: kill the worker there
    assert wait_for(lambda: len(heard.of("wk-1", "/trial/end")) >= 1, 40)
    time.sleep(2.0)
    kill(w1)
    time.sleep(1.0)  # the robot goes on: nobody hears it, its publisher's cache keeps it
    w2 = worker(ep, "wk-1", state, train_csv)
    robot.join()
    out = finish(w2)
    heard.close()
    robot.close()
    r = out["robots"]["wk-1"]
    assert r["resumed"] == 1 and (r["gaps"], r["missing"], r["errors"]) == (0, 0, [])
    write_recording(tmp_path / "robot.mcap", "wk-1", 3, robot.start_ns)
    want = replayed(tmp_path / "robot.mcap", train_csv)
    ends = heard.of("wk-1", "/trial/end")
    assert [e["primitive"] for e in want["/trial/end"]] == ["tap", "indent", "slide"]
    assert all(e["valid"] for e in ends), [e["reasons"] for e in ends]
    for topic in DECIDED:  # every result as the replay has it (each at least once: duplicates are item 2's)
        got = heard.of("wk-1", topic)
        assert all(p in got for p in want[topic]) and all(p in want[topic] for p in got), topic
