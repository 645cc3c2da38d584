"""Robot profiles: how a ROS 2 robot's topics map to the sensor streams.

A profile is a small TOML table (``docs/ROS2.md``, ``examples/profiles/``). It
is parsed and validated here (errors name the key), then resolved against the
bag's topics (topic -> message type): what the profile leaves out is taken
from the defaults when that is unambiguous, and an ambiguity is an error
listing the candidates.

Defaults: force from the one ``geometry_msgs/msg/WrenchStamped`` topic
(normal = ``wrench.force.z``, tangential = ``wrench.force.x``), position from
the one ``geometry_msgs/msg/PoseStamped`` topic (``pose.position.z``,
``pose.position.x``), sample time = ``header.stamp``, trial events from a
``std_msgs/msg/String`` topic (FORMAT.md's trial-event JSON: the only String
topic, or the only one whose name holds ``trial``; with several robots, looked
for in the robot's namespace, the first part of its force topic); no String
topic means trials are found from the signals (``trial-finder``). A String topic
named ``.../ground_truth`` carries FORMAT.md's ground-truth JSON (as ``streamosr
convert`` writes it) and is passed on to the decoder.

>>> topics = {"/ft": "geometry_msgs/msg/WrenchStamped", "/tcp": "geometry_msgs/msg/PoseStamped",
...           "/trials": "std_msgs/msg/String"}
>>> (r,) = resolve_profile(parse_profile({}), topics)
>>> r.force.topic, r.force.normal.field, r.position.tangential.field, r.trials
('/ft', 'wrench.force.z', 'pose.position.x', '/trials')
>>> parse_profile({"force": {"normal": {"scale": "x"}}})
Traceback (most recent call last):
...
streamosr.errors.UserError: robot profile: force.normal.scale must be a number; got 'x'
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from typing import Any

from streamosr.errors import UserError

__all__ = ["DEFAULT_TYPE", "Axis", "RobotProfile", "StreamMap", "parse_profile", "resolve_profile"]

WRENCH = "geometry_msgs/msg/WrenchStamped"
POSE = "geometry_msgs/msg/PoseStamped"
JOINTS = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"

#: default fields per message type: (normal, tangential)
DEFAULT_FIELDS: dict[str, tuple[str, str]] = {
    WRENCH: ("wrench.force.z", "wrench.force.x"),
    POSE: ("pose.position.z", "pose.position.x"),
    JOINTS: ("position", "position"),
}
#: the message type of each stream when a profile names none
DEFAULT_TYPE = {"force": WRENCH, "position": POSE}
_ROBOT_KEYS = {"name", "session", "stamp", "object", "force", "position", "trials"}
_MSGTYPE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*/msg/[A-Za-z][A-Za-z0-9_]*$")
_STREAM_KEYS = {"topic", "type", "mounting", "normal", "tangential", "stamp", "estimated"}
_AXIS_KEYS = {"field", "joint", "sign", "scale"}
_TRIAL_KEYS = {"topic", "mode", "ground_truth"}


@dataclass(frozen=True)
class Axis:
    """One axis: ``value = sign * scale * message[field]`` (``[joint]`` for JointState)."""

    field: str = ""
    joint: str = ""
    sign: float = 1.0
    scale: float = 1.0


@dataclass(frozen=True)
class StreamMap:
    """Where one stream (force or position) comes from."""

    topic: str = ""
    type: str = ""
    normal: Axis = Axis()
    tangential: Axis = Axis()
    stamp: str = ""  # "header" or "log"; "" = the robot's
    estimated: bool = False  # force only: a wrench estimated from joint torques (offset and drift compensated)


@dataclass(frozen=True)
class RobotProfile:
    """One robot of a profile (a bag may hold several)."""

    name: str = ""
    session: str = ""
    stamp: str = "header"
    object: str = ""
    force: StreamMap = StreamMap()
    position: StreamMap = StreamMap()
    trials: str = ""  # topic of the String trial events; "" = none
    trials_mode: str = "topic"  # "topic" or "auto"
    ground_truth: str = ""  # topic of String ground truth (FORMAT.md's JSON); "" = none
    extra: dict[str, Any] = field(default_factory=dict, compare=False)

    def stamp_of(self, s: StreamMap) -> str:
        return s.stamp or self.stamp


def _bad(key: str, expected: str, got: Any) -> UserError:
    return UserError(f"robot profile: {key} must be {expected}; got {got!r}")


def _unknown(table: dict[str, Any], known: set[str], where: str) -> None:
    extra = sorted(set(table) - known)
    if extra:
        raise UserError(f"robot profile: unknown key {where + extra[0]!r} (known: {', '.join(sorted(known))})")


def _str(t: dict[str, Any], k: str, where: str, default: str = "", choices: tuple[str, ...] = ()) -> str:
    v = t.get(k, default)
    if not isinstance(v, str) or (choices and v not in choices):
        raise _bad(where + k, "one of " + ", ".join(repr(c) for c in choices) if choices else "a string", v)
    return v


def _axis(t: Any, where: str) -> Axis:
    if not isinstance(t, dict):
        raise _bad(where.rstrip("."), "a table (field, joint, sign, scale)", t)
    _unknown(t, _AXIS_KEYS, where)
    sign = t.get("sign", 1)
    if sign not in (1, -1):
        raise _bad(where + "sign", "1 or -1", sign)
    scale = t.get("scale", 1.0)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)):
        raise _bad(where + "scale", "a number", scale)
    if scale == 0:
        raise _bad(where + "scale", "a non-zero number", scale)
    return Axis(_str(t, "field", where), _str(t, "joint", where), float(sign), float(scale))


def _stream(t: Any, where: str) -> StreamMap:
    if not isinstance(t, dict):
        raise _bad(where.rstrip("."), "a table", t)
    _unknown(t, _STREAM_KEYS, where)
    mounting = _str(t, "mounting", where, "", ("", "upright", "upside_down"))
    normal = _axis(t.get("normal", {}), where + "normal.")
    tangential = _axis(t.get("tangential", {}), where + "tangential.")
    if mounting == "upside_down":  # rotated 180 degrees about the tangential (x) axis: z -> -z
        normal = replace(normal, sign=-normal.sign)
    est = t.get("estimated", False)
    if not isinstance(est, bool):
        raise _bad(where + "estimated", "true or false", est)
    if est and where.endswith("position."):
        raise _bad(where + "estimated", "left out (only the force can be estimated)", est)
    typ = _str(t, "type", where)
    if typ and _MSGTYPE.match(typ) is None:  # else no topic ever matches it, and nothing says why
        raise _bad(where + "type", "a ROS message type, 'package/msg/Name' (ROS 1 bags' types too, as rosbags "
                   "names them: 'geometry_msgs/msg/WrenchStamped')", typ)
    return StreamMap(_str(t, "topic", where), typ, normal, tangential,
                     _str(t, "stamp", where, "", ("", "header", "log")), est)


def _robot(t: dict[str, Any], where: str, name: str) -> RobotProfile:
    _unknown(t, _ROBOT_KEYS, where)
    trials = t.get("trials", {})
    if not isinstance(trials, dict):
        raise _bad(where + "trials", "a table (topic, mode)", trials)
    _unknown(trials, _TRIAL_KEYS, where + "trials.")
    return RobotProfile(
        name=_str(t, "name", where, name),
        session=_str(t, "session", where),
        stamp=_str(t, "stamp", where, "header", ("header", "log")),
        object=_str(t, "object", where),
        force=_stream(t.get("force", {}), where + "force."),
        position=_stream(t.get("position", {}), where + "position."),
        trials=_str(trials, "topic", where + "trials."),
        trials_mode=_str(trials, "mode", where + "trials.", "topic", ("topic", "auto")),
        ground_truth=_str(trials, "ground_truth", where + "trials."),
    )


def parse_profile(table: dict[str, Any]) -> list[RobotProfile]:
    """The robots of a profile table: the top level is one robot, or ``[robots.NAME]`` tables."""
    if not isinstance(table, dict):
        raise _bad("(top level)", "a table", table)
    if "robots" in table:
        robots = table["robots"]
        if set(table) - {"robots"}:
            raise UserError("robot profile: with [robots.NAME] tables, put every key inside them "
                            f"(found {', '.join(sorted(set(table) - {'robots'}))} at the top level)")
        if not isinstance(robots, dict) or not robots or not all(isinstance(v, dict) for v in robots.values()):
            raise _bad("robots", "a table of robot tables ([robots.NAME])", robots)
        return [_robot(v, f"robots.{k}.", k) for k, v in robots.items()]
    return [_robot(table, "", "")]


def _pick(kind: str, s: StreamMap, topics: dict[str, str], taken: set[str]) -> StreamMap:
    if s.topic:
        if topics and s.topic not in topics:
            raise UserError(f"robot profile: {kind}.topic {s.topic!r} is not in the bag "
                            f"(topics: {', '.join(sorted(topics)) or 'none'})")
        typ = s.type or topics.get(s.topic, "")
    else:
        typ = s.type or DEFAULT_TYPE[kind]
        cands = sorted(t for t, ty in topics.items() if ty == typ and t not in taken)
        if not cands:
            raise UserError(f"no {typ} topic for {kind} in the bag (topics: "
                            + ", ".join(f"{t} [{ty}]" for t, ty in sorted(topics.items())) +
                            f"); name it in a robot profile ({kind}.topic, {kind}.type)")
        if len(cands) > 1:
            raise UserError(f"{len(cands)} {typ} topics could be the {kind}: {', '.join(cands)}; "
                            f"choose one in a robot profile ({kind}.topic = ...)")
        s = replace(s, topic=cands[0])
    if typ not in topics.values() and topics and s.topic in topics:
        typ = topics[s.topic]
    defaults = DEFAULT_FIELDS.get(typ)
    axes = {}
    for ax in ("normal", "tangential"):
        a: Axis = getattr(s, ax)
        if typ == JOINTS and not a.joint:
            raise UserError(f"robot profile: {kind}.{ax}.joint is needed: {s.topic} is a {JOINTS}")
        if not a.field:
            if defaults is None:
                raise UserError(f"robot profile: {kind}.{ax}.field is needed: {s.topic} is a {typ or 'message'} "
                                "with no default field")
            a = replace(a, field=defaults[0 if ax == "normal" else 1])
        axes[ax] = a
    return replace(s, type=typ, **axes)


def resolve_profile(robots: list[RobotProfile], topics: dict[str, str]) -> list[RobotProfile]:
    """Fill in each robot's topics and fields from ``topics`` (topic -> message type)."""
    out = []
    taken: set[str] = set()
    several = len(robots) > 1
    for r in robots:
        if several and (not r.force.topic or not r.position.topic):
            raise UserError(f"robot profile: robot {r.name!r}: with several robots each names its force.topic "
                            "and position.topic")
        force = _pick("force", r.force, topics, taken)
        position = _pick("position", r.position, topics, taken | {force.topic})
        taken |= {force.topic, position.topic}
        trials = r.trials
        strings = sorted(t for t, ty in topics.items() if ty == STRING)
        if several:  # each robot's own: the String topics in its force topic's namespace
            ns = "/" + force.topic.strip("/").split("/")[0] + "/"
            strings = [t for t in strings if t.startswith(ns)]
        truth = r.ground_truth
        if not truth:
            named_truth = [t for t in strings if t.rsplit("/", 1)[-1] == "ground_truth"]
            truth = named_truth[0] if len(named_truth) == 1 else ""
        elif topics and truth not in topics:
            raise UserError(f"robot profile: trials.ground_truth {truth!r} is not in the bag")
        strings = [t for t in strings if t != truth]
        if r.trials_mode == "auto":
            trials = ""
        elif not trials:
            named = [t for t in strings if "trial" in t.rsplit("/", 1)[-1]]
            if len(strings) == 1:
                trials = strings[0]
            elif len(named) == 1:
                trials = named[0]
            elif strings:
                raise UserError(f"{len(strings)} {STRING} topics could carry the trial events"
                                f"{' of robot ' + repr(r.name) if several else ''}: {', '.join(strings)}; "
                                "choose one in a robot profile (trials.topic = ...) "
                                "or find trials from the signals (trials.mode = \"auto\")")
        elif topics and trials not in topics:
            raise UserError(f"robot profile: trials.topic {trials!r} is not in the bag")
        out.append(replace(r, force=force, position=position, trials=trials, ground_truth=truth))
    return out
