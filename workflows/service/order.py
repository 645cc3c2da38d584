"""The recogniser service's input order: every robot's feature rows in one deterministic sequence.

A row's key is ``(log time, robot, session, object, repetition)``: the log time is the
exploration's end (the log time of the trial end that completed it, the stamp the worker puts
in the attachment), then the robot id and the row's own identity break ties. Rows are decided
in key order. Live, a row is held until no row with a smaller key can still come:

- every robot whose pipeline is alive (its ``pipeline/<worker>`` liveliness token) has shown
  progress past the row's log time (its *watermark*: the largest log time of anything the
  service received from it: feature rows and the ``progress`` topics, trial ends by default),
  strictly (``mark > t``), the row's own robot included;
- a robot whose pipeline is gone does not hold anything back once ``linger_s`` (wall clock)
  has passed since its token went and since anything last came from it: a liveliness
  declaration travels ahead of queued data, so a worker's last rows may come just after its
  token's end; nor does a robot whose pipeline has not appeared yet: ``expect`` (the fleet's
  size) holds every row until that many robots' pipelines have appeared;
- a robot alive but without progress for ``idle_s`` (wall clock) stops holding rows back
  (counted in ``idle_releases``); a row of it that then arrives behind the released ones is
  *late*: counted, decided at once, and the only way live and replay can differ;
- keys are kept for ``horizon_s`` of log time behind the stream (to tell duplicates); a row
  older than that is *stale*: dropped and counted.

A replay of the same rows (:meth:`RowOrder.release` with ``final=True``) therefore releases
them in the same order as live, late rows apart. Duplicates (a key already released or
pending: a republished row) are dropped and counted.

>>> o = RowOrder()
>>> o.set_alive("arm-1", True); o.set_alive("arm-2", True)
>>> o.add("arm-2", 50, {"session": "s2", "object": "cup", "repetition": 0})
'pending'
>>> o.release()         # arm-1 has shown nothing yet: it may still send an earlier row
[]
>>> o.mark("arm-1", 60); o.mark("arm-2", 55)
>>> [(e.robot, e.log_time) for e in o.release()]
[('arm-2', 50)]
>>> o.add("arm-1", 40, {"session": "s1", "object": "cup", "repetition": 0})
'late'
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field
from typing import Any

__all__ = ["OrderedRow", "RowOrder", "row_key"]

Key = tuple[int, str, str, str, int]


def row_key(robot: str, log_time: int, row: dict[str, Any]) -> Key:
    """The sort key of one robot's feature row (its JSON)."""
    return (int(log_time), robot, str(row.get("session", "")), str(row.get("object", "")),
            int(row.get("repetition", 0) or 0))


@dataclass(order=True)
class OrderedRow:
    """One feature row waiting for its turn: its key, robot, log time and JSON."""

    key: Key
    robot: str = field(compare=False)
    log_time: int = field(compare=False)
    row: dict[str, Any] = field(compare=False)

    def to_state(self) -> dict[str, Any]:
        return {"key": list(self.key), "robot": self.robot, "log_time": self.log_time, "row": self.row}

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> OrderedRow:
        k = s["key"]
        return cls((int(k[0]), str(k[1]), str(k[2]), str(k[3]), int(k[4])), s["robot"], int(s["log_time"]),
                   dict(s["row"]))


class RowOrder:
    """Hold feature rows until their turn (see the module documentation for the rule)."""

    def __init__(self, idle_s: float = 0.0, horizon_s: float = 3600.0, linger_s: float = 0.0):
        if idle_s < 0:
            raise ValueError(f"idle_s must be >= 0; got {idle_s}")
        if linger_s < 0:
            raise ValueError(f"linger_s must be >= 0; got {linger_s}")
        if horizon_s <= 0:
            raise ValueError(f"horizon_s must be > 0; got {horizon_s}")
        self.idle_s = idle_s
        self.horizon_s = horizon_s
        self.linger_s = linger_s
        self._gone_at: dict[str, float] = {}
        self._rx_at: dict[str, float] = {}
        self._horizon_ns = int(horizon_s * 1e9)
        self._idle: set[str] = set()
        self._pending: list[OrderedRow] = []
        self._pending_keys: set[Key] = set()
        self._late: list[OrderedRow] = []
        self._released: set[Key] = set()
        self.last: Key | None = None
        self.marks: dict[str, int] = {}
        self._advanced_at: dict[str, float] = {}
        self._alive: dict[str, int] = {}
        self.counts = {"rows": 0, "released": 0, "duplicates": 0, "late": 0, "idle_releases": 0, "stale": 0}

    # -- what arrives -----------------------------------------------------------------
    def mark(self, robot: str, log_time: int, now: float = 0.0) -> None:
        """``robot`` has progressed to ``log_time`` (anything it published; not a row itself)."""
        self._rx_at[robot] = now
        if log_time > self.marks.get(robot, -1):
            self.marks[robot] = int(log_time)
            self._advanced_at[robot] = now
            self._idle.discard(robot)

    def set_alive(self, robot: str, alive: bool, now: float = 0.0) -> None:
        """A pipeline serving ``robot`` appeared (``True``) or went away (``False``) at ``now``."""
        n = self._alive.get(robot, 0) + (1 if alive else -1)
        self._alive[robot] = max(n, 0)
        if n <= 0:
            self._gone_at[robot] = now
        else:
            self._gone_at.pop(robot, None)

    def _lingering(self, robot: str, now: float | None) -> bool:
        """Whether a robot whose pipelines are all gone may still have rows on the way."""
        if not self.linger_s or now is None or robot not in self._gone_at:
            return False
        return (now - self._gone_at[robot] < self.linger_s
                or now - self._rx_at.get(robot, self._gone_at[robot]) < self.linger_s)

    def alive(self) -> list[str]:
        return sorted(r for r, n in self._alive.items() if n > 0)

    def add(self, robot: str, log_time: int, row: dict[str, Any], now: float = 0.0) -> str:
        """Take one row; returns ``"pending"``, ``"duplicate"`` (dropped), ``"late"`` (its turn
        has passed: the caller decides it at once, see :meth:`take_late`) or ``"stale"`` (older
        than ``horizon_s`` behind the stream: dropped, as keys that old are no longer kept to
        tell a duplicate)."""
        key = row_key(robot, log_time, row)
        self.counts["rows"] += 1
        self.mark(robot, log_time, now)
        front = self.last[0] if self.last is not None else max(self.marks.values())
        if key[0] < front - self._horizon_ns:
            self.counts["stale"] += 1
            return "stale"
        if key in self._released or key in self._pending_keys:
            self.counts["duplicates"] += 1
            return "duplicate"
        if self.last is not None and key < self.last:
            self.counts["late"] += 1
            self._released.add(key)
            self._late.append(OrderedRow(key, robot, int(log_time), row))
            return "late"
        heapq.heappush(self._pending, OrderedRow(key, robot, int(log_time), row))
        self._pending_keys.add(key)
        return "pending"

    # -- what leaves -----------------------------------------------------------------
    def _blocked(self, t: int, now: float | None) -> bool:
        for robot in self.alive():
            if self.marks.get(robot, -1) > t:
                continue
            if self.idle_s and now is not None and now - self._advanced_at.get(robot, now) >= self.idle_s:
                if robot not in self._idle:  # once per silence, not per call
                    self._idle.add(robot)
                    self.counts["idle_releases"] += 1
                continue
            return True
        return any(self.marks.get(r, -1) <= t and self._lingering(r, now)
                   for r, n in self._alive.items() if n == 0)

    def lingering(self, now: float | None) -> bool:
        """Whether any robot whose pipeline went is still within ``linger_s``."""
        return any(self._lingering(r, now) for r, n in self._alive.items() if n == 0)

    def release(self, now: float | None = None, *, final: bool = False, expect: int = 0) -> list[OrderedRow]:
        """The rows whose turn has come, in key order (``final``: every pending row). ``expect``:
        nothing before that many robots' pipelines have appeared (a fleet of known size: a robot
        whose pipeline is not up yet cannot hold rows back, so without it its first rows could
        come late)."""
        out: list[OrderedRow] = []
        if not final and len(self._alive) < expect:
            return out
        while self._pending:
            head = self._pending[0]
            if not final and self._blocked(head.key[0], now):
                break
            heapq.heappop(self._pending)
            self._pending_keys.discard(head.key)
            self._released.add(head.key)
            self.last = head.key
            out.append(head)
        self.counts["released"] += len(out)
        if out:
            self.forget()
        return out

    def forget(self) -> None:
        """Keep the keys (decided, and pending ones never decided: a standby's) of the last
        ``horizon_s`` of log time only, so the state stays the size of that window."""
        front = self.last[0] if self.last is not None else max(self.marks.values(), default=0)
        floor = front - self._horizon_ns
        if self._released and min(self._released)[0] < floor:
            self._released = {k for k in self._released if k[0] >= floor}
        if self.last is None and self._pending and self._pending[0].key[0] < floor:
            old = [r for r in self._pending if r.key[0] < floor]
            self._pending = [r for r in self._pending if r.key[0] >= floor]
            heapq.heapify(self._pending)
            self._pending_keys -= {r.key for r in old}
            self.counts["stale"] += len(old)

    def take_late(self) -> list[OrderedRow]:
        """The late rows taken since the last call (their turn passed; decide them now)."""
        out, self._late = self._late, []
        return out

    @property
    def pending(self) -> int:
        return len(self._pending)

    # -- state -------------------------------------------------------------------------
    def to_state(self) -> dict[str, Any]:
        """What a restarted or standby service needs (liveliness and wall clocks are live facts, not state)."""
        return {"pending": [r.to_state() for r in sorted(self._pending)],
                "released": [list(k) for k in sorted(self._released)],
                "last": list(self.last) if self.last is not None else None,
                "marks": dict(self.marks), "counts": dict(self.counts), "idle_s": self.idle_s,
                "horizon_s": self.horizon_s, "linger_s": self.linger_s}

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> RowOrder:
        o = cls(float(s.get("idle_s", 0.0)), float(s.get("horizon_s", 3600.0)), float(s.get("linger_s", 0.0)))
        o._pending = [OrderedRow.from_state(r) for r in s["pending"]]
        heapq.heapify(o._pending)
        o._pending_keys = {r.key for r in o._pending}
        o._released = {OrderedRow.from_state({"key": k, "robot": "", "log_time": 0, "row": {}}).key
                       for k in s["released"]}
        last = s.get("last")
        o.last = OrderedRow.from_state({"key": last, "robot": "", "log_time": 0, "row": {}}).key if last else None
        o.marks = {str(k): int(v) for k, v in s["marks"].items()}
        o.counts = {**o.counts, **{k: int(v) for k, v in s["counts"].items()}}
        return o

    def merge(self, other: RowOrder) -> None:
        """Take what ``other`` (a standby's own view) saw that this state has not: rows not yet
        released or pending here, and progress marks; the live facts (liveliness, idle clocks) too."""
        for r in sorted(other._pending):
            if r.key in self._released or r.key in self._pending_keys:
                continue
            if self.last is not None and r.key < self.last:
                continue  # decided by the state's owner before it saved: its effect is in the state
            heapq.heappush(self._pending, r)
            self._pending_keys.add(r.key)
        for robot, t in other.marks.items():
            if t > self.marks.get(robot, -1):
                self.marks[robot] = t
        self._advanced_at.update(other._advanced_at)
        self._alive = dict(other._alive)
        self._gone_at = dict(other._gone_at)
        self._rx_at.update(other._rx_at)
