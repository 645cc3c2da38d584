"""The zenoh sink's ledger: which results the router has, so a restored pipeline publishes each once.

``put`` returns when zenoh has queued a sample, not when it has left the process: a worker
killed a moment after a put loses the sample (seen here: 11 kills of 15 right after a put lost
it). A ledger line written at the put would then tell the restored pipeline "already published"
and the result would never arrive. So a put is only *pending* here until a **fence** confirms it:
a query sent after it, on the same link at the same priority (reliable, FIFO), whose final reply
means the router has handled every sample before it. Only then is its line appended to the
ledger file (one unbuffered write). What the snapshot holds unconfirmed (no router reachable
within the fence's timeout) is kept in the snapshot with its payload and published again after a
restore.

A result can still come twice: when the process dies after the router has a sample but before
the fence's reply is back (one round trip to the router). Both copies carry the same topic, log
time, robot and trial id (the consumer's idempotency key); none is lost.

>>> import os, tempfile
>>> path = os.path.join(tempfile.mkdtemp(), "arm-1.published")
>>> led = Ledger(path)
>>> led.put(10, "/decisions", ["k", "/decisions", 10, "{}"])
>>> led.put(20, "/features", ["k", "/features", 20, "{}"])
>>> led.pending, led.size
(2, 0)
>>> led.confirm(1)  # the fence sent after the first put came back
>>> open(path).read(), led.size, led.unconfirmed()
('10\\t/decisions\\n', 14, [['k', '/features', 20, '{}']])
"""

from __future__ import annotations

import os
import threading
from collections import deque
from typing import Any

__all__ = ["CLOSE_FENCE_S", "FENCE_TIMEOUT_S", "SNAPSHOT_FENCE_S", "Ledger", "fence_key"]

#: the default wait of :meth:`Ledger.fence` for the router to confirm what was published
FENCE_TIMEOUT_S = 2.0
#: a snapshot's wait: short, because the pipeline waits with it (and while a full receive queue
#: holds zenoh's receive thread, the reply waits for the pipeline): what it does not confirm is
#: kept in the snapshot and published again after a restore (a duplicate at worst, never a loss)
SNAPSHOT_FENCE_S = 0.1
#: the wait at the end of a run, before the sink's publishers go
CLOSE_FENCE_S = 2.0


def fence_key(root: str, epoch: int) -> str:
    """The key a sink's fences query: no queryable answers it, so the router's final reply is all.

    >>> fence_key("streamosr", 7)
    'streamosr/_fence/7'
    """
    return f"{root}/_fence/{epoch}"


class Ledger:
    """Lines ``log_time<TAB>topic`` of the results the router confirmed, appended to ``path``.

    ``put`` records a result as pending (with ``again``, what the sink needs to publish it again); :meth:`fence` and :meth:`fence_async` confirm what was put before them;
    :attr:`size` is the file's length, what a snapshot holds.
    """

    def __init__(self, path: str):
        self.path = path
        self.size = 0
        self.continued = False  # restored: the file goes on; otherwise truncated at the first write
        self._fd: int | None = None
        self._lock = threading.Lock()
        self._pending: deque[tuple[int, bytes, list[Any]]] = deque()
        self._puts = 0
        self._in_flight = False
        self.fences = 0
        self.unconfirmed_fences = 0

    @property
    def pending(self) -> int:
        with self._lock:
            return len(self._pending)

    def put(self, log_time: int, topic: str, again: list[Any]) -> None:
        with self._lock:
            self._pending.append((self._puts, f"{int(log_time)}\t{topic}\n".encode(), again))
            self._puts += 1

    def confirm(self, upto: int) -> None:
        """The router has every result put before the ``upto``-th: append their lines."""
        with self._lock:
            lines = []
            while self._pending and self._pending[0][0] < upto:
                lines.append(self._pending.popleft()[1])
            if lines:
                self._write(b"".join(lines))

    def _write(self, data: bytes) -> None:
        if self._fd is None:
            os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
            if not self.continued:  # a fresh pipeline: nothing of an older ledger applies
                os.ftruncate(self._fd, 0)
                self.size = 0
        os.write(self._fd, data)
        self.size += len(data)

    def unconfirmed(self) -> list[list[Any]]:
        """The ``again`` of each result put and not confirmed, in order."""
        with self._lock:
            return [again for _, _, again in self._pending]

    # -- fences ---------------------------------------------------------------------------
    def fence(self, session: Any, key: str, timeout: float = FENCE_TIMEOUT_S) -> bool:
        """Wait for the router to confirm every pending result; True when none is left pending."""
        with self._lock:
            if not self._pending:
                return True
            upto = self._puts
        ok = _confirmed(session, list(session.get(key, **_fence_args(timeout))))
        self.fences += 1
        if ok:
            self.confirm(upto)
        else:
            self.unconfirmed_fences += 1
        return ok and not self.pending

    def fence_async(self, session: Any, key: str, timeout: float = 10.0) -> None:
        """Send a fence for what is pending; its reply confirms it (on zenoh's thread)."""
        import zenoh  # deferred: an optional transport; this module loads without it

        with self._lock:
            if self._in_flight or not self._pending:
                return
            self._in_flight = True
            upto = self._puts
        replies: list[Any] = []

        def done() -> None:
            ok = _confirmed(session, replies)
            with self._lock:
                self._in_flight = False
                self.fences += 1
                if not ok:
                    self.unconfirmed_fences += 1
            if ok:
                self.confirm(upto)

        try:
            session.get(key, zenoh.handlers.Callback(replies.append, done), **_fence_args(timeout))
        except Exception:  # a closed session: the next fence (or the snapshot's) tries again
            with self._lock:
                self._in_flight = False

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _fence_args(timeout: float) -> dict[str, Any]:
    """A query the way a result is put (priority data, blocking, reliable), never answered locally."""
    import zenoh  # deferred: an optional transport; this module loads without it

    return {"timeout": timeout, "priority": zenoh.Priority.DATA,
            "congestion_control": zenoh.CongestionControl.BLOCK,
            "allowed_destination": zenoh.Locality.REMOTE}


def _confirmed(session: Any, replies: list[Any]) -> bool:
    """A fence confirms when it ended without an error reply (a timeout is one) while connected:
    with no router or peer the query ends at once, and so did every sample before it."""
    if any(getattr(r, "err", None) is not None for r in replies):
        return False
    try:
        info = session.info
        return bool(info.routers_zid() or info.peers_zid())
    except Exception:
        return False
