"""The rows of a rosbag2 ``.db3`` that SQLite cannot reach: its table leaf pages, read one by one.

SQLite finds a table's rows from the table's root page down through interior pages. rosbag2
appends messages, so the interior pages that lead to the early rows are rewritten as the table
grows, often near the end of the file: a ``.db3`` cut short (a copy that did not finish, a full
disk) can hold thousands of complete rows on its leaf pages that SQLite no longer reaches (a cut
at 10 % often gives SQLite nothing at all). This module reads the file as the SQLite file format
lays it out (https://www.sqlite.org/fileformat2.html): the page size from the header, every page
whose type byte says *table leaf* (0x0D), each cell's row id and record, and keeps the records
shaped as rosbag2's ``messages`` rows: ``(id INTEGER PRIMARY KEY, topic_id INTEGER, timestamp
INTEGER, data BLOB)``, the id stored as NULL (an alias of the row id). A record whose payload
spills onto an overflow page past the end of the file is counted, not returned.

>>> import os, sqlite3, tempfile
>>> path = os.path.join(tempfile.mkdtemp(), "bag.db3")
>>> con = sqlite3.connect(path)
>>> _ = con.execute("CREATE TABLE messages (id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, "
...                 "timestamp INTEGER NOT NULL, data BLOB NOT NULL)")
>>> _ = con.executemany("INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)",
...                     [(1, 10 * k, bytes([k % 256]) * 40) for k in range(1, 301)])
>>> con.commit(); con.close()
>>> scan = scan_messages(path)
>>> len(scan.rows), scan.rows[0][:3], scan.rows[-1][:3], scan.lost
(300, (1, 1, 10), (300, 1, 3000), 0)
>>> cut = path + ".cut"
>>> _ = open(cut, "wb").write(open(path, "rb").read()[: os.path.getsize(path) // 2])
>>> part = scan_messages(cut)  # the first half: the table's root page (its row ids) came after it
>>> len(part.rows), [r[0] for r in part.rows] == list(range(1, 81))
(80, True)
"""

from __future__ import annotations

import mmap
from dataclasses import dataclass, field

__all__ = ["PageScan", "scan_messages"]

_MAGIC = b"SQLite format 3\x00"
_TABLE_LEAF = 0x0D


@dataclass
class PageScan:
    """``rows``: ``(row id, topic id, log time, data)`` sorted by row id (one per row id);
    ``lost``: records cut off (overflow pages past the end); ``pages``: the pages read."""

    rows: list[tuple[int, int, int, bytes]] = field(default_factory=list)
    lost: int = 0
    pages: int = 0


def _varint(buf: bytes | mmap.mmap, at: int) -> tuple[int, int]:
    """SQLite's big-endian varint at ``at``: (value, next offset)."""
    v = 0
    for i in range(8):
        b = buf[at + i]
        v = (v << 7) | (b & 0x7F)
        if b < 0x80:
            return v, at + i + 1
    return (v << 8) | buf[at + 8], at + 9


_INT_BYTES = {1: 1, 2: 2, 3: 3, 4: 4, 5: 6, 6: 8}


def _message(payload: bytes) -> tuple[int, int, bytes] | None:
    """(topic id, log time, data) of a record shaped as a ``messages`` row, else None."""
    try:
        hsize, at = _varint(payload, 0)
        types = []
        while at < hsize and len(types) < 5:
            t, at = _varint(payload, at)
            types.append(t)
    except IndexError:
        return None
    if len(types) != 4 or types[0] != 0 or types[3] < 12 or types[3] % 2:
        return None
    pos = hsize
    ints = []
    for t in types[1:3]:
        if t in (8, 9):
            ints.append(t - 8)
            continue
        n = _INT_BYTES.get(t)
        if n is None:
            return None
        ints.append(int.from_bytes(payload[pos:pos + n], "big", signed=True))
        pos += n
    size = (types[3] - 12) // 2
    data = payload[pos:pos + size]
    if len(data) != size:
        return None
    return ints[0], ints[1], bytes(data)


def scan_messages(path: str) -> PageScan:
    """Every ``messages`` row on the table leaf pages of the SQLite file ``path`` (see the module)."""
    out = PageScan()
    with open(path, "rb") as f:
        size = f.seek(0, 2)
        if size < 100:
            return out
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            if buf[:16] != _MAGIC:
                return out
            page = int.from_bytes(buf[16:18], "big")
            page = 65536 if page == 1 else page
            if page < 512 or page & (page - 1):
                return out
            usable = page - buf[20]
            found: dict[int, tuple[int, int, bytes]] = {}
            for start in range(0, size - page + 1, page):
                head = start + (100 if start == 0 else 0)
                if buf[head] != _TABLE_LEAF:
                    continue
                out.pages += 1
                cells = int.from_bytes(buf[head + 3:head + 5], "big")
                for k in range(cells):
                    ptr = head + 8 + 2 * k
                    if ptr + 2 > start + page:
                        break
                    at = start + int.from_bytes(buf[ptr:ptr + 2], "big")
                    if not start < at < start + page:
                        continue
                    try:
                        plen, at = _varint(buf, at)
                        rowid, at = _varint(buf, at)
                    except IndexError:
                        continue
                    payload = _payload(buf, at, plen, usable, page, size)
                    if payload is None:
                        out.lost += 1
                        continue
                    msg = _message(payload)
                    if msg is not None and rowid > 0:
                        found[rowid] = msg
            out.rows = [(rid, *found[rid]) for rid in sorted(found)]
    return out


def _payload(buf: mmap.mmap, at: int, plen: int, usable: int, page: int, size: int) -> bytes | None:
    """A cell's payload of ``plen`` bytes from ``at``, following its overflow pages; None when cut."""
    x = usable - 35
    if plen <= x:
        data = buf[at:at + plen]
        return data if len(data) == plen else None
    m = ((usable - 12) * 32 // 255) - 23
    k = m + (plen - m) % (usable - 4)
    local = k if k <= x else m
    parts = [buf[at:at + local]]
    nxt = int.from_bytes(buf[at + local:at + local + 4], "big")
    left = plen - local
    seen = 0
    while left > 0:
        off = (nxt - 1) * page
        if nxt < 1 or off + page > size or seen > size // page:
            return None
        take = min(left, usable - 4)
        parts.append(buf[off + 4:off + 4 + take])
        nxt = int.from_bytes(buf[off:off + 4], "big")
        left -= take
        seen += 1
    return b"".join(parts)
