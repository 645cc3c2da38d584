"""The lab-wide recogniser live: two simulated robots, one worker (estimation only), one service.

Acceptance (issue 14, item 3): two robots touch the same novel object and get the same cluster
from the shared recogniser; what the service published equals its replay over the workers'
results files.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from streamosr.io.payload import to_jsonable
from streamosr.io.zenoh_config import open_session
from streamosr.io.zenoh_keys import decode_attachment
from streamosr_haptics.workflows.service_core import replay_service

from .conftest import wait_for

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "STREAMOSR_NO_PROGRESS": "1", "PYTHONPATH": str(ROOT)}
NOVEL = "wooden_block"  # the catalogue's 2nd object: novel to the recogniser (not in its training)


@pytest.fixture
def cli():
    """Start ``streamosr ARGS`` processes; any still running at the end of the test is killed."""
    procs: list[subprocess.Popen] = []

    def start(*args: str) -> subprocess.Popen:
        p = subprocess.Popen([sys.executable, "-m", "streamosr", *args], cwd=ROOT, env=ENV,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(p)
        return p

    yield start
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.communicate()


def finish(p: subprocess.Popen, timeout: float = 90) -> dict:
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        raise AssertionError(f"timed out: {err[-2000:]}") from None
    assert p.returncode == 0, err[-3000:]
    return json.loads(out)


@pytest.fixture(scope="module")
def train_without_novel(tmp_path_factory) -> str:
    """The simulator's true features of 19 objects: the wooden block is novel to the recogniser."""
    from streamosr_haptics.simulator.truth import true_features, write_features_csv

    path = tmp_path_factory.mktemp("train") / "train.csv"
    write_features_csv([r for r in true_features(20, 5, seed=100) if r["object"] != NOVEL], path)
    return str(path)


class Results:
    """A plain zenoh subscriber of every robot's results (what a monitor sees)."""

    def __init__(self, session, topics=("decisions", "metrics", "recognition/**")):
        self.got: list[tuple[str, str, int, dict]] = []
        self._lock = threading.Lock()
        self.subs = [session.declare_subscriber(f"streamosr/*/out/{t}", self._on) for t in topics]

    def _on(self, s) -> None:
        parts = str(s.key_expr).split("/")
        att = decode_attachment(s.attachment.to_bytes())
        with self._lock:
            self.got.append((parts[1], "/" + "/".join(parts[3:]), att.log_time, json.loads(s.payload.to_bytes())))

    def of(self, topic: str) -> list[tuple[str, str, int, dict]]:
        with self._lock:
            return [g for g in self.got if g[1] == topic]

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()


def test_two_robots_same_novel_object_same_cluster_and_replay_equal(router, tmp_path, train_without_novel, cli):
    ep = router[0]
    zc = ["--mode", "client", "--connect", ep]
    session = open_session(mode="client", connect=router)
    seen = Results(session)
    try:
        _two_robots(cli, session, seen, zc, tmp_path, train_without_novel)
    finally:
        seen.close()
        session.close()


def _two_robots(cli, session, seen, zc, tmp_path, train_without_novel) -> None:
    # alpha = 1: a cluster founded by one sample is centred on it (the paper's 0.4 pulls the centre
    # 60 % towards the regression's prediction, so even an identical second sample may found its own)
    service = cli("recogniser-service", "--train-features", train_without_novel, "--set", "cluster.alpha=1.0",
                  *zc, "--exit-when-done",
                  "--expect-robots", "2", "--json", "--state-dir", str(tmp_path / "state"), "--service-id", "svc-a")
    assert wait_for(lambda: any(r.ok is not None for r in session.liveliness().get(
        "streamosr/_recogniser/lab/active/*", timeout=0.5)), timeout_s=30)
    worker = cli("live", "--recogniser", "service", "--train-features", train_without_novel, *zc,
                 "--exit-when-done", "--expect-robots", "2", "--json", "--out", str(tmp_path / "res-{robot}.mcap"))
    # the same seed: both robots explore the same spots of the same objects (sponge, wooden block,
    # rubber ball), so the novel object gives both robots the same feature row
    sims = [cli("sim-robot", "--robot", robot, "--seed", "0", "--objects", "3", "--trials", "1", "--short",
                "--max-rate", "--wait-s", "30", *zc, "--json") for robot in ("arm-1", "arm-2")]
    for sim in sims:
        finish(sim)
    served = finish(worker)
    summary = finish(service)
    assert sorted(served["robots"]) == ["arm-1", "arm-2"] and summary["robots"] == ["arm-1", "arm-2"]
    assert summary["role"] == "active" and summary["bad_rows"] == 0
    assert summary["rows"]["late"] == summary["rows"]["duplicates"] == 0 and summary["rows"]["fed"] == 6
    assert wait_for(lambda: len(seen.of("/decisions")) + len(seen.of("/recognition/rejected")) >= 6, timeout_s=5)
    novel = {robot: p for robot, _, _, p in seen.of("/decisions") if p["true_label"] == NOVEL}
    assert sorted(novel) == ["arm-1", "arm-2"]  # one decision per robot's exploration of it
    a, b = novel["arm-1"], novel["arm-2"]
    assert not a["known"] and not b["known"]
    assert a["label"] == b["label"] and a["label"].startswith("novel-")  # the same cluster
    first, second = sorted((a, b), key=lambda d: d["index"])
    assert second["index"] == first["index"] + 1  # one lab-wide stream: consecutive indices
    assert first["n_clusters"] == second["n_clusters"] == 1  # the second robot's row joined the first one's
    indices = sorted(p["index"] for _, t, _, p in seen.got if t in ("/decisions", "/recognition/rejected"))
    assert indices == list(range(6))  # every row of both robots decided once, in one sequence
    # the same feature stream replayed through the service gives the same results
    replayed = replay_service([str(tmp_path / f"res-{r}.mcap") for r in ("arm-1", "arm-2")],
                              train_features=train_without_novel, overrides=["cluster.alpha=1.0"])
    as_live = [[r, t, lt, to_jsonable(p)] for r, t, lt, p in replayed]
    assert len(as_live) == len(seen.got) >= 12
    assert sorted(map(json.dumps, as_live)) == sorted(json.dumps(list(g)) for g in seen.got)
