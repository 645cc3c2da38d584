"""Helpers of the recogniser service tests: processes, a results subscriber, training features."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from streamosr.io.zenoh.keys import decode_attachment

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "STREAMOSR_NO_PROGRESS": "1", "PYTHONPATH": str(ROOT)}


@pytest.fixture
def cli():
    """Start ``streamosr ARGS`` processes; any still running at the end of the test is killed."""
    procs: list[subprocess.Popen] = []

    def start(*args: str, nice: int | None = None) -> subprocess.Popen:
        # nice: at that nice value, set by the host as systemd `Nice=` does
        p = subprocess.Popen([sys.executable, "-m", "streamosr", *args], cwd=ROOT, env=ENV,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             preexec_fn=None if nice is None else lambda: os.setpriority(os.PRIO_PROCESS, 0, nice))
        procs.append(p)
        return p

    yield start
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.communicate()


def train_without(path: Path, novel: tuple[str, ...]) -> str:
    """The simulator's true features (20 objects, 5 explorations) without the ``novel`` objects."""
    from streamosr_haptics.simulator.truth import true_features, write_features_csv

    write_features_csv([r for r in true_features(20, 5, seed=100) if r["object"] not in novel], path)
    return str(path)


class Results:
    """A plain zenoh subscriber of every robot's results (what a monitor sees):
    ``(robot, topic, log_time, payload)``."""

    def __init__(self, session, topics=("decisions", "metrics", "recognition/**")):
        self.got: list[tuple[str, str, int, dict]] = []
        self._lock = threading.Lock()
        self.subs = [session.declare_subscriber(f"streamosr/*/out/{t}", self._on) for t in topics]

    def _on(self, s) -> None:
        parts = str(s.key_expr).split("/")
        att = decode_attachment(s.attachment.to_bytes())
        with self._lock:
            self.got.append((parts[1], "/" + "/".join(parts[3:]), att.log_time, json.loads(s.payload.to_bytes())))

    def of(self, *topics: str) -> list[tuple[str, str, int, dict]]:
        with self._lock:
            return [g for g in self.got if g[1] in topics]

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
