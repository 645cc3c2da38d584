"""``rmw-zenoh-source``: a ROS 2 robot's rmw_zenoh topics as the batches ``rosbag-source`` emits.

A :class:`~streamosr.io.zenoh.source.ZenohSource` over an :class:`~streamosr.io.rmw_zenoh.hub.RmwZenohHub`
(the layout of :mod:`streamosr.io.rmw_zenoh.layout`): the messages of one topic that arrive together
become one :class:`~streamosr.io.rosbag.source.Ros2Batch` (log time = the attachment's source
timestamp; CDR decoded on demand by :mod:`streamosr.io.rosbag.cdr`, exactly as a bag's), so
whatever reads a bag's batches (``ros2-haptics``) reads a live robot unchanged.

Losses are accounted as for streamosr robots: per robot and topic, the attachment's sequence
number (rmw_zenoh numbers from 1 per publisher) must go up by one; a jump is a
:class:`~streamosr.message.StreamGap` (counted ``gaps`` / ``missing``), a new publisher gid is a
restart (``restarts``, the numbering starts again). A put whose attachment is not rmw_zenoh's,
or whose key names a type hash other than the decoder's definition of that type (the robot
was built with another message definition: its bytes would be misread), is dropped, counted
(``bad_attachment``, ``bad_type_hash``), said in ``hints`` and announced as a gap.

Batches carry a watermark (every message with a log time up to it has been delivered): the
latest log time received, less ``reorder_ms`` (messages of several publishers may arrive a
little out of their source order), so a trial event published a little after the samples it
stamps still comes out before them.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from streamosr.errors import ConfigError
from streamosr.io.rmw_zenoh.hub import RmwZenohHub
from streamosr.io.rmw_zenoh.layout import (
    NO_HASH,
    decode_attachment,
    expected_type_hash,
    ros_type_name,
)
from streamosr.io.rosbag import cdr as ros2_cdr
from streamosr.io.rosbag.batch import Ros2Batch
from streamosr.io.rosbag.cdr import MessageBatch
from streamosr.io.zenoh.config import session_args, shared_session
from streamosr.io.zenoh.hub import HubItem
from streamosr.io.zenoh.keys import default_id, pipeline_token_key
from streamosr.io.zenoh.source import KeyState, ZenohSource
from streamosr.message import GAP_TOPIC, Message, StreamGap
from streamosr.operator import Param
from streamosr.records import ChannelInfo

__all__ = ["RmwZenohSource"]

_RCL_TOPICS = ("/rosout", "/parameter_events")
_EPOCH_MASK = (1 << 63) - 1


class RmwZenohSource(ZenohSource):
    """ROS 2 topics of an rmw_zenoh robot as :class:`Ros2Batch` messages (gaps and silences as
    ``zenoh-source``'s). Standalone it takes ``topics`` of ``domain`` as robot ``robot``; in
    ``streamosr live --rmw-zenoh`` the worker's hub routes the topics to robots."""

    name = "rmw-zenoh-source"
    params = {
        **ZenohSource.params,
        "kinds": Param(list, [], items=str, doc="only these ROS topics (of those routed to the robot); empty: all"),
        "topic_format": Param(str, "/{kind}", doc="not used: a message's topic is its ROS topic"),
        "domain": Param(int, 0, interval=(0, 232), doc="ROS_DOMAIN_ID of the robot"),
        "topics": Param(list, [], items=str, doc="standalone: these topics (empty: every topic but rcl's "
                        "/rosout and /parameter_events)"),
        "robot": Param(str, "ros2", doc="standalone: the robot id the topics are given"),
        "reorder_ms": Param(float, 100.0, interval=(0, 10_000), doc="watermark lag: how late a message may "
                            "arrive after messages of later source time and still be put in order"),
        "check_type_hash": Param(bool, True, doc="drop messages whose key names another type hash than the "
                                 "decoder's definition of their type"),
    }

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        """None: its items are rmw_zenoh samples (CDR, keys of a ROS graph), which
        tests/ros2/test_rmw_zenoh.py builds; ``zenoh-source``'s case is not one of them."""
        return None

    def validate(self) -> None:
        super().validate()
        if self.topics and any(not t.startswith("/") for t in self.topics):
            raise ConfigError("topics", "fully qualified ROS topic names ('/ns/topic')", self.topics)

    def setup(self) -> None:
        super().setup()
        self._channels_rmw: dict[tuple[str, str, str], ChannelInfo] = {}
        self._bad_hash = 0
        self._foreign_type = 0
        self._late = 0
        self._hints: dict[str, str] = {}
        self._wm = 0  # log times are ns since the epoch: nothing delivered yet (a negative one would mean none)
        self._wm_before = self._wm  # the watermark before the convert() under way
        self._last_key: tuple[str, str, str] | None = None  # (robot, topic, key) of the newest batch
        self._quiet_watermarks = 0  # watermarks moved by a quiet robot (tick)
        self._max_lt = -(2**63)

    def warm_up(self) -> None:
        """Compile the JointState decoder its batches are decoded with (:func:`ros2_cdr.warm_up
        <streamosr.io.rosbag.cdr.warm_up>`): a worker does it before it subscribes."""
        ros2_cdr.warm_up()

    def _route(self, topic: str, msgtype: str) -> str | None:
        if self.topics:
            return self.robot if topic in self.topics else None
        return None if topic in _RCL_TOPICS else self.robot

    def open(self) -> None:
        if self._hub is not None:
            return
        if self.hub:
            return super().open()
        self._session_ref = shared_session(self.zenoh_config or None, **session_args(self))
        self._hub = RmwZenohHub(self._session_ref.session, self._exprs, domain=self.domain, route=self._route,
                                root=self.root, queue_size=self.queue_size)
        self._own_hub = True
        self._queue = self._hub.claim(self._single)
        pid = self.pipeline_id or default_id(self.step_name)
        self._token = self._hub.session.liveliness().declare_token(pipeline_token_key(self._single, pid, self.root))
        self._opened_at = time.monotonic()

    # -- data --------------------------------------------------------------------
    def _check_type(self, topic: str, enc: str) -> str:
        """'' if the key's type and hash are usable, else why not."""
        dds, _, thash = enc.partition(";")
        try:
            msgtype = ros_type_name(dds)
        except ValueError as exc:
            self._foreign_type += 1
            return str(exc)
        if not self.check_type_hash or thash == NO_HASH:
            return ""
        want = expected_type_hash(msgtype)
        if want and thash != want:
            self._bad_hash += 1
            why = (f"type hash {thash} is not that of the {msgtype} the decoder knows ({want}): the robot's "
                   "message definition differs, its bytes would be misread")
            self._hints[f"{topic} type hash"] = f"topic {topic}: {why}; its messages are dropped"
            return why
        return ""

    def convert(self, items: Sequence[HubItem]) -> list[Message]:
        """Hub items -> gap markers, then one :class:`Ros2Batch` per topic (first-seen order).

        An item is one message, or (from :class:`RmwZenohHub`'s drain) the messages of one topic
        and key that arrived together: lists of payloads and attachments. A run of those whose
        attachments are all rmw_zenoh's, of one publisher, numbered on from the last, is taken at
        once (numpy over the attachments); any other is taken message by message."""
        out: list[Message] = []
        runs: dict[tuple[str, str, str], tuple[list[int], list[bytes]]] = {}
        now = time.monotonic()
        self._wm_before = self._wm
        for robot, topic, data, att_bytes, enc, recv_ns in (item[:6] for item in items):
            r = self._robot(robot, recv_ns)
            r["last_rx"] = now
            if r["silent"]:
                r["silent"] = r["done"] = False
            datas, atts = (data, att_bytes) if isinstance(data, list) else ([data], [att_bytes])
            if self._kinds is not None and topic not in self._kinds:
                self._filtered += len(datas)
                continue
            ks = self._keys.get((robot, topic))
            if ks is None:
                ks = self._keys[(robot, topic)] = KeyState()
                ks.next_seq = 1
            why = self._check_type(topic, enc)
            if why:
                for _ in datas:
                    self._drop(robot, topic, ks, r, f"unusable message of {topic} dropped: {why}", out)
                continue
            run = runs.get((robot, topic, enc))
            if run is None:
                run = runs[(robot, topic, enc)] = ([], [])
            if len(datas) > 1 and self._take_run(ks, r, datas, atts, run):
                continue
            for d, a in zip(datas, atts):
                self._take_one(robot, topic, ks, r, d, a, recv_ns, run, out)
        if runs:
            self._wm = max(self._wm, self._max_lt - int(self.reorder_ms * 1e6))
        runs = {k: v for k, v in runs.items() if v[0]}
        if runs:
            self._last_key = next(reversed(runs))
        last = len(runs) - 1
        for i, ((robot, topic, enc), (lts, datas)) in enumerate(runs.items()):
            ch = self._rmw_channel(robot, topic, enc)
            lt_arr = np.asarray(lts, np.int64)
            # only the call's last batch may say everything up to the new watermark has come
            wm = self._wm if i == last else self._wm_before
            self._emitted += len(datas)
            out.append(Message(topic, int(lt_arr.max()), Ros2Batch(ch, lt_arr, MessageBatch.from_list(datas), wm)))
        return out

    def _take_run(self, ks: KeyState, r: dict[str, Any], datas: list[bytes], atts: list[bytes | None],
                  run: tuple[list[int], list[bytes]]) -> bool:
        """Take ``datas`` at once if every attachment is rmw_zenoh's 0.2.4+ form, of the publisher
        ``ks`` follows, numbered on from ``ks.next_seq``; False (nothing taken) otherwise."""
        n = len(datas)
        given = [a for a in atts if a is not None]
        if ks.epoch is None or len(given) != n:
            return False
        joined = b"".join(given)
        if len(joined) != 33 * n:
            return False
        arr = np.frombuffer(joined, np.uint8).reshape(n, 33)
        if not np.all(arr[:, 16] == 16):
            return False
        seq = arr[:, 0:8].copy().view("<i8").ravel()
        if int(seq[0]) != ks.next_seq or not np.all(np.diff(seq) == 1):
            return False
        epoch = arr[:, 17:25].copy().view("<u8").ravel() & np.uint64(_EPOCH_MASK)
        if not np.all(epoch == np.uint64(ks.epoch)):
            return False
        lt = arr[:, 8:16].copy().view("<i8").ravel()
        ks.next_seq += n
        ks.received += n
        r["messages"] += n
        top = int(lt.max())
        if top > r["log_time"]:
            r["log_time"] = top
        self._late += int(np.count_nonzero(lt <= self._wm_before))
        if top > self._max_lt:
            self._max_lt = top
        run[0].extend(lt.tolist())
        run[1].extend(datas)
        return True

    def _take_one(self, robot: str, topic: str, ks: KeyState, r: dict[str, Any], data: bytes,
                  att_bytes: bytes | None, recv_ns: int, run: tuple[list[int], list[bytes]],
                  out: list[Message]) -> None:
        """One message: its attachment checked, its sequence number followed (gaps, restarts)."""
        try:
            att = decode_attachment(att_bytes)
        except ValueError as exc:
            self._bad_attachment += 1
            which = "none" if att_bytes is None else "foreign"
            self._hints[f"{topic} attachment {which}"] = f"topic {topic}: {exc}; such messages are " + (
                "dropped" if self.require_attachment else "taken without loss detection")
            if self.require_attachment:
                self._drop(robot, topic, ks, r, f"unusable message of {topic} dropped: {exc}", out)
                return
            seq, lt, epoch = ks.next_seq, recv_ns, ks.epoch if ks.epoch is not None else 0
        else:
            seq, lt = att.seq, att.source_ts
            epoch = int.from_bytes(att.gid[:8], "little") & _EPOCH_MASK
        if ks.epoch != epoch:
            if ks.epoch is not None:
                ks.restarts += 1
            ks.epoch = epoch
            ks.next_seq = 1  # rmw_zenoh numbers each publisher's messages from 1
        if seq < ks.next_seq:
            ks.stale += 1
            return
        if seq > ks.next_seq:
            missing = seq - ks.next_seq
            ks.gaps += 1
            ks.missing += missing
            r["gaps"] += 1
            r["missing"] += missing
            when = "before this source subscribed" if not ks.received else "lost in transit"
            out.append(Message(GAP_TOPIC, lt, StreamGap(
                robot, topic, ks.next_seq, seq, missing, lt,
                f"{missing} message(s) of {topic} {when} (seq {ks.next_seq}..{seq - 1})")))
        ks.next_seq = seq + 1
        ks.received += 1
        r["messages"] += 1
        if lt > r["log_time"]:
            r["log_time"] = lt
        if lt <= self._wm_before:
            self._late += 1
        if lt > self._max_lt:
            self._max_lt = lt
        run[0].append(lt)
        run[1].append(data)

    def _rmw_channel(self, robot: str, topic: str, enc: str) -> ChannelInfo:
        key = (robot, topic, enc)
        ch = self._channels_rmw.get(key)
        if ch is None:
            dds, _, thash = enc.partition(";")
            ch = ChannelInfo(len(self._channels_rmw) + 1, topic, "cdr", 0, ros_type_name(dds), "ros2msg", b"",
                             {"robot": robot, "domain": str(self.domain), "type_hash": thash,
                              "encoding": "cdr", "key": f"{self.domain}{topic}/{dds}/{thash}"})
            self._channels_rmw[key] = ch
        return ch

    def tick(self) -> tuple[list[Message], bool]:
        """Timers (:meth:`ZenohSource.tick`), and the watermark of a quiet robot: once nothing has
        come for ``reorder_ms``, a message still on its way would be later than the watermark
        allows anyway, so everything received is declared delivered (an empty batch carrying the
        newest log time): the samples a robot sent last before a pause (between trials, say) go
        on at once instead of waiting for its next message."""
        out, done = super().tick()
        if self._last_key is not None and self._wm < self._max_lt:
            quiet = time.monotonic() - max(r["last_rx"] for r in self._robots.values())
            if quiet * 1e3 >= self.reorder_ms:
                self._wm = self._max_lt
                self._quiet_watermarks += 1
                ch = self._rmw_channel(*self._last_key)
                out.append(Message(ch.topic, self._wm, Ros2Batch(
                    ch, np.zeros(0, np.int64), MessageBatch.from_list([]), self._wm)))
        return out, done

    def stats(self) -> dict[str, Any]:
        st = super().stats()
        st.update(bad_type_hash=self._bad_hash, foreign_type=self._foreign_type, late=self._late,
                  watermark=self._wm, quiet_watermarks=self._quiet_watermarks, hints=sorted(self._hints.values()))
        if isinstance(self._hub, RmwZenohHub):
            st["discovery"] = self._hub.discovery()
        return st
