"""``foxglove-sink``: serve pipeline messages live over the Foxglove WebSocket protocol.

Each topic is a JSON channel with a fixed JSON schema: the one declared for it in
the ``schemas`` setting (a ``module:attribute`` mapping of topic -> JSON schema,
the same hook as ``mcap-sink``'s, named by its ``title``). The declared topics are
advertised together when the first message arrives, so a client sees every
channel at once. A topic without a declared schema is skipped and counted
(``undeclared = "skip"``, the default) or served with a schema derived from its
first payload (``"derive"``). ``prefix`` is put before every topic (a live
worker serves ``/<robot>/decisions``, ...); the schemas are declared without it.

Payloads become JSON through the ``encoders`` hook when it names one for the
topic (``module:attribute`` mapping topic -> ``callable(payload)`` returning the
JSON object served, or a list of ``(log time ns, object)`` pairs served as that
many messages: how a batch of samples becomes plot points), else through ``to_json()`` /
:func:`streamosr.io.payload.to_jsonable`. ``max_rate_hz`` caps a topic at so many
messages per second of log time (the rest are dropped, counted): the decision
depends on the log times, not on the wall clock.
A message on a channel no client subscribes to is not even encoded (counted
``unwatched``), so a server nobody looks at costs a dictionary lookup per message.

The server (``host``, ``port``; loopback by default, port 0 = a free port) is
shared by every sink of the process naming the same address
(:mod:`streamosr.io.foxglove.server`); it is released at the end of the stream.
A client that connects, subscribes or goes away changes nothing for the
pipeline: the SDK buffers up to ``backlog`` messages per client and drops the
oldest for a client that cannot keep up.

>>> from streamosr.message import Message
>>> from streamosr.operator import collect
>>> sink = FoxgloveSink(port=0, undeclared="derive")
>>> collect(sink, [Message("/decisions", 5, {"label": "cup"})])   # nobody watches: not encoded
[]
>>> sink.stats()["unwatched"], sink.stats()["served"]
(1, 0)
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from typing import Any

from streamosr.errors import ConfigError
from streamosr.io.foxglove.server import DEFAULT_HOST, DEFAULT_PORT, FoxgloveServer, serve
from streamosr.io.mcap.sink import declared_schemas, json_schema_of, named_mapping
from streamosr.io.payload import to_jsonable
from streamosr.message import Message
from streamosr.operator import Emit, Param, Sink

__all__ = ["FoxgloveSink"]


def _check_rates(rates: dict[str, Any]) -> str | None:
    for topic, hz in rates.items():
        if isinstance(hz, bool) or not isinstance(hz, (int, float)) or not math.isfinite(hz) or hz <= 0:
            return f"a table of topic -> messages per second > 0 (topic {topic!r} has {hz!r})"
    return None


class FoxgloveSink(Sink):
    """Serve messages as JSON channels of a Foxglove WebSocket server."""

    name = "foxglove-sink"
    params = {
        "host": Param(str, DEFAULT_HOST, doc="address to listen on (loopback by default)"),
        "port": Param(int, DEFAULT_PORT, interval=(0, 65535), doc="port to listen on (0: any free port)"),
        "schemas": Param(str, "", doc="'module:attribute' naming a mapping of topic -> JSON schema (its 'title' "
                         "is the schema name): the channels served, with their fixed schema"),
        "undeclared": Param(str, "skip", choices=("skip", "derive"),
                            doc="a topic without a declared schema: skipped (counted), or served with a "
                            "schema derived from its first payload"),
        "encoders": Param(str, "", doc="'module:attribute' naming a mapping of topic -> callable(payload) "
                          "returning the JSON object served, or a list of (log time ns, object) pairs served "
                          "as that many messages (default: to_json() / to_jsonable)"),
        "max_rate_hz": Param(dict, {}, check_fn=_check_rates,
                             doc="topic -> at most this many messages per second of log time (the rest dropped)"),
        "prefix": Param(str, "", doc="put before every topic served, e.g. '/arm-1'"),
        "topics": Param(list, [], items=str, doc="only topics starting with one of these (empty: all)"),
        "server_name": Param(str, "streamosr", doc="the name the server gives clients"),
        "backlog": Param(int, 1024, interval=(1, None), doc="messages buffered per client (oldest dropped)"),
    }

    def validate(self) -> None:
        if self.prefix and (not self.prefix.startswith("/") or self.prefix.endswith("/")):
            raise ConfigError("prefix", "empty or a topic prefix starting with '/' and not ending with one",
                              self.prefix)

    def setup(self) -> None:
        self._declared = declared_schemas(self.schemas) if self.schemas else {}
        self._encoders: dict[str, Callable[[Any], Any]] = (
            named_mapping(self.encoders, "encoders") if self.encoders else {})
        for topic, fn in self._encoders.items():
            if not callable(fn):
                raise ConfigError("encoders", f"a mapping of topic -> callable (topic {topic!r} has a "
                                  f"{type(fn).__name__})", self.encoders)
        self._period = {t: int(1e9 / float(hz)) for t, hz in self.max_rate_hz.items()}
        self._next: dict[str, int] = {}
        self._allow = tuple(self.topics)
        self._server: FoxgloveServer | None = None
        self._channels: dict[str, Any] = {}  # topic (without prefix) -> channel, or None: skipped
        self._served: dict[str, int] = {}
        self._skipped: dict[str, int] = {}
        self._rate_dropped = 0
        self._unwatched = 0
        self._released = False

    # -- serving --------------------------------------------------------------------
    def open(self) -> str:
        """Serve now, before the first message: start (or join) the server and advertise the
        declared channels; returns the server's ``ws://`` URL."""
        return self._open().url

    def _open(self) -> FoxgloveServer:
        if self._server is None:
            self._server = serve(self.host, self.port, self.server_name, self.backlog)
            for topic, (title, data) in self._declared.items():
                if not self._allow or topic.startswith(self._allow):
                    self._channels[topic] = self._server.channel(self.prefix + topic, title, data)
        return self._server

    def _channel(self, topic: str, payload: Any) -> Any:
        if topic in self._channels:
            return self._channels[topic]
        srv = self._open()
        if topic in self._channels:
            return self._channels[topic]
        ch = None
        if self.undeclared == "derive":
            title = f"streamosr.{type(payload).__name__}"
            schema = json_schema_of(title, self._value(topic, payload))
            if schema.get("type") == "object":  # the SDK serves object schemas only
                ch = srv.channel(self.prefix + topic, title, json.dumps(schema).encode())
        self._channels[topic] = ch
        return ch

    def _value(self, topic: str, payload: Any) -> Any:
        """The JSON form of ``payload`` (the first object its encoder gives) for a derived schema."""
        fn = self._encoders.get(topic)
        value = fn(payload) if fn is not None else payload
        if isinstance(value, list):
            value = value[0][1] if value else {}
        return to_jsonable(value)

    def process(self, msg: Message, emit: Emit) -> None:
        topic = msg.topic
        if self._released or (self._allow and not topic.startswith(self._allow)):
            return
        ch = self._channel(topic, msg.payload)
        if ch is None:
            self._skipped[topic] = self._skipped.get(topic, 0) + 1
            return
        fn = self._encoders.get(topic)
        if fn is None:
            if self._keep(topic, int(msg.log_time)):
                self._log(ch, topic, int(msg.log_time), msg.payload)
            return
        if not ch.has_sinks():  # no client subscribes to it: nothing to encode
            self._unwatched += 1
            return
        value = fn(msg.payload)
        for t, v in (value if isinstance(value, list) else [(int(msg.log_time), value)]):
            if self._keep(topic, int(t)):
                self._log(ch, topic, int(t), v)

    def _keep(self, topic: str, t: int) -> bool:
        """The rate cap, on log time only (never the wall clock)."""
        period = self._period.get(topic)
        if period is None:
            return True
        if t < self._next.get(topic, t):
            self._rate_dropped += 1
            return False
        self._next[topic] = t + period
        return True

    def _log(self, ch: Any, topic: str, t: int, value: Any) -> None:
        if not ch.has_sinks():
            self._unwatched += 1
            return
        ch.log(json.dumps(to_jsonable(value), separators=(",", ":"), allow_nan=False).encode(), log_time=t)
        self._served[topic] = self._served.get(topic, 0) + 1

    def _release(self) -> None:
        if self._server is not None and not self._released:
            for topic, ch in self._channels.items():
                if ch is not None:
                    self._server.release_channel(self.prefix + topic)
            self._server.release()
        self._released = True

    def flush(self, emit: Emit) -> None:
        self._release()  # end of stream: nothing more to serve

    def close(self) -> None:
        self._release()

    def watched(self, topic: str) -> bool:
        """Whether a client subscribes to ``topic`` (as the pipeline names it, without ``prefix``)."""
        ch = self._channels.get(topic)
        return ch is not None and not self._released and bool(ch.has_sinks())

    @property
    def url(self) -> str | None:
        """``ws://HOST:PORT`` of the server once it serves (the bound port when ``port`` is 0)."""
        return self._server.url if self._server is not None else None

    def stats(self) -> dict[str, Any]:
        return {"url": self.url, "served": sum(self._served.values()), "per_topic": dict(self._served),
                "skipped_undeclared": dict(self._skipped), "rate_dropped": self._rate_dropped,
                "unwatched": self._unwatched,
                "channels": sorted(self.prefix + t for t, c in self._channels.items() if c is not None)}

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.builtins import example_messages
        from streamosr.testing import Case

        # a server of its own on a free loopback port; nobody connects: nothing is encoded
        return Case({"port": 0, "undeclared": "derive", "max_rate_hz": {"/a": 500.0}}, example_messages(),
                    sink=True, stateful=False)
