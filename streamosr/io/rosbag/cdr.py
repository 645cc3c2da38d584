"""ROS 2 CDR messages to numpy columns: a vectorised fast path and rosbags' typestore.

A ROS 2 bag at 1 kHz holds one message per sample, so decoding message by
message (rosbags' ``deserialize_cdr`` costs ~4 µs a message) would dominate a
replay. :func:`decode_columns` decodes a whole batch of messages of one type at
once and returns one numpy column per leaf field (``"wrench.force.z"``,
``"header.stamp"`` as int64 ns, ...):

- the fixed-layout stamped messages in :data:`FIXED` (a ``std_msgs/Header``
  followed only by float64 fields: WrenchStamped, PoseStamped, TwistStamped,
  PointStamped, Vector3Stamped, AccelStamped) by gathering bytes at computed
  offsets (pure numpy);
- ``sensor_msgs/msg/JointState`` by a compiled walk over each message
  (numba), giving ``position``, ``velocity``, ``effort`` as (n, joints) arrays
  and the joint ``name`` list;
- ``std_msgs/msg/String`` to a list of strings;
- anything else (and any batch the fast path cannot take, e.g. big-endian
  CDR or joint names that change) through rosbags' typestore, message by
  message, flattened to the same column names.

Tests prove the fast path equal to rosbags' deserialisation.

>>> from rosbags.typesys import Stores, get_typestore
>>> ts = get_typestore(Stores.ROS2_HUMBLE)
>>> W, H, T, Wr, V = (ts.types[n] for n in ("geometry_msgs/msg/WrenchStamped", "std_msgs/msg/Header",
...     "builtin_interfaces/msg/Time", "geometry_msgs/msg/Wrench", "geometry_msgs/msg/Vector3"))
>>> msgs = [ts.serialize_cdr(W(H(T(1, k), "ft"), Wr(V(k, 0., 2. * k), V(0., 0., 0.))), W.__msgtype__)
...         for k in range(3)]
>>> batch = MessageBatch.from_list(msgs)
>>> cols = decode_columns("geometry_msgs/msg/WrenchStamped", batch)
>>> cols["header.stamp"].tolist(), cols["wrench.force.z"].tolist()
([1000000000, 1000000001, 1000000002], [0.0, 2.0, 4.0])
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from streamosr.errors import DataError

__all__ = [
    "FIXED",
    "MessageBatch",
    "decode_columns",
    "gather",
    "typestore_for",
    "warm_up",
]

_HEADER_FIELDS = ("header.stamp.sec", "header.stamp.nanosec")

#: msgtype -> the float64 fields that follow its std_msgs/Header, in wire order
FIXED: dict[str, tuple[str, ...]] = {
    "geometry_msgs/msg/WrenchStamped": tuple(
        f"wrench.{a}.{c}" for a in ("force", "torque") for c in "xyz"),
    "geometry_msgs/msg/PoseStamped": tuple(
        [f"pose.position.{c}" for c in "xyz"] + [f"pose.orientation.{c}" for c in "xyzw"]),
    "geometry_msgs/msg/TwistStamped": tuple(
        f"twist.{a}.{c}" for a in ("linear", "angular") for c in "xyz"),
    "geometry_msgs/msg/AccelStamped": tuple(
        f"accel.{a}.{c}" for a in ("linear", "angular") for c in "xyz"),
    "geometry_msgs/msg/PointStamped": tuple(f"point.{c}" for c in "xyz"),
    "geometry_msgs/msg/Vector3Stamped": tuple(f"vector.{c}" for c in "xyz"),
}


@dataclass
class MessageBatch:
    """Messages of one channel as slices of one byte buffer (zero copy from a chunk).

    ``buf`` is a uint8 array, message ``i`` is ``buf[offsets[i]:offsets[i] + sizes[i]]``.
    """

    buf: np.ndarray
    offsets: np.ndarray
    sizes: np.ndarray

    def __len__(self) -> int:
        return int(self.offsets.size)

    def data(self, i: int) -> bytes:
        o = int(self.offsets[i])
        return self.buf[o:o + int(self.sizes[i])].tobytes()

    @classmethod
    def from_list(cls, messages: list[bytes]) -> MessageBatch:
        """A batch from separate byte strings (copies them into one buffer)."""
        sizes = np.fromiter((len(m) for m in messages), np.int64, len(messages))
        offsets = np.zeros(len(messages), np.int64)
        if len(messages) > 1:
            np.cumsum(sizes[:-1], out=offsets[1:])
        buf = np.frombuffer(b"".join(messages), np.uint8)
        return cls(buf, offsets, sizes)


def gather(buf: np.ndarray, offsets: np.ndarray, width: int) -> np.ndarray:
    """``width`` bytes at each offset as a contiguous (n, width) uint8 array.

    >>> gather(np.arange(10, dtype=np.uint8), np.array([1, 5]), 3).tolist()
    [[1, 2, 3], [5, 6, 7]]
    """
    # one fancy index over a window view: the index array has n entries, not n x width
    win = np.lib.stride_tricks.as_strided(buf, shape=(max(buf.size - width + 1, 0), width),
                                          strides=(buf.strides[0], buf.strides[0]), writeable=False)
    return win[offsets]


def _u32(buf: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    return gather(buf, offsets, 4).view("<u4").ravel().astype(np.int64)


# -- fixed layouts ------------------------------------------------------------------------
def _header(buf: np.ndarray, off: np.ndarray, sizes: np.ndarray, what: str) -> tuple[np.ndarray, ...]:
    """sec, nanosec and the offset of the first field after the header (from message start)."""
    if np.any(sizes < 16):
        i = int(np.flatnonzero(sizes < 16)[0])
        raise DataError(f"{what}: message {i} has {int(sizes[i])} bytes, a stamped message needs >= 16")
    sec = gather(buf, off + 4, 4).view("<i4").ravel().astype(np.int64)
    nsec = gather(buf, off + 8, 4).view("<u4").ravel().astype(np.int64)
    strlen = _u32(buf, off + 12)
    # alignment counts from the byte after the 4-byte encapsulation header
    body = 4 + ((12 + strlen + 7) & ~np.int64(7))
    return sec, nsec, body


def _little_endian(buf: np.ndarray, off: np.ndarray) -> bool:
    return bool(off.size == 0 or (np.all(buf[off] == 0) and np.all(buf[off + 1] == 1)))


def _fixed(msgtype: str, batch: MessageBatch, what: str) -> dict[str, Any] | None:
    fields = FIXED[msgtype]
    buf, off, sizes = batch.buf, batch.offsets, batch.sizes
    n = len(off)
    if np.any(sizes < 16):
        i = int(np.flatnonzero(sizes < 16)[0])
        raise DataError(f"{what}: message {i} has {int(sizes[i])} bytes, a stamped message needs >= 16")
    nf = 8 * len(fields)
    raw = gather(buf, off, 16)  # encapsulation header, sec, nanosec, frame_id length
    if not (np.all(raw[:, 0] == 0) and np.all(raw[:, 1] == 1)):
        return None
    strlen = raw[:, 12:16].copy().view("<u4").ravel().astype(np.int64)
    # alignment counts from the byte after the 4-byte encapsulation header
    body = 4 + ((12 + strlen + 7) & ~np.int64(7))
    need = body + nf
    short = need > sizes
    if np.any(short):
        i = int(np.flatnonzero(short)[0])
        raise DataError(f"{what}: message {i} has {int(sizes[i])} bytes, {msgtype} needs {int(need[i])}")
    b0 = int(body[0]) if n else 0
    if n and np.all(body == b0):  # one frame_id length (the usual case): one copy of each message
        whole = gather(buf, off, b0 + nf)
        head = whole[:, 4:12].copy().view("<u4")
        vals = whole[:, b0:].copy().view("<f8")
    else:
        head = raw[:, 4:12].copy().view("<u4")
        vals = gather(buf, off + body, nf).view("<f8")
    sec = head[:, 0].view("<i4").astype(np.int64)
    nsec = head[:, 1].astype(np.int64)
    cols: dict[str, Any] = {"header.stamp.sec": sec, "header.stamp.nanosec": nsec,
                            "header.stamp": sec * 1_000_000_000 + nsec}
    for k, name in enumerate(fields):
        cols[name] = vals[:, k]
    return cols


def _string(batch: MessageBatch, what: str) -> dict[str, Any]:
    out = []
    for i in range(len(batch)):
        d = batch.data(i)
        n = int.from_bytes(d[4:8], "little") if len(d) >= 8 else -1
        if n < 1 or 8 + n > len(d):
            raise DataError(f"{what}: message {i} is not a std_msgs/msg/String ({len(d)} bytes)")
        out.append(d[8:8 + n - 1].decode("utf-8", errors="replace"))
    return {"data": out}


# -- JointState (compiled) ----------------------------------------------------------------
@functools.cache
def _joint_kernel() -> Any:
    from numba import njit

    @njit(cache=True)
    def u32(buf, i):  # pragma: no cover - compiled
        return np.int64(buf[i]) | (np.int64(buf[i + 1]) << 8) | (np.int64(buf[i + 2]) << 16) | (np.int64(buf[i + 3]) << 24)

    @njit(cache=True)
    def walk(buf, off, sizes, k, arrays, names_end):  # pragma: no cover - compiled
        """Byte offsets of each message's position/velocity/effort (-1: empty); stops at a misfit."""
        for i in range(off.size):
            o = off[i] + 4  # alignment counts from the byte after the encapsulation header
            size = sizes[i] - 4
            p = 8
            p += 4 + u32(buf, o + p)
            p = (p + 3) & ~3
            if p + 4 > size or u32(buf, o + p) != k:
                return i
            p += 4
            for _ in range(k):
                p = (p + 3) & ~3
                if p + 4 > size:
                    return i
                p += 4 + u32(buf, o + p)
            names_end[i] = p
            for a in range(3):
                p = (p + 3) & ~3
                if p + 4 > size:
                    return i
                cnt = u32(buf, o + p)
                p += 4
                if cnt == 0:
                    arrays[i, a] = -1
                    continue
                if cnt != k:
                    return i
                p = (p + 7) & ~7
                if p + 8 * cnt > size:
                    return i
                arrays[i, a] = o + p
                p += 8 * cnt
        return off.size

    return walk


def _joint_state(batch: MessageBatch, what: str, ts: Any) -> dict[str, Any] | None:
    buf, off, sizes = batch.buf, batch.offsets.astype(np.int64), batch.sizes.astype(np.int64)
    n = len(batch)
    if n == 0:
        return None
    sec, nsec, _ = _header(buf, off, sizes, what)
    names = list(ts.deserialize_cdr(batch.data(0), "sensor_msgs/msg/JointState").name)
    k = len(names)
    arrays = np.full((n, 3), -1, np.int64)
    names_end = np.zeros(n, np.int64)
    if _joint_kernel()(buf, off, sizes, k, arrays, names_end) != n:
        return None  # a message of another shape: the caller falls back to the typestore
    # the joint names must be the same bytes in every message (else: fallback)
    start = 4 + ((12 + _u32(buf, off + 12) + 3) & ~np.int64(3))
    if np.any(start != start[0]) or np.any(names_end != names_end[0]):
        return None
    blk = gather(buf, off + start[0], int(names_end[0] + 4 - start[0]))
    if not np.all(blk == blk[0]):
        return None
    cols: dict[str, Any] = {"header.stamp.sec": sec, "header.stamp.nanosec": nsec,
                            "header.stamp": sec * 1_000_000_000 + nsec, "name": names}
    for a, key in enumerate(("position", "velocity", "effort")):
        at = arrays[:, a]
        val = np.full((n, k), np.nan)
        have = at >= 0
        if np.any(have) and k:
            val[have] = gather(buf, at[have], 8 * k).view("<f8").reshape(-1, k)
        cols[key] = val
    return cols


def warm_up() -> None:
    """Compile the JointState kernel now (or load it from numba's cache).

    A live worker calls it (through its source's ``warm_up``) before it subscribes: compiled at
    the first robot's first JointState instead, it held up the dispatcher for about 1.7 s on a
    cold cache (longer on a busy machine). Both kinds of buffer a batch can have are compiled
    for: read-only (``MessageBatch.from_list``, a live source's batches) and writable.

    >>> warm_up()
    >>> len(_joint_kernel().signatures) >= 2
    True
    """
    ts = typestore_for("sensor_msgs/msg/JointState")
    t = ts.types
    msg = t["sensor_msgs/msg/JointState"](
        t["std_msgs/msg/Header"](t["builtin_interfaces/msg/Time"](0, 0), ""), ["j"],
        np.zeros(1), np.zeros(0), np.zeros(0))
    data = ts.serialize_cdr(msg, "sensor_msgs/msg/JointState")
    ro = MessageBatch.from_list([data])
    for batch in (ro, MessageBatch(ro.buf.copy(), ro.offsets, ro.sizes)):
        decode_columns("sensor_msgs/msg/JointState", batch)


# -- generic (rosbags typestore) ------------------------------------------------------------
@functools.cache
def default_store() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def typestore_for(msgtype: str, schema_text: str = "") -> Any:
    """rosbags' ROS 2 (Humble) typestore, with ``msgtype`` registered from its schema text if new.

    >>> typestore_for("geometry_msgs/msg/WrenchStamped").types["geometry_msgs/msg/WrenchStamped"].__msgtype__
    'geometry_msgs/msg/WrenchStamped'
    """
    ts = default_store()
    if msgtype not in ts.types:
        if not schema_text:
            raise DataError(f"message type {msgtype!r} is not a standard ROS 2 type and the bag has no definition of it")
        from rosbags.typesys import get_types_from_msg

        try:
            ts.register(get_types_from_msg(schema_text, msgtype))
        except Exception as exc:
            raise DataError(f"message type {msgtype!r}: its definition does not parse ({exc})") from None
    return ts


def _flatten(obj: Any, prefix: str, out: dict[str, list[Any]]) -> None:
    fields = getattr(obj, "__dataclass_fields__", None)
    if fields is None:
        out.setdefault(prefix, []).append(obj)
        return
    if getattr(obj, "__msgtype__", "") == "builtin_interfaces/msg/Time":
        out.setdefault(prefix, []).append(int(obj.sec) * 1_000_000_000 + int(obj.nanosec))
    for f in fields:
        if f == "__msgtype__":
            continue
        _flatten(getattr(obj, f), f"{prefix}.{f}" if prefix else f, out)


def _generic(msgtype: str, batch: MessageBatch, what: str, ts: Any) -> dict[str, Any]:
    cols: dict[str, list[Any]] = {}
    for i in range(len(batch)):
        try:
            msg = ts.deserialize_cdr(batch.data(i), msgtype)
        except Exception as exc:
            raise DataError(f"{what}: message {i} does not decode as {msgtype} ({type(exc).__name__}: {exc})") from None
        _flatten(msg, "", cols)
    out: dict[str, Any] = {}
    for k, v in cols.items():
        if v and isinstance(v[0], (bool, int, float, np.number)):
            out[k] = np.asarray(v)
        elif v and isinstance(v[0], np.ndarray) and all(a.shape == v[0].shape for a in v):
            out[k] = np.stack(v)
        else:
            out[k] = v
    return out


def decode_columns(msgtype: str, batch: MessageBatch, *, schema_text: str = "", what: str = "",
                   fast: bool = True) -> dict[str, Any]:
    """Decode a batch of CDR messages of ``msgtype`` into columns (see the module doc).

    ``fast=False`` always takes rosbags' typestore (the reference the fast path is tested
    against). Raises :class:`~streamosr.errors.DataError` naming ``what`` (e.g. the topic)
    and the message for a payload that does not decode.
    """
    what = what or msgtype
    if fast and len(batch) and msgtype in FIXED:
        out = _fixed(msgtype, batch, what)  # None: not little-endian CDR
        if out is not None:
            return out
    elif fast and len(batch) and _little_endian(batch.buf, batch.offsets):
        if msgtype == "std_msgs/msg/String":
            return _string(batch, what)
        if msgtype == "sensor_msgs/msg/JointState":
            out = _joint_state(batch, what, typestore_for(msgtype))
            if out is not None:
                return out
    return _generic(msgtype, batch, what, typestore_for(msgtype, schema_text))
