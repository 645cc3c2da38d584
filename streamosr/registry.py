"""Find operators by name.

Names come from the engine's built-ins and from the ``streamosr.operators``
entry point group: each entry point loads either an :class:`Operator` subclass
(registered under its ``name``) or a mapping ``{name: "module:Class"}``. A
``module:Class`` path always works, so a user plugs in an operator without
editing the engine or installing anything.

>>> resolve("passthrough").__name__
'PassThroughOperator'
>>> resolve("streamosr.builtins:PassThroughOperator").name
'passthrough'
>>> resolve("no-such-op")
Traceback (most recent call last):
...
LookupError: unknown operator 'no-such-op'...
"""

from __future__ import annotations

import difflib
import importlib
from functools import cache
from importlib.metadata import entry_points

from streamosr.operator import Operator

__all__ = ["available", "resolve", "BUILTINS"]

BUILTINS: dict[str, str] = {
    "passthrough": "streamosr.builtins:PassThroughOperator",
    "topic-filter": "streamosr.builtins:TopicFilterOperator",
    "mcap-source": "streamosr.io.mcap.source:McapSource",
    "mcap-sink": "streamosr.io.mcap.sink:McapSink",
    "rosbag-source": "streamosr.io.rosbag.source:RosbagSource",
    "table-source": "streamosr.io.table:TableSource",
    "jsonl-sink": "streamosr.io.sinks:JsonlSink",
    "csv-sink": "streamosr.io.sinks:CsvSink",
    "memory-sink": "streamosr.io.sinks:MemorySink",
    "zenoh-source": "streamosr.io.zenoh.source:ZenohSource",
    "rmw-zenoh-source": "streamosr.io.rmw_zenoh.source:RmwZenohSource",
    "zenoh-sink": "streamosr.io.zenoh.sink:ZenohSink",
    "foxglove-sink": "streamosr.io.foxglove.sink:FoxgloveSink",
}


@cache
def _plugins() -> dict[str, object]:
    found: dict[str, object] = {}
    for ep in entry_points(group="streamosr.operators"):
        try:
            obj = ep.load()
        except Exception as exc:  # a broken plugin must not break the engine
            found[f"<broken plugin {ep.name}>"] = exc
            continue
        if isinstance(obj, dict):
            found.update(obj)
        elif isinstance(obj, type) and issubclass(obj, Operator):
            found[obj.name or ep.name] = obj
    return found


def available() -> dict[str, object]:
    """Every registered name and its ``module:Class`` path (or class)."""
    names: dict[str, object] = dict(BUILTINS)
    names.update({k: v for k, v in _plugins().items() if not k.startswith("<")})
    return names


def _load_path(path: str) -> type[Operator]:
    module_name, _, attr = path.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise LookupError(f"operator path {path!r}: cannot import module {module_name!r} ({exc})") from None
    try:
        obj = getattr(module, attr)
    except AttributeError:
        raise LookupError(f"operator path {path!r}: module {module_name!r} has no {attr!r}") from None
    if not (isinstance(obj, type) and issubclass(obj, Operator)):
        raise LookupError(f"operator path {path!r} names {obj!r}, which is not an Operator subclass")
    return obj


def resolve(name: str) -> type[Operator]:
    """The operator class for a registry name or a ``module:Class`` path."""
    if ":" in name:
        return _load_path(name)
    names = available()
    if name not in names:
        close = difflib.get_close_matches(name, names, n=3)
        hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        broken = [k for k in _plugins() if k.startswith("<")]
        extra = f" (plugins that failed to load: {', '.join(broken)})" if broken else ""
        raise LookupError(
            f"unknown operator {name!r}{hint} Known: {', '.join(sorted(names))}{extra}"
        )
    target = names[name]
    if isinstance(target, str):
        return _load_path(target)
    return target  # type: ignore[return-value]
