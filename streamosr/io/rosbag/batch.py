"""``Ros2Batch``: consecutive messages of one topic of a bag or a live ROS 2 robot, as CDR bytes.

What ``rosbag-source`` and ``rmw-zenoh-source`` emit, whatever the storage (MCAP, sqlite3, a ROS 1
bag converted to CDR): log times, the bytes, and the columns decoded once on demand.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr.errors import DataError
from streamosr.io.rosbag.cdr import MessageBatch, decode_columns
from streamosr.records import ChannelInfo

__all__ = ["Ros2Batch"]


class Ros2Batch:
    """Consecutive messages of one channel: log times and the CDR bytes, decoded on demand.

    The payload of ``rosbag-source``; ``columns()`` gives numpy columns per field
    (:func:`streamosr.io.rosbag.cdr.decode_columns`, computed once).
    """

    __slots__ = ("channel", "log_time", "messages", "watermark", "_cols")

    def __init__(self, channel: ChannelInfo, log_time: np.ndarray, messages: MessageBatch, watermark: int = -1):
        self.channel = channel
        self.log_time = log_time
        self.messages = messages
        self.watermark = watermark
        self._cols: dict[str, Any] | None = None

    @property
    def msgtype(self) -> str:
        return self.channel.schema_name

    @property
    def topic(self) -> str:
        return self.channel.topic

    def __len__(self) -> int:
        return int(self.log_time.size)

    def columns(self, *, fast: bool = True) -> dict[str, Any]:
        if self._cols is None or not fast:
            cols = decode_columns(self.msgtype, self.messages, schema_text=self.channel.schema_data.decode(
                "utf-8", errors="replace"), what=f"topic {self.topic!r} ({self.msgtype})", fast=fast)
            if not fast:
                return cols
            self._cols = cols
        return self._cols

    def select(self, keep: np.ndarray) -> Ros2Batch:
        """The messages at indices ``keep`` (same channel and watermark)."""
        m = self.messages
        return Ros2Batch(self.channel, self.log_time[keep], MessageBatch(m.buf, m.offsets[keep], m.sizes[keep]),
                         self.watermark)

    def decodable(self) -> tuple[Ros2Batch, int, str]:
        """This batch without the messages that do not decode (a damaged payload: a bit flip the
        storage did not catch), how many were left out and why the first of them failed.

        Each message is decoded alone, so it is for a batch whose :meth:`columns` raised. (A batch
        whose bytes are converted when decoded, a ROS 1 one, has its own: it converts each alone.)"""
        keep: list[int] = []
        why = ""
        for i in range(len(self) if type(self) is Ros2Batch else 0):
            try:
                self.select(np.array([i])).columns(fast=False)
            except DataError as exc:
                why = why or str(exc)
                continue
            keep.append(i)
        return self.select(np.array(keep, np.int64)), len(self) - len(keep), why

    def to_json(self) -> dict[str, Any]:
        return {"topic": self.topic, "msgtype": self.msgtype, "messages": len(self)}

    def __eq__(self, other: object) -> bool:
        """Same channel, log times, watermark and message bytes (the decoded cache is not compared)."""
        if not isinstance(other, Ros2Batch):
            return NotImplemented
        return (self.channel == other.channel and self.watermark == other.watermark
                and np.array_equal(self.log_time, other.log_time) and len(self) == len(other)
                and all(self.messages.data(i) == other.messages.data(i) for i in range(len(self))))

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"Ros2Batch({self.topic!r}, {self.msgtype!r}, {len(self)} messages)"
