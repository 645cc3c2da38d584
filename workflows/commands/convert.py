"""``streamosr convert IN OUT``: a ROS 2 bag to a recording of ours, or a recording to a ROS 2 bag.

- **bag -> recording** (``OUT.mcap``): the bag's force, position and trial topics, mapped by the
  robot profile (``--profile``; ``docs/ROS2.md``), become the recording format of
  ``recordings/FORMAT.md``; with no trial topic (or ``--trials auto``) the trials are found
  from the signals (``trial-finder``; ``--labels`` names their objects). One robot per
  recording (``--robot NAME`` for a profile with several).
- **recording -> bag** (``OUT`` a new folder): a rosbag2 bag written with rosbags' Writer (MCAP
  storage, CDR), one message per sample: ``/haptics/force`` as ``geometry_msgs/msg/WrenchStamped``
  (normal = force.z, tangential = force.x), ``/haptics/position`` as
  ``geometry_msgs/msg/PoseStamped`` (position.z / position.x), stamped in the header;
  ``/haptics/trial`` and ``/haptics/ground_truth`` as ``std_msgs/msg/String`` with the JSON.
  ``ros2 bag play``, rosbags and Foxglove read it, and ``streamosr estimate`` reads it back with
  no profile. The command stream has no standard message: it is left out (counted).
- **--repair BAG OUT**: a bag the recorder did not finish (cut by a crash: an MCAP file without
  summary or index, a ``.db3`` with its ``-wal`` or ``-journal`` beside it or cut short, a ROS 1
  ``.bag.active`` without index; often no ``metadata.yaml``) or a damaged one, rewritten in its own
  storage as a finished bag (rosbag2 MCAP or sqlite3 with ``metadata.yaml``, or an indexed ROS 1
  ``.bag``, by rosbags' writers) from every complete message it holds, so ROS tools open it again.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from streamosr.cli import add_command, add_common, emit_json
from streamosr.errors import UserError
from streamosr_haptics.workflows.ros2_input import add_bag_arguments

__all__ = ["add_parser", "bag_to_recording", "recording_to_bag"]

WRENCH = "geometry_msgs/msg/WrenchStamped"
POSE = "geometry_msgs/msg/PoseStamped"
STRING = "std_msgs/msg/String"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "convert",
                    "convert a ROS 2 bag to a recording, or a recording to a ROS 2 bag", __doc__)
    p.add_argument("input", metavar="IN", help="a bag (ROS 2: folder, metadata.yaml, .mcap or .db3; ROS 1: .bag) or a recording (.mcap)")
    p.add_argument("output", metavar="OUT", help="a recording (.mcap) for a bag; a new bag folder for a recording")
    p.add_argument("--robot", default="", help="which robot of a profile with several")
    p.add_argument("--repair", action="store_true",
                   help="IN is an unfinished or damaged bag: write a finished bag OUT (a new folder; a .bag "
                   "for a ROS 1 bag) of the same storage from every complete message it holds")
    add_bag_arguments(p)
    add_common(p)
    p.set_defaults(func=_cmd)


# -- bag -> recording ---------------------------------------------------------------------
def _recording_writer(f: Any, session: str, robot: str) -> tuple[Any, dict[str, int]]:
    from mcap.writer import CompressionType, Writer

    # deferred: the CLI imports every command module to build its parser
    from streamosr import __version__
    from streamosr_haptics.operators.codec import SCHEMA_TEXT, SCHEMAS, TOPICS

    w = Writer(f, compression=CompressionType.ZSTD, enable_crcs=True, enable_data_crcs=True)
    w.start(profile="", library=f"streamosr {__version__} convert")
    ch = {}
    for kind in ("force", "position", "trial", "ground_truth"):
        enc, senc = ("json", "jsonschema") if kind in ("trial", "ground_truth") else ("cdr", "ros2msg")
        sid = w.register_schema(SCHEMAS[kind], senc, SCHEMA_TEXT[kind].encode())
        ch[TOPICS[kind]] = w.register_channel(TOPICS[kind], enc, sid)
    w.add_metadata("streamosr", {"format": "streamosr-recording", "format_version": "1", "robot": robot,
                                 "sample_rate_hz": "1000", "units": "force=N,position=m,time=ns",
                                 "software": f"streamosr {__version__} convert", "session": session})
    return w, ch


def bag_to_recording(bags: list[str], out: str, *, profile: str | None = None, robot: str = "",
                     trials: str | None = None, labels: str | None = None) -> dict[str, Any]:
    """Convert ROS 2 bags to one recording; returns counts."""
    # deferred: the CLI imports every command module to build its parser
    from streamosr.io.rosbag.source import RosbagSource, resolve
    from streamosr.message import Message
    from streamosr_haptics.operators.ros2_haptics import Ros2HapticsOperator
    from streamosr_haptics.operators.ros2_profile import parse_profile, resolve_profile
    from streamosr_haptics.workflows.ros2_input import load_intervals, load_profile, require_markers

    table = load_profile(profile)
    topics: dict[str, str] = {}
    for b in bags:
        topics.update(resolve(b).topics)
    try:
        robots = resolve_profile(parse_profile(table), topics)
    except UserError as exc:
        raise UserError(f"{profile + ': ' if profile else ''}{exc}") from None
    if len(robots) > 1 and not robot:
        raise UserError(f"the profile has {len(robots)} robots ({', '.join(r.name for r in robots)}): "
                        "a recording holds one, choose it with --robot NAME")
    chosen = next((r for r in robots if r.name == robot), None) if robot else robots[0]
    if chosen is None:
        raise UserError(f"--robot {robot}: not in the profile (robots: {', '.join(r.name for r in robots)})")
    require_markers([chosen], trials)
    auto = trials == "auto" or not chosen.trials
    session = chosen.session or Path(bags[0]).name
    find: dict[str, Any] = {"session": session}
    if labels:
        find["intervals"] = load_intervals(labels)
    adapt = Ros2HapticsOperator(profile=table, robot=robot if len(robots) > 1 else "", topics=topics,
                        trials="auto" if trials == "auto" else "profile", find_trials=find)
    counts = {"force": 0, "position": 0, "trial": 0, "ground_truth": 0}
    t0 = time.perf_counter()
    with open(out, "wb") as f:
        w, ch = _recording_writer(f, session, chosen.name or "ros2")
        seq = dict.fromkeys(ch, 0)

        def write(m: Message) -> None:
            cid = ch.get(m.topic)
            if cid is None:
                return
            w.add_message(cid, log_time=m.log_time, data=bytes(m.payload.data), publish_time=m.log_time,
                          sequence=seq[m.topic])
            seq[m.topic] += 1
            counts[m.topic.rsplit("/", 1)[-1]] += 1

        src = RosbagSource(paths=list(bags))
        try:
            for chunk in src.chunks():
                adapt.process_batch(chunk, write)
            adapt.flush(write)
        finally:
            w.finish()
    return {"input": list(bags), "output": out, "direction": "bag -> recording", "robot": chosen.name,
            "trials": "auto" if auto else chosen.trials, "messages": counts,
            "samples": dict(adapt.stats()["samples_out"]), "wall_s": time.perf_counter() - t0}


# -- recording -> bag -----------------------------------------------------------------------
def _templates(ts: Any) -> dict[str, tuple[np.ndarray, int]]:
    """CDR bytes of one WrenchStamped / PoseStamped (rosbags' serialisation) and their value offset."""
    T = ts.types
    hdr = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](0, 0), "haptic_sensor")
    v = T["geometry_msgs/msg/Vector3"]
    w = ts.serialize_cdr(T[WRENCH](hdr, T["geometry_msgs/msg/Wrench"](v(0.0, 0.0, 0.0), v(0.0, 0.0, 0.0))), WRENCH)
    p = ts.serialize_cdr(T[POSE](hdr, T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](0.0, 0.0, 0.0),
                                                                  T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0))), POSE)
    return {WRENCH: (np.frombuffer(w, np.uint8), len(w) - 48), POSE: (np.frombuffer(p, np.uint8), len(p) - 56)}


def _stamped(tmpl: tuple[np.ndarray, int], t: np.ndarray, x: np.ndarray, z: np.ndarray) -> list[bytes]:
    """One message per sample from the template: stamp, then x and z of the first vector."""
    rec, body = tmpl
    n = t.size
    arr = np.tile(rec, (n, 1))
    arr[:, 4:8] = (t // 1_000_000_000).astype("<i4").view(np.uint8).reshape(n, 4)
    arr[:, 8:12] = (t % 1_000_000_000).astype("<u4").view(np.uint8).reshape(n, 4)
    arr[:, body:body + 8] = np.asarray(x, "<f8").view(np.uint8).reshape(n, 8)
    arr[:, body + 16:body + 24] = np.asarray(z, "<f8").view(np.uint8).reshape(n, 8)
    return [r.tobytes() for r in arr]


def recording_to_bag(recordings: list[str], out: str) -> dict[str, Any]:
    """Convert recordings of ours to one ROS 2 bag folder ``out``; returns counts."""
    from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

    # deferred: the CLI imports every command module to build its parser
    from streamosr.io.mcap.source import McapSource
    from streamosr.io.rosbag.cdr import typestore_for
    from streamosr_haptics.operators.codec import (
        CHANNELS,
        SCHEMAS,
        TOPICS,
        decode_batch,
        decode_json,
    )

    if Path(out).exists():
        raise UserError(f"{out}: exists already; a ROS 2 bag is written to a new folder")
    ts = typestore_for(WRENCH)
    tm = _templates(ts)
    kind_of = {v: k for k, v in SCHEMAS.items()}
    counts = {"force": 0, "position": 0, "trial": 0, "ground_truth": 0, "skipped": 0}
    pend: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {"force": [], "position": []}
    last = {"force": -1, "position": -1}
    events: list[tuple[int, str, bytes]] = []
    t0 = time.perf_counter()
    try:
        w = Writer(Path(out), version=9, storage_plugin=StoragePlugin.MCAP)
        w.open()
    except WriterError as exc:
        raise UserError(f"{out}: cannot write a bag ({exc})") from None
    try:
        conns = {"force": w.add_connection(TOPICS["force"], WRENCH, typestore=ts),
                 "position": w.add_connection(TOPICS["position"], POSE, typestore=ts),
                 "trial": w.add_connection(TOPICS["trial"], STRING, typestore=ts),
                 "ground_truth": w.add_connection(TOPICS["ground_truth"], STRING, typestore=ts)}
        S = ts.types[STRING]

        def drain(upto: int) -> None:
            out_t, out_k, out_d = [], [], []
            for kind in ("force", "position"):
                if not pend[kind]:
                    continue
                t = np.concatenate([p[0] for p in pend[kind]])
                a = np.concatenate([p[1] for p in pend[kind]])
                b = np.concatenate([p[2] for p in pend[kind]])
                n = int(np.searchsorted(t, upto, side="right"))
                pend[kind] = [(t[n:], a[n:], b[n:])] if n < t.size else []
                if n:
                    out_t.append(t[:n])
                    out_k.extend([kind] * n)
                    out_d.extend(_stamped(tm[WRENCH if kind == "force" else POSE], t[:n], b[:n], a[:n]))
                    counts[kind] += n
            keep = []
            for e in events:
                if e[0] <= upto:
                    out_t.append(np.array([e[0]], np.int64))
                    out_k.append(e[1])
                    out_d.append(e[2])
                    counts[e[1]] += 1
                else:
                    keep.append(e)
            events[:] = keep
            if not out_t:
                return
            stamps = np.concatenate(out_t)
            for i in np.argsort(stamps, kind="stable").tolist():
                w.write(conns[out_k[i]], int(stamps[i]), out_d[i])

        src = McapSource(paths=list(recordings))
        for chunk in src.chunks():
            for m in chunk:
                kind = kind_of.get(getattr(m.payload, "schema_name", ""))
                if kind in ("force", "position"):
                    t, ch = decode_batch(m.payload.data, len(CHANNELS[kind]))
                    pend[kind].append((np.array(t, np.int64), np.array(ch[0], np.float64), np.array(ch[1], np.float64)))
                    if t.size:
                        last[kind] = int(t[-1])
                elif kind in ("trial", "ground_truth"):
                    text = bytes(m.payload.data).decode("utf-8", errors="replace")
                    try:
                        stamp = int(decode_json(m.payload.data).get("stamp_ns", m.log_time))
                    except ValueError:
                        stamp = m.log_time
                    events.append((stamp, kind, ts.serialize_cdr(S(text), STRING)))
                else:
                    counts["skipped"] += 1
            drain(min(last.values()))
        drain(2**63 - 1)
    finally:
        w.close()
    return {"input": list(recordings), "output": out, "direction": "recording -> bag",
            "messages": counts, "wall_s": time.perf_counter() - t0}


def _cmd(args: argparse.Namespace) -> int:
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.inputs import resolve_inputs

    if args.repair:
        return _repair(args)
    if resolve_inputs([args.input]).bags is not None:
        if not args.output.endswith(".mcap"):
            raise UserError(f"{args.output}: a bag converts to a recording: give an output ending in .mcap")
        s = bag_to_recording([args.input], args.output, profile=args.profile, robot=args.robot,
                             trials=args.trials, labels=args.labels)
    else:
        if args.profile or args.trials or args.labels:
            raise UserError("--profile, --trials and --labels are for a ROS 2 bag input; the input is a recording")
        s = recording_to_bag([args.input], args.output)
    if args.json:
        emit_json(s)
    else:
        print(f"{s['output']}: {s['direction']}, " + ", ".join(f"{v:,} {k}" for k, v in s["messages"].items())
              + f" messages in {s['wall_s']:.1f} s", file=sys.stdout)
    return 0


def _repair(args: argparse.Namespace) -> int:
    # deferred: rosbags' writer is loaded only for a repair
    from streamosr.io.rosbag.repair import repair

    s = repair(args.input, args.output)
    if args.json:
        emit_json(s)
        return 0
    print(f"{s['out']}: a finished bag ({s['written']}) of {s['messages']:,} messages "
          f"({len(s['topics'])} topics) from {s['bag']}")
    for line in s["damage"]:
        print(f"  the input: {line}")
    return 0
