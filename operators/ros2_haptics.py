"""ROS 2 messages to the decoder's input: the ``ros2-haptics`` adapter.

Consumes the ``Ros2Batch`` messages of ``rosbag-source`` (ROS 2 messages decoded to numpy columns by the engine) and
emits, for one robot of a robot profile (:mod:`streamosr_haptics.operators.ros2_profile`),
exactly what ``sensor-decoder`` reads from a recording (``recordings/FORMAT.md``):
force and position batches (``normal``/``tangential`` = sign x scale x the
profile's field or joint, stamped by ``header.stamp`` or the log time) and the
trial events carried by a ``std_msgs/msg/String`` topic, in stamp order
(:class:`~streamosr_haptics.operators.stamp_merge.StampMerger`: no batch straddles a trial event).
Samples are held until the source's watermark (every topic delivered up to that
log time) has passed them, so an event logged in the same chunk as later
samples still comes out before them.

A robot with no trial topic (or ``trials = "auto"``) gets its trials from the
signals: the output goes through a :class:`~streamosr_haptics.operators.trial_finder.TrialFinderOperator`
(settings in ``find_trials``) inside the adapter, so a plain pipeline
(``pipelines/ros2_estimate.toml``) reads a bag without markers too.

Topics are resolved against ``topics`` (the bag's topic -> type, given by the
workflow from the bag's metadata); without it, against the topics seen in the
first ``discover_s`` seconds of log time, and a later topic that would have
made the choice ambiguous is an error.

>>> import numpy as np
>>> from streamosr.message import Message
>>> from streamosr.operator import collect
>>> class Batch:  # what rosbag-source's batches offer: log times, a watermark, decoded columns
...     msgtype, watermark, log_time = "geometry_msgs/msg/WrenchStamped", 3, np.array([1, 2])
...     def __len__(self):
...         return 2
...     def columns(self):
...         return {"header.stamp": np.array([1, 2]), "wrench.force.z": np.array([2.0, 2.5]),
...                 "wrench.force.x": np.array([0.5, 0.5])}
>>> op = Ros2HapticsOperator(topics={"/ft": "geometry_msgs/msg/WrenchStamped", "/p": "geometry_msgs/msg/PoseStamped"})
>>> out = collect(op, [Message("/ft", 2, Batch())])
>>> [(m.topic, m.payload.schema_name) for m in out]
[('/haptics/force', 'streamosr_msgs/msg/ForceBatch')]
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import replace
from typing import Any

import numpy as np

from streamosr.errors import ConfigError, DataError, UserError
from streamosr.message import Message, StreamGap, StreamSilence
from streamosr.operator import Emit, Operator, Param
from streamosr_haptics.operators.ros2_profile import (
    JOINTS,
    RobotProfile,
    StreamMap,
    parse_profile,
    resolve_profile,
)
from streamosr_haptics.operators.stamp_merge import StampMerger
from streamosr_haptics.operators.trial_finder import TrialFinderOperator, through_finder

__all__ = ["Ros2HapticsOperator"]

_INF = 2**63 - 1


def _check_topics(v: dict[str, Any]) -> str | None:
    if not all(isinstance(k, str) and isinstance(t, str) for k, t in v.items()):
        return "a table of topic = message type strings"
    return None


class Ros2HapticsOperator(Operator):
    """Map one robot's ROS 2 force / position / trial topics to recording records."""

    name = "ros2-haptics"
    params = {
        "profile": Param(dict, {}, doc="the robot profile table (docs/ROS2.md); empty: the defaults"),
        "robot": Param(str, "", doc="which robot of a profile with [robots.NAME] tables ('' = the only one)"),
        "topics": Param(dict, {}, check_fn=_check_topics,
                        doc="the bag's topics (topic = message type) to resolve the profile against; "
                        "empty: the topics seen in the first discover_s seconds"),
        "prefix": Param(str, "", doc="prefix of the output topics (several robots: one per robot)"),
        "discover_s": Param(float, 1.0, interval=(0.0, None), doc="without topics: how long to look for topics"),
        "trials": Param(str, "profile", choices=("profile", "auto"),
                        doc="'auto': find trials from the signals even when the bag has a trial topic"),
        "find_trials": Param(dict, {}, doc="settings of the trial finder used when trials are found from the "
                             "signals (trial-finder: object, intervals, thresholds; session defaults to the robot's)"),
        "block_ms": Param(float, 500.0, interval=(0.0, None), open_low=True,
                          doc="samples go out in blocks of this many ms of their stamps (aligned to the stamp clock, "
                          "so the output does not depend on how the input came batched): large for a bag (fewer, "
                          "larger batches), small for a live robot (a sample waits for its block to end)"),
    }

    def validate(self) -> None:
        self._robot_index(parse_profile(self.profile))

    def _robot_index(self, robots: list[RobotProfile]) -> int:
        names = [r.name for r in robots]
        if self.robot:
            if self.robot not in names:
                raise UserError(f"robot profile has no robot {self.robot!r} (robots: {', '.join(names)})")
            return names.index(self.robot)
        if len(robots) > 1:
            raise UserError("robot profile has several robots: set robot = NAME, one adapter per robot")
        return 0

    def setup(self) -> None:
        self._robots = parse_profile(self.profile)
        self._index = self._robot_index(self._robots)
        self._spec: RobotProfile = self._robots[self._index]
        self._reset()
        if self.topics:
            self._resolve(dict(self.topics))

    def _reset(self) -> None:
        self._robot: RobotProfile | None = None
        self._merger = StampMerger(("force", "position"), prefix=self.prefix, block_ms=self.block_ms)
        self._held: list[Message] = []
        self._seen: dict[str, str] = {}
        self._c: Counter = Counter()
        self._skipped: Counter = Counter()
        self._undecodable: dict[str, str] = {}  # topic -> why its first damaged message did not decode
        self._lag: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {"force": [], "position": []}
        self._safe = {"force": -_INF, "position": -_INF}
        self._finder: TrialFinderOperator | None = None
        self._markers: list[tuple[int, Message]] = []  # a live source's gap / silence markers, held until their stamp

    def _resolve(self, topics: dict[str, str]) -> None:
        specs = list(self._robots)
        if self.trials == "auto":
            specs[self._index] = replace(self._spec, trials_mode="auto")
        self._robot = resolve_profile(specs, topics)[self._index]
        if not self._robot.trials:
            settings = {"prefix": self.prefix, "session": self._robot.session or self._robot.name or "auto",
                        "object": self._robot.object, **self.find_trials}
            try:
                self._finder = TrialFinderOperator(**settings)
            except ConfigError as exc:
                raise ConfigError(f"find_trials.{exc.setting}", exc.expected, exc.got) from None
        self._roles: dict[str, list[str]] = {}
        for role, topic in (("force", self._robot.force.topic), ("position", self._robot.position.topic)):
            self._roles.setdefault(topic, []).append(role)  # one topic may carry both
        if self._robot.trials:
            self._roles.setdefault(self._robot.trials, []).append("trial")
        if self._robot.ground_truth:
            self._roles.setdefault(self._robot.ground_truth, []).append("ground_truth")

    # -- data path ---------------------------------------------------------------------------
    def process(self, msg: Message, emit: Emit) -> None:
        self.process_batch([msg], emit)

    def process_batch(self, msgs: list[Message], emit: Emit) -> None:
        if self._robot is None:
            for m in msgs:
                t = getattr(m.payload, "msgtype", None)
                if t is not None:
                    self._seen.setdefault(m.topic, t)
            self._held.extend(msgs)
            # the time the held batches span (a batch's messages reach back to its first log time)
            first = min(int(np.asarray(getattr(m.payload, "log_time", m.log_time)).min()) for m in self._held)
            if self._held[-1].log_time - first < self.discover_s * 1e9:
                return
            self._resolve(self._seen)
            msgs, self._held = self._held, []
        for m in msgs:  # drained after each message: the output never depends on the batching
            self._one(m)
            self._drain(m, emit)

    def _drain(self, m: Message, emit: Emit) -> None:
        self._drain_samples(m, emit)
        self._release_markers(emit)

    def _release_markers(self, emit: Emit, final: bool = False) -> None:
        """Pass a live source's StreamGap / StreamSilence on once the samples before it are out
        (so the decoder flags the trial it hit), with their log time."""
        lt = self._merger._lt
        while self._markers and (final or self._markers[0][0] <= lt):
            _, mk = self._markers.pop(0)
            emit(Message(mk.topic, max(lt, 0), mk.payload))  # on the stamp clock of the records around it

    def _drain_samples(self, m: Message, emit: Emit) -> None:
        w = getattr(m.payload, "watermark", None)
        if w is None or w < 0:
            self._merger.drain(through_finder(self._finder, emit))
            return
        for role, lag in self._lag.items():
            if not lag:
                continue
            lt = np.concatenate([a for a, _ in lag])
            st = np.concatenate([b for _, b in lag])
            n = int(np.searchsorted(lt, w, side="right"))
            if n:
                self._safe[role] = max(self._safe[role], int(st[:n].max()))
            self._lag[role] = [(lt[n:], st[n:])] if n < lt.size else []
        self._merger.drain(through_finder(self._finder, emit), until=min(self._safe.values()))

    def _one(self, m: Message) -> None:
        b = m.payload
        if isinstance(b, (StreamGap, StreamSilence)):
            # its place on the stamp clock: after the newest sample received before it
            self._markers.append((max(self._merger.last.values()), m))
            return
        if hasattr(b, "watermark") and hasattr(b, "__len__") and not len(b):
            return  # a live source's watermark alone (a quiet robot): drained after it
        roles = self._roles.get(m.topic)
        if roles is None or not hasattr(b, "columns"):
            t = getattr(b, "msgtype", type(b).__name__)
            if not self.topics and self._robot is not None and m.topic not in self._seen:
                self._seen[m.topic] = t
                self._check_late(m.topic, t)
            self._skipped[f"{m.topic} [{t}]"] += len(b) if hasattr(b, "__len__") else 1
            return
        try:
            cols = b.columns()
        except DataError:
            if not hasattr(b, "decodable"):
                raise
            good, bad, why = b.decodable()  # a damaged payload: the others of the batch go on
            if not len(good):
                raise
            self._c["undecodable_messages"] += bad
            self._undecodable.setdefault(m.topic, why)
            m, b = Message(m.topic, m.log_time, good), good
            cols = b.columns()
        for role in roles:
            self._c[f"messages_{role}"] += len(b)
            if role == "trial":
                for text in cols["data"]:
                    self._event(text)
            elif role == "ground_truth":  # after the samples up to its log time (the trial's end)
                for lt, text in zip(np.asarray(b.log_time).tolist(), cols["data"]):
                    self._merger.add_event(int(lt), "end", text.encode(), kind="ground_truth")
            else:
                self._samples(m, role, cols)

    def _samples(self, m: Message, role: str, cols: dict[str, Any]) -> None:
        b = m.payload
        assert self._robot is not None
        s: StreamMap = getattr(self._robot, role)
        if self._robot.stamp_of(s) == "log":
            stamps = np.asarray(b.log_time, np.int64)
        else:
            stamps = np.asarray(cols["header.stamp"], np.int64)
            if stamps.size and not stamps.any():
                raise DataError(f"topic {m.topic!r}: header.stamp is 0 in every message: set stamp = \"log\" "
                                "in the robot profile to use the log time")
        vals = [self._axis(m.topic, cols, s, ax) for ax in ("normal", "tangential")]
        self._merger.add_samples(role, stamps, vals)
        self._lag[role].append((np.asarray(b.log_time, np.int64), stamps))

    def _axis(self, topic: str, cols: dict[str, Any], s: StreamMap, ax: str) -> np.ndarray:
        a = getattr(s, ax)
        if a.field not in cols:
            fields = ", ".join(k for k, v in cols.items() if isinstance(v, np.ndarray))
            raise UserError(f"robot profile: {ax}.field {a.field!r}: topic {topic!r} ({s.type}) has no such "
                            f"field (numeric fields: {fields})")
        v = cols[a.field]
        if s.type == JOINTS or a.joint:
            names = list(cols.get("name", []))
            if a.joint not in names:
                raise DataError(f"topic {topic!r}: no joint {a.joint!r} (joints: {', '.join(map(str, names))})")
            v = np.asarray(v)[:, names.index(a.joint)]
        return a.sign * a.scale * np.asarray(v, np.float64)

    def _event(self, text: str) -> None:
        self._c["trial_events"] += 1
        try:
            ev = json.loads(text)
            stamp, kind = int(ev["stamp_ns"]), str(ev["event"])
        except (ValueError, KeyError, TypeError):
            # not a trial event: forwarded at once, the decoder flags it and says why
            self._merger.add_event(None, "", text.encode())
            return
        self._merger.add_event(stamp, kind, text.encode())

    def _check_late(self, topic: str, msgtype: str) -> None:
        r = self._robot
        assert r is not None
        for kind in ("force", "position"):
            s: StreamMap = getattr(r, kind)
            if not getattr(self._spec, kind).topic and msgtype == s.type:
                raise UserError(f"two {msgtype} topics could be the {kind}: {s.topic}, {topic}; "
                                f"choose one in a robot profile ({kind}.topic = ...)")

    def flush(self, emit: Emit) -> None:
        if self._robot is None and self._held:
            self._resolve(self._seen)
            held, self._held = self._held, []
            for m in held:
                self._one(m)
        self._merger.drain(through_finder(self._finder, emit), final=True)
        if self._finder is not None:
            self._finder.flush(emit)
        self._release_markers(emit, final=True)

    # -- state and reporting -------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        if self._held:
            raise DataError("ros2-haptics: a checkpoint during topic discovery cannot be taken; give topics")
        lag = {}
        for role, parts in self._lag.items():
            lag[f"lag_lt_{role}"] = np.concatenate([a for a, _ in parts]) if parts else np.zeros(0, np.int64)
            lag[f"lag_st_{role}"] = np.concatenate([b for _, b in parts]) if parts else np.zeros(0, np.int64)
        return {"merger": self._merger.to_state(), "seen": dict(self._seen), "counts": dict(self._c),
                "resolved": self._robot is not None, "safe": dict(self._safe), **lag,
                "finder": self._finder.snapshot() if self._finder is not None else {}}

    def restore(self, state: dict[str, Any]) -> None:
        if not state:
            return
        self._reset()
        self._seen = dict(state["seen"])
        if state["resolved"]:
            self._resolve(dict(self.topics) or self._seen)
        self._merger = StampMerger.from_state(state["merger"], ("force", "position"), prefix=self.prefix,
                                              block_ms=self.block_ms)
        self._c = Counter(state["counts"])
        self._safe = {k: int(v) for k, v in state["safe"].items()}
        if self._finder is not None and state["finder"]:
            self._finder.restore(state["finder"])
        for role in self._lag:
            lt = np.asarray(state[f"lag_lt_{role}"], np.int64)
            self._lag[role] = [(lt, np.asarray(state[f"lag_st_{role}"], np.int64))] if lt.size else []

    def stats(self) -> dict[str, Any]:
        r = self._robot
        return {
            "robot": r.name if r else self._spec.name,
            "force_topic": r.force.topic if r else "",
            "position_topic": r.position.topic if r else "",
            "trial_topic": r.trials if r else "",
            "ground_truth_topic": r.ground_truth if r else "",
            **dict(self._c),
            "samples_out": dict(self._merger.emitted_samples),
            "events_out": self._merger.emitted_events,
            "skipped": dict(self._skipped),
            "undecodable": dict(self._undecodable),
            **({"trial_finder": self._finder.stats()} if self._finder is not None else {}),
        }

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        """A tiny robot session (a tap inside a trial, then a press) as rosbag-source delivers it."""
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.testing import Case
        from streamosr_haptics.operators.example_inputs import ROS2_TOPICS, ros2_messages

        return Case({"topics": dict(ROS2_TOPICS)}, ros2_messages())
