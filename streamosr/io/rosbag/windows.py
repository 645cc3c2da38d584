"""Messages that a reader yields one at a time, gathered into per-topic batches.

rosbags' readers (sqlite3 storage, ROS 1 bags) yield ``(connection, log time, bytes)``
one message at a time, in log-time order. :func:`gather_windows` collects them into
**windows** of about ``window`` messages (cut only where the log time changes); each window becomes one batch per topic
(at most ``batch`` messages each: the raw payloads concatenated into one buffer with
offsets, :class:`~streamosr.io.ros2_cdr.MessageBatch`), sorted by their last log time
as the batches of one MCAP chunk are. Downstream then sees numpy batches only, never a
Python object per message.

>>> rows = [(1, 10, b"a"), (2, 11, b"bb"), (1, 12, b"c")]
>>> [[(cid, lt.tolist(), [b.data(i) for i in range(len(b))]) for cid, lt, b in w]
...  for w in gather_windows(iter(rows), batch=8, window=8)]
[[(2, [11], [b'bb']), (1, [10, 12], [b'a', b'c'])]]
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import numpy as np

from streamosr.io.rosbag.cdr import MessageBatch

__all__ = ["gather_windows"]


def _batches(lts: dict[int, list[int]], datas: dict[int, list[bytes]], batch: int) -> list[
        tuple[int, np.ndarray, MessageBatch]]:
    out = []
    for cid, lt in lts.items():
        lt_a = np.asarray(lt, np.int64)
        d = datas[cid]
        for a in range(0, lt_a.size, batch):
            out.append((cid, lt_a[a:a + batch], MessageBatch.from_list(d[a:a + batch])))
    out.sort(key=lambda x: int(x[1][-1]))
    return out


def gather_windows(rows: Iterable[tuple[int, int, bytes]], *, batch: int,
                   window: int) -> Iterator[list[tuple[int, np.ndarray, MessageBatch]]]:
    """``(channel id, log time, payload)`` rows to windows of ``(channel id, log times, batch)``.

    A window holds at least ``window`` messages (the last one fewer), and is never cut between two
    messages of the same log time, so that a watermark at a window's end is exact: every message
    up to its last log time has been read.

    Exceptions raised by ``rows`` propagate after the messages read before them are yielded
    (a damaged file keeps what came before the damage).
    """
    lts: dict[int, list[int]] = {}
    datas: dict[int, list[bytes]] = {}
    n = 0
    last = None
    try:
        for cid, lt, data in rows:
            if n >= window and lt != last:  # never between two messages of one log time
                yield _batches(lts, datas, batch)
                lts, datas, n = {}, {}, 0
            try:
                lts[cid].append(lt)
                datas[cid].append(data)
            except KeyError:
                lts[cid] = [lt]
                datas[cid] = [data]
            n += 1
            last = lt
    except Exception:  # damage: what was read before it goes out first
        if n:
            yield _batches(lts, datas, batch)
        raise
    if n:
        yield _batches(lts, datas, batch)
