"""``zenoh-source``: live robot topics as the raw records ``mcap-source`` emits, with gaps and
silences announced (see :mod:`streamosr.io.zenoh.streams` for the key layout and losslessness).

(Why this module is over 400 lines: it is one class, whose pull path (``read``) and push path
(the worker's dispatcher: ``convert``) share the per-key state, the resequencing and the gap
and silence accounting; the pure parts are already apart in ``zenoh.order`` and ``zenoh.keys``.)
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Iterator, Sequence
from typing import Any

from streamosr.errors import ConfigError
from streamosr.io.zenoh.config import ZENOH_SETTINGS, session_args, shared_session
from streamosr.io.zenoh.hub import HISTORY, MISS, HubItem, ZenohHub
from streamosr.io.zenoh.keys import (
    ROBOT_RE,
    Attachment,
    attachment_order,
    check_robot_expr,
    decode_attachment,
    default_id,
    encode_attachment,
    input_key,
    pipeline_token_key,
)
from streamosr.io.zenoh.order import Resequencer
from streamosr.io.zenoh.publisher import undeclare_all
from streamosr.message import GAP_TOPIC, SILENCE_TOPIC, Message, StreamGap, StreamSilence
from streamosr.operator import Param, PushSource
from streamosr.records import ChannelInfo, RawRecord

__all__ = ["ZenohSource"]


_ENC_NAMES = {"application/cdr": ("cdr", "ros2msg"), "application/json": ("json", "jsonschema")}


class KeyState:
    __slots__ = ("epoch", "next_seq", "received", "gaps", "missing", "restarts", "stale", "unconfirmed", "zenoh_missed")

    def __init__(self) -> None:
        self.epoch: int | None = None
        self.next_seq = 0
        self.received = 0
        self.gaps = 0
        self.missing = 0
        self.restarts = 0
        self.stale = 0
        self.unconfirmed = 0  # missing counted from the sequence numbers, not (yet) reported by zenoh
        self.zenoh_missed = 0  # missing reported by zenoh's sample-miss listener


class ZenohSource(PushSource):
    """Live robot topics from zenoh as raw records (the payloads ``mcap-source`` emits).

    Subscribes to ``<root>/<robots>/<kind>`` for each robot expression in
    ``robots``; each message is ``Message(topic, log_time, RawRecord)`` with the
    topic from ``topic_format`` (``{robot}`` and ``{kind}`` substituted), the
    log time from the attachment, the schema from the zenoh encoding and the
    robot in ``payload.channel.metadata["robot"]``. Sequence gaps come out as
    :class:`StreamGap` on ``/streamosr/gap`` and silences as
    :class:`StreamSilence` on ``/streamosr/silence``.
    """

    name = "zenoh-source"
    live = True
    params = {
        "robots": Param(list, ["*"], items=str, doc="robot-id key expressions ('*', 'arm-3', 'lab-a-$*')"),
        "kinds": Param(list, [], items=str, doc="only these kinds (last key chunk); empty: every kind"),
        "topic_format": Param(str, "/{kind}", doc="message topic; '{robot}' and '{kind}' are substituted"),
        "hub": Param(str, "", doc="name of a ZenohHub opened by this process (a worker); empty: own session"),
        "queue_size": Param(int, 4096, interval=(1, None), doc="bounded queue of samples per robot"),
        "chunk": Param(int, 256, interval=(1, None), doc="at most this many messages per chunk"),
        "coalesce_ms": Param(float, 0.0, interval=(0, 100), doc="after a first sample, wait this long "
                             "for more before handing a chunk on (fewer, larger chunks; adds that latency; "
                             "the decoder's `coalesce` merges what a chunk holds without waiting)"),
        "silence_s": Param(float, 3.0, interval=(0, None), doc="announce a robot silent after this long without data (0: never)"),
        "linger_s": Param(float, 0.5, interval=(0, None), doc="after a robot's liveliness token goes, wait this long for late data"),
        "end_when_done": Param(bool, False, doc="end the stream once every robot seen is gone or silent "
                               "(instead of announcing it with a StreamSilence message)"),
        "expect_robots": Param(int, 0, interval=(0, None), doc="with end_when_done: do not end before this many robots were seen"),
        "max_wait_s": Param(float, 0.0, interval=(0, None), doc="end after this long with no robot at all (0: wait forever)"),
        "require_attachment": Param(bool, True, doc="drop (and count as a gap) samples without a valid attachment"),
        "reorder_s": Param(float, 5.0, interval=(0, None), doc="hold a robot's sample at most this long for "
                           "an earlier one (history and recovery come key by key); then the earlier is lost"),
        "pipeline_id": Param(str, "", doc="id of this pipeline's liveliness token; empty: host-pid-step"),
        "direct": Param(bool, False, doc="let the runner pull this source in its own thread instead of "
                        "through a thread and queue of its own (one source per pipeline; the source's "
                        "bounded queue still blocks zenoh when full): fewer thread hand-offs"),
        **ZENOH_SETTINGS,
    }

    def validate(self) -> None:
        if not [check_robot_expr(r) for r in self.robots]:
            raise ConfigError("robots", "at least one robot-id key expression", self.robots)
        try:
            self.topic_format.format(robot="r", kind="k")
        except (KeyError, IndexError, ValueError):
            raise ConfigError("topic_format", "a format using only {robot} and {kind}", self.topic_format) from None

    def setup(self) -> None:
        if self.direct:
            self.live = False  # the runner pulls chunks() itself
        self._exprs = [check_robot_expr(r) for r in self.robots]
        self._single = self._exprs[0] if len(self._exprs) == 1 and ROBOT_RE.match(self._exprs[0]) else None
        self._kinds = frozenset(self.kinds) if self.kinds else None
        self._stop = threading.Event()
        self._hub: ZenohHub | None = None
        self._own_hub = False
        self._session_ref: Any = None
        self._token: Any = None
        self._keys: dict[tuple[str, str], KeyState] = {}
        self._channels: dict[tuple[str, str, str], ChannelInfo] = {}
        self._robots: dict[str, dict[str, Any]] = {}
        self._order: dict[str, Resequencer] = {}
        self._bad_attachment = 0
        self._unknown_encoding = 0
        self._filtered = 0
        self._emitted = 0
        self._silence_msgs = 0

    # -- lifecycle ------------------------------------------------------------------
    def open(self) -> None:
        if self._hub is not None:
            return
        if self.hub:
            self._hub = ZenohHub.named(self.hub)
        else:
            self._session_ref = shared_session(self.zenoh_config or None, **session_args(self))
            self._hub = ZenohHub(self._session_ref.session, self._exprs, root=self.root, queue_size=self.queue_size)
            self._own_hub = True
        self._queue = self._hub.claim(self._single)
        pid = self.pipeline_id or default_id(self.step_name)
        self._token = self._hub.session.liveliness().declare_token(pipeline_token_key(self._single, pid, self.root))
        self._opened_at = time.monotonic()

    def attach(self, feed: Any) -> None:
        """Be fed by a dispatcher that owns the queue of ``feed`` (a :class:`ZenohHub`; :meth:`convert`,
        :meth:`tick`) instead of claiming a queue of its own: one thread then serves many sources."""
        hub: ZenohHub = feed
        self._hub = hub
        self._own_hub = False
        self._attached = True
        pid = self.pipeline_id or default_id(self.step_name)
        self._token = hub.session.liveliness().declare_token(pipeline_token_key(self._single, pid, self.root))
        self._opened_at = time.monotonic()

    def convert(self, items: Sequence[HubItem]) -> list[Message]:
        """The messages of hub items (``(robot, kind, data, attachment, encoding, recv_ns)``)."""
        out: list[Message] = []
        now = time.monotonic()  # one reading for what came together
        for item in items:
            self._convert(item, out, now)
        return out

    def tick(self) -> tuple[list[Message], bool]:
        """Timers of an attached source: (silence messages, whether its stream is over)."""
        out: list[Message] = []
        done = self._timers(out)
        return out, done

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        self._stop.set()
        if self._token is not None:
            undeclare_all([self._token])
            self._token = None
        if getattr(self, "_attached", False):
            self._hub = None
            return
        if self._hub is not None:
            self._hub.release(self._single)
            if self._own_hub:
                self._hub.close()
        self._hub = None
        if self._session_ref is not None:
            self._session_ref.close()
            self._session_ref = None

    # -- data --------------------------------------------------------------------
    def _channel(self, robot: str, kind: str, encoding: str, *, restored: bool = False) -> ChannelInfo:
        key = (robot, kind, encoding)
        ch = self._channels.get(key)
        if ch is None:
            mime, _, schema = encoding.partition(";")
            msg_enc, schema_enc = _ENC_NAMES.get(mime, (mime, ""))
            if mime not in _ENC_NAMES and not restored:
                self._unknown_encoding += 1
            topic = self.topic_format.format(robot=robot, kind=kind)
            ch = ChannelInfo(
                len(self._channels) + 1, topic, msg_enc, 0, schema, schema_enc, b"",
                {"robot": robot, "key": input_key(robot, kind, self.root), "encoding": encoding},
            )
            self._channels[key] = ch
        return ch

    def _robot(self, robot: str, recv_ns: int) -> dict[str, Any]:
        r = self._robots.get(robot)
        if r is None:
            now = time.monotonic()
            r = {"last_rx": now, "first_rx_ns": recv_ns, "log_time": 0, "silent": False, "messages": 0,
                 "gaps": 0, "missing": 0, "done": False, "reason": ""}
            self._robots[robot] = r
        return r

    def _convert(self, item: HubItem, out: list[Message], now: float | None = None) -> None:
        robot, kind, data, att_bytes, encoding, recv_ns = item[:6]
        if encoding == HISTORY:  # the robot appeared: ask its caches for what this source lacks
            since = self.history_since(robot)
            if since:  # a robot resumed from a position is served from now on (silence, going away),
                # a new one from its first sample, as before (one that never publishes makes no run)
                r = self._robot(robot, recv_ns)
                r["last_rx"] = time.monotonic()
                r["silent"] = r["done"] = False
            if self._hub is not None:
                self._hub.request_history(robot, since)
            return
        r = self._robots.get(robot) or self._robot(robot, recv_ns)
        if now is None:
            now = time.monotonic()
        r["last_rx"] = now
        if r["silent"]:
            r["silent"] = r["done"] = False
        if encoding == MISS:
            self._miss(robot, kind, int(data), out)
            return
        order = attachment_order(att_bytes)
        if order is None:  # no robot-wide order (a v1 publisher, a bad attachment): as it came
            self._accept(item, r, out)
            return
        rs = self._order.get(robot)
        if rs is None:
            rs = self._order[robot] = Resequencer(self.reorder_s)
        for it in rs.push(int.from_bytes(att_bytes[1:9], "little"), order, item, now):
            self._accept(it, r, out)

    def _miss(self, robot: str, kind: str, nb: int, out: list[Message]) -> None:
        """zenoh gave up ``nb`` samples of ``robot``/``kind`` (older than the publisher's cache):
        what was held for them goes on, and the loss is the key's gap (once: a gap the
        sequence numbers already counted is only confirmed)."""
        r = self._robots[robot]
        rs = self._order.get(robot)
        if rs is not None:
            for it in rs.flush():
                self._accept(it, r, out)
        ks = self._keys.get((robot, kind))
        if ks is None:
            ks = self._keys[(robot, kind)] = KeyState()
        ks.zenoh_missed += nb
        confirmed = min(nb, ks.unconfirmed)
        ks.unconfirmed -= confirmed
        rest = nb - confirmed
        if rest:
            self._gap(robot, kind, ks, r, ks.next_seq + rest, r["log_time"],
                      "not recoverable from the publisher's cache (zenoh sample miss)", out)
            ks.unconfirmed -= rest  # the miss reported it: not to be confirmed again
            ks.next_seq += rest

    def _gap(self, robot: str, kind: str, ks: KeyState, r: dict[str, Any], got: int, log_time: int,
             why: str, out: list[Message]) -> None:
        missing = got - ks.next_seq
        ks.gaps += 1
        ks.missing += missing
        ks.unconfirmed += missing
        r["gaps"] += 1
        r["missing"] += missing
        out.append(Message(GAP_TOPIC, log_time, StreamGap(
            robot, kind, ks.next_seq, got, missing, log_time,
            f"{missing} message(s) of {input_key(robot, kind, self.root)} {why} (seq {ks.next_seq}..{got - 1})")))

    def _drop(self, robot: str, kind: str, ks: KeyState, r: dict[str, Any], reason: str,
              out: list[Message]) -> None:
        """Count one unusable message of ``kind`` as a gap of one message, ``reason`` saying why."""
        r["gaps"] += 1
        r["missing"] += 1
        ks.gaps += 1
        ks.missing += 1
        out.append(Message(GAP_TOPIC, r["log_time"], StreamGap(
            robot, kind, ks.next_seq, ks.next_seq, 1, r["log_time"], reason)))

    def _accept(self, item: HubItem, r: dict[str, Any], out: list[Message]) -> None:
        robot, kind, data, att_bytes, encoding, recv_ns = item[:6]
        if self._kinds is not None and kind not in self._kinds:
            self._filtered += 1
            return
        ks = self._keys.get((robot, kind))
        if ks is None:
            ks = self._keys[(robot, kind)] = KeyState()
        try:
            att = decode_attachment(att_bytes)
        except ValueError as exc:
            self._bad_attachment += 1
            if self.require_attachment:
                self._drop(robot, kind, ks, r, f"unusable sample dropped: {exc}", out)
                return
            att = Attachment(0, ks.next_seq, recv_ns, recv_ns)
        if ks.epoch != att.epoch:
            if ks.epoch is not None:
                ks.restarts += 1
            ks.epoch = att.epoch
            ks.next_seq = 0  # a publisher numbers every key from 0
        if att.seq < ks.next_seq:
            ks.stale += 1  # a duplicate or out of order: already accounted for
            return
        if att.seq > ks.next_seq:
            self._gap(robot, kind, ks, r, att.seq, att.log_time,
                      "before this source subscribed" if not ks.received else "lost in transit (not in the publisher's cache)",
                      out)
        ks.next_seq = att.seq + 1
        ks.received += 1
        r["messages"] += 1
        if att.log_time > r["log_time"]:
            r["log_time"] = att.log_time
        ch = self._channel(robot, kind, encoding)
        self._emitted += 1
        out.append(Message(ch.topic, att.log_time, RawRecord(ch, data, att.pub_ns, att.seq & 0xFFFFFFFF, 0)))

    def _timers(self, out: list[Message]) -> bool:
        """Announce silences; True when a bounded run is over."""
        now = time.monotonic()
        hub = self._hub
        assert hub is not None
        for robot, rs in self._order.items():  # an earlier sample that never came: go on without it
            if rs.pending:
                for it in rs.expire(now):
                    self._accept(it, self._robots[robot], out)
        for robot, r in self._robots.items():
            if r["silent"]:
                continue
            alive, gone_at = hub.robot_state(robot)
            quiet = now - r["last_rx"]
            reason = None
            # the token can overtake the publisher's last data (declarations have priority):
            # wait linger_s after both
            if (alive is False and gone_at is not None
                    and now - gone_at[0] >= self.linger_s and quiet >= self.linger_s):
                reason = "publisher gone (liveliness token dropped)"
            elif self.silence_s and quiet >= self.silence_s:
                reason = f"no data for {self.silence_s:g} s"
            if reason is not None:
                rs = self._order.get(robot)
                if rs is not None and rs.pending:  # what waited for earlier samples goes on without them
                    for it in rs.flush():
                        self._accept(it, r, out)
                r["silent"] = True
                r["reason"] = reason
                self._silence_msgs += 1
                if self.end_when_done:
                    r["done"] = True  # the end of the stream says it: no marker
                else:
                    out.append(Message(SILENCE_TOPIC, r["log_time"],
                                       StreamSilence(robot, r["log_time"], reason, round(quiet, 3))))
        if self.end_when_done and not self._robots and self._single is not None:
            # started by the robot's appearance (the history item), gone before its first sample
            alive, gone_at = hub.robot_state(self._single)
            if alive is False and gone_at is not None and now - gone_at[0] >= self.linger_s:
                return True
        if self.end_when_done and self._robots and len(self._robots) >= self.expect_robots:
            # every robot seen went away or silent (a robot that comes back starts a new run)
            if all(r["done"] for r in self._robots.values()):
                return True
        if self.max_wait_s and not self._robots and now - self._opened_at >= self.max_wait_s:
            return True
        return False

    def chunks(self) -> Iterator[list[Message]]:
        if self._hub is None:
            self.open()
        q = self._queue
        size = self.chunk
        next_timer = time.monotonic() + 0.05
        while not self._stop.is_set():
            out: list[Message] = []
            try:
                item = q.get(timeout=0.05)
            except queue.Empty:
                item = None
            if item is not None:
                items = [item]
                if self.coalesce_ms and q.empty():
                    time.sleep(self.coalesce_ms / 1000)
                while len(items) < size:
                    try:
                        items.append(q.get_nowait())
                    except queue.Empty:
                        break
                out = self.convert(items)
            now = time.monotonic()
            done = False
            if now >= next_timer:
                next_timer = now + 0.05
                done = self._timers(out)
            if out:
                yield out
            if done and q.empty():
                return

    def history_since(self, robot: str) -> dict[str, tuple[int, int]]:
        """Per kind of ``robot``, the position (publisher epoch, next sequence number) this source
        has (restored from a snapshot, or processed): its history is asked from there on."""
        return {k: (s.epoch, s.next_seq) for (r, k), s in self._keys.items() if r == robot and s.epoch is not None}

    # -- state -------------------------------------------------------------------
    def position(self) -> dict[str, Any]:
        return {f"{r}/{k}": {"epoch": s.epoch, "next_seq": s.next_seq} for (r, k), s in self._keys.items()}

    def snapshot(self) -> dict[str, Any]:
        return {"keys": {f"{r}/{k}": [s.epoch if s.epoch is not None else -1, s.next_seq, s.received]
                         for (r, k), s in self._keys.items()},
                "order": {r: rs.to_state() for r, rs in self._order.items()},
                # the channels in the order they were made: a restored source numbers them alike
                "channels": [list(key) for key in self._channels]}

    def restore(self, state: dict[str, Any]) -> None:
        self._channels = {}
        for robot, kind, encoding in (state or {}).get("channels", []):  # none in a state saved before
            self._channel(str(robot), str(kind), str(encoding), restored=True)
        self._order = {}
        for robot, st in (state or {}).get("order", {}).items():
            # what the snapshot covers: samples before this order are dropped
            self._order[robot] = Resequencer.from_state(st, self.reorder_s)
        self._keys = {}
        for key, (epoch, nxt, received) in (state or {}).get("keys", {}).items():
            robot, _, kind = key.partition("/")
            ks = KeyState()
            ks.epoch = None if epoch == -1 else int(epoch)
            ks.next_seq = int(nxt)
            ks.received = int(received)
            self._keys[(robot, kind)] = ks

    def stats(self) -> dict[str, Any]:
        keys = {f"{r}/{k}": {"received": s.received, "gaps": s.gaps, "missing": s.missing,
                             "restarts": s.restarts, "stale": s.stale}
                for (r, k), s in sorted(self._keys.items())}
        order = list(self._order.values())
        out = {
            "messages": self._emitted,
            "gaps": sum(s.gaps for s in self._keys.values()),
            "missing": sum(s.missing for s in self._keys.values()),
            "bad_attachment": self._bad_attachment,
            "unknown_encoding": self._unknown_encoding,
            "filtered": self._filtered,
            "silences": self._silence_msgs,
            # samples already processed (covered by the restored snapshot, or duplicates), dropped
            "duplicates": sum(rs.duplicates for rs in order),
            "reordered": sum(rs.held for rs in order),  # waited for an earlier sample of another key
            "order_skipped": sum(rs.skipped for rs in order),  # never came (the per-key gaps count them)
            "zenoh_missed": sum(s.zenoh_missed for s in self._keys.values()),
            "robots": sorted(self._robots),
            "keys": keys,
        }
        if self._hub is not None:
            out["hub_received"] = self._hub.received
            out["hub_blocked_s"] = round(self._hub.blocked_s, 3)
            out["foreign_keys"] = self._hub.foreign
        return out

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        """Two robots' samples on two kinds, as a hub hands them (one lost in transit, one
        duplicate, one robot-wide order that holds a sample for an earlier one)."""
        # deferred: the contract suite's module, loaded by tests only
        from streamosr.testing import Case

        def item(robot: str, kind: str, seq: int, t: int, order: int | None = None) -> tuple:
            return (robot, kind, f'{{"v": {seq}}}'.encode(), encode_attachment(3, seq, t, t, order),
                    "application/json;example", t)

        items = [item("r1", "a", 0, 10), item("r1", "b", 0, 11), item("r2", "a", 0, 12), item("r1", "a", 1, 20),
                 item("r1", "a", 3, 40), item("r1", "a", 3, 40), item("r1", "b", 1, 41),
                 item("r2", "a", 2, 50, order=2), item("r2", "a", 1, 45, order=1), item("r2", "b", 0, 60, order=3)]
        return Case({"robots": ["*"], "topic_format": "/{robot}/{kind}"}, items=items)


# -- the sink --------------------------------------------------------------------
