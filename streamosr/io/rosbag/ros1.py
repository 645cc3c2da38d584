"""ROS 1 bags (``.bag``, v2.0, chunks uncompressed, bz2 or lz4) as batches of CDR messages.

The file is read by rosbags' ROS 1 reader (``rosbags.rosbag1.Reader``: it names message
types as ROS 2 does, ``geometry_msgs/msg/WrenchStamped``); its messages, yielded one at a
time in log-time order, are gathered per topic into :class:`Ros1Batch` windows
(:mod:`streamosr.io.rosbag.windows`). A batch holds the ROS 1 payloads and converts them to
CDR the first time they are used, with rosbags' ``ros1_to_cdr`` (byte-level, the
converter ``rosbags-convert`` uses: the type's definition as the bag has it, with ROS 2's
``std_msgs/Header``, which drops ROS 1's ``seq``), so the same column decoder and robot
profiles apply as for a ROS 2 bag; a topic nobody uses is never converted.

A type whose definition in the bag does not build a complete type (a custom message
referring to a type the bag does not define) is listed by :func:`ros1_topics` as not
decodable, with the reason; using it is a :class:`~streamosr.errors.DataError` naming
the topic.

**A bag its recorder did not close** (``.bag.active``, as a killed ``rosbag record`` leaves
it) or cut short has no index rosbags can read (rosbags reads a bag through the index at its
end): it is read record by record from the start instead
(:mod:`streamosr.io.rosbag.ros1_stream`), every complete message before the cut is replayed,
and the account names the file as unfinished and where it ends (its last complete record, the
messages read, the last log time). A bag whose index rosbags refuses for another reason is read
the same way and reported as damaged. A damaged chunk in an indexed bag stops the reading
there: the messages before it are replayed and the damage is reported.

>>> import os, tempfile
>>> from rosbags.rosbag1 import Writer
>>> from rosbags.typesys import Stores, get_typestore
>>> ts = get_typestore(Stores.ROS1_NOETIC)
>>> S = ts.types["std_msgs/msg/String"]
>>> bag = os.path.join(tempfile.mkdtemp(), "a.bag")
>>> with Writer(bag) as w:
...     c = w.add_connection("/chatter", S.__msgtype__, typestore=ts)
...     for k in range(3):
...         w.write(c, 10 + k, ts.serialize_ros1(S(f"hi {k}"), S.__msgtype__))
>>> ros1_topics(bag)
({'/chatter': 'std_msgs/msg/String'}, {'/chatter': 3}, {})
>>> [(b.topic, b.log_time.tolist(), b.columns()["data"]) for w in read_ros1(bag, batch=10, window=100, damage=[])
...  for b in w]
[('/chatter', [10, 11, 12], ['hi 0', 'hi 1', 'hi 2'])]
"""

from __future__ import annotations

import contextlib
import functools
import io
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from streamosr.errors import DataError, UserError
from streamosr.io.rosbag.batch import Ros2Batch
from streamosr.io.rosbag.cdr import MessageBatch
from streamosr.io.rosbag.ros1_stream import Ros1Scan, ros1_state, walk_ros1
from streamosr.io.rosbag.windows import gather_windows
from streamosr.records import ChannelInfo

__all__ = ["Ros1Batch", "converter", "read_ros1", "ros1_state", "ros1_topics"]


@functools.lru_cache(maxsize=256)
def converter(msgtype: str, msgdef: str) -> tuple[Callable[[Any], Any] | None, str, str]:
    """(ROS 1 bytes -> CDR bytes, the type's ROS 2 definition, '') for a type as a bag defines it,
    or ``(None, '', reason)`` when the definition does not make a complete type.

    >>> from rosbags.typesys import Stores, get_typestore
    >>> fn, text, why = converter("lab_msgs/msg/Grip", "float64 width\\nlab_msgs/Motor motor\\n")
    >>> fn, why
    (None, "its definition in the bag refers to types it does not define: 'lab_msgs/msg/Motor'")
    """
    from rosbags.convert.converter import generate_message_converter
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    try:
        typs = get_types_from_msg(msgdef, msgtype)
    except Exception as exc:  # rosbags' parser raises several kinds
        return None, "", f"its definition in the bag does not parse ({type(exc).__name__}: {exc})"
    src = get_typestore(Stores.EMPTY)
    dst = get_typestore(Stores.EMPTY)
    try:
        src.register(typs)
        header = get_typestore(Stores.ROS2_HUMBLE).fielddefs["std_msgs/msg/Header"]
        dst.register({**src.fielddefs, "std_msgs/msg/Header": header})
    except Exception as exc:
        return None, "", f"its definition in the bag does not register ({type(exc).__name__}: {exc})"
    missing = sorted(_missing(src.fielddefs, msgtype))
    if missing:
        return None, "", f"its definition in the bag refers to types it does not define: {', '.join(map(repr, missing))}"
    try:
        text = dst.generate_msgdef(msgtype, ros_version=2)[0]
        with contextlib.redirect_stdout(io.StringIO()):  # rosbags prints "Msgtype will be migrated"
            fn = generate_message_converter(src, dst, msgtype, msgtype, {}, src_is2=False, dst_is2=True)
    except Exception as exc:
        return None, "", f"rosbags cannot convert it ({type(exc).__name__}: {exc})"
    return fn, text, ""


def _missing(fielddefs: dict[str, Any], msgtype: str) -> set[str]:
    seen: set[str] = set()
    missing: set[str] = set()
    todo = [msgtype]
    while todo:
        t = todo.pop()
        if t in seen:
            continue
        seen.add(t)
        if t not in fielddefs:
            missing.add(t)
            continue
        for _, desc in fielddefs[t][1]:
            sub = desc[1][0] if desc[0] in (3, 4) else desc  # Nodetype.ARRAY / SEQUENCE
            if sub[0] == 2:  # Nodetype.NAME
                todo.append(sub[1])
    return missing


class Ros1Batch(Ros2Batch):
    """A :class:`~streamosr.io.rosbag.Ros2Batch` of ROS 1 messages, converted to CDR on first use."""

    __slots__ = ("_raw", "_cdr", "_convert", "_why")

    def __init__(self, channel: ChannelInfo, log_time: np.ndarray, raw: MessageBatch,
                 convert: Callable[[Any], Any] | None, why: str = "", watermark: int = -1):
        self._convert = convert
        self._why = why
        self._cdr: MessageBatch | None = None
        super().__init__(channel, log_time, raw, watermark)

    @property  # type: ignore[override]
    def messages(self) -> MessageBatch:
        if self._cdr is None:
            self._cdr = self._to_cdr()
        return self._cdr

    @messages.setter
    def messages(self, raw: MessageBatch) -> None:
        self._raw = raw
        self._cdr = None

    def _to_cdr(self) -> MessageBatch:
        what = f"topic {self.topic!r} ({self.msgtype})"
        if self._convert is None:
            raise DataError(f"{what} of a ROS 1 bag cannot be decoded: {self._why}")
        from rosbags.serde import SerdeError

        raw = self._raw
        mv = memoryview(raw.buf)
        fn = self._convert
        out = []
        for i, (o, s) in enumerate(zip(raw.offsets.tolist(), raw.sizes.tolist())):
            try:
                out.append(fn(mv[o:o + s]))
            except (SerdeError, ValueError, IndexError) as exc:
                raise DataError(f"{what}: ROS 1 message {i} of a batch does not convert to CDR ({exc})") from None
        return MessageBatch.from_list(out)

    def decodable(self) -> tuple[Ros2Batch, int, str]:
        """This batch, converted, without the messages that do not convert to CDR or decode (a damaged
        payload: a bit flip the bag did not catch), how many were left out and why the first failed.

        Each message is converted alone, so it is for a batch whose :meth:`columns` raised."""
        what = f"topic {self.topic!r} ({self.msgtype})"
        if self._convert is None:
            return self.select(np.array([], np.int64)), len(self), f"{what} of a ROS 1 bag cannot be decoded: {self._why}"
        from rosbags.serde import SerdeError

        raw = self._raw
        mv = memoryview(raw.buf)
        keep: list[int] = []
        out = []
        why = ""
        for i, (o, s) in enumerate(zip(raw.offsets.tolist(), raw.sizes.tolist())):
            try:
                out.append(self._convert(mv[o:o + s]))
            except (SerdeError, ValueError, IndexError) as exc:
                why = why or f"{what}: a ROS 1 message does not convert to CDR ({exc})"
                continue
            keep.append(i)
        cdr = Ros2Batch(self.channel, self.log_time[np.array(keep, np.int64)], MessageBatch.from_list(out),
                        self.watermark)
        good, _, why2 = cdr.decodable()
        return good, len(self) - len(good), why or why2


def _open(path: str) -> Any:
    """rosbags' reader, open; DataError naming the file (and rosbags' reason) if it refuses the bag."""
    from rosbags.rosbag1 import Reader, ReaderError

    try:
        r = Reader(Path(path))
        r.open()
    except (ReaderError, OSError, ValueError, AssertionError) as exc:
        raise DataError(f"{path}: rosbags cannot open this ROS 1 bag: {str(exc) or type(exc).__name__}") from None
    return r


def _scan(path: str) -> Ros1Scan:
    """The bag walked record by record (no index rosbags reads), its messages counted, not kept."""
    scan = Ros1Scan(path)
    for _ in walk_ros1(path, scan):
        pass
    return scan


def _channels(connections: Any) -> dict[int, tuple[ChannelInfo, Callable[[Any], Any] | None, str]]:
    out = {}
    for c in connections:
        fn, text, why = converter(c.msgtype, str(getattr(c.msgdef, "data", "") or ""))
        meta = {"ros1_md5sum": str(c.digest or "")}
        if why:
            meta["undecodable"] = why
        info = ChannelInfo(int(c.id), c.topic, "cdr", int(c.id), c.msgtype, "ros2msg" if text else "",
                           text.encode(), meta)
        out[int(c.id)] = (info, fn, why)
    return out


def ros1_topics(path: str) -> tuple[dict[str, str], dict[str, int], dict[str, str]]:
    """(topic -> message type, topic -> messages, topic -> why it cannot be decoded) of one ``.bag``
    (one without an index rosbags reads is walked record by record: :mod:`~streamosr.io.rosbag.ros1_stream`).

    Raises :class:`~streamosr.errors.UserError` naming the file when it is not a readable ROS 1 bag.
    """
    try:
        r = _open(path)
    except DataError:
        scan = _scan(path)
        topics, counts = {}, {}
        for c in scan.connections.values():
            topics.setdefault(c.topic, c.msgtype)
            counts[c.topic] = counts.get(c.topic, 0) + scan.counts.get(c.id, 0)
        bad = {info.topic: why for info, _, why in _channels(scan.connections.values()).values() if why}
        return topics, counts, bad
    try:
        topics, counts, bad = {}, {}, {}
        for topic, info in r.topics.items():
            topics[topic] = str(info.msgtype or "")
            counts[topic] = int(info.msgcount)
        for info, _, why in _channels(r.connections).values():
            if why:
                bad[info.topic] = why
        return topics, counts, bad
    finally:
        r.close()


def read_ros1(path: str, *, batch: int, window: int, damage: list[str],
              channels: dict[str, ChannelInfo] | None = None,
              unfinished: list[dict[str, Any]] | None = None) -> Iterator[list[Ros1Batch]]:
    """The messages of one ROS 1 bag as windows of :class:`Ros1Batch`.

    Damage is appended to ``damage`` (one line naming the file); the windows read before it
    are yielded first. A bag without an index rosbags reads is walked record by record and, if
    its recorder did not finish it, also appended to ``unfinished`` (path, where it ends,
    messages, last log time). ``channels`` (topic -> channel) is filled as topics are found.
    """
    try:
        reader = _open(path)
    except DataError as exc:
        yield from _read_walk(path, str(exc), batch=batch, window=window, damage=damage, channels=channels,
                              unfinished=unfinished)
        return
    read = 0
    try:
        chans = _channels(reader.connections)
        for info, _, _ in chans.values():
            if channels is not None:
                channels.setdefault(info.topic, info)
        rows = ((c.id, t, d) for c, t, d in reader.messages())
        try:
            for win in gather_windows(rows, batch=batch, window=window):
                out = []
                for cid, lt, msgs in win:
                    info, fn, why = chans[int(cid)]
                    out.append(Ros1Batch(info, lt, msgs, fn, why))
                    read += len(msgs)
                yield out
        except Exception as exc:  # rosbags' reader, bz2, lz4, struct: anything a damaged chunk raises
            what = f"{type(exc).__name__}: {exc}" if str(exc) else (
                "a message is not where the bag's index says: the index or a chunk is damaged")
            damage.append(f"{path}: damaged ROS 1 bag after message {read} ({what}); reading stopped there")
    finally:
        reader.close()


def _read_walk(path: str, refusal: str, *, batch: int, window: int, damage: list[str],
               channels: dict[str, ChannelInfo] | None,
               unfinished: list[dict[str, Any]] | None) -> Iterator[list[Ros1Batch]]:
    """A bag rosbags refused, walked record by record (connections are met as the walk goes)."""
    scan = Ros1Scan(path)
    chans: dict[int, tuple[ChannelInfo, Callable[[Any], Any] | None, str]] = {}
    unknown = 0
    try:
        for win in gather_windows(walk_ros1(path, scan), batch=batch, window=window):
            out = []
            for cid, lt, msgs in win:
                if int(cid) not in chans and int(cid) in scan.connections:
                    chans.update(_channels([scan.connections[int(cid)]]))
                    info = chans[int(cid)][0]
                    if channels is not None:
                        channels.setdefault(info.topic, info)
                if int(cid) not in chans:
                    unknown += len(msgs)
                    continue
                info, fn, why = chans[int(cid)]
                out.append(Ros1Batch(info, lt, msgs, fn, why))
            if out:
                yield out
    except UserError as exc:  # not a ROS 1 bag after all, or its bag header is damaged
        damage.append(f"{exc} ({refusal.split(': ', 1)[-1]}); nothing of it was read")
        return
    for info, _, _ in _channels(scan.connections.values()).values():
        if channels is not None:
            channels.setdefault(info.topic, info)
    extra = "".join(f"; {d}" for d in scan.damage)
    if unknown:
        extra += f"; {unknown} message(s) of connections the bag does not define skipped"
    if scan.unfinished:
        damage.append(scan.describe() + extra)
        if unfinished is not None:
            unfinished.append({"path": path, "storage": "ros1", "offset": scan.end, "size": scan.size,
                               "messages": scan.messages, "log_time": scan.last_log_time,
                               "detail": scan.problem or ros1_state(path)})
    else:
        damage.append(f"{scan.describe()} ({refusal.split(': ', 1)[-1]}){extra}")
