"""ROS 2 bags written with rosbags' own Writer from the simulator's signals (test data).

A session as a robot logs it: WrenchStamped (normal = force.z, tangential =
force.x), PoseStamped (position.z / position.x) at 1 kHz, stamped in the
header, the sensor streaming between trials (idle, out of contact), and trial
events as std_msgs/String carrying FORMAT.md's JSON. Variants: the trial topic
left out, the position as a JointState, the force sensor upside down, two
WrenchStamped topics; MCAP or sqlite3 storage, or a ROS 1 bag (rosbags' ROS 1 writer, the
same messages in ROS 1's serialisation: rosbags' ``cdr_to_ros1``, ``seq`` 0).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from streamosr.io.rosbag.source import RosbagSource
from streamosr.message import Message
from streamosr_haptics.simulator.session import simulate_trial

TS = get_typestore(Stores.ROS2_HUMBLE)
TS1 = get_typestore(Stores.ROS1_NOETIC)
T = TS.types
WRENCH = "geometry_msgs/msg/WrenchStamped"
POSE = "geometry_msgs/msg/PoseStamped"
JOINTS = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"
T0 = 1_700_000_000_000_000_000


def _stamp(t: int) -> Any:
    return T["builtin_interfaces/msg/Time"](int(t // 1_000_000_000), int(t % 1_000_000_000))


def wrench(t: int, fx: float, fz: float, frame: str = "ft_sensor") -> bytes:
    v = T["geometry_msgs/msg/Vector3"]
    m = T[WRENCH](T["std_msgs/msg/Header"](_stamp(t), frame),
                  T["geometry_msgs/msg/Wrench"](v(float(fx), 0.1, float(fz)), v(0.01, 0.02, 0.03)))
    return TS.serialize_cdr(m, WRENCH)


def pose(t: int, x: float, z: float) -> bytes:
    m = T[POSE](T["std_msgs/msg/Header"](_stamp(t), "base"),
                T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](float(x), 0.0, float(z)),
                                            T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0)))
    return TS.serialize_cdr(m, POSE)


def joints(t: int, x: float, z: float) -> bytes:
    m = T[JOINTS](T["std_msgs/msg/Header"](_stamp(t), ""), ["shoulder", "z_axis", "x_axis"],
                  np.array([0.25, z * 1000.0, x * 1000.0]), np.array([], dtype=np.float64),
                  np.array([], dtype=np.float64))
    return TS.serialize_cdr(m, JOINTS)


def string(text: str) -> bytes:
    return TS.serialize_cdr(T[STRING](text), STRING)


def session(objects: list[str], reps: int = 1, *, idle_s: float = 1.0, seed: int = 0) -> list[dict[str, Any]]:
    """Simulated trials laid end to end with idle streaming between them (stamps in ns)."""
    out = []
    t = T0
    for rep in range(reps):
        for obj in objects:
            for prim in ("tap", "indent", "slide"):
                t += int(idle_s * 1e9)
                tr = simulate_trial(obj, prim, rep, seed=seed, t0_ns=t)
                tr["session"] = "bag-0"
                out.append(tr)
                t = int(tr["t_ns"][-1])
    return out


class Ros1Writer:
    """rosbags' ROS 1 writer taking the CDR messages of this module (``add_connection``/``write``
    as rosbag2's Writer): each is converted with rosbags' ``cdr_to_ros1`` (Header ``seq`` 0)."""

    def __init__(self, path: Path, compression: str = ""):
        self.w = Writer1(path)
        if compression:
            self.w.set_compression(Writer1.CompressionFormat[compression.upper()])

    def __enter__(self) -> Ros1Writer:
        self.w.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.w.close()

    def add_connection(self, topic: str, msgtype: str, typestore: Any = None, **kw: Any) -> Any:
        return self.w.add_connection(topic, msgtype, typestore=TS1, **kw)

    def write(self, conn: Any, t: int, cdr: bytes) -> None:
        self.w.write(conn, t, bytes(TS.cdr_to_ros1(cdr, conn.msgtype)))


def bag_writer(path: Path, storage: str = "mcap", compression: str = "") -> Any:
    """rosbags' writer of ``storage``: ``mcap`` or ``sqlite3`` (rosbag2, version 9), ``ros1`` (``.bag``;
    ``compression`` ``bz2`` or ``lz4`` chunks)."""
    if storage == "ros1":
        return Ros1Writer(path, compression)
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    return Writer(path, version=9, storage_plugin=plugin)


def write_bag(path: str | Path, trials: list[dict[str, Any]], *, events: bool = True,
              position: str = "pose", upside_down: bool = False, second_wrench: bool = False,
              idle_s: float = 1.0, drop_wrench: frozenset[int] = frozenset(), storage: str = "mcap",
              compression: str = "") -> Path:
    """Write ``trials`` (from :func:`session`) as a rosbag2 bag (``storage`` ``mcap`` or ``sqlite3``;
    returns its folder) or a ROS 1 bag (``ros1``: ``path`` is the ``.bag`` file).
    ``drop_wrench``: stamps whose WrenchStamped is left out (messages lost)."""
    path = Path(path)
    with bag_writer(path, storage, compression) as w:
        _robot(w, trials, "", events=events, position=position, upside_down=upside_down,
               second_wrench=second_wrench, idle_s=idle_s, drop_wrench=drop_wrench)
    return path


def write_robots_bag(path: str | Path, robots: dict[str, tuple[list[dict[str, Any]], dict[str, Any]]]) -> Path:
    """Several robots in one bag: ``{ns: (trials, write options)}``, topics under ``/<ns>``."""
    path = Path(path)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        for ns, (trials, kw) in robots.items():
            _robot(w, trials, f"/{ns}", **kw)
    return path


def _robot(w: Any, trials: list[dict[str, Any]], ns: str, *, events: bool = True, position: str = "pose",
           upside_down: bool = False, second_wrench: bool = False, idle_s: float = 1.0,
           drop_wrench: frozenset[int] = frozenset()) -> None:
    cf = w.add_connection(f"{ns}/ft_sensor/wrench", WRENCH, typestore=TS)
    if position == "pose":
        cp = w.add_connection(f"{ns}/tcp_pose", POSE, typestore=TS)
    else:
        cp = w.add_connection(f"{ns}/joint_states", JOINTS, typestore=TS)
    ce = w.add_connection(f"{ns}/trial_events", STRING, typestore=TS) if events else None
    c2 = w.add_connection(f"{ns}/wrist/wrench", WRENCH, typestore=TS) if second_wrench else None
    sign = -1.0 if upside_down else 1.0
    prev_end = None
    for tr in trials:
        t = tr["t_ns"]
        idle_n = int(idle_s * 1000) - 1
        # the sensor streams between trials: out of contact, at the coming trial's start pose
        idle_t = t[0] - 1_000_000 * np.arange(idle_n + 1, 1, -1)  # up to 2 ms before: none at the start stamp
        if prev_end is not None:
            idle_t = idle_t[idle_t > prev_end]
        fn = np.concatenate([np.zeros(idle_t.size), tr["force_n"]])
        ftg = np.concatenate([np.zeros(idle_t.size), tr["force_t"]])
        pn = np.concatenate([np.full(idle_t.size, tr["pos_n"][0] - 0.005), tr["pos_n"]])
        pt = np.concatenate([np.full(idle_t.size, tr["pos_t"][0]), tr["pos_t"]])
        ts = np.concatenate([idle_t, t])
        start = int(t[0]) - 1_000_000  # the trial starts one sample period before its first sample
        ev = {"stamp_ns": start, "session": tr["session"], "object": tr["object"],
              "primitive": tr["primitive"], "repetition": int(tr["repetition"]),
              "trial_id": f"{tr['session']}/{tr['object']}/{tr['primitive']}/{tr['repetition']}"}
        for k in range(ts.size):
            s = int(ts[k])
            if ce is not None and s == int(t[0]):
                w.write(ce, start, string(json.dumps({"event": "start", **ev})))
            if s not in drop_wrench:
                w.write(cf, s, wrench(s, ftg[k], sign * fn[k]))
            if c2 is not None:
                w.write(c2, s, wrench(s, 0.0, 0.0))
            w.write(cp, s, pose(s, pt[k], pn[k]) if position == "pose" else joints(s, pt[k], pn[k]))
        if ce is not None:
            w.write(ce, int(t[-1]), string(json.dumps({**ev, "event": "end", "stamp_ns": int(t[-1])})))
        prev_end = int(t[-1])


def truth_rows(trials: list[dict[str, Any]]) -> dict[tuple[str, int], dict[str, float]]:
    """The synthesised values per (object, repetition): each property from the primitive measuring it."""
    out: dict[tuple[str, int], dict[str, float]] = {}
    which = {"tap": "restitution", "indent": ("stiffness", "viscosity"), "slide": "friction"}
    for tr in trials:
        d = out.setdefault((tr["object"], int(tr["repetition"])), {})
        keys = which[tr["primitive"]]
        for k in (keys if isinstance(keys, tuple) else (keys,)):
            d[k] = float(tr["truth"][k])
    return out


def reference_rows(trials: list[dict[str, Any]]) -> dict[tuple[str, int], dict[str, float]]:
    """What the estimators give on the same trials with no file format at all: each trial's
    samples handed to tap / indent / slide -> steady state in memory, as the decoder would."""
    from streamosr.builtins import ArraySource
    from streamosr.message import Message
    from streamosr.pipeline import Pipeline
    from streamosr.runner import Runner
    from streamosr_haptics.operators.messages import TOPIC, SampleBatch, TrialEnd, TrialInfo

    msgs = []
    for tr in trials:
        t = tr["t_ns"]
        start = int(t[0]) - 1_000_000
        ti = TrialInfo(f"{tr['session']}/{tr['object']}/{tr['primitive']}/{tr['repetition']}", tr["session"],
                       tr["object"], tr["primitive"], int(tr["repetition"]), start)
        for a in range(0, len(t), 500):
            b = min(len(t), a + 500)
            msgs.append(Message(TOPIC["samples"], int(t[b - 1]), SampleBatch(
                ti, t[a:b], tr["force_n"][a:b], tr["force_t"][a:b], tr["pos_n"][a:b], tr["pos_t"][a:b])))
        msgs.append(Message(TOPIC["end"], int(t[-1]), TrialEnd(ti, int(t[-1]), len(t))))
    p = Pipeline("reference")
    p.add("src", ArraySource, messages=msgs, chunk=64)
    for prim in ("tap", "indent", "slide"):
        p.add(prim, f"{prim}-estimator", inputs=["src"])
    p.add("steady", "steady-state", inputs=["tap", "indent", "slide"])
    p.add("out", "memory-sink", inputs=["steady"])
    built = p.build()
    Runner(built, handle_signals=False).run()
    out = {}
    for m in built.operators["out"].messages:
        row = m.payload
        out[(row.object, int(row.repetition))] = {k: float(getattr(row, k)) for k in
                                                  ("stiffness", "viscosity", "restitution", "friction")}
    return out


def tiny_bag(path: Path, *, events: bool = True) -> Path:
    """2.5 s at 1 kHz: a 60 ms tap at 1 s (with a trial around it when ``events``), then a press
    (the session of :func:`streamosr_haptics.operators.example_inputs.ros2_messages`)."""
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cf = w.add_connection("/ft", WRENCH, typestore=TS)
        cp = w.add_connection("/pose", POSE, typestore=TS)
        ce = w.add_connection("/trials", STRING, typestore=TS)
        ev = {"session": "c", "object": "cup", "primitive": "tap", "repetition": 0, "trial_id": "c/cup/tap/0"}
        for k in range(2500):
            t = T0 + k * 1_000_000
            if events and k == 400:
                w.write(ce, t, string(json.dumps({"event": "start", "stamp_ns": t, **ev})))
            fz = 2.0 if 1000 <= k < 1060 or 1900 <= k < 2400 else 0.0
            w.write(cf, t, wrench(t, 0.1 * fz, fz))
            w.write(cp, t, pose(t, 0.0, 0.001 * np.sin(k / 50.0)))
            if events and k == 1600:
                w.write(ce, t, string(json.dumps({"event": "end", "stamp_ns": t, **ev})))
    return path


def bag_messages(path: Path) -> list[Message]:
    """What rosbag-source delivers for the bag at ``path`` (batches of 300)."""
    return [m for c in RosbagSource(paths=[str(path)], batch=300).chunks() for m in c]


#: per object: the contact laws' values of :mod:`~streamosr_haptics.operators.estimators.testsignals`
#: (the estimators' own models: the world where their accuracy is the paper's)
MODEL_VALUES = {
    "sponge": {"stiffness": 300.0, "viscosity": 3.0, "restitution": 0.25, "friction": 0.9},
    "ceramic_mug": {"stiffness": 2500.0, "viscosity": 8.0, "restitution": 0.7, "friction": 0.35},
    "rubber_ball": {"stiffness": 900.0, "viscosity": 5.0, "restitution": 0.8, "friction": 0.75},
    "wooden_block": {"stiffness": 1800.0, "viscosity": 12.0, "restitution": 0.5, "friction": 0.45},
    "foam_block": {"stiffness": 150.0, "viscosity": 2.0, "restitution": 0.15, "friction": 0.6},
}


def model_session(objects: list[str], reps: int = 1, *, idle_s: float = 1.0, seed: int = 0) -> list[dict[str, Any]]:
    """Like :func:`session`, but each trial follows the estimators' own contact laws
    (Kelvin-Voigt indentation, Hunt-Crossley tap, Coulomb slide: ``testsignals``) with the
    object's :data:`MODEL_VALUES`, so the rows must come back at those values."""
    from streamosr_haptics.operators.estimators import testsignals

    out = []
    t = T0
    rng = np.random.default_rng(seed)
    for rep in range(reps):
        for obj in objects:
            v = MODEL_VALUES[obj]
            for prim, kw in (("tap", {"restitution": v["restitution"]}),
                             ("indent", {"stiffness": v["stiffness"], "viscosity": v["viscosity"]}),
                             ("slide", {"friction": v["friction"]})):
                t += int(idle_s * 1e9)
                tr = testsignals.trial(prim, rng, t0_ns=t, **kw)
                tr.update(object=obj, primitive=prim, repetition=rep, session="bag-0")
                out.append(tr)
                t = int(tr["t_ns"][-1])
    return out
