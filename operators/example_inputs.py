"""Seeded example inputs of the haptic operators: what their contract cases feed them.

Package code (not the test tree), so that ``streamosr.testing.check_operator`` runs on
an installed copy and a plugin author can feed their own operator the same streams:

- :func:`recording_messages`: raw records of a few short trials in the recording
  format (``recordings/FORMAT.md``), as ``mcap-source`` emits them: one trial with a
  NaN, one without end event, ground truth after each;
- :func:`trial_messages`: one trial's channels (:mod:`~streamosr_haptics.operators.estimators.testsignals`)
  as the decoder's ``SampleBatch`` messages and its ``TrialEnd``;
- :func:`estimate_messages`: the three estimators' outputs for two explorations
  (the second incomplete), as ``steady-state`` receives them;
- :func:`ros2_messages`: a tiny robot session (2.5 s at 1 kHz: a tap inside a trial,
  then a press) as ``rosbag-source`` delivers it, decoded columns per topic with a
  watermark (:class:`ColumnBatch`).

Everything is deterministic (fixed seeds, fixed stamps).

>>> msgs = recording_messages(trials=1)
>>> [m.topic for m in msgs[:4]]
['/haptics/trial', '/haptics/force', '/haptics/position', '/haptics/command']
>>> from streamosr_haptics.operators.estimators.testsignals import tap_trial
>>> [m.topic for m in trial_messages(tap_trial(np.random.default_rng(0), duration=0.2), trial_info("tap"))]
['/trial/samples', '/trial/end']
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np

from streamosr.message import Message
from streamosr.records import RawRecord
from streamosr_haptics.operators.codec import TOPICS, encode_batch, encode_json
from streamosr_haptics.operators.messages import (
    TOPIC,
    EstimateBatch,
    SampleBatch,
    TrialEnd,
    TrialInfo,
)
from streamosr_haptics.operators.stamp_merge import record_channel

__all__ = ["ROS2_TOPICS", "TABLE_PROFILE", "ColumnBatch", "TableRows", "estimate_messages", "recording_messages",
           "ros2_messages", "table_messages", "trial_info", "trial_messages", "unmarked_records"]

#: the topics of :func:`ros2_messages` and their message types (ros2-haptics' ``topics`` setting)
ROS2_TOPICS = {"/ft": "geometry_msgs/msg/WrenchStamped", "/pose": "geometry_msgs/msg/PoseStamped",
               "/trials": "std_msgs/msg/String"}
_T0 = 1_700_000_000_000_000_000


def trial_info(primitive: str, obj: str = "cup", rep: int = 0, session: str = "s", start_ns: int = 0) -> TrialInfo:
    """The info of trial ``session/obj/primitive/rep``."""
    return TrialInfo(f"{session}/{obj}/{primitive}/{rep}", session, obj, primitive, rep, start_ns)


def trial_messages(tr: dict[str, Any], info: TrialInfo, *, batch: int = 500, valid: bool = True,
                   reasons: tuple[str, ...] = (), truth: dict[str, float] | None = None) -> list[Message]:
    """A trial (the channels of a ``testsignals`` trial) as SampleBatch messages of ``batch``
    samples, then its TrialEnd (``truth`` defaults to the trial's)."""
    out = []
    n = len(tr["t_ns"])
    for a in range(0, n, batch):
        b = min(n, a + batch)
        sb = SampleBatch(info, tr["t_ns"][a:b], tr["force_n"][a:b], tr["force_t"][a:b],
                         tr["pos_n"][a:b], tr["pos_t"][a:b])
        out.append(Message(TOPIC["samples"], int(tr["t_ns"][b - 1]), sb))
    end_ns = int(tr["t_ns"][-1]) if n else info.start_ns
    out.append(Message(TOPIC["end"], end_ns, TrialEnd(info, end_ns, n, valid=valid, reasons=reasons,
                                                      truth=truth if truth is not None else tr.get("truth"))))
    return out


def estimate_messages(seed: int = 3) -> list[Message]:
    """Estimator outputs of two explorations of one object (the second without its slide)."""
    msgs = []
    t = np.arange(3000, dtype=np.int64) * 1_000_000
    rng = np.random.default_rng(seed)
    for rep in range(2):
        for prim, names in [("tap", ("restitution",)), ("indent", ("stiffness", "viscosity")),
                            ("slide", ("friction",))]:
            if rep == 1 and prim == "slide":
                continue  # an incomplete exploration: flushed at the end, flagged
            ti = trial_info(prim, rep=rep)
            for a in range(0, 3000, 1000):
                vals = {k: 1.0 + 0.01 * rng.standard_normal(1000) for k in names}
                var = {k: np.full(1000, 1e-4) for k in names}
                msgs.append(Message(f"{TOPIC['estimate']}/{prim}", int(t[a + 999]),
                                    EstimateBatch(ti, t[a:a + 1000], vals, var)))
            msgs.append(Message(TOPIC["end"], int(t[-1]), TrialEnd(ti, int(t[-1]), 3000,
                                                                  truth={k: 1.0 for k in names})))
    return msgs


def recording_messages(trials: int = 3, n: int = 120, batch: int = 40) -> list[Message]:
    """Raw records of ``trials`` short trials of ``n`` samples in batches of ``batch``
    (trial 1 has a NaN force sample, trial 2 no end event)."""
    channels = {k: record_channel(k) for k in TOPICS}
    out = []
    t0 = 10**18
    for k in range(trials):
        t = t0 + np.arange(n, dtype=np.int64) * 1_000_000
        tid = f"c/obj/tap/{k}"
        ev = {"event": "start", "stamp_ns": int(t[0]), "session": "c", "object": "obj", "primitive": "tap",
              "repetition": k, "trial_id": tid}
        msgs = [("trial", int(t[0]), encode_json(ev))]
        x = np.sin(np.arange(n) / 7.0).astype(np.float32) + k
        if k == 1:
            x[50] = np.nan
        for i in range(0, n, batch):
            s = t[i : i + batch]
            lt = int(s[-1])
            msgs.append(("force", lt, encode_batch(s, [x[i : i + batch], x[i : i + batch] / 2])))
            msgs.append(("position", lt, encode_batch(s, [x[i : i + batch] / 100, x[i : i + batch] / 10])))
            c = x[i : i + batch]
            msgs.append(("command", lt, encode_batch(s, [c, c, np.full(len(s), np.nan), c])))
        end = int(t[-1])
        if k != 2:
            msgs.append(("trial", end, encode_json({**ev, "event": "end", "stamp_ns": end})))
        msgs.append(("ground_truth", end, encode_json({"trial_id": tid, "stiffness": 1.0 + k, "viscosity": 2.0,
                                                      "restitution": 0.5, "friction": 0.2})))
        for kind, lt, data in msgs:
            out.append(Message(TOPICS[kind], lt, RawRecord(channels[kind], data, lt)))
        t0 = end + 50_000_000
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class ColumnBatch:
    """Consecutive ROS 2 messages of one topic, decoded to columns: what ``ros2-haptics``
    reads from a ``rosbag-source`` batch (``msgtype``, ``log_time``, ``watermark``,
    ``columns()``, ``len()``)."""

    msgtype: str
    log_time: np.ndarray
    cols: dict[str, Any]
    #: every topic was delivered up to this log time
    watermark: int = -1

    def columns(self) -> dict[str, Any]:
        return self.cols

    def __len__(self) -> int:
        return int(self.log_time.size)


@dataclasses.dataclass(eq=False)
class TableRows:
    """Consecutive rows of one table file: what ``table-haptics`` reads from a ``table-source``
    batch (``file``, ``file_index``, ``log_time``, ``columns()``, ``text``, ``meta``, ``last``,
    ``error``, ``len()``)."""

    file: str
    file_index: int
    log_time: np.ndarray
    cols: dict[str, np.ndarray]
    text: dict[str, np.ndarray]
    meta: dict[str, str]
    last: bool = False
    error: str = ""

    def columns(self) -> dict[str, np.ndarray]:
        return self.cols

    def __len__(self) -> int:
        return int(self.log_time.size)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TableRows):
            return NotImplemented
        return ((self.file, self.file_index, self.meta, self.last, self.error)
                == (other.file, other.file_index, other.meta, other.last, other.error)
                and np.array_equal(self.log_time, other.log_time) and self.cols.keys() == other.cols.keys()
                and all(np.array_equal(v, other.cols[k]) for k, v in self.cols.items()))


def _robot_signals() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sample index, stamp, normal force and normal position of 2.5 s at 1 kHz: a 60 ms tap at 1 s,
    then a 0.5 s press at 1.9 s."""
    k = np.arange(2500)
    t = _T0 + k * 1_000_000
    fz = np.where(((k >= 1000) & (k < 1060)) | ((k >= 1900) & (k < 2400)), 2.0, 0.0)
    return k, t, fz, 0.001 * np.sin(k / 50.0)


def ros2_messages(*, events: bool = True, batch: int = 300) -> list[Message]:
    """2.5 s at 1 kHz on :data:`ROS2_TOPICS`: a 60 ms tap at 1 s (inside a trial from 0.4 s to
    1.6 s when ``events``), then a 0.5 s press at 1.9 s; blocks of ``batch`` ms per topic."""
    k, t, fz, z = _robot_signals()
    ev = {"session": "c", "object": "cup", "primitive": "tap", "repetition": 0, "trial_id": "c/cup/tap/0"}
    marks = {400: "start", 1600: "end"} if events else {}
    out = []
    for a in range(0, len(k), batch):
        s = slice(a, a + batch)
        lt = t[s]
        w = int(lt[-1])
        found = [(i, e) for i, e in marks.items() if a <= i < a + batch]
        for i, e in found:
            text = json.dumps({"event": e, "stamp_ns": int(t[i]), **ev})
            out.append(Message("/trials", int(t[i]), ColumnBatch(ROS2_TOPICS["/trials"], t[i:i + 1],
                                                                  {"data": [text]}, w)))
        out.append(Message("/ft", w, ColumnBatch(ROS2_TOPICS["/ft"], lt, {
            "header.stamp": lt.copy(), "wrench.force.z": fz[s], "wrench.force.x": 0.1 * fz[s]}, w)))
        out.append(Message("/pose", w, ColumnBatch(ROS2_TOPICS["/pose"], lt, {
            "header.stamp": lt.copy(), "pose.position.z": z[s], "pose.position.x": np.zeros(len(lt))}, w)))
    out.sort(key=lambda m: m.log_time)
    return out


def unmarked_records(*, batch: int = 300) -> list[Message]:
    """The signals of :func:`ros2_messages` as the decoder's input records without trial events,
    in blocks of ``batch`` ms per stream: what ``trial-finder`` reads. (Made directly, not by
    running ``ros2-haptics``, which embeds a trial finder.)"""
    k, t, fz, z = _robot_signals()
    channels = {kind: record_channel(kind) for kind in ("force", "position")}
    out = []
    for a in range(0, len(k), batch):
        lt = t[a:a + batch]
        w = int(lt[-1])
        cols = {"force": [fz[a:a + batch], 0.1 * fz[a:a + batch]], "position": [z[a:a + batch], np.zeros(len(lt))]}
        for kind, ch in channels.items():
            out.append(Message(ch.topic, w, RawRecord(ch, encode_batch(lt, cols[kind]), w)))
    return out


#: the table profile of :func:`table_messages` (columns in mN and mm, time in ms)
TABLE_PROFILE: dict[str, Any] = {
    "table": {"time": {"column": "t_ms", "unit": "ms"}},
    "force": {"normal": {"column": "fz_mN", "unit": "mN"}, "tangential": {"column": "fx_mN", "unit": "mN"}},
    "position": {"normal": {"column": "z_mm", "unit": "mm"}, "tangential": {"column": "x_mm", "unit": "mm"}},
    "trials": {"session": "c", "pattern": r"^(?P<object>[a-z]+)_(?P<primitive>tap|indent|slide)_\d+\.csv$"},
}


def table_messages(*, batch: int = 300) -> list[Message]:
    """The signals of :func:`ros2_messages` as ``table-source`` delivers two files: a tap trial
    (0.4 s to 1.6 s) and a press (1.9 s to 2.5 s), labelled by their names, ``batch`` rows each."""
    k, t, fz, z = _robot_signals()
    files = [("cup_tap_0.csv", "tap", slice(400, 1600)), ("cup_indent_0.csv", "indent", slice(1900, 2500))]
    out = []
    for index, (name, prim, s) in enumerate(files):
        tt, f, zz = t[s], fz[s] * 1000.0, z[s] * 1000.0
        meta = {"file": name, "stem": name[:-4], "object": "cup", "primitive": prim}
        for a in range(0, tt.size, batch):
            b = slice(a, a + batch)
            cols = {"fz_mN": f[b], "fx_mN": 0.1 * f[b], "z_mm": zz[b], "x_mm": np.zeros(tt[b].size)}
            last = a + batch >= tt.size
            out.append(Message("/table", int(tt[b][-1]), TableRows(name, index, tt[b], cols, {}, meta, last=last)))
    return out
