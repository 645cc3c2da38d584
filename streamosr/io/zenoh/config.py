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
from streamosr.io.zenoh.keys import KEY_ROOT
from streamosr.params import Param

__all__ = [
    "AUTO",
    "DEFAULT_LISTEN",
    "DEFAULT_WORKER_ENDPOINT",
    "ENDPOINT_ENV",
    "add_zenoh_options",
    "describe_endpoints",
    "listener_on",
    "open_error",
    "parse_endpoints",
    "well_known_endpoint",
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
#: the well-known endpoint: ``streamosr router`` listens on it; ``live``, ``sim-robot``, ``monitor``
#: and ``recogniser-service`` connect to whatever listens there, or listen on it when nothing does
DEFAULT_WORKER_ENDPOINT = "tcp/127.0.0.1:7447"
#: environment variable that moves the well-known endpoint (another port for a second set-up on one host)
ENDPOINT_ENV = "STREAMOSR_ENDPOINT"
#: a command's default endpoints: connect to the well-known endpoint if something listens on it, else listen there
AUTO = "auto"
#: how endpoints are written on the command line
SPELLINGS = "an endpoint such as tcp/127.0.0.1:7447 (or 127.0.0.1:7447), or none"


def well_known_endpoint() -> str:
    """The well-known endpoint: ``$STREAMOSR_ENDPOINT``, else :data:`DEFAULT_WORKER_ENDPOINT`."""
    import os

    value = os.environ.get(ENDPOINT_ENV, "").strip()
    if not value:
        return DEFAULT_WORKER_ENDPOINT
    eps = parse_endpoints([value], ENDPOINT_ENV)
    if len(eps) != 1:
        raise UserError(f"{ENDPOINT_ENV}={value!r}: expected one endpoint such as tcp/127.0.0.1:7447")
    return eps[0]


def parse_endpoints(values: Sequence[str], option: str) -> list[str]:
    """Endpoints as the command line spells them, as zenoh takes them; ``none`` is no endpoint.

    Each value may hold several, separated by commas.

    >>> parse_endpoints(["none"], "--listen"), parse_endpoints(["127.0.0.1:7447", "tls/h:1"], "--connect")
    ([], ['tcp/127.0.0.1:7447', 'tls/h:1'])
    >>> parse_endpoints(["7447"], "--connect")
    Traceback (most recent call last):
    ...
    streamosr.errors.UserError: --connect '7447': expected an endpoint such as tcp/127.0.0.1:7447 (or 127.0.0.1:7447), or none
    """
    out: list[str] = []
    for value in values:
        for ep in (v.strip() for v in str(value).split(",")):
            if ep.lower() in ("none", ""):
                continue
            if "/" not in ep:
                host, sep, port = ep.rpartition(":")
                if not sep or not host or not port.isdigit():
                    raise UserError(f"{option} {ep!r}: expected {SPELLINGS}")
                ep = f"tcp/{ep}"
            proto, _, addr = ep.partition("/")
            if not proto or not addr:
                raise UserError(f"{option} {ep!r}: expected {SPELLINGS}")
            out.append(ep)
    return out


def listener_on(endpoint: str, timeout_s: float = 0.3) -> bool:
    """Whether something accepts TCP connections on ``endpoint`` (``tcp/HOST:PORT``; False for others).

    >>> listener_on("tcp/127.0.0.1:1"), listener_on("udp/127.0.0.1:7447")
    (False, False)
    """
    import socket

    proto, _, addr = endpoint.partition("/")
    host, _, port = addr.split("#")[0].rpartition(":")
    if proto != "tcp" or not port.isdigit() or port == "0":
        return False
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            return True
    except OSError:
        return False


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
        raise UserError(open_error(cfg, exc, config_file)) from None


def open_error(cfg: Any, exc: BaseException, config_file: str | Path | None = None) -> str:
    """One line for a session zenoh could not open: the endpoints and what went wrong, in words.

    zenoh's message ends with the Rust source location (``at .../tcp.rs:61.``): dropped.
    """
    import re

    where = f" (config {config_file})" if config_file else ""
    listen, connect = json.loads(cfg.get_json("listen/endpoints")), json.loads(cfg.get_json("connect/endpoints"))
    text = re.sub(r"\s+at\s+\S+\.rs:\d+\.?", "", str(exc)).strip()
    if "Address already in use" in text or "os error 98" in text:
        busy = ", ".join(listen)
        return (f"cannot listen on {busy}{where}: the address is in use (by a router, another streamosr command "
                f"or another program); connect to it instead: --connect {busy} --listen none")
    return f"cannot open a zenoh session{where}: listen {listen}, connect {connect}: {text}"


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

    ``listen`` / ``connect`` are this command's defaults, used only when neither a config file
    nor the options give endpoints; ``listen=[AUTO]``: connect to the well-known endpoint when
    something listens on it (a router, another command), else listen on it.
    """
    auto = list(listen) == [AUTO]
    known = DEFAULT_WORKER_ENDPOINT
    g = p.add_argument_group("zenoh", f"endpoints: {SPELLINGS}; {ENDPOINT_ENV} moves the well-known "
                             f"endpoint {known}")
    g.add_argument("--zenoh-config", metavar="FILE.json5", default=None,
                   help="zenoh JSON5 config (endpoints, mode, TLS/mTLS, access control)")
    g.add_argument("--mode", choices=MODES, default=None, help="zenoh mode (default: the config's, else peer)")
    g.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="endpoint to connect to (repeatable; default: "
                   + (f"{known} when something listens there, else none)" if auto else f"{', '.join(connect) or 'none'})"))
    g.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="endpoint to listen on (repeatable; default: "
                   + (f"{known}, or {DEFAULT_LISTEN} when something already listens there)" if auto
                      else f"{', '.join(listen) or DEFAULT_LISTEN})"))
    p.set_defaults(_zenoh_default_listen=list(listen), _zenoh_default_connect=list(connect))


def session_kwargs(args: Any) -> dict[str, Any]:
    """``config_file``, ``mode``, ``connect``, ``listen`` from :func:`add_zenoh_options` options.

    Endpoints are parsed by :func:`parse_endpoints` (``none`` is an empty list); the
    well-known endpoint in a command's defaults is :func:`well_known_endpoint`. A ``--mode
    client`` session listens on nothing unless ``--listen`` says so: a client reaches the
    network through the router it connects to. With the :data:`AUTO` default and no endpoint
    given, the session connects to the well-known endpoint when something listens there and
    listens on an ephemeral loopback port, else listens on the well-known endpoint; the choice
    is kept in ``args.zenoh_auto`` (``"connected"``, ``"listening"`` or None) for the command to say.

    >>> import argparse
    >>> p = argparse.ArgumentParser()
    >>> add_zenoh_options(p, listen=[DEFAULT_LISTEN], connect=[DEFAULT_WORKER_ENDPOINT])
    >>> session_kwargs(p.parse_args([]))["connect"]
    ['tcp/127.0.0.1:7447']
    >>> session_kwargs(p.parse_args(["--mode", "client", "--connect", "127.0.0.1:7000"]))["listen"]
    []
    >>> session_kwargs(p.parse_args(["--listen", "none"]))["listen"]
    []
    """
    cfg = getattr(args, "zenoh_config", None)
    known = well_known_endpoint()
    connect = None if args.connect is None else parse_endpoints(args.connect, "--connect")
    listen = None if args.listen is None else parse_endpoints(args.listen, "--listen")
    out: dict[str, Any] = {"config_file": cfg, "mode": args.mode}
    args.zenoh_auto = None
    if cfg is None:
        dl = [known if e == DEFAULT_WORKER_ENDPOINT else e for e in args._zenoh_default_listen]
        dc = [known if e == DEFAULT_WORKER_ENDPOINT else e for e in args._zenoh_default_connect]
        if dl == [AUTO]:
            if connect is None and listen is None:
                if listener_on(known):
                    connect, args.zenoh_auto = [known], "connected"
                    dl = [DEFAULT_LISTEN]
                else:
                    listen, args.zenoh_auto = [known], "listening"
            else:  # told where to connect (or listen): the well-known endpoint is not taken
                dl = [DEFAULT_LISTEN]
        if connect is None and dc:
            connect = dc
        if listen is None and args.mode == "client":
            listen = []
        elif listen is None and dl:
            listen = dl
    out.update(connect=connect, listen=listen)
    return out


def describe_endpoints(kw: dict[str, Any], auto: str | None = None) -> str:
    """Where a session of :func:`session_kwargs` listens and connects, in words (``auto``: its choice).

    >>> describe_endpoints({"listen": ["tcp/127.0.0.1:7447"], "connect": []}, "listening")
    'listening on tcp/127.0.0.1:7447 (nothing listened there yet)'
    >>> describe_endpoints({"listen": [], "connect": ["tcp/127.0.0.1:7447"], "mode": "client"})
    'client, listening on nothing, connecting to tcp/127.0.0.1:7447'
    """
    parts = [kw["mode"]] if kw.get("mode") else []
    if kw.get("config_file"):
        parts.append(f"config {kw['config_file']}")
    listen, connect = kw.get("listen"), kw.get("connect")
    if listen is not None:
        parts.append(f"listening on {', '.join(listen) or 'nothing'}")
    if connect:
        parts.append(f"connecting to {', '.join(connect)}")
    text = ", ".join(parts) or "zenoh defaults"
    if auto == "listening":
        text += " (nothing listened there yet)"
    elif auto == "connected":
        text += " (a router or another command listens there)"
    return text


#: the zenoh settings every zenoh operator takes (a session of its own, or the shared one)
ZENOH_SETTINGS = {
    "zenoh_config": Param(str, "", path=True, doc="zenoh JSON5 config file (endpoints, mode, TLS); empty: secure defaults"),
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
