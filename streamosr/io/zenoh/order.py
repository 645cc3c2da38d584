"""Put one robot's samples back in the order the robot published them.

zenoh keeps the order of one key's samples (an ``AdvancedSubscriber`` holds a key's later
samples until a missed one is recovered or given up), but not across keys: history and
recovered samples come key by key from each key's cache. A robot's pipeline needs the robot's
order across its keys (a trial's start event before its samples, its end event after them), so
a robot's publisher numbers every put with one robot-wide counter (the attachment's ``order``,
version 2, :func:`streamosr.io.zenoh.keys.attachment_order`) and :class:`Resequencer` releases
samples in that order: at once when a sample is the next one (the live case: no added latency),
held while an earlier one is still on its way (from another key's cache), and given up after
``hold_s`` (the earlier ones are lost: the per-key sequence numbers then count them). A sample
whose order is below the next expected one was already processed (covered by a restored
snapshot, or a duplicate): it is dropped and counted.

>>> rs = Resequencer(hold_s=1.0)
>>> rs.push(7, 0, "a", now=0.0), rs.push(7, 2, "c", now=0.1), rs.push(7, 1, "b", now=0.2)
(['a'], [], ['b', 'c'])
>>> rs.push(7, 1, "b again", now=0.3), rs.duplicates
([], 1)
>>> rs.push(7, 5, "f", now=0.4), rs.expire(now=1.0), rs.expire(now=1.5), rs.skipped
([], [], ['f'], 2)
"""

from __future__ import annotations

from typing import Any

__all__ = ["Resequencer"]


class Resequencer:
    """One robot's samples in publication order (see the module documentation).

    ``push(epoch, order, item, now)`` returns the items now in order; ``expire(now)`` gives up
    a hole older than ``hold_s`` and returns what follows it; ``flush()`` gives up every hole
    at once (zenoh reported the missing samples lost). A new ``epoch`` (the robot's publisher
    restarted) first releases what is held of the old one, in order, then starts again from 0.
    """

    __slots__ = ("hold_s", "epoch", "next", "pending", "hole_since", "duplicates", "skipped", "held")

    def __init__(self, hold_s: float = 1.0):
        self.hold_s = float(hold_s)
        self.epoch: int | None = None
        self.next: int | None = None  # None: no position yet (a fresh robot, no snapshot)
        self.pending: dict[int, Any] = {}
        self.hole_since: float | None = None
        self.duplicates = 0  # samples at an order already passed (already processed)
        self.skipped = 0  # orders given up (never came)
        self.held = 0  # samples that had to wait for an earlier one

    def push(self, epoch: int, order: int, item: Any, now: float) -> list[Any]:
        out: list[Any] = []
        if epoch != self.epoch:
            if self.epoch is not None and self.pending:
                out += self.flush()
            self.epoch, self.next, self.pending, self.hole_since = epoch, None, {}, None
        nxt = self.next
        if (nxt is not None and order < nxt) or order in self.pending:
            self.duplicates += 1
            return out
        if nxt is None and order == 0:
            nxt = self.next = 0
        if order == nxt:
            out.append(item)
            self.next = order + 1
            if self.pending:
                out += self._run(now)
            return out
        self.pending[order] = item
        self.held += 1
        if self.hole_since is None:
            self.hole_since = now
        return out

    def _run(self, now: float) -> list[Any]:
        out: list[Any] = []
        pending = self.pending
        nxt = self.next
        while nxt in pending:
            out.append(pending.pop(nxt))
            nxt += 1
        self.next = nxt
        self.hole_since = now if pending else None
        return out

    def expire(self, now: float) -> list[Any]:
        if not self.pending or self.hole_since is None or now - self.hole_since < self.hold_s:
            return []
        return self._give_up(now)

    def flush(self) -> list[Any]:
        out: list[Any] = []
        while self.pending:
            out += self._give_up(self.hole_since or 0.0)
        return out

    def _give_up(self, now: float) -> list[Any]:
        first = min(self.pending)
        if self.next is not None:
            self.skipped += first - self.next
        self.next = first
        return self._run(now)

    def to_state(self) -> list[int]:
        """``[epoch, next]`` (``-1`` for none) for a snapshot: what was processed."""
        return [-1 if self.epoch is None else self.epoch, -1 if self.next is None else self.next]

    @classmethod
    def from_state(cls, state: list[int], hold_s: float = 1.0) -> Resequencer:
        """A resequencer at the position :meth:`to_state` returned (nothing pending)."""
        rs = cls(hold_s)
        epoch, nxt = (int(v) for v in state)
        rs.epoch = None if epoch == -1 else epoch
        rs.next = None if nxt == -1 else nxt
        return rs
