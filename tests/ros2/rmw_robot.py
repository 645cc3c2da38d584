"""A fake ROS 2 robot on rmw_zenoh, no ROS needed (test data): plain zenoh + rosbags.

Written from ros2/rmw_zenoh ``docs/design.md`` (the 0.2.4+ layout), independently of
streamosr's own rmw_zenoh code: data keys ``<domain>/<topic>/<pkg>::msg::dds_::<Name>_/<RIHS01 hash>``,
a publisher liveliness token ``@ros2_lv/<domain>/<zid>/<node id>/<entity id>/MP/%/<ns>/<node>/
<topic>/<type>/<hash>/<qos>`` per topic, CDR payloads serialised by rosbags, and each put's
attachment (sequence number from 1, source timestamp, gid) serialised by zenoh-ext.
"""

from __future__ import annotations

import hashlib
import time
from typing import Any

import numpy as np
import zenoh
from zenoh.ext import Int64, z_serialize

from tests.ros2.bagmaker import POSE, STRING, TS, WRENCH, _robot, pose, string, wrench


class Collect:
    """A rosbags ``Writer`` stand-in for :func:`tests.ros2.bagmaker._robot`: keeps what it writes."""

    def __init__(self) -> None:
        self.conns: list[tuple[str, str]] = []
        self.messages: list[tuple[str, int, bytes]] = []  # (topic, log time, CDR)

    def add_connection(self, topic: str, msgtype: str, typestore: Any = None) -> tuple[str, str]:
        self.conns.append((topic, msgtype))
        return (topic, msgtype)

    def write(self, conn: tuple[str, str], log_time: int, data: bytes) -> None:
        self.messages.append((conn[0], log_time, bytes(data)))


def bag_messages(trials: list[dict[str, Any]], ns: str = "", **kw: Any) -> Collect:
    """The messages :func:`tests.ros2.bagmaker.write_bag` writes for ``trials``, in its order."""
    c = Collect()
    _robot(c, trials, ns, **kw)
    return c


def sim_messages(robot: str, seed: int, ns: str) -> Collect:
    """A simulated ``--short`` session (1 object, 1 exploration: what ``sim-robot`` publishes) as a ROS 2
    robot logs it: one WrenchStamped / PoseStamped per sample, the trial events as String."""
    from streamosr_haptics.operators.codec import decode_batch
    from streamosr_haptics.workflows.live.sim_robot import session_messages

    c = Collect()
    cf = c.add_connection(f"{ns}/ft_sensor/wrench", WRENCH)
    cp = c.add_connection(f"{ns}/tcp_pose", POSE)
    ce = c.add_connection(f"{ns}/trial_events", STRING)
    for kind, log_time, data in session_messages(1, 1, seed, start_ns=1_800_000_000_000_000_000, short=True,
                                                 session=f"{robot}-s{seed}"):
        if kind == "trial":
            c.write(ce, log_time, string(data.decode()))
        elif kind in ("force", "position"):
            t, (vn, vt) = decode_batch(data, 2)
            for k in range(t.size):
                s = int(t[k])
                if kind == "force":
                    c.write(cf, s, wrench(s, float(vt[k]), float(vn[k])))
                else:
                    c.write(cp, s, pose(s, float(vt[k]), float(vn[k])))
    return c


def dds(msgtype: str) -> str:
    pkg, kind, name = msgtype.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


class FakeRmwRobot:
    """Publishers and liveliness tokens of a ROS 2 node on rmw_zenoh, on a plain zenoh session."""

    def __init__(self, session: Any, conns: list[tuple[str, str]], *, domain: int = 0, node: str = "driver",
                 namespace: str = "", type_hash: dict[str, str] | None = None):
        self.session = session
        self.zid = str(session.zid())
        self.pubs: dict[str, list[Any]] = {}
        ns = namespace.replace("/", "%") or "%"
        for i, (topic, msgtype) in enumerate(conns):
            h = (type_hash or {}).get(topic) or TS.hash_rihs01(msgtype)
            key = f"{domain}/{topic.strip('/')}/{dds(msgtype)}/{h}"
            token = (f"@ros2_lv/{domain}/{self.zid}/0/{10 + i}/MP/%/{ns}/{node}/{topic.replace('/', '%')}/"
                     f"{dds(msgtype)}/{h}/::,10:,:,:,,")
            pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                            reliability=zenoh.Reliability.RELIABLE)
            tok = session.liveliness().declare_token(token)
            gid = hashlib.blake2b(token.encode(), digest_size=16).digest()  # rmw_zenoh: XXH3-128 of the token
            self.pubs[topic] = [pub, tok, gid, 1]

    def wait_matched(self, timeout_s: float = 20.0) -> None:
        end = time.monotonic() + timeout_s
        while not all(p[0].matching_status.matching for p in self.pubs.values()):
            if time.monotonic() > end:
                raise AssertionError("no subscriber matched the fake robot's topics")
            time.sleep(0.02)

    def put(self, topic: str, data: bytes, *, drop: bool = False, attachment: bytes | None = None) -> None:
        """One message; ``drop``: its sequence number is used but nothing is sent (a loss)."""
        p = self.pubs[topic]
        att = attachment if attachment is not None else z_serialize(
            (Int64(p[3]), Int64(time.time_ns()), p[2])).to_bytes()
        p[3] += 1
        if not drop:
            p[0].put(data, attachment=att)

    def publish(self, messages: list[tuple[str, int, bytes]], *, drop: set[int] | None = None,
                realtime: bool = False) -> int:
        """Publish ``messages`` in order (``drop``: indices not sent); returns how many were sent."""
        drop = drop or set()
        t0 = time.monotonic()
        first = messages[0][1] if messages else 0
        for i, (topic, stamp, data) in enumerate(messages):
            if realtime:
                wait = (stamp - first) / 1e9 - (time.monotonic() - t0)
                if wait > 0:
                    time.sleep(wait)
            self.put(topic, data, drop=i in drop)
        return len(messages) - len(drop)

    def close(self) -> None:
        time.sleep(0.1)  # let the last puts leave before the tokens go
        for p in self.pubs.values():
            p[1].undeclare()
        for p in self.pubs.values():
            p[0].undeclare()


def indices_of(messages: list[tuple[str, int, bytes]], topic: str, between: tuple[int, int]) -> np.ndarray:
    """Indices of ``topic``'s messages logged within ``between`` (ns)."""
    return np.array([i for i, (t, lt, _) in enumerate(messages) if t == topic and between[0] <= lt <= between[1]])
