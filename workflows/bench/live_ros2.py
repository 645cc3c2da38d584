"""``streamosr bench live --ros2``: ROS 2 robots on rmw_zenoh, one message per sample, against a plain subscriber.

The set-up of ``bench live`` (a router in this process, the worker ``streamosr live
--rmw-zenoh`` in its own process at the current priority, the robots in a publisher process,
all on loopback), but each robot is a ROS 2 driver on rmw_zenoh, as ROS 2 drivers publish:
``geometry_msgs/WrenchStamped`` on ``/<robot>/ft_sensor/wrench`` and ``geometry_msgs/PoseStamped``
on ``/<robot>/tcp_pose``, **one message per sample at 1 kHz each** (CDR, rmw_zenoh's keys,
liveliness tokens and attachments: :mod:`streamosr.io.rmw_zenoh.layout`), and the trial events
as ``std_msgs/String`` on ``/<robot>/trial_events``. The session is ``bench live``'s, robots
staggered the same way. For N in a ramp:

- the worker: **sustained** when there is zero loss (every trial back once, valid, with every
  sample; no gap counted), the publisher kept its schedule, and the worker's last trial end
  came at most ``MAX_BEHIND_MS`` after the last put (a worker that cannot keep up falls ever
  further behind); its CPU per robot-second, and the p99 latency from a wrench message's
  publication to the running estimate computed from it (``bench live``'s rule; reported, not
  judged: a ROS 2 robot's samples wait for the source's watermark, ``reorder_ms``);
- the **plain subscriber**, the same publication again: a zenoh-python subscriber of the
  domain with an empty callback, in its own process, the least any Python consumer of these
  messages pays (``plain_cpu_per_robot_s``; ``plain.received`` says it got every message).
  ``ratio_to_plain`` is the worker's CPU per robot over it.

``--json`` gives ``{"robots_sustained": N, "cpu_per_robot_core": ..., "ratio_to_plain": ..., "ramp": [...]}``
(the headline figures at the largest sustained step).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np

from streamosr.io.rmw_zenoh.layout import expected_type_hash, publisher_token, topic_key
from streamosr.io.zenoh.config import listening_locators, open_session
from streamosr_haptics.operators.codec import decode_batch
from streamosr_haptics.workflows.bench.live import (
    _start_worker,
    _step,
    _stop_workers,
    expected_session,
)
from streamosr_haptics.workflows.live.sim_robot import session_messages

__all__ = ["bench_live_ros2", "ros2_messages"]

WRENCH = "geometry_msgs/msg/WrenchStamped"
POSE = "geometry_msgs/msg/PoseStamped"
STRING = "std_msgs/msg/String"
#: the ROS domain the benchmark's robots and worker use (apart from a lab's default 0)
DOMAIN = 77
#: the ramp of robots (``--quick``: the first two)
RAMP = (1, 2, 4, 8, 12, 16)
#: sustained: zero loss, the publisher on its schedule, and the worker's last trial end at most
#: MAX_BEHIND_MS after the last put (a worker that cannot keep up falls ever further behind)
MAX_LATE_MS, MAX_BEHIND_MS = 50.0, 1000.0


def _topics(robot: str) -> dict[str, str]:
    return {f"/{robot}/ft_sensor/wrench": WRENCH, f"/{robot}/tcp_pose": POSE, f"/{robot}/trial_events": STRING}


def _template(msgtype: str, frame: str) -> tuple[np.ndarray, int]:
    """A message's CDR bytes (stamp 0, values 0) from rosbags, and where its doubles start."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    header = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](0, 0), frame)
    if msgtype == WRENCH:
        v = T["geometry_msgs/msg/Vector3"]
        msg = T[WRENCH](header, T["geometry_msgs/msg/Wrench"](v(0.0, 0.0, 0.0), v(0.0, 0.0, 0.0)))
        doubles = 6
    else:
        msg = T[POSE](header, T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](0.0, 0.0, 0.0),
                                                          T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0)))
        doubles = 7
    raw = np.frombuffer(ts.serialize_cdr(msg, msgtype), np.uint8).copy()
    return raw, raw.size - 8 * doubles


def _stamped(msgtype: str, frame: str, stamps: np.ndarray, x: np.ndarray, z: np.ndarray) -> list[bytes]:
    """One CDR message per sample: header stamp, then x (force.x / position.x: tangential) and
    z (force.z / position.z: normal), as :mod:`tests.ros2.bagmaker` lays a robot out."""
    tmpl, body = _template(msgtype, frame)
    n = stamps.size
    arr = np.tile(tmpl, (n, 1))
    arr[:, 4:8] = (stamps // 1_000_000_000).astype("<i4").view(np.uint8).reshape(n, 4)
    arr[:, 8:12] = (stamps % 1_000_000_000).astype("<u4").view(np.uint8).reshape(n, 4)
    arr[:, body:body + 8] = x.astype("<f8").view(np.uint8).reshape(n, 8)
    arr[:, body + 16:body + 24] = z.astype("<f8").view(np.uint8).reshape(n, 8)
    return [r.tobytes() for r in arr]


#: the header stamps of the benchmark's messages start here (the publisher puts them on its own clock)
T0 = 1_800_000_000_000_000_000
_SESSION: tuple[list[tuple[int, dict[str, Any]]], dict[str, np.ndarray]] | None = None


def _session() -> tuple[list[tuple[int, dict[str, Any]]], dict[str, np.ndarray]]:
    """``bench live``'s session from 0 ns: its trial events, and per sensor (stamp, tangential, normal)."""
    global _SESSION
    if _SESSION is None:
        events: list[tuple[int, dict[str, Any]]] = []
        cols: dict[str, list[np.ndarray]] = {"force": [], "position": []}
        for kind, log_time, data in session_messages(1, 1, 0, start_ns=0, short=True, session="bench"):
            if kind == "trial":
                events.append((log_time, json.loads(data)))
            elif kind in cols:
                t, (vn, vt) = decode_batch(data, 2)
                cols[kind].append(np.stack([t.astype(np.float64), vt, vn]))
        _SESSION = events, {k: np.concatenate(v, axis=1) for k, v in cols.items()}
    return _SESSION


def ros2_messages(robot: str, start_ns: int) -> list[tuple[int, str, bytes]]:
    """``(stamp, topic, CDR)`` of ``bench live``'s session from ``start_ns`` as a ROS 2 driver
    publishes it, by stamp: a WrenchStamped and a PoseStamped per sample, each trial event (its
    JSON) as a String.

    >>> from rosbags.typesys import Stores, get_typestore
    >>> msgs = ros2_messages("r0", 1_000_000_000)
    >>> stamp, topic, data = next(m for m in msgs if m[1] == "/r0/ft_sensor/wrench")
    >>> w = get_typestore(Stores.ROS2_HUMBLE).deserialize_cdr(data, WRENCH)
    >>> w.header.stamp.sec * 10**9 + w.header.stamp.nanosec == stamp, w.header.frame_id
    (True, 'ft_sensor')
    """
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    events, cols = _session()
    out: list[tuple[int, str, bytes]] = []
    for stamp, doc in events:
        doc = {**doc, "stamp_ns": doc["stamp_ns"] + start_ns} if "stamp_ns" in doc else doc
        text = json.dumps(doc, separators=(",", ":"))
        out.append((stamp + start_ns, f"/{robot}/trial_events", bytes(ts.serialize_cdr(ts.types[STRING](text), STRING))))
    for kind, msgtype, topic, frame in (("force", WRENCH, "ft_sensor/wrench", "ft_sensor"),
                                        ("position", POSE, "tcp_pose", "base")):
        c = cols[kind]
        stamps = c[0].astype(np.int64) + start_ns
        out += zip(stamps.tolist(), [f"/{robot}/{topic}"] * stamps.size, _stamped(msgtype, frame, stamps, c[1], c[2]))
    out.sort(key=lambda m: m[0])
    return out


def _attachments(seqs: np.ndarray, stamps: np.ndarray, gid: bytes) -> list[bytes]:
    """rmw_zenoh's attachments (:func:`~streamosr.io.rmw_zenoh.layout.encode_attachment`'s layout:
    int64 sequence number, int64 source timestamp, the gid's length byte and the gid), made at once
    (the publisher writes the time of each put over the source timestamps, ``stamps``)."""
    n = seqs.size
    arr = np.empty((n, 33), np.uint8)
    arr[:, 0:8] = seqs.astype("<i8").view(np.uint8).reshape(n, 8)
    arr[:, 8:16] = stamps.astype("<i8").view(np.uint8).reshape(n, 8)
    arr[:, 16] = 16
    arr[:, 17:] = np.frombuffer(gid, np.uint8)
    return [r.tobytes() for r in arr]


def _publisher(ep: str, robots: list[str], conn: Any, lead_s: float, stagger_s: float, spread: bool = True,
               domain: int = DOMAIN) -> None:
    """Publisher process (``bench live``'s contract, :func:`~.live._step`): ``robots`` as ROS 2
    drivers on rmw_zenoh, robot ``i`` of ``N`` starting ``i * stagger_s / N`` later (plus
    ``i / N`` ms with ``spread``); a message stamped ``T0 + t`` is put at ``start + t``."""
    import zenoh

    n_r = len(robots)
    session = open_session(mode="client", connect=[ep], listen=[])
    zid = str(session.zid())
    tokens, all_pubs = [], []
    plan: list[tuple[int, int, Any, bytes, bytes, bool]] = []  # (stamp, robot, publisher, CDR, attachment, force)
    for i, robot in enumerate(robots):
        offset = int(i * stagger_s * 1e9) // n_r + (i * 1_000_000 // n_r if spread else 0)
        msgs = ros2_messages(robot, T0 + offset)
        stamps = np.array([m[0] for m in msgs], np.int64)
        for e, (topic, msgtype) in enumerate(_topics(robot).items()):
            h = expected_type_hash(msgtype)
            tok = publisher_token(domain, zid, i, 10 + e, f"/{robot}", "driver", topic, msgtype, h)
            pub = session.declare_publisher(topic_key(domain, topic, msgtype, h),
                                            congestion_control=zenoh.CongestionControl.BLOCK,
                                            reliability=zenoh.Reliability.RELIABLE)
            tokens.append(session.liveliness().declare_token(tok))
            all_pubs.append(pub)
            gid = hashlib.blake2b(tok.encode(), digest_size=16).digest()  # rmw_zenoh: a hash of the token
            idx = np.array([k for k, m in enumerate(msgs) if m[1] == topic], np.int64)
            atts = _attachments(np.arange(1, idx.size + 1), stamps[idx], gid)
            force = msgtype == WRENCH
            plan += [(int(stamps[k]), i, pub, msgs[k][2], a, force) for k, a in zip(idx.tolist(), atts)]
    plan.sort(key=lambda p: (p[0], p[1]))
    deadline = time.monotonic() + 30
    for p in all_pubs:
        while not p.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
    start = time.time_ns() + int(lead_s * 1e9)
    force_pub: dict[str, list[tuple[int, int]]] = {r: [] for r in robots}
    late = 0
    cpu0 = time.process_time()
    for stamp, i, pub, data, att, force in plan:
        due = start + stamp - T0
        now = time.time_ns()
        if due > now + 100_000:
            time.sleep((due - now) / 1e9)
        elif now - due > late:
            late = now - due
        # the source timestamp is the time of the put, as rmw_zenoh's publisher stamps it (the
        # worker's transport stage runs from it)
        pub.put(data, attachment=b"".join((att[:8], time.time_ns().to_bytes(8, "little"), att[16:])))
        if force:
            force_pub[robots[i]].append((stamp, time.time_ns()))
    cpu = time.process_time() - cpu0
    end_ns = time.time_ns()
    time.sleep(0.3)  # the last puts leave before the tokens go
    for t in tokens:
        t.undeclare()
    for p in all_pubs:
        p.undeclare()
    session.close()
    conn.send({"cpu_s": cpu, "start": start, "end_ns": end_ns, "late_ms": late / 1e6, "messages": len(plan),
               "force_pub": {r: np.array(v, np.int64).reshape(-1, 2) for r, v in force_pub.items()}})
    conn.close()


def plain_subscriber(ep: str, domain: int = DOMAIN) -> None:
    """The floor (its own process): one zenoh-python subscriber of every topic of ``domain``, an
    empty callback (it only counts); prints the count when stdin closes."""
    got = [0]

    def cb(_sample: Any) -> None:
        got[0] += 1

    session = open_session(mode="client", connect=[ep], listen=[])
    sub = session.declare_subscriber(f"{int(domain)}/**", cb)
    print("ready", flush=True)
    sys.stdin.read()
    sub.undeclare()
    session.close()
    print(json.dumps({"received": got[0]}), flush=True)


def _plain_step(ep: str, session: Any, n: int, robots: list[str], expect: dict[str, int],
                session_s: float) -> dict[str, Any]:
    proc = subprocess.Popen([sys.executable, "-m", __name__, ep, str(DOMAIN)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        r = _step(ep, session, n, "plain", expect, [proc.pid], session_s, robots=robots, floor=True,
                  publisher=_publisher)
        out, _ = proc.communicate("", timeout=30)
        received = json.loads(out.strip().splitlines()[-1])["received"]
    finally:
        if proc.poll() is None:
            proc.kill()
    return {"cpu_per_robot_s": r.get("worker_cpu_per_robot_s"), "received": received,
            "published": r.get("messages"), "machine": r.get("machine")}


def bench_live_ros2(args: argparse.Namespace) -> dict[str, Any]:
    """The ramp of ROS 2 robots on one worker, each step beside the plain subscriber; see the module
    documentation."""
    # deferred: simulator.truth loads numba (~0.1 s); the publishers this spawns import this module
    from streamosr_haptics.simulator.truth import true_features, write_features_csv

    quick = bool(getattr(args, "quick", False))
    ramp = list(RAMP[:2] if quick else RAMP)
    expect, session_s = expected_session()
    names = {n: [f"b{n}_{i}" for i in range(n)] for n in ramp}
    tmp = tempfile.mkdtemp(prefix="streamosr-bench-ros2-")
    fleet = os.path.join(tmp, "fleet.toml")
    with open(fleet, "w") as f:
        for r in ["warm_0", *(r for v in names.values() for r in v)]:
            f.write(f'[robots.{r}]\nforce.topic = "/{r}/ft_sensor/wrench"\nposition.topic = "/{r}/tcp_pose"\n')
    train = os.path.join(tmp, "train.csv")
    write_features_csv(true_features(20, 5, seed=100), train)
    router = open_session(mode="router", listen=["tcp/127.0.0.1:0"], adminspace=True)
    ep = listening_locators(router)[0]
    session = open_session(mode="client", connect=[ep], listen=[])
    rmw = ["--rmw-zenoh", "--domain", str(DOMAIN), "--profile", fleet]
    workers = [_start_worker(ep, "*", "bench-ros2", train, extra=rmw)]
    steps: list[dict[str, Any]] = []
    try:
        time.sleep(1.0)
        _step(ep, session, 1, "warm", expect, [workers[0].pid], 1.0, robots=["warm_0"], publisher=_publisher)
        for n in ramp:
            r = _step(ep, session, n, f"b{n}", expect, [workers[0].pid], session_s, robots=names[n],
                      publisher=_publisher)
            if "error" in r:  # the publisher failed: nothing measured
                r["sustained"] = False
                steps.append(r)
                break
            r["sustained"] = bool(r.get("lossless") and r["publisher_late_ms"] <= MAX_LATE_MS
                                  and r.get("behind_ms") is not None and r["behind_ms"] <= MAX_BEHIND_MS)
            steps.append(r)
            if not r["sustained"]:
                break
        _stop_workers(workers)
        workers = []
        for r in steps:  # the same publication, a plain subscriber instead of the worker
            if "error" in r:
                continue
            plain = _plain_step(ep, session, r["robots"], names[r["robots"]], expect, session_s)
            r["plain"] = plain
            r["plain_cpu_per_robot_s"] = plain["cpu_per_robot_s"]
            r["ratio_to_plain"] = r["worker_cpu_per_robot_s"] / plain["cpu_per_robot_s"]
    finally:
        _stop_workers(workers)
        session.close()
        router.close()
        shutil.rmtree(tmp, ignore_errors=True)
    ok = [s for s in steps if s["sustained"]]
    best = ok[-1] if ok else (steps[0] if steps else {})
    return {
        "robots_sustained": best["robots"] if ok else 0,
        "cpu_per_robot_core": best.get("worker_cpu_per_robot_s"),
        "plain_cpu_per_robot_core": best.get("plain_cpu_per_robot_s"),
        "ratio_to_plain": best.get("ratio_to_plain"),
        "p50_ms": best.get("p50_ms"),
        "p99_ms": best.get("p99_ms"),
        "messages_per_robot_s": 2000,
        "criteria": {"zero_loss": True, "max_publisher_late_ms": MAX_LATE_MS, "max_behind_ms": MAX_BEHIND_MS},
        "ramp": steps,
        "cpus": os.cpu_count(),
    }


if __name__ == "__main__":  # the plain subscriber's process
    plain_subscriber(sys.argv[1], int(sys.argv[2]))
