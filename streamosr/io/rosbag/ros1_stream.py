"""ROS 1 bags without a usable index, read record by record from the start.

rosbags' ROS 1 reader (``rosbags.rosbag1.Reader``) reads a bag through its index: the
connection and chunk info records at the end of the file, found by the bag header's
``index_pos``. ``rosbag record`` writes them when it stops, so a recorder that was killed
leaves a ``.bag.active`` without them (``index_pos`` 0), and a bag cut short (a copy that did
not finish, a full disk) has its index past the end of the file. rosbags refuses both.

:func:`walk_ros1` reads such a file as a stream (bag format v2.0), with rosbags' own record
parser (``rosbags.rosbag1.reader.Header``, ``read_uint32``, its decompressors): the bag header
(op 0x03), then chunks (0x05; uncompressed, bz2 or lz4) holding connection (0x07) and message
data (0x02) records, the index data records (0x04) after each chunk and, in a finished bag, the
connection and chunk info (0x06) records of the index. The chunk a killed recorder had open
claims size 0 in its header (``rosbag record`` fills the sizes in when it closes a chunk), and a
chunk cut by the end of the file holds less than its header says: the complete message records
at the start of either are read (bz2 and lz4 data only as far as it decompresses). A damaged
chunk whose record is intact is skipped; a damaged record header ends the walk. What the walk
found (connections, messages per connection, where it ended and why) is a :class:`Ros1Scan`.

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
>>> ros1_state(bag)
''
>>> data = open(bag, "rb").read()
>>> cut = bag + ".active"
>>> at = data.index(b"index_pos=") + 10  # as rosbags' writer leaves it before it closes the bag
>>> _ = open(cut, "wb").write(data[:at] + bytes(8) + data[at + 8:])
>>> ros1_state(cut)
'the bag header has no index position: the recorder did not close it'
>>> scan = Ros1Scan(cut)
>>> [(cid, t, bytes(d)) for cid, t, d in walk_ros1(cut, scan)][0]
(0, 10, b'\\x04\\x00\\x00\\x00hi 0')
>>> scan.messages, scan.last_log_time, scan.indexed, [c.topic for c in scan.connections.values()]
(3, 12, False, ['/chatter'])
"""

from __future__ import annotations

import bz2
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from typing import Any

from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag1,
    MessageDefinition,
    MessageDefinitionFormat,
)
from rosbags.rosbag1.reader import (
    Header,
    ReaderError,
    RecordType,
    decompressors,
    normalize,
    read_uint32,
)
from rosbags.typesys.msg import normalize_msgtype

from streamosr.errors import UserError
from streamosr.io.rosbag.unfinished import describe_end

__all__ = ["Ros1Scan", "ros1_state", "walk_ros1"]

_MAGIC = b"#ROSBAG V2.0\n"
#: what a damaged or cut record raises in rosbags' parser (and ``RecordType`` for an unknown op)
_BAD = (ReaderError, ValueError, KeyError, OSError, RuntimeError, EOFError)


@dataclass
class Ros1Scan:
    """What :func:`walk_ros1` found in one ROS 1 bag.

    ``indexed``: the bag header gives an index position; ``index_read``: the walk reached the
    index (a finished bag); ``end``: the byte offset after the last complete record; ``messages``
    and ``last_log_time`` (ns, -1 for none): the complete messages read; ``problem``: what ended
    the walk before the end of the file (empty if nothing did); ``damage``: chunks skipped.
    """

    path: str
    size: int = 0
    indexed: bool = False
    index_pos: int = 0
    index_read: bool = False
    end: int = 0
    messages: int = 0
    last_log_time: int = -1
    problem: str = ""
    connections: dict[int, Connection] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    damage: list[str] = field(default_factory=list)

    @property
    def unfinished(self) -> bool:
        """The recorder did not finish the file: no index position, the index past its end, or the
        file cut inside its index."""
        return not self.indexed or self.index_pos >= self.size or (bool(self.problem) and self.end >= self.index_pos)

    def describe(self) -> str:
        """One line: the file, that it is unfinished or damaged, and where it ends."""
        if self.unfinished:
            why = self.problem or ("the index position is past the end of the file" if self.indexed else
                                   "every chunk before the end of the file read")
            return describe_end(self.path, self.end, self.size, self.messages, self.last_log_time, why,
                                missing="no index records: " + ("the file is cut short before or inside its index"
                                                                if self.indexed else "the recorder did not close it"))
        last = f", the last at log time {self.last_log_time} ns" if self.messages else ""
        return (f"{self.path}: damaged ROS 1 bag (rosbags cannot read its index; read record by record): the last "
                f"complete record ends at byte {self.end} of {self.size}"
                + (f" ({self.problem})" if self.problem else "") + f"; {self.messages} complete messages read{last}")


def _bag_header(f: Any, path: str) -> tuple[int, int]:
    """(index position, byte offset after the bag header record) of the open file ``f``."""
    if f.read(len(_MAGIC)) != _MAGIC:
        raise UserError(f"{path}: not a ROS 1 bag (v2.0): it does not start with '#ROSBAG V2.0'")
    try:
        header = Header.read(f, RecordType.BAGHEADER)
        pos = header.get_uint64("index_pos")
        f.seek(read_uint32(f), os.SEEK_CUR)  # the header record's padding
    except _BAD as exc:
        raise UserError(f"{path}: a ROS 1 bag whose bag header record is damaged ({exc})") from None
    return pos, f.tell()


def ros1_state(path: str) -> str:
    """Why the ROS 1 bag at ``path`` has no index rosbags can read (its recorder did not close it,
    or it is cut short), or ``''``; only its header is read."""
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as f:
            pos, _ = _bag_header(f, path)
    except (OSError, UserError):
        return ""
    if pos == 0:
        return "the bag header has no index position: the recorder did not close it"
    if pos >= size:
        return f"the file is cut short: its index would start at byte {pos:,}, past its end ({size:,} bytes)"
    return ""


def _connection(header: Header, body: Header) -> Connection:
    """A rosbags connection from a connection record's header and data (as rosbags' reader reads it)."""
    callerid = body.get_string("callerid") if "callerid" in body else None
    latching = body.get_string("latching") if "latching" in body else None
    return Connection(header.get_uint32("conn"), normalize(header.get_string("topic")),
                      normalize_msgtype(body.get_string("type")),
                      MessageDefinition(MessageDefinitionFormat.MSG, body.get_string("message_definition")),
                      body.get_string("md5sum"), 0,
                      ConnectionExtRosbag1(callerid, int(latching) if latching not in (None, "") else None), None)


def _partial(compression: str, data: bytes) -> bytes:
    """As much of a chunk's compressed data as decompresses (the data of a chunk cut short)."""
    if compression == "none":
        return data
    try:
        if compression == "bz2":
            return bz2.BZ2Decompressor().decompress(data)
        if compression == "lz4":
            # deferred: lz4 comes with rosbags; only a cut lz4 chunk needs its streaming decompressor
            from lz4.frame import LZ4FrameDecompressor

            return bytes(LZ4FrameDecompressor().decompress(data))
    except _BAD:
        return b""
    return b""


def _chunk_records(raw: bytes, scan: Ros1Scan, whole: bool) -> Iterator[tuple[int, int, bytes]]:
    """The connection and message records of one chunk's data; a record cut (or damaged) ends it."""
    bio = BytesIO(raw)
    n = len(raw)
    while bio.tell() < n:
        at = bio.tell()
        try:
            header = Header.read(bio)
            op = header.get_uint8("op")
            if op == RecordType.CONNECTION:
                conn = _connection(header, Header.read(bio))
                scan.connections.setdefault(conn.id, conn)
                continue
            size = read_uint32(bio)
            data = raw[bio.tell():bio.tell() + size]
            if len(data) != size:
                raise ReaderError(f"a record of {size} bytes at byte {at} of {n}")
            bio.seek(size, os.SEEK_CUR)
            if op != RecordType.MSGDATA:
                continue
            cid, t = header.get_uint32("conn"), header.get_time("time")
        except _BAD as exc:
            if whole:
                scan.damage.append(f"a damaged record inside the chunk at byte {at} of {n} ({exc}; the rest of the "
                                   "chunk skipped)")
            return
        scan.counts[cid] = scan.counts.get(cid, 0) + 1
        scan.messages += 1
        scan.last_log_time = max(scan.last_log_time, t)
        yield cid, t, data


def walk_ros1(path: str, scan: Ros1Scan | None = None) -> Iterator[tuple[int, int, bytes]]:
    """``(connection id, log time, ROS 1 payload)`` of every complete message of the bag at ``path``,
    in the order the file holds them; what was found is filled into ``scan``.

    Raises :class:`~streamosr.errors.UserError` naming the file if it is not a ROS 1 bag or its
    bag header is damaged; damage further on ends the walk (``scan.problem``), never raises.
    """
    scan = scan if scan is not None else Ros1Scan(path)
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror or exc})") from None
    with f:
        scan.size = size = os.fstat(f.fileno()).st_size
        scan.index_pos, scan.end = _bag_header(f, path)
        scan.indexed = scan.index_pos != 0
        while f.tell() < size:
            at = f.tell()
            try:
                header = Header.read(f)
                op = header.get_uint8("op")
                if op == RecordType.CONNECTION:
                    conn = _connection(header, Header.read(f))
                    scan.connections.setdefault(conn.id, conn)
                    scan.end = f.tell()
                    continue
                dsize = read_uint32(f)
                if op == RecordType.CHUNK:
                    compression = header.get_string("compression")
                    declared = header.get_uint32("size")
            except _BAD as exc:
                scan.problem = ("the file ends inside a record" if f.tell() >= size else
                                f"a damaged record header at byte {at} ({exc})")
                break
            if op == RecordType.CHUNK:
                still_open = dsize == 0 and declared == 0
                if still_open or f.tell() + dsize > size:
                    yield from _chunk_records(_partial(compression, f.read()), scan, whole=False)
                    scan.problem = ("the last chunk is still open, its header giving no size: the recorder was "
                                    "writing it; what of it is complete is read" if still_open else
                                    "the file ends inside a chunk; what of it is complete is read")
                    break
                data = f.read(dsize)
                try:
                    raw = decompressors[compression](data)
                except _BAD as exc:
                    scan.damage.append(f"a damaged chunk at byte {at} ({type(exc).__name__}: {exc}; skipped)")
                else:
                    yield from _chunk_records(raw, scan, whole=True)
            elif f.tell() + dsize > size:
                scan.problem = "the file ends inside a record"
                break
            elif op == RecordType.MSGDATA:  # a bag written without chunks
                data = f.read(dsize)
                try:
                    cid, t = header.get_uint32("conn"), header.get_time("time")
                except _BAD as exc:
                    scan.problem = f"a damaged message record at byte {at} ({exc})"
                    break
                scan.counts[cid] = scan.counts.get(cid, 0) + 1
                scan.messages += 1
                scan.last_log_time = max(scan.last_log_time, t)
                yield cid, t, data
            else:
                if op == RecordType.CHUNK_INFO:
                    scan.index_read = True
                elif op not in (RecordType.IDXDATA, RecordType.BAGHEADER):
                    scan.problem = f"a record of unknown op code {op:#04x} at byte {at}"
                    break
                f.seek(dsize, os.SEEK_CUR)
            scan.end = f.tell()
    return
