"""One Foxglove WebSocket server per address in a process, shared by the sinks that name it.

:func:`serve` starts a server of the ``foxglove-sdk`` package (its own
:class:`foxglove.Context`, never the SDK's global one) on ``host:port`` or, when
one is already running in this process at that address, hands out the same one;
:meth:`FoxgloveServer.release` stops it when its last user lets go. A live
worker opens the server once (so that clients stay connected while robots come
and go) and its robots' ``foxglove-sink`` steps share it; channels are shared
per topic between the sinks serving it at the same time. Port 0 asks the system for a free port: :attr:`FoxgloveServer.port`
is the port bound.

>>> srv = serve("127.0.0.1", 0)
>>> srv.port > 0 and serve("127.0.0.1", srv.port) is srv
True
>>> srv.url == f"ws://127.0.0.1:{srv.port}"
True
>>> srv.release(); srv.release()   # two users: stopped by the second
>>> srv.stopped
True
>>> parse_hostport("localhost:9000", "--foxglove")
('localhost', 9000)
>>> parse_hostport("8765", "--foxglove")
Traceback (most recent call last):
...
streamosr.errors.UserError: --foxglove must be HOST:PORT (e.g. 127.0.0.1:8765, port 0 = any free port); got '8765'
"""

from __future__ import annotations

import threading
from typing import Any

from streamosr.errors import DataError, UserError

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "FoxgloveServer", "parse_hostport", "serve"]

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765  # the Foxglove app's default WebSocket port

_LOCK = threading.Lock()
_SERVERS: dict[tuple[str, int], FoxgloveServer] = {}


def parse_hostport(text: str, option: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6) as ``(host, port)``; :class:`UserError` naming ``option``."""
    host, sep, port = text.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if not sep or not host or not port.isdigit() or int(port) > 65535:
        raise UserError(f"{option} must be HOST:PORT (e.g. {DEFAULT_HOST}:{DEFAULT_PORT}, port 0 = any free "
                        f"port); got {text!r}")
    return host, int(port)


class FoxgloveServer:
    """A running ``foxglove-sdk`` WebSocket server, its context and its channels."""

    def __init__(self, host: str, port: int, name: str = "streamosr", backlog: int = 1024):
        import foxglove

        self.host = host
        self.context = foxglove.Context()
        try:
            self._server: Any = foxglove.start_server(name=name, host=host, port=port, context=self.context,
                                                      message_backlog_size=backlog)
        except Exception as exc:  # the SDK raises RuntimeError("FoxgloveError: Failed to bind port: ...")
            why = str(exc).removeprefix("FoxgloveError: ")
            raise UserError(f"cannot serve Foxglove WebSocket on {host}:{port}: {why}") from None
        self.port = int(self._server.port)
        self.users = 1
        self.stopped = False
        self._channels: dict[str, list[Any]] = {}  # topic -> [channel, schema key, users]

    @property
    def url(self) -> str:
        """The address a Foxglove client opens (``ws://HOST:PORT``)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def channel(self, topic: str, schema_name: str, schema: bytes) -> Any:
        """The JSON channel of ``topic`` with this JSON schema (shared by every user that asks);
        :class:`DataError` when ``topic`` is already served with another schema."""
        import foxglove

        with _LOCK:
            entry = self._channels.get(topic)
            if entry is not None:
                if entry[1] != (schema_name, schema):
                    raise DataError(f"Foxglove topic {topic!r} is already served with schema {entry[1][0]!r}; "
                                    f"cannot serve it with {schema_name!r} too")
                entry[2] += 1
                return entry[0]
            ch = foxglove.Channel(topic, message_encoding="json", context=self.context,
                                  schema=foxglove.Schema(name=schema_name, encoding="jsonschema", data=schema))
            self._channels[topic] = [ch, (schema_name, schema), 1]
            return ch

    def release_channel(self, topic: str) -> None:
        """One user of ``topic`` is done; the last one closes it (clients see it unadvertised)."""
        with _LOCK:
            entry = self._channels.get(topic)
            if entry is None:
                return
            entry[2] -= 1
            if entry[2] <= 0:
                del self._channels[topic]
                entry[0].close()

    def release(self) -> None:
        """One user is done; the last one stops the server."""
        with _LOCK:
            self.users -= 1
            if self.users > 0 or self.stopped:
                return
            self.stopped = True
            if _SERVERS.get((self.host, self.port)) is self:
                del _SERVERS[(self.host, self.port)]
            channels = [e[0] for e in self._channels.values()]
            self._channels.clear()
        for ch in channels:
            ch.close()
        self._server.stop()


def serve(host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, name: str = "streamosr",
          backlog: int = 1024) -> FoxgloveServer:
    """The server of this process at ``host:port`` (one more user), started if there is none.

    Port 0 always starts a new server on a free port; ``name`` and ``backlog`` (messages
    buffered per client) apply to a server started here. Raises :class:`UserError`
    when the address cannot be bound (in use, not an address of this machine).
    """
    with _LOCK:
        srv = _SERVERS.get((host, port)) if port else None
        if srv is not None:
            srv.users += 1
            return srv
    srv = FoxgloveServer(host, port, name, backlog)
    with _LOCK:
        _SERVERS[(host, srv.port)] = srv
    return srv
