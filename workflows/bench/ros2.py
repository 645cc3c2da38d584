"""``streamosr bench ros2``: decoding WrenchStamped from a ROS 2 bag, against rosbags.

Writes a bag of ``--samples`` (default 1 M) ``geometry_msgs/msg/WrenchStamped``
messages at 1 kHz with rosbags' Writer (MCAP storage; each message's CDR
bytes are rosbags' serialisation of one message with its stamp and values
patched in, so writing takes seconds), then in the same run:

- ``rosbag-source`` reading the bag and decoding every batch to columns
  (``messages_per_s``, best of ``--repeats``), the whole path from the file;
- rosbags' per-message ``deserialize_cdr`` over the same messages' bytes (already
  in memory, so the baseline leaves out reading the file: it favours rosbags);
  ``ratio_to_rosbags`` is the first rate over this one;
- rosbags' own reader plus ``deserialize_cdr`` on a subset, for reference;
- the same messages written as a rosbag2 bag in **sqlite3** storage and as a **ROS 1** bag
  (uncompressed chunks; payloads made by rosbags' ``cdr_to_ros1``), read by ``rosbag-source``
  through rosbags' readers and decoded the same way (``sqlite3``, ``ros1``: rate, best of
  ``--repeats``, and ``ratio_to_mcap``, the time over MCAP's); for ROS 1 also the reading alone
  (``read_only_messages_per_s``: batches made, payloads not yet converted to CDR), so the cost of
  rosbags' reader and of its ``ros1_to_cdr`` show apart.
"""

from __future__ import annotations

import argparse
import math
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from streamosr.io.rosbag.source import RosbagSource, warm_up

__all__ = ["bench_ros2", "write_other_bags", "write_wrench_bag"]

WRENCH = "geometry_msgs/msg/WrenchStamped"


def write_wrench_bag(path: Path, n: int, *, t0: int = 1_700_000_000_000_000_000) -> list[bytes]:
    """A bag of ``n`` WrenchStamped at 1 kHz written with rosbags; returns the messages' bytes."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    v = T["geometry_msgs/msg/Vector3"]
    tmpl = ts.serialize_cdr(T[WRENCH](T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](0, 0), "ft_sensor"),
                                      T["geometry_msgs/msg/Wrench"](v(0.0, 0.0, 0.0), v(0.0, 0.0, 0.0))), WRENCH)
    stamps = t0 + np.arange(n, dtype=np.int64) * 1_000_000
    rec = np.frombuffer(tmpl, np.uint8).copy()
    arr = np.tile(rec, (n, 1))
    arr[:, 4:8] = (stamps // 1_000_000_000).astype("<i4").view(np.uint8).reshape(n, 4)
    arr[:, 8:12] = (stamps % 1_000_000_000).astype("<u4").view(np.uint8).reshape(n, 4)
    body = len(tmpl) - 48
    rng = np.random.default_rng(0)
    arr[:, body:] = rng.normal(size=(n, 6)).astype("<f8").view(np.uint8).reshape(n, 48)
    msgs = [r.tobytes() for r in arr]
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/ft_sensor/wrench", WRENCH, typestore=ts)
        for s, m in zip(stamps.tolist(), msgs):
            w.write(c, s, m)
    return msgs


def write_other_bags(root: Path, msgs: list[bytes], *, t0: int = 1_700_000_000_000_000_000) -> dict[str, Path]:
    """The messages of :func:`write_wrench_bag` (same stamps) as a sqlite3 rosbag2 bag and a ROS 1 bag."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    stamps = (t0 + np.arange(len(msgs), dtype=np.int64) * 1_000_000).tolist()
    out = {"sqlite3": root / "sqlite3", "ros1": root / "bag.bag"}
    with Writer(out["sqlite3"], version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        c = w.add_connection("/ft_sensor/wrench", WRENCH, typestore=ts)
        for s, m in zip(stamps, msgs):
            w.write(c, s, m)
    with Writer1(out["ros1"]) as w1:
        c1 = w1.add_connection("/ft_sensor/wrench", WRENCH, typestore=get_typestore(Stores.ROS1_NOETIC))
        for s, m in zip(stamps, msgs):
            w1.write(c1, s, ts.cdr_to_ros1(m, WRENCH))
    return out


def _read(path: Path, repeats: int, *, decode: bool = True) -> tuple[float, int, float]:
    """(best seconds, messages, sum of every force.z) of rosbag-source over ``path``, decoding to columns or not."""
    best = float("inf")
    total = 0
    parts: list[np.ndarray] = []
    for _ in range(repeats):
        src = RosbagSource(paths=[str(path)])
        t0 = time.perf_counter()
        total, parts = 0, []
        for chunk in src.chunks():
            for m in chunk:
                if decode:
                    cols = m.payload.columns()
                    total += cols["header.stamp"].size
                    parts.append(cols["wrench.force.z"])
                else:
                    total += len(m.payload)
        best = min(best, time.perf_counter() - t0)
    return best, total, math.fsum(np.concatenate(parts)) if parts else 0.0


def bench_ros2(*, samples: int = 1_000_000, repeats: int = 3, ref_messages: int = 100_000) -> dict[str, Any]:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    tmp = Path(tempfile.mkdtemp(prefix="streamosr-bench-ros2-"))
    try:
        bag = tmp / "bag"
        t0 = time.perf_counter()
        msgs = write_wrench_bag(bag, samples)
        write_s = time.perf_counter() - t0

        warm_up()  # compile (or load from numba's cache) before timing
        best = float("inf")
        total = 0
        checksum = 0.0
        for _ in range(repeats):
            src = RosbagSource(paths=[str(bag)])
            t0 = time.perf_counter()
            total = 0
            checksum = 0.0
            for chunk in src.chunks():
                for m in chunk:
                    cols = m.payload.columns()
                    total += cols["header.stamp"].size
                    checksum += float(cols["wrench.force.z"][-1])
            best = min(best, time.perf_counter() - t0)
        ts = get_typestore(Stores.ROS2_HUMBLE)
        sub = msgs[:ref_messages]
        t0 = time.perf_counter()
        for d in sub:
            ts.deserialize_cdr(d, WRENCH)
        ref_s = time.perf_counter() - t0
        ref_rate = len(sub) / ref_s
        t0 = time.perf_counter()
        k = 0
        with AnyReader([bag], default_typestore=ts) as r:
            for conn, _, raw in r.messages():
                r.deserialize(raw, conn.msgtype)
                k += 1
                if k >= ref_messages:
                    break
        reader_rate = k / (time.perf_counter() - t0)
        rate = total / best
        others = write_other_bags(tmp, msgs)
        mcap_sum = _read(bag, 1)[2]  # what every path must decode (untimed)
        other: dict[str, Any] = {}
        for name, path in others.items():
            secs, n, chk = _read(path, repeats)
            other[name] = {"messages": n, "decode_s": secs, "messages_per_s": n / secs, "ratio_to_mcap": secs / best,
                           "bag_bytes": sum(f.stat().st_size for f in ([path] if path.is_file() else path.glob("*.db3"))),
                           "same_values_as_mcap": chk == mcap_sum}
        secs, n, _ = _read(others["ros1"], repeats, decode=False)
        other["ros1"]["read_only_messages_per_s"] = n / secs
        return {
            "messages": total,
            "bag_bytes": sum(f.stat().st_size for f in bag.glob("*.mcap")),
            "write_s": write_s,
            "decode_s": best,
            "messages_per_s": rate,
            "rosbags_deserialize_messages_per_s": ref_rate,
            "rosbags_reader_messages_per_s": reader_rate,
            "rosbags_subset_messages": len(sub),
            "ratio_to_rosbags": rate / ref_rate,
            "ratio_to_rosbags_reader": rate / reader_rate,
            "checksum": checksum,
            **other,
        }
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def bench(args: argparse.Namespace) -> dict[str, Any]:
    """Entry point of ``streamosr bench ros2`` (``--quick``: 200 k messages, one repeat)."""
    quick = bool(getattr(args, "quick", False))
    n = int(getattr(args, "samples", None) or (200_000 if quick else 1_000_000))
    return bench_ros2(samples=n, repeats=1 if quick else max(1, int(getattr(args, "repeats", 3))),
                      ref_messages=min(n, 20_000 if quick else 100_000))
