"""zenoh session configuration: secure defaults, a JSON5 file, explicit overrides.

Every streamosr zenoh session starts from these defaults, then applies the
user's JSON5 file (``--zenoh-config``), then explicit overrides (``mode``,
``connect``, ``listen``):

- ``mode`` ``"peer"``;
- multicast scouting **off** (nothing is announced on the LAN); gossip scouting
  stays on, so peers learn of each other only through peers they already reach;
- ``listen`` on ``tcp/127.0.0.1:0`` (loopback, an ephemeral port) and no
  ``connect`` endpoints: a session is reachable from this host only unless the
  user says otherwise.

TLS / mTLS, routers, client mode, access control: all through the JSON5 file,
exactly as zenoh documents it (``transport/link/tls/...``); see ``docs/LIVE.md``.

>>> cfg = session_config(connect=["tcp/127.0.0.1:7447"])
>>> import json
>>> json.loads(cfg.get_json("scouting/multicast/enabled"))
False
>>> json.loads(cfg.get_json("connect/endpoints"))
['tcp/127.0.0.1:7447']
>>> session_config(mode="server")
Traceback (most recent call last):
...
streamosr.errors.ConfigError: setting 'mode' must be one of 'peer', 'client', 'router'; got 'server' (str)
"""

from __future__ import annotations

import json
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from streamosr.errors import ConfigError, UserError
from streamosr.io.zenoh_keys import KEY_ROOT
from streamosr.params import Param

__all__ = [
    "DEFAULT_LISTEN",
    "DEFAULT_WORKER_ENDPOINT",
    "add_zenoh_options",
    "in_arrival_order",
    "session_kwargs",
    "MODES",
    "listening_locators",
    "open_session",
    "session_config",
    "shared_session",
]

MODES = ("peer", "client", "router")
#: where a session listens unless told otherwise: loopback, an ephemeral port
DEFAULT_LISTEN = "tcp/127.0.0.1:0"
#: the well-known endpoint ``streamosr live`` listens on and robots connect to by default
DEFAULT_WORKER_ENDPOINT = "tcp/127.0.0.1:7447"


def _zenoh() -> Any:
    import zenoh

    return zenoh


def session_config(
    config_file: str | Path | None = None,
    *,
    mode: str | None = None,
    connect: Sequence[str] | None = None,
    listen: Sequence[str] | None = None,
    adminspace: bool = False,
) -> Any:
    """A ``zenoh.Config``: secure defaults, then ``config_file``, then the overrides.

    Parameters
    ----------
    config_file
        A zenoh JSON5 configuration file (any key zenoh knows: TLS, routers,
        access control). Keys it sets replace the defaults.
    mode
        ``"peer"``, ``"client"`` or ``"router"``; ``None`` keeps the file's or the default.
    connect, listen
        Endpoints such as ``tcp/127.0.0.1:7447``; ``None`` keeps the file's or the default.
    adminspace
        Let this session answer admin-space queries about itself (used to find
        the port an ephemeral listener got).
    """
    zenoh = _zenoh()
    if mode is not None and mode not in MODES:
        raise ConfigError("mode", "one of " + ", ".join(repr(m) for m in MODES), mode)
    if config_file:
        path = Path(config_file)
        if not path.is_file():
            raise UserError(f"{path}: zenoh config file not found")
        try:
            cfg = zenoh.Config.from_file(str(path))
        except Exception as exc:  # zenoh raises ZError with the parser's message
            raise UserError(f"{path}: invalid zenoh config ({exc})") from None
    else:
        cfg = zenoh.Config()
    default = zenoh.Config()

    def given(key: str) -> bool:
        """Whether the file set ``key`` (zenoh reports unset keys as their defaults)."""
        return bool(config_file) and cfg.get_json(key) != default.get_json(key)

    def put(key: str, value: Any) -> None:
        try:
            cfg.insert_json5(key, json.dumps(value))
        except Exception as exc:
            raise UserError(f"zenoh config: cannot set {key} = {value!r} ({exc})") from None

    # secure defaults, unless the file set them
    if not given("scouting/multicast/enabled"):
        put("scouting/multicast/enabled", False)
    if listen is None and not given("listen/endpoints"):
        put("listen/endpoints", [DEFAULT_LISTEN])
    if mode is not None:
        put("mode", mode)
    if connect is not None:
        put("connect/endpoints", list(connect))
    if listen is not None:
        put("listen/endpoints", list(listen))
    if adminspace:
        put("adminspace/enabled", True)
        put("adminspace/permissions/read", True)
    return cfg


def open_session(
    config_file: str | Path | None = None,
    *,
    mode: str | None = None,
    connect: Sequence[str] | None = None,
    listen: Sequence[str] | None = None,
    adminspace: bool = False,
) -> Any:
    """Open a zenoh session with :func:`session_config`; errors name the endpoints."""
    zenoh = _zenoh()
    cfg = session_config(config_file, mode=mode, connect=connect, listen=listen, adminspace=adminspace)
    try:
        return zenoh.open(cfg)
    except Exception as exc:
        where = f" (config {config_file})" if config_file else ""
        eps = json.loads(cfg.get_json("listen/endpoints")), json.loads(cfg.get_json("connect/endpoints"))
        raise UserError(
            f"cannot open a zenoh session{where}: listen {eps[0]}, connect {eps[1]}: {exc}"
        ) from None


_shared: dict[tuple, list[Any]] = {}
_shared_lock = threading.Lock()


class _SharedRef:
    """A reference to a process-wide session; ``close()`` drops the reference."""

    def __init__(self, key: tuple, session: Any):
        self._key = key
        self.session = session
        self._closed = False

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with _shared_lock:
            entry = _shared.get(self._key)
            if entry is None:
                return
            entry[1] -= 1
            if entry[1] <= 0:
                del _shared[self._key]
                try:
                    entry[0].close()
                except Exception:
                    pass


def shared_session(
    config_file: str | None = None,
    *,
    mode: str | None = None,
    connect: Sequence[str] | None = None,
    listen: Sequence[str] | None = None,
) -> _SharedRef:
    """One session per distinct configuration in this process, reference counted.

    Many sources and sinks of one worker then share one zenoh session (one
    transport, one set of links) instead of one each.
    """
    key = (str(config_file or ""), mode, tuple(connect or ()) if connect is not None else None,
           tuple(listen or ()) if listen is not None else None)
    with _shared_lock:
        entry = _shared.get(key)
        if entry is None or entry[0].is_closed():
            entry = [open_session(config_file, mode=mode, connect=connect, listen=listen), 0]
            _shared[key] = entry
        entry[1] += 1
        return _SharedRef(key, entry[0])


def listening_locators(session: Any, timeout_s: float = 2.0) -> list[str]:
    """The endpoints ``session`` listens on (ports resolved), via its admin space.

    The session must have been opened with ``adminspace=True``.
    """
    zid = str(session.info.zid())
    for reply in session.get(f"@/{zid}/*", timeout=timeout_s):
        ok = reply.ok
        if ok is None:
            continue
        try:
            doc = json.loads(ok.payload.to_bytes())
        except ValueError:
            continue
        if isinstance(doc, dict) and "locators" in doc:
            return [str(x) for x in doc["locators"]]
    raise RuntimeError(f"zenoh session {zid} did not report its locators (admin space disabled?)")


def add_zenoh_options(p: Any, *, listen: Sequence[str] = (), connect: Sequence[str] = ()) -> None:
    """Add ``--zenoh-config``, ``--mode``, ``--connect``, ``--listen`` to an argparse parser.

    ``listen`` / ``connect`` are this command's defaults, used only when
    neither a config file nor the option gives endpoints.
    """
    g = p.add_argument_group("zenoh")
    g.add_argument("--zenoh-config", metavar="FILE.json5", default=None,
                   help="zenoh JSON5 config (endpoints, mode, TLS/mTLS, access control)")
    g.add_argument("--mode", choices=MODES, default=None, help="zenoh mode (default: the config's, else peer)")
    g.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help=f"endpoint to connect to (repeatable; default {', '.join(connect) or 'none'})")
    g.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help=f"endpoint to listen on (repeatable; default {', '.join(listen) or DEFAULT_LISTEN})")
    p.set_defaults(_zenoh_default_listen=list(listen), _zenoh_default_connect=list(connect))


def session_kwargs(args: Any) -> dict[str, Any]:
    """``config_file``, ``mode``, ``connect``, ``listen`` from :func:`add_zenoh_options` options.

    A ``--mode client`` session listens on nothing unless ``--listen`` says so: a client
    reaches the network through the router it connects to, and a command's default listener
    (``streamosr live``: the well-known port 7447) would keep a second client on the same host
    from starting.

    >>> import argparse
    >>> p = argparse.ArgumentParser()
    >>> add_zenoh_options(p, listen=[DEFAULT_WORKER_ENDPOINT])
    >>> session_kwargs(p.parse_args([]))["listen"]
    ['tcp/127.0.0.1:7447']
    >>> session_kwargs(p.parse_args(["--mode", "client", "--connect", "tcp/127.0.0.1:7000"]))["listen"]
    []
    >>> session_kwargs(p.parse_args(["--mode", "client", "--listen", "tcp/127.0.0.1:0"]))["listen"]
    ['tcp/127.0.0.1:0']
    """
    cfg = getattr(args, "zenoh_config", None)
    connect = args.connect
    listen = args.listen
    if cfg is None:
        if connect is None and args._zenoh_default_connect:
            connect = list(args._zenoh_default_connect)
        if listen is None and args.mode == "client":
            listen = []
        elif listen is None and args._zenoh_default_listen:
            listen = list(args._zenoh_default_listen)
    return {"config_file": cfg, "mode": args.mode, "connect": connect, "listen": listen}


#: the zenoh settings every zenoh operator takes (a session of its own, or the shared one)
ZENOH_SETTINGS = {
    "zenoh_config": Param(str, "", doc="zenoh JSON5 config file (endpoints, mode, TLS); empty: secure defaults"),
    "mode": Param(str, "", choices=("", "peer", "client", "router"), doc="zenoh mode; empty: the config's"),
    "connect": Param(list, [], items=str, doc="endpoints to connect to, e.g. tcp/127.0.0.1:7447"),
    "listen": Param(list, [], items=str, doc="endpoints to listen on; empty: the config's (default tcp/127.0.0.1:0)"),
    "root": Param(str, KEY_ROOT, doc="first key chunk of every streamosr key"),
}


def session_args(op: Any) -> dict[str, Any]:
    """The session keywords of an operator built with :data:`ZENOH_SETTINGS`."""
    return {
        "mode": op.mode or None,
        "connect": list(op.connect) if op.connect else None,
        "listen": list(op.listen) if op.listen else None,
    }


def in_arrival_order(callback: Any) -> Any:
    """A subscriber handler that calls ``callback`` on zenoh's receive thread, in arrival order.

    zenoh-python runs a plain Python callback in a thread of its own per subscriber
    (``zenoh.handlers.Callback(..., indirect=True)``, its default). The callbacks of two
    subscribers then interleave in any order, although zenoh delivers one link's samples in
    the order they were sent: a sample of one key can reach its callback after a later
    sample of another key. A consumer that merges several keys of one publisher (feature rows
    and the progress marks after them, liveliness changes and data) needs the order it was
    sent in; this handler (``indirect=False``) keeps it. ``callback`` runs on zenoh's network
    thread, so it must only hand the sample on (a bounded queue); it must not call zenoh.
    ``indirect`` is marked unstable in eclipse-zenoh (hence the ``<1.11`` bound in
    pyproject.toml); tests/live/test_zenoh_order_live.py checks the order it gives.

    >>> import zenoh
    >>> h = in_arrival_order(print)
    >>> isinstance(h, zenoh.handlers.Callback), h.indirect
    (True, False)
    """
    import zenoh

    return zenoh.handlers.Callback(callback, indirect=False)
