"""ROS 2 bags as input of the haptic commands (``inspect``, ``estimate``, ``replay``, ``convert``).

:mod:`streamosr_haptics.workflows.inputs` tells whether the recordings given are ROS 2
bags (a rosbag2 folder, its ``metadata.yaml`` or an ``.mcap`` written by ROS 2); :func:`wire_bag`
rewrites a recording pipeline (``source`` -> ``decode`` -> ...) for them:
``rosbag-source`` -> ``ros2-haptics`` (one per robot of the profile; it finds the
trials from the signals when the robot has no trial topic, or with ``--trials
auto``) -> ``decode`` (one per robot) -> the rest unchanged. See ``docs/ROS2.md``.
"""

from __future__ import annotations

import argparse
import csv
import tomllib
from pathlib import Path
from typing import Any

from streamosr.errors import UserError
from streamosr.io.rosbag.meta import resolve
from streamosr.io.zenoh.keys import check_robot_id
from streamosr.pipeline import Step
from streamosr_haptics.operators.codec import TOPICS

__all__ = ["add_bag_arguments", "bag_has_ground_truth", "estimated_wrench", "load_intervals", "load_profile",
           "spec_params", "wire_bag", "wire_input"]


def add_bag_arguments(p: argparse.ArgumentParser) -> None:
    """``--profile``, ``--trials`` and ``--labels`` for commands that read recordings."""
    p.add_argument("--profile", metavar="ROBOT.toml", help="robot profile for a ROS 2 bag (docs/ROS2.md)")
    p.add_argument("--trials", choices=("markers", "auto"), default=None,
                   help="auto: find trials from the signals even when the recording has trial events; "
                   "markers: only the trial events (a bag without them is an error); default: the events "
                   "when there are, else from the signals")
    p.add_argument("--labels", metavar="INTERVALS.csv",
                   help="object/repetition labels of auto trials: a CSV of start_s,end_s,object[,repetition]")


def bag_has_ground_truth(bags: list[str]) -> bool:
    """Whether a bag has a String topic named ``.../ground_truth`` (as ``convert`` writes it)."""

    return any(t.rsplit("/", 1)[-1] == "ground_truth" and ty == "std_msgs/msg/String"
               for b in bags for t, ty in resolve(b).topics.items())


def load_profile(path: str | None) -> dict[str, Any]:
    """The profile table of a TOML file (``{}`` without one); errors name the file."""
    if not path:
        return {}
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise UserError(f"{path}: robot profile not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: robot profile is not valid TOML ({exc})") from None


def estimated_wrench(table: dict[str, Any], path: str | None = None) -> bool:
    """Whether a profile (a robot profile or a table profile) says the force is a wrench estimated
    from joint torques (``force.estimated = true``); robots of one profile that disagree are an error."""
    # deferred: the profiles' parsers are the haptic operators' (loaded when a command runs)
    from streamosr_haptics.operators.ros2_profile import parse_profile
    from streamosr_haptics.operators.table_profile import is_table_profile, parse_table_profile

    where = f"{path}: " if path else ""
    try:
        if is_table_profile(table):
            return parse_table_profile(table).force.estimated
        flags = {r.name: r.force.estimated for r in parse_profile(table)}
    except UserError as exc:
        raise UserError(f"{where}{exc}") from None
    if len(set(flags.values())) > 1:
        raise UserError(f"{where}robot profile: force.estimated differs between robots "
                        f"({', '.join(f'{k}: {v}' for k, v in flags.items())}); read them in separate runs")
    return any(flags.values())


def spec_params(spec: Any, params: dict[str, Any], estimated: bool) -> dict[str, Any]:
    """``params`` and, when the spec declares it, ``estimated_wrench``; an estimated wrench with a
    spec that has no such parameter (no ``wrench-offset`` step) is an error."""
    # deferred: the CLI imports every command module to build its parser
    from streamosr.pipeline import Pipeline

    if "estimated_wrench" in Pipeline.declared(spec):
        return {**params, "estimated_wrench": estimated}
    if estimated:
        raise UserError(f"{spec}: the profile says the force is estimated (force.estimated = true), but the "
                        "spec has no estimated_wrench parameter (a wrench-offset step before the estimators)")
    return params


def load_intervals(path: str | None) -> list[dict[str, Any]]:
    """Label intervals: CSV with ``start_s``, ``end_s`` (s since the first sample, or ``start_ns``/``end_ns``),
    ``object`` and optionally ``repetition``."""
    if not path:
        return []
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except FileNotFoundError:
        raise UserError(f"{path}: labels file not found") from None
    out = []
    for i, r in enumerate(rows, start=2):
        try:
            if "start_ns" in r:
                d = {"start_ns": int(r["start_ns"]), "end_ns": int(r["end_ns"])}
            else:
                d = {"start_s": float(r["start_s"]), "end_s": float(r["end_s"])}
            d["object"] = str(r.get("object") or "")
            if r.get("repetition"):
                d["repetition"] = int(r["repetition"])
        except (KeyError, TypeError, ValueError) as exc:
            raise UserError(f"{path}, line {i}: expected start_s,end_s (or start_ns,end_ns),object[,repetition]; "
                            f"got {dict(r)} ({exc})") from None
        out.append(d)
    return out


def require_markers(robots: list[Any], trials: str | None) -> None:
    """With ``--trials markers`` a robot without a trial topic is an error."""
    if trials != "markers":
        return
    for r in robots:
        if not r.trials:
            who = f"robot {r.name!r}" if r.name else "the robot"
            raise UserError(f"--trials markers: {who} has no trial topic (std_msgs/msg/String) in the bag; "
                            "name it in the profile (trials.topic) or find trials from the signals (--trials auto)")


def _require_decodable(robots: list[Any], bags: list[str]) -> None:
    """A topic a robot reads whose messages cannot be decoded (a ROS 1 type the bag defines
    incompletely) is an error naming it and why."""

    bad: dict[str, str] = {}
    for b in bags:
        bad.update(resolve(b).undecodable)
    for r in robots:
        for role, topic in (("force", r.force.topic), ("position", r.position.topic), ("trials", r.trials)):
            if topic in bad:
                raise UserError(f"{role} topic {topic!r} cannot be decoded: {bad[topic]}")


def _profile_source(profile: dict[str, Any], path: str | None) -> str:
    return path or "(default profile)"


def wire_bag(p: Any, bags: list[str], *, profile: dict[str, Any] | None = None, profile_path: str | None = None,
             trials: str | None = None, intervals: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """Rewrite pipeline ``p`` (steps ``source`` and ``decode``) to read ROS 2 ``bags``.

    Returns what was chosen per robot (topics, trial mode) for the command's report.
    """
    # deferred: the CLI's parser imports this module; ros2_profile (~3 ms) is for ROS 2 inputs
    from streamosr_haptics.operators.ros2_profile import parse_profile, resolve_profile

    for step in ("source", "decode"):
        if step not in p.steps:
            raise UserError(f"the pipeline needs a step named {step!r} to read a ROS 2 bag")
    topics: dict[str, str] = {}
    for b in bags:
        topics.update(resolve(b).topics)
    table = profile or {}
    try:
        robots = resolve_profile(parse_profile(table), topics)
    except UserError as exc:
        where = f"{profile_path}: " if profile_path else ""
        raise UserError(f"{where}{exc}") from None
    require_markers(robots, trials)
    _require_decodable(robots, bags)
    p.replace("source", "rosbag-source", paths=list(bags))
    decode = p.steps["decode"]
    branches: list[Step] = []
    decodes = []
    chosen = []
    for r in robots:
        tag = f"-{r.name}" if len(robots) > 1 else ""
        prefix = f"/{r.name}" if len(robots) > 1 else ""
        auto = trials == "auto" or not r.trials
        find: dict[str, Any] = {"session": r.session or Path(bags[0]).name}
        if intervals:
            find["intervals"] = intervals
        branches.append(Step(f"adapt{tag}", "ros2-haptics", inputs=["source"], settings={
            "profile": table, "robot": r.name if len(robots) > 1 else "", "topics": topics, "prefix": prefix,
            "trials": "auto" if trials == "auto" else "profile", "find_trials": find}))
        dset = dict(decode.settings)
        if prefix:
            dset["topics"] = {k: prefix + v for k, v in TOPICS.items()}
        branches.append(Step(f"decode{tag}", decode.operator, dset, [f"adapt{tag}"], decode.on_error))
        decodes.append(f"decode{tag}")
        chosen.append({"robot": r.name, "force": r.force.topic, "position": r.position.topic,
                       "trials": "auto" if auto else r.trials})
    p.expand("decode", branches, outputs=decodes)
    return {"profile": _profile_source(table, profile_path), "robots": chosen}


def wire_input(p: Any, bags: list[str] | None, *, profile: str | None = None, trials: str | None = None,
               labels: str | None = None) -> dict[str, Any] | None:
    """What a recording command does with its inputs: bags are wired for ROS 2 (:func:`wire_bag`);
    a recording of ours with ``trials="auto"`` gets a ``trial-finder`` before its decoder."""
    intervals = load_intervals(labels)
    if bags is not None:
        return wire_bag(p, bags, profile=load_profile(profile), profile_path=profile, trials=trials,
                        intervals=intervals)
    if profile:
        raise UserError(f"--profile {profile}: a robot profile is for ROS 2 bags; the inputs are recordings")
    if trials == "auto":
        if "decode" not in p.steps:
            raise UserError("the pipeline needs a step named 'decode' to find trials")
        settings: dict[str, Any] = {"intervals": intervals} if intervals else {}
        p.insert_before("decode", "trials", "trial-finder", **settings)
    return None


# -- live ROS 2 robots over rmw_zenoh ---------------------------------------------------------
def rmw_robot_ids(profile: dict[str, Any], default: str = "ros2") -> list[str]:
    """The robot ids of a profile for ``streamosr live --rmw-zenoh``: each ``[robots.NAME]``, else
    the profile's ``name``, else ``default``."""
    # deferred: the CLI's parser imports this module; ros2_profile (~3 ms) is for ROS 2 inputs
    from streamosr_haptics.operators.ros2_profile import parse_profile

    robots = parse_profile(profile)
    ids = [r.name or default for r in robots]
    for i in ids:
        check_robot_id(i, "robot profile: name")
    return ids


def rmw_route(profile: dict[str, Any], default: str = "ros2") -> Any:
    """``route(topic, msgtype) -> robot id | None`` for an :class:`~streamosr.io.rmw_zenoh.hub.RmwZenohHub`:
    which robot of ``profile`` a discovered publisher's topic may serve (the topics it names, else
    every topic of the types it would choose among, as for a bag; String topics for the trials).

    >>> route = rmw_route({"robots": {"a": {"force": {"topic": "/a/ft"}, "position": {"topic": "/a/pose"}}}})
    >>> route("/a/ft", "geometry_msgs/msg/WrenchStamped"), route("/a/trial", "std_msgs/msg/String"), route("/b/ft", "x")
    ('a', 'a', None)
    """
    # deferred: the CLI's parser imports this module; ros2_profile (~3 ms) is for ROS 2 inputs
    from streamosr_haptics.operators.ros2_profile import DEFAULT_TYPE, STRING, parse_profile

    robots = parse_profile(profile)
    ids = rmw_robot_ids(profile, default)
    several = len(robots) > 1

    def takes(r: Any, topic: str, msgtype: str) -> bool:
        named = {r.force.topic, r.position.topic, r.trials, r.ground_truth} - {""}
        if topic in named:
            return True
        if several:  # each names its force and position topics; its String topics are in its namespace
            ns = "/" + r.force.topic.strip("/").split("/")[0] + "/"
            return msgtype == STRING and topic.startswith(ns) and r.trials_mode != "auto"
        for kind in ("force", "position"):
            s = getattr(r, kind)
            if not s.topic and msgtype == (s.type or DEFAULT_TYPE[kind]):
                return True
        return msgtype == STRING  # trial events or ground truth: the adapter chooses

    def route(topic: str, msgtype: str) -> str | None:
        for rid, r in zip(ids, robots):
            if takes(r, topic, msgtype):
                return rid
        return None

    return route


#: ``ros2-haptics``' ``block_ms`` for a live ROS 2 robot, as long as the source's ``reorder_ms``: a sample
#: waits at most this long for its block (a bag's 500 ms blocks held a live sample a quarter of a second on
#: average); smaller blocks cost CPU (more, smaller batches through the decoder and estimators)
LIVE_BLOCK_MS = 100.0


def wire_rmw(p: Any, profile: dict[str, Any], robot: str, topics: dict[str, str], *,
             trials: str | None = None, domain: int = 0) -> str:
    """Rewrite a live pipeline (steps ``source``, a zenoh source, and ``decode``) for a ROS 2 robot on
    rmw_zenoh: ``rmw-zenoh-source`` -> ``ros2-haptics`` (step ``adapt``, ``robot`` of ``profile``,
    resolved against its discovered ``topics``) -> ``decode``. Returns the adapter's step name."""
    src = next(s for s in p.steps.values() if s.operator == "zenoh-source")
    if "decode" not in p.steps:
        raise UserError("the live pipeline needs a step named 'decode' to read a ROS 2 robot")
    names = rmw_robot_ids(profile)
    kept = {k: v for k, v in src.settings.items() if k not in ("topic_format", "kinds")}
    p.replace(src.name, "rmw-zenoh-source", **{**kept, "domain": domain})
    name = robot if robot in names else names[0]
    # deferred: the CLI's parser imports this module; ros2_profile (~3 ms) is for ROS 2 inputs
    from streamosr_haptics.operators.ros2_profile import parse_profile

    spec = parse_profile(profile)[names.index(name)]
    find: dict[str, Any] = {"session": spec.session or name}
    # this robot's table only: it is resolved against its own topics (other robots may be another worker's)
    own = {"robots": {name: profile["robots"][name]}} if "robots" in profile else profile
    if p.steps["decode"].inputs != [src.name]:
        raise UserError(f"the live pipeline's 'decode' step must read its source {src.name!r} alone to read a "
                        f"ROS 2 robot; it reads {p.steps['decode'].inputs}")
    p.insert_before("decode", "adapt", "ros2-haptics", profile=own, topics=dict(topics),
                    trials="auto" if trials == "auto" else "profile", find_trials=find, block_ms=LIVE_BLOCK_MS)
    return "adapt"
