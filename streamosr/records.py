"""The raw record: one message as a source read it, before any operator decoded it.

Every reader of recorded or live bytes emits ``Message(topic, log_time, RawRecord)``:
``mcap-source`` (files), ``zenoh-source`` (live topics) and the haptic adapters that
synthesise records in the recording format (``ros2-haptics``, ``trial-finder``). The payload
carries the channel (topic, schema name and encodings, metadata) and the message bytes;
decoding is the job of an operator that knows the schema.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["ChannelInfo", "RawRecord"]


@dataclass(frozen=True)
class ChannelInfo:
    """A channel as the source knows it: topic, encodings and its schema's name."""

    id: int
    topic: str
    message_encoding: str
    schema_id: int
    schema_name: str = ""
    schema_encoding: str = ""
    schema_data: bytes = b""
    metadata: dict[str, str] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "topic": self.topic,
            "message_encoding": self.message_encoding,
            "schema_name": self.schema_name,
            "schema_encoding": self.schema_encoding,
        }


class RawRecord:
    """One message as read: its channel, its data bytes, where it came from.

    The payload of every message of ``mcap-source`` and ``zenoh-source`` (``file_index``: which
    of the source's files; ``sequence``: the MCAP or zenoh sequence number); records a haptic
    adapter synthesises leave both 0. Decoding is the job of an operator that knows the
    schema (``sensor-decoder`` for recordings).

    >>> ch = ChannelInfo(1, "/a", "json", 1, "my.Schema", "jsonschema")
    >>> r = RawRecord(ch, b"{}", 5, 0, 0)
    >>> r.schema_name, r.message_encoding, r.to_json()["bytes"]
    ('my.Schema', 'json', 2)
    """

    __slots__ = ("channel", "data", "publish_time", "sequence", "file_index")

    def __init__(
        self,
        channel: ChannelInfo,
        data: bytes | memoryview,
        publish_time: int = 0,
        sequence: int = 0,
        file_index: int = 0,
    ):
        self.channel = channel
        self.data = data
        self.publish_time = publish_time
        self.sequence = sequence
        self.file_index = file_index

    @property
    def schema_name(self) -> str:
        return self.channel.schema_name

    @property
    def schema_encoding(self) -> str:
        return self.channel.schema_encoding

    @property
    def message_encoding(self) -> str:
        return self.channel.message_encoding

    def to_json(self) -> dict[str, Any]:
        return {
            "schema_name": self.channel.schema_name,
            "schema_encoding": self.channel.schema_encoding,
            "message_encoding": self.channel.message_encoding,
            "bytes": len(self.data),
            "file_index": self.file_index,
            "sequence": self.sequence,
        }

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RawRecord):
            return NotImplemented
        return (
            self.channel == other.channel
            and bytes(self.data) == bytes(other.data)
            and self.publish_time == other.publish_time
            and self.sequence == other.sequence
            and self.file_index == other.file_index
        )

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"RawRecord({self.channel.topic!r}, {self.channel.schema_name!r}, {len(self.data)} bytes)"
