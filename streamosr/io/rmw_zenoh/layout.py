"""The wire layout of ROS 2's ``rmw_zenoh_cpp``: data keys, liveliness tokens, the attachment.

Followed: ros2/rmw_zenoh ``docs/design.md`` (commit 2feea92b) and the code it names
(``liveliness_utils.cpp`` at 3411fdec, ``attachment_helpers.cpp`` at 534747dc,
``rmw_publisher_data.cpp`` at 3e19ec73): the layout of the rmw_zenoh_cpp 0.2.4+ releases
(Jazzy, Kilted, Rolling; zenoh 1.x), ``docs/ROS2.md`` says more.

* data key: ``<domain_id>/<topic without its leading and trailing '/'>/<DDS type name>/<type hash>``,
  e.g. ``0/ft/wrench/geometry_msgs::msg::dds_::WrenchStamped_/RIHS01_8dc3...``;
* a publisher's liveliness token: ``@ros2_lv/<domain_id>/<zid>/<node id>/<entity id>/MP/<enclave>/
  <namespace>/<node>/<topic>/<type>/<hash>/<qos>``, names mangled (``/`` -> ``%``, empty -> ``%``);
* the attachment of every put (zenoh-ext serialisation): ``int64`` sequence number (from 1),
  ``int64`` source timestamp (ns since the epoch), the 16-byte publisher gid as a sequence
  (LEB128 length ``0x10``, then 16 bytes): 33 bytes, little endian. Releases 0.2.0-0.2.3 put
  labels before each field (``"sequence_number"``, ...); those are read too.

Nothing here knows what a message means; :mod:`streamosr.io.rosbag.cdr` decodes the payloads.

>>> key = topic_key(0, "/ft/wrench", "geometry_msgs/msg/WrenchStamped", "RIHS01_ab")
>>> key
'0/ft/wrench/geometry_msgs::msg::dds_::WrenchStamped_/RIHS01_ab'
>>> parse_topic_key(key)
TopicKey(domain=0, topic='/ft/wrench', msgtype='geometry_msgs/msg/WrenchStamped', type_hash='RIHS01_ab')
>>> a = decode_attachment(encode_attachment(7, 1_000, bytes(range(16))))
>>> a.seq, a.source_ts, a.gid.hex()[:8]
(7, 1000, '00010203')
"""

from __future__ import annotations

import functools
import re
import struct
from typing import NamedTuple

from streamosr.io.rosbag.cdr import default_store

__all__ = ["LIVELINESS_PREFIX", "Entity", "RmwAttachment", "TopicKey", "attachment_kind", "decode_attachment",
           "dds_type_name", "demangle", "encode_attachment", "expected_type_hash", "mangle", "parse_token",
           "parse_topic_key", "publisher_token", "ros_type_name", "token_subscription", "topic_key",
           "topic_subscription"]

LIVELINESS_PREFIX = "@ros2_lv"
#: entity kinds of a liveliness token
KINDS = {"NN": "node", "MP": "publisher", "MS": "subscription", "SS": "service", "SC": "client"}
_DDS_RE = re.compile(r"^([A-Za-z0-9_]+)::(msg|srv|action)::dds_::([A-Za-z0-9_]+)_$")
_ROS_RE = re.compile(r"^([A-Za-z0-9_]+)/(msg|srv|action)/([A-Za-z0-9_]+)$")
_HEAD = struct.Struct("<qqB")
_FIXED = struct.Struct("<qqB16s")
_LABELS = (b"sequence_number", b"source_timestamp", b"source_gid")
#: rmw_zenoh for Humble has no type hashes; it puts this string instead
NO_HASH = "TypeHashNotSupported"


class TopicKey(NamedTuple):
    """A data key expression, parsed."""

    domain: int
    topic: str
    msgtype: str
    type_hash: str


class Entity(NamedTuple):
    """A liveliness token of the ROS graph, parsed (topic fields empty for a node)."""

    domain: int
    zid: str
    node_id: str
    entity_id: str
    kind: str  # "NN", "MP", "MS", "SS", "SC"
    enclave: str
    namespace: str
    node: str
    topic: str = ""
    msgtype: str = ""
    type_hash: str = ""
    qos: str = ""


class RmwAttachment(NamedTuple):
    """What rmw_zenoh attaches to every put."""

    seq: int
    source_ts: int
    gid: bytes


def mangle(name: str) -> str:
    """A name as one key chunk: ``/`` -> ``%`` (an empty name is ``%``).

    >>> mangle("/robot1/chatter"), mangle("")
    ('%robot1%chatter', '%')
    """
    return name.replace("/", "%") or "%"


def demangle(chunk: str) -> str:
    """Inverse of :func:`mangle` (``%`` -> ``/``)."""
    return chunk.replace("%", "/")


def dds_type_name(msgtype: str) -> str:
    """``pkg/msg/Name`` -> ``pkg::msg::dds_::Name_`` (the name rmw_zenoh puts in keys).

    >>> dds_type_name("std_msgs/msg/String")
    'std_msgs::msg::dds_::String_'
    """
    m = _ROS_RE.match(msgtype)
    if m is None:
        raise ValueError(f"message type {msgtype!r}: expected 'package/msg/Name'")
    return f"{m[1]}::{m[2]}::dds_::{m[3]}_"


def ros_type_name(dds: str) -> str:
    """Inverse of :func:`dds_type_name`; ``ValueError`` naming what came otherwise.

    >>> ros_type_name("std_msgs::msg::dds_::String_")
    'std_msgs/msg/String'
    """
    m = _DDS_RE.match(dds)
    if m is None:
        raise ValueError(f"type name {dds!r}: expected 'package::msg::dds_::Name_'")
    return f"{m[1]}/{m[2]}/{m[3]}"


def _topic_chunks(topic: str) -> str:
    t = topic.strip("/")
    if not t or "//" in t or any(c in t for c in "*$?#"):
        raise ValueError(f"topic {topic!r}: expected a fully qualified ROS name such as '/ns/topic'")
    return t


def topic_key(domain: int, topic: str, msgtype: str, type_hash: str) -> str:
    """The data key of ``topic`` (a fully qualified name) in ``domain``."""
    return f"{int(domain)}/{_topic_chunks(topic)}/{dds_type_name(msgtype)}/{type_hash}"


def topic_subscription(domain: int, topic: str) -> str:
    """Key expression of every type and hash published on ``topic`` (a wrong one is then seen, not
    silently missed): ``<domain>/<topic>/*/*`` (``*`` is exactly one chunk, so no sub-topic matches)."""
    return f"{int(domain)}/{_topic_chunks(topic)}/*/*"


def parse_topic_key(key: str) -> TopicKey:
    """Inverse of :func:`topic_key`; ``ValueError`` saying what is wrong."""
    parts = key.split("/")
    if len(parts) < 4 or not parts[0].isdigit():
        raise ValueError(f"key {key!r}: expected <domain>/<topic>/<type>/<type hash>")
    return TopicKey(int(parts[0]), "/" + "/".join(parts[1:-2]), ros_type_name(parts[-2]), parts[-1])


def token_subscription(domain: int) -> str:
    """Key expression of every liveliness token of ``domain``."""
    return f"{LIVELINESS_PREFIX}/{int(domain)}/**"


def publisher_token(domain: int, zid: str, node_id: int, entity_id: int, namespace: str, node: str, topic: str,
                    msgtype: str, type_hash: str, qos: str = "::,10:,:,:,,", enclave: str = "") -> str:
    """A publisher's liveliness token as rmw_zenoh declares it (``qos``: its compact QoS as
    ``qos_to_keyexpr`` writes it; the default is design.md's example with a depth of 10).

    >>> publisher_token(0, "ab12", 0, 10, "/", "talker", "/chatter", "std_msgs/msg/String", "RIHS01_x")
    '@ros2_lv/0/ab12/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/RIHS01_x/::,10:,:,:,,'
    """
    ns = "" if namespace == "/" else namespace
    return "/".join([LIVELINESS_PREFIX, str(int(domain)), zid, str(node_id), str(entity_id), "MP", mangle(enclave),
                     mangle(ns), mangle(node), mangle(topic), mangle(dds_type_name(msgtype)), mangle(type_hash), qos])


def parse_token(key: str) -> Entity:
    """A liveliness token of the ROS graph; ``ValueError`` saying what is wrong.

    >>> e = parse_token("@ros2_lv/2/8b20/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/RIHS01_df/::,7:,:,:,,")
    >>> e.kind, e.node, e.topic, e.msgtype
    ('MP', 'talker', '/chatter', 'std_msgs/msg/String')
    """
    parts = key.split("/")
    if len(parts) < 9 or parts[0] != LIVELINESS_PREFIX or not parts[1].isdigit():
        raise ValueError(f"liveliness token {key!r}: expected {LIVELINESS_PREFIX}/<domain>/<zid>/<node id>/"
                         "<entity id>/<kind>/<enclave>/<namespace>/<node>[/<topic>/<type>/<hash>/<qos>]")
    kind = parts[5]
    if kind not in KINDS:
        raise ValueError(f"liveliness token {key!r}: entity kind {kind!r}, expected one of {', '.join(KINDS)}")
    base = (int(parts[1]), parts[2], parts[3], parts[4], kind, demangle(parts[6]), demangle(parts[7]),
            demangle(parts[8]))
    if kind == "NN":
        return Entity(*base)
    if len(parts) != 13:
        raise ValueError(f"liveliness token {key!r}: a {KINDS[kind]} token has 13 chunks; got {len(parts)}")
    return Entity(*base, demangle(parts[9]), ros_type_name(demangle(parts[10])), demangle(parts[11]), parts[12])


def encode_attachment(seq: int, source_ts: int, gid: bytes) -> bytes:
    """The attachment rmw_zenoh (0.2.4+) puts, serialised with zenoh-ext (``zenoh.ext.z_serialize``)."""
    from zenoh.ext import Int64, z_serialize

    if len(gid) != 16:
        raise ValueError(f"gid has {len(gid)} bytes; expected 16")
    return z_serialize((Int64(seq), Int64(source_ts), bytes(gid))).to_bytes()


def attachment_kind(data: bytes | None) -> str:
    """``"rmw"`` (0.2.4+), ``"rmw-labelled"`` (0.2.0-0.2.3) or ``""`` (not rmw_zenoh's)."""
    if data is None:
        return ""
    if len(data) == _HEAD.size + 16 and data[16] == 16:
        return "rmw"
    if data[:1] == b"\x0f" and data[1:16] == _LABELS[0]:
        return "rmw-labelled"
    return ""


def decode_attachment(data: bytes | None) -> RmwAttachment:
    """The sequence number, source timestamp and gid of a put; ``ValueError`` saying what came.

    The 0.2.4+ form has one fixed layout (33 bytes, the gid's length byte 16) and is unpacked with
    :mod:`struct` (0.08 us against zenoh-ext's ``z_deserialize`` 3.5 us, measured here; the tests prove
    both equal); the labelled form of 0.2.0-0.2.3 goes through ``zenoh.ext.z_deserialize``.

    >>> decode_attachment(b"\\x01" * 33)
    Traceback (most recent call last):
    ...
    ValueError: attachment of 33 bytes is not rmw_zenoh's (int64 sequence number, int64 source timestamp, 16-byte gid as zenoh-ext serialises them); starts 0101010101010101
    """
    kind = attachment_kind(data)
    if not kind:
        if data is None:
            raise ValueError("no attachment (rmw_zenoh puts a sequence number, a source timestamp and a gid)")
        raise ValueError(f"attachment of {len(data)} bytes is not rmw_zenoh's (int64 sequence number, int64 source "
                         f"timestamp, 16-byte gid as zenoh-ext serialises them); starts {data[:8].hex()}")
    assert data is not None
    if kind == "rmw":
        seq, ts, _, gid = _FIXED.unpack(data)
        return RmwAttachment(seq, ts, gid)
    from zenoh import ZBytes
    from zenoh.ext import Int64, ZDeserializeError, z_deserialize

    try:
        l1, seq, l2, ts, l3, gid = z_deserialize(tuple[str, Int64, str, Int64, str, bytes], ZBytes(data))
        if (l1, l2, l3) != tuple(x.decode() for x in _LABELS):
            raise ValueError(f"labelled attachment with labels {l1!r}, {l2!r}, {l3!r}")
    except ZDeserializeError as exc:
        raise ValueError(f"attachment of {len(data)} bytes does not deserialise as rmw_zenoh's: {exc}") from None
    if len(gid) != 16:
        raise ValueError(f"attachment gid has {len(gid)} bytes; expected 16")
    return RmwAttachment(int(seq), int(ts), bytes(gid))


@functools.cache
def expected_type_hash(msgtype: str) -> str:
    """The RIHS01 hash (REP-2016) of ``msgtype`` as the decoder knows it (rosbags' typestore, the one
    :mod:`streamosr.io.rosbag.cdr` decodes with); ``""`` for a type it does not know.

    >>> expected_type_hash("std_msgs/msg/String")
    'RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18'
    """
    ts = default_store()
    if msgtype not in ts.types:
        return ""
    return str(ts.hash_rihs01(msgtype))
