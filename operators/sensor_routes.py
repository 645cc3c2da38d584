"""Which content kind a raw record's channel carries: the decoder's topic matching.

A channel is read as a kind (force, position, command, trial, ground_truth) when
it is on the topic chosen for that kind (``SensorDecoderOperator``'s ``topics``) and its
schema name and message encoding are the kind's (``recordings/FORMAT.md``); a
channel there with no schema at all and the kind's message encoding is read as
that kind, with a hint. Anything else is skipped under a key saying why; a
misnamed topic carrying a kind's schema leaves a hint naming the setting to change.
The decoder caches one :class:`Route` per channel object.

>>> from types import SimpleNamespace as Rec
>>> from streamosr_haptics.operators.codec import SCHEMAS, TOPICS
>>> kind_by_topic = {v: k for k, v in TOPICS.items()}
>>> hints = {}
>>> route_of("/haptics/force", Rec(schema_name=SCHEMAS["force"], message_encoding="cdr", data=b""),
...          None, TOPICS, kind_by_topic, hints).kind
'force'
>>> r = route_of("/ati/wrench", Rec(schema_name=SCHEMAS["force"], message_encoding="cdr", data=b""),
...              None, TOPICS, kind_by_topic, hints)
>>> r.kind, r.skip
(None, '/ati/wrench [streamosr_msgs/msg/ForceBatch]: not the selected force topic')
>>> hints["force"]
"topic '/ati/wrench' carries streamosr_msgs/msg/ForceBatch but force is read from '/haptics/force'; set topics.force = '/ati/wrench' to use it"
"""

from __future__ import annotations

from typing import Any, NamedTuple

from streamosr_haptics.operators.codec import ENCODINGS, SCHEMAS, TOPICS

__all__ = ["KIND_BY_SCHEMA", "MESSAGE_ENCODING", "Route", "check_topics", "route_of"]

KIND_BY_SCHEMA = {v: k for k, v in SCHEMAS.items()}
MESSAGE_ENCODING = {k: v[0] for k, v in ENCODINGS.items()}  # kind -> message encoding


class Route(NamedTuple):
    """Where the messages of one channel go."""

    channel: Any  # the record's channel object (the cache is keyed by its id: checked with ``is``)
    kind: str | None  # the content kind they are read as; None: skipped
    skip: str | None  # when skipped: the key they are counted under ("topic [schema]: why")
    topic: str


def check_topics(value: dict[str, Any]) -> str | None:
    """The ``topics`` setting's check: what was expected, or None when it is fine."""
    bad = sorted(set(value) - set(TOPICS))
    if bad:
        return f"a table with keys among {', '.join(TOPICS)} (unknown key {bad[0]!r})"
    for k, v in value.items():
        if not isinstance(v, str) or not v:
            return f"a table of topic names (topics.{k} is {v!r})"
    if len(set(value.values())) != len(value):
        return "a table of distinct topic names"
    return None


def route_of(topic: str, rec: Any, ch: Any, topics: dict[str, str], kind_by_topic: dict[str, str],
             hints: dict[str, str]) -> Route:
    """The route of record ``rec`` (channel ``ch``) on ``topic``; hints for the user go to ``hints``."""
    schema = getattr(rec, "schema_name", None)
    if schema is None or getattr(rec, "data", None) is None:
        return Route(ch, None, f"{topic} [no schema]: payload {type(rec).__name__} is not a raw MCAP/zenoh record",
                     topic)
    kind = kind_by_topic.get(topic)
    tag = f"{topic} [{schema or 'no schema'}]: "
    if kind is None:
        other = KIND_BY_SCHEMA.get(schema)
        if other is not None:
            hints[other] = (
                f"topic {topic!r} carries {schema} but {other} is read from "
                f"{topics[other]!r}; set topics.{other} = {topic!r} to use it"
            )
            return Route(ch, None, tag + f"not the selected {other} topic", topic)
        return Route(ch, None, tag + "unknown topic", topic)
    want_enc = MESSAGE_ENCODING[kind]
    enc = getattr(rec, "message_encoding", want_enc)
    if schema == SCHEMAS[kind] and enc == want_enc:
        return Route(ch, kind, None, topic)
    meta = getattr(ch, "metadata", None) or {}
    where = f"topic {topic!r}" + "".join(f", {k} {meta[k]!r}" for k in ("key", "encoding") if k in meta)
    want = f"message encoding {want_enc!r} with schema {SCHEMAS[kind]!r}"
    if not schema and enc == want_enc:
        # no schema at all (a zenoh encoding without ';<schema>', an MCAP channel without a
        # Schema record): the topic chosen for the kind says what it carries
        hints[f"{topic} no schema"] = (
            f"{where} names no schema: read as {SCHEMAS[kind]} because it is the {kind} topic "
            f"(expected {want})")
        return Route(ch, kind, None, topic)
    got = f"message encoding {enc!r} with schema {schema!r}" if schema else f"message encoding {enc!r} and no schema"
    hints[f"{topic} rejected"] = f"{where}: expected {want}, got {got}; its messages are skipped"
    if schema != SCHEMAS[kind]:
        return Route(ch, None, tag + f"schema is not {SCHEMAS[kind]}", topic)
    return Route(ch, None, tag + f"message encoding {enc!r}, expected {want_enc!r}", topic)
