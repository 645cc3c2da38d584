"""When the live worker saves a robot's state: every ``snapshot_every_s`` of wall clock or of
the robot's data, whichever first, but not twice within ``CATCH_UP_SAVE_S``."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from streamosr.message import Message
from streamosr_haptics.workflows.live import worker as live_worker
from streamosr_haptics.workflows.live.worker import _Pipe, _RobotRun

S = 1_000_000_000


def _pipe(every: float, saves: list[float], clock: list[float]) -> _Pipe:
    pipe = object.__new__(_Pipe)
    worker = SimpleNamespace(_labels=None, snapshot_every_s=every,
                             _save=lambda runner, robot, run: saves.append(clock[0]))
    pipe.worker, pipe.rr, pipe.run, pipe.src_name, pipe.error = worker, _RobotRun("arm-1"), 1, "src", None
    pipe.runner = SimpleNamespace(feed=lambda name, msgs: None)
    pipe.last_save, pipe.saved_log, pipe.log = clock[0], None, None  # (no log step: live --quiet)
    return pipe


@pytest.fixture
def clock(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(live_worker.time, "monotonic", lambda: now[0])
    return now


def test_live_data_saves_on_the_wall_clock(clock):
    saves: list[float] = []
    pipe = _pipe(5.0, saves, clock)
    for k in range(120):  # 12 s of data arriving in real time, a batch every 0.1 s
        clock[0] = 100.0 + 0.1 * (k + 1)
        pipe._pass([Message("/force", k * S // 10, None)])
    assert saves == pytest.approx([105.0, 110.0])


def test_a_catch_up_saves_by_data_time_at_most_every_catch_up_save_s(clock):
    saves: list[float] = []
    pipe = _pipe(5.0, saves, clock)
    for k in range(300):  # 30 s of history processed in 3 s of wall clock: a save every 5 s of data
        clock[0] = 100.0 + 0.01 * (k + 1)
        pipe._pass([Message("/force", k * S // 10, None)])
    assert saves == pytest.approx([100.51, 101.01, 101.51, 102.01, 102.51])
    saves.clear()
    clock[0] = 200.0
    pipe = _pipe(5.0, saves, clock)
    for k in range(300):  # 30 s of history in 0.3 s: no two saves within CATCH_UP_SAVE_S
        clock[0] = 200.0 + 0.001 * (k + 1)
        pipe._pass([Message("/force", k * S // 10, None)])
    gap = live_worker.CATCH_UP_SAVE_S
    assert len(saves) == 1 and saves[0] == pytest.approx(200.0 + gap)


def test_no_snapshots_when_off(clock):
    saves: list[float] = []
    pipe = _pipe(0.0, saves, clock)
    clock[0] = 1e6
    pipe._pass([Message("/force", 10**12, None)])
    assert saves == []
