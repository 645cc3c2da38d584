"""A robot that keeps streaming between trials, as raw records cut into any batches.

The simulator's trials (the short robot of ``sim-robot --short``) are laid on one
1 kHz grid of stamps that also runs before, between and after them (the robot at
rest: no force, the position held), so that sensor batches straddle every start
and end event. :func:`messages` cuts that one stream into batches of any sizes
and returns the raw-record messages a recording (or a live robot) would give.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from streamosr.message import Message
from streamosr.records import ChannelInfo, RawRecord
from streamosr_haptics.operators.codec import CHANNELS, SCHEMAS, encode_batch

PERIOD = 1_000_000
T0 = 1_700_000_000_000_000_000
TOPICS = {k: f"/haptics/{k}" for k in ("force", "position", "command", "trial", "ground_truth")}
_ENC = {"force": "cdr", "position": "cdr", "command": "cdr", "trial": "json", "ground_truth": "json"}
_CH = {k: ChannelInfo(i + 1, TOPICS[k], _ENC[k], i + 1, SCHEMAS[k], "ros2msg" if _ENC[k] == "cdr" else "jsonschema",
                      b"", {}) for i, k in enumerate(TOPICS)}


@dataclass
class Stream:
    """One continuous sensor stream and the trials on it."""

    t: np.ndarray  # every stamp, 1 kHz
    channels: dict[str, list[np.ndarray]]  # kind -> float32 channels at ``t``
    events: list[tuple[int, str, bytes]]  # (log time, kind, JSON bytes)
    trials: dict[str, tuple[int, int]]  # trial id -> (start stamp, end stamp)


def record(kind: str, log_time: int, data: bytes) -> Message:
    return Message(TOPICS[kind], log_time, RawRecord(_CH[kind], data, log_time, 0, 0))


def stream(objects: int = 1, seed: int = 0, *, idle_ms: int = 137, pre_ms: int = 251) -> Stream:
    """Explorations of ``objects`` objects (1 repetition), ``idle_ms`` of rest between trials."""
    from streamosr_haptics.simulator.session import session_plan, simulate_trial
    from streamosr_haptics.workflows.live.sim_robot import _short_robot

    robot = _short_robot()
    plan = session_plan(objects, 1, seed, robot=robot, start_ns=T0 + pre_ms * PERIOD)
    # re-time the plan: trial k starts idle_ms after the previous trial's last sample
    parts: list[dict[str, np.ndarray]] = []
    events: list[tuple[int, str, bytes]] = []
    trials: dict[str, tuple[int, int]] = {}
    start = T0 + pre_ms * PERIOD
    for p in plan:
        tr = simulate_trial(p.obj_index, p.primitive, p.repetition, seed=seed, t0_ns=start, robot=robot)
        end = int(tr["t_ns"][-1])
        ident = {"session": p.session, "object": p.object, "primitive": p.primitive,
                 "repetition": p.repetition, "trial_id": p.trial_id}
        events.append((start, "trial", json.dumps({"event": "start", "stamp_ns": start, **ident}).encode()))
        truth = {"trial_id": p.trial_id, **{k: float(v) for k, v in tr["truth"].items()}}
        events.append((start, "ground_truth", json.dumps(truth).encode()))
        events.append((end, "trial", json.dumps({"event": "end", "stamp_ns": end, **ident}).encode()))
        trials[p.trial_id] = (start, end)
        parts.append(tr)
        start = end + idle_ms * PERIOD
    t = np.arange(T0, start + pre_ms * PERIOD, PERIOD, dtype=np.int64)
    names = {"force": ("force_n", "force_t"), "position": ("pos_n", "pos_t"), "command": CHANNELS["command"]}
    channels: dict[str, list[np.ndarray]] = {}
    for kind, cols in names.items():
        out = []
        for col in cols:
            v = np.zeros(len(t), np.float32)
            last = 0.0
            i0 = 0
            for tr in parts:
                a = int(np.searchsorted(t, tr["t_ns"][0]))
                b = a + len(tr["t_ns"])
                rest = 0.0 if kind == "force" else last  # at rest: no force, position held
                v[i0:a] = rest
                v[a:b] = tr[col]
                last = float(v[b - 1])
                i0 = b
            v[i0:] = 0.0 if kind == "force" else last
            out.append(v)
        channels[kind] = out
    return Stream(t, channels, events, trials)


def messages(s: Stream, sizes: list[int]) -> list[Message]:
    """The stream cut into sensor batches of ``sizes`` samples (repeated to the end),
    merged with the events in log-time order (events first at equal log times)."""
    cuts = []
    i, k = 0, 0
    while i < len(s.t):
        n = sizes[k % len(sizes)]
        cuts.append((i, min(i + n, len(s.t))))
        i += n
        k += 1
    out = [(lt, 0, j, record(kind, lt, data)) for j, (lt, kind, data) in enumerate(s.events)]
    for j, (a, b) in enumerate(cuts):
        lt = int(s.t[b - 1])
        for q, kind in enumerate(("force", "position", "command")):
            data = encode_batch(s.t[a:b], [c[a:b] for c in s.channels[kind]])
            out.append((lt, 1, 3 * j + q, record(kind, lt, data)))
    out.sort(key=lambda x: x[:3])
    return [m for *_, m in out]


def inside(s: Stream, trial_id: str) -> np.ndarray:
    """The stamps with start <= stamp <= end of the trial."""
    a, b = s.trials[trial_id]
    return s.t[(s.t >= a) & (s.t <= b)]
