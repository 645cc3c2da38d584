"""A live session with faults: a simulated robot in this process, the worker as a subprocess
(so SIGKILL is real), the results heard on zenoh, and the replay of the robot's recording."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from streamosr.io.payload import to_jsonable
from streamosr.io.zenoh.config import open_session

from .conftest import wait_for

__all__ = ["DECIDED", "Heard", "Robot", "finish", "kill", "mcap_results", "replayed", "wait_for", "worker", "write_recording"]

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "STREAMOSR_NO_PROGRESS": "1", "PYTHONPATH": str(ROOT)}
DECIDED = ("/trial/end", "/features", "/decisions")  # what must come exactly once, as the replay says


def worker(ep: str, robots: str, state_dir: Path, train_csv: str, *extra: str) -> subprocess.Popen:
    """``streamosr live`` in its own process, snapshots every 0.5 s."""
    args = ["live", "--robots", robots, "--mode", "client", "--connect", ep, "--listen", "none",
            "--state-dir", str(state_dir), "--snapshot-every-s", "0.5", "--exit-when-done", "--json",
            "--train-features", train_csv, *extra]
    return subprocess.Popen([sys.executable, "-m", "streamosr", *args], cwd=ROOT, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def kill(p: subprocess.Popen) -> None:
    p.send_signal(signal.SIGKILL)
    p.wait(10)


def finish(p: subprocess.Popen, timeout: float = 90) -> dict[str, Any]:
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        said = "\n".join(x for x in err.splitlines() if "training rows for class" not in x)
        raise AssertionError(f"worker timed out: {out[-1500:]} {said[-3000:]}") from None
    said = "\n".join(x for x in err.splitlines() if "training rows for class" not in x)  # not the fit's warnings
    assert p.returncode == 0, f"exit code {p.returncode}: {said[-3000:]} / stdout: {out[-3000:]}"
    return json.loads(out)


class Heard:
    """Every result published under ``streamosr/<robots>/out/``, as (robot, topic, payload)."""

    def __init__(self, ep: str, robots: str = "*"):
        self.session = open_session(mode="client", connect=[ep], listen=[])
        self.items: list[tuple[str, str, dict]] = []
        self._lock = threading.Lock()
        self._sub = self.session.declare_subscriber(f"streamosr/{robots}/out/**", self._on)

    def _on(self, sample: Any) -> None:
        parts = str(sample.key_expr).split("/")
        robot, topic = parts[1], "/" + "/".join(parts[3:])
        if topic == "/worker":
            return
        with self._lock:
            self.items.append((robot, topic, json.loads(sample.payload.to_bytes())))

    def of(self, robot: str, topic: str) -> list[dict]:
        with self._lock:
            return [p for r, t, p in self.items if r == robot and t == topic]

    def close(self) -> None:
        self._sub.undeclare()
        self.session.close()


def write_recording(path: Path, robot: str, seed: int, start_ns: int, objects: int = 1, trials: int = 1) -> None:
    """The robot's session as a recording (``recordings/FORMAT.md``): what the robot published."""
    from streamosr_haptics.simulator.writer import RecordingWriter
    from streamosr_haptics.workflows.live.sim_robot import session_messages

    msgs = list(session_messages(objects, trials, seed, start_ns=start_ns, short=True, session=f"{robot}-s{seed}"))
    with open(path, "wb") as f, RecordingWriter(f, session=f"{robot}-s{seed}", robot=robot) as w:
        w.write_messages(msgs, 0)


def replayed(path: Path, train_csv: str, method: str | None = None) -> dict[str, list[dict]]:
    """The results a replay of the recording gives, per topic of :data:`DECIDED` (``method``: as
    ``live --method``)."""
    from streamosr_haptics.workflows.live.command import DEFAULT_SPEC, replay
    from streamosr_haptics.workflows.live.spec import method_overrides

    out: dict[str, list[dict]] = {t: [] for t in DECIDED}
    for m in replay(str(path), train_features=train_csv, overrides=method_overrides(DEFAULT_SPEC, method)):
        if m.topic in out:
            out[m.topic].append(json.loads(json.dumps(to_jsonable(m.payload))))
    return out


class Robot:
    """A simulated robot publishing one session in a thread of this process (realtime, --short)."""

    def __init__(self, ep: str, robot: str, seed: int, *, cache_s: float = 20.0, objects: int = 1):
        from streamosr_haptics.workflows.live.sim_robot import publish_session

        self.robot, self.seed = robot, seed
        self.session = open_session(mode="client", connect=[ep], listen=[])
        self.start_ns = time.time_ns() + 200_000_000
        self.result: dict[str, Any] = {}
        self.released = threading.Event()
        self.thread = threading.Thread(target=lambda: self.result.update(publish_session(
            self.session, robot, objects=objects, seed=seed, realtime=True, short=True, wait_s=30,
            start_ns=self.start_ns, cache_s=cache_s, linger_s=120.0, release=self.released)),
            daemon=True)  # a robot stays up after its session, until released (a restarted worker recovers from its cache)
        self.thread.start()

    def release(self) -> None:
        """End the robot's wait after its session: its liveliness token goes."""
        self.released.set()

    def join(self, timeout: float = 60) -> None:
        self.thread.join(timeout)
        assert not self.thread.is_alive(), f"robot {self.robot} did not finish"

    def close(self) -> None:
        self.released.set()
        self.session.close()


def mcap_results(path: Path) -> dict[str, list[dict]]:
    """What a results MCAP holds, per topic of :data:`DECIDED`, in file order."""
    from mcap.reader import make_reader

    out: dict[str, list[dict]] = {t: [] for t in DECIDED}
    with open(path, "rb") as f:
        for _, ch, m in make_reader(f).iter_messages(log_time_order=False):
            if ch.topic in out:
                out[ch.topic].append(json.loads(m.data))
    return out
