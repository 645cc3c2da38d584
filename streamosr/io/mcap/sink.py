"""Write pipeline messages to an MCAP file that Foxglove Studio and ``mcap`` read.

``mcap-sink`` writes each message as JSON (encoding ``json``) on its topic, with
one ``jsonschema`` schema per topic: the one declared for the topic in the
``schemas`` setting (a ``module:attribute`` mapping of topic -> JSON schema,
named by its ``title``), else one derived from the first payload written
there (a permissive schema: the fields and their JSON types, nothing
required). Payloads become JSON through their ``to_json()`` method, else
:func:`streamosr.io.payload.to_jsonable` (NaN and infinities become ``null``).
Raw records from ``mcap-source`` or ``zenoh-source`` are copied as they are,
with their own schema and encoding, so ``mcap-source -> topic-filter ->
mcap-sink`` cuts a recording down without decoding it.

Chunks are compressed (``zstd`` by default) and the file is finished on
``close()``, which the runner calls at the end, on error and on SIGINT/SIGTERM.
It is written as ``PATH.partial`` and renamed to ``PATH`` only when the run
reaches the end of its input; an interrupted or failed run leaves a valid,
finished ``PATH.partial`` (with a summary) holding every message written before
the stop, and a run that writes nothing leaves no file. The number of messages
written is part of the snapshot: a run resumed from a checkpoint copies that
many messages of ``PATH.partial`` into a new file (same schemas and channels,
in the same order) and continues it, so the resumed run's file holds the same
messages as an uninterrupted run's. A run killed after it committed ``PATH``
but before its state said so resumes from ``PATH`` the same way.

>>> import os, tempfile
>>> from streamosr.message import Message
>>> from streamosr.operator import collect
>>> from mcap.reader import make_reader
>>> path = os.path.join(tempfile.mkdtemp(), "out.mcap")
>>> sink = McapSink(path=path)
>>> _ = collect(sink, [Message("/decisions", 5, {"label": "cup", "score": 0.9})])  # flushes: complete
>>> sink.close()
>>> with open(path, "rb") as f:
...     [(c.topic, s.name, m.data) for s, c, m in make_reader(f).iter_messages()]
[('/decisions', 'streamosr.dict', b'{"label":"cup","score":0.9}')]
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from streamosr import __version__
from streamosr.errors import ConfigError, DataError
from streamosr.io.mcap.records import READ_ERRORS
from streamosr.io.outfile import OutFile
from streamosr.io.payload import to_jsonable
from streamosr.message import Message
from streamosr.operator import Emit, Param, Sink

__all__ = ["McapSink", "declared_schemas", "json_schema_of", "named_mapping"]

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


def _type_of(value: Any) -> dict[str, Any]:
    if isinstance(value, bool):
        return {"type": "boolean"}
    if isinstance(value, int):
        return {"type": "integer"}
    if isinstance(value, float):
        return {"type": "number"}
    if isinstance(value, str):
        return {"type": "string"}
    if value is None:
        return {}
    if isinstance(value, list):
        return {"type": "array", "items": _type_of(value[0]) if value else {}}
    if isinstance(value, dict):
        return {"type": "object", "properties": {str(k): _type_of(v) for k, v in value.items()}}
    return {}


def json_schema_of(title: str, value: Any) -> dict[str, Any]:
    """A permissive JSON schema describing ``value`` (nothing required, nulls allowed).

    >>> json_schema_of("x", {"a": 1, "b": [0.5]})["properties"]
    {'a': {'type': 'integer'}, 'b': {'type': 'array', 'items': {'type': 'number'}}}
    """
    schema = {"title": title, **_type_of(value)}
    if "type" not in schema:
        schema["type"] = "object"
    return schema


def named_mapping(path: str, setting: str) -> dict[str, Any]:
    """The mapping a ``module:attribute`` setting names; :class:`ConfigError` naming the setting."""
    import importlib

    module_name, _, attr = path.partition(":")
    if not module_name or not attr:
        raise ConfigError(setting, "'module:attribute' naming a mapping (no ':')", path)
    try:
        mapping = getattr(importlib.import_module(module_name), attr)
    except ImportError:
        raise ConfigError(setting, f"'module:attribute' naming a mapping (cannot import module {module_name!r})",
                          path) from None
    except AttributeError:
        raise ConfigError(setting, f"'module:attribute' naming a mapping (module {module_name!r} has no {attr!r})",
                          path) from None
    if not isinstance(mapping, dict):
        raise ConfigError(setting, f"'module:attribute' naming a mapping (it is a {type(mapping).__name__})", path)
    return mapping


def declared_schemas(path: str) -> dict[str, tuple[str, bytes]]:
    """Topic -> (schema name, JSON schema bytes) from a ``module:attribute`` mapping of
    topic -> JSON schema; raises :class:`ConfigError` (setting ``schemas``) when it is not one.

    >>> declared_schemas("nosuch_module:X")
    Traceback (most recent call last):
    ...
    streamosr.errors.ConfigError: setting 'schemas' must be 'module:attribute' naming a mapping of topic -> JSON schema (cannot import module 'nosuch_module'); got 'nosuch_module:X' (str)
    """
    import importlib

    def bad(why: str) -> ConfigError:
        return ConfigError("schemas", f"'module:attribute' naming a mapping of topic -> JSON schema ({why})", path)

    module_name, _, attr = path.partition(":")
    if not module_name or not attr:
        raise bad("no ':'")
    try:
        mapping = getattr(importlib.import_module(module_name), attr)
    except ImportError:
        raise bad(f"cannot import module {module_name!r}") from None
    except AttributeError:
        raise bad(f"module {module_name!r} has no {attr!r}") from None
    if not isinstance(mapping, dict):
        raise bad(f"it is a {type(mapping).__name__}")
    out: dict[str, tuple[str, bytes]] = {}
    by_name: dict[str, bytes] = {}
    for topic, schema in mapping.items():
        title = schema.get("title") if isinstance(schema, dict) else None
        if not isinstance(topic, str) or not isinstance(title, str) or not title:
            raise bad(f"the schema of {topic!r} is not a JSON schema object with a 'title'")
        data = json.dumps(schema, sort_keys=True).encode()
        if by_name.setdefault(title, data) != data:
            raise bad(f"schema name {title!r} names two different schemas")
        out[topic] = (title, data)
    return out


class McapSink(Sink):
    """Write messages to an MCAP file: JSON per topic, or raw records as they came."""

    name = "mcap-sink"
    params = {
        "path": Param(str, path=True, doc="output MCAP file"),
        "topics": Param(list, [], items=str, doc="only these topics (empty: every topic)"),
        "compression": Param(str, "zstd", choices=tuple(_COMPRESSION), doc="chunk compression"),
        "chunk_size": Param(int, 1 << 20, interval=(1024, None), doc="uncompressed bytes per chunk"),
        "schemas": Param(
            str, "", doc="'module:attribute' naming a mapping of topic -> JSON schema (its 'title' is the "
            "schema name): those topics are written with that fixed schema; other topics (or all, when "
            "empty) get a schema derived from their first payload"),
        "raw": Param(str, "copy", choices=("copy", "skip", "only"),
                     doc="raw records (from a source): copied as they came, skipped, or the only thing written"),
        "raw_schemas": Param(
            str, "", doc="'module:attribute' naming a mapping of schema name -> (schema encoding, schema text) "
            "for raw records whose channel names a schema but carries no text (e.g. from zenoh)"),
        "exclude": Param(list, [], items=str, doc="topic prefixes never written"),
        "metadata": Param(dict, {}, doc="metadata records written first, {name: {key: value}}; empty: one "
                          "'streamosr' record saying the file holds results"),
    }

    def validate(self) -> None:
        if self.schemas:
            declared_schemas(self.schemas)
        if self.raw_schemas:
            named_mapping(self.raw_schemas, "raw_schemas")
        for name, value in self.metadata.items():
            if not isinstance(value, dict):
                raise ConfigError("metadata", "a table of {name: {key: value}}", {name: value})

    def setup(self) -> None:
        self._out: OutFile | None = None
        self._w: Writer | None = None
        self._channels: dict[tuple[str, Any], int] = {}
        self._channel_keys: list[list[Any]] = []  # JSON form of the keys, in channel id order
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._counts: dict[str, int] = {}
        self._allow = frozenset(self.topics) if self.topics else None
        self._finished = False
        self._complete = False
        self._resume_from: int | None = None
        self._pending_keys: list[list[Any]] = []
        self._declared = declared_schemas(self.schemas) if self.schemas else {}
        self._raw_texts = named_mapping(self.raw_schemas, "raw_schemas") if self.raw_schemas else {}
        self._exclude = tuple(self.exclude)
        self._skipped = 0

    def _outfile(self) -> OutFile:
        if self._out is None:
            self._out = OutFile(self.path, step=self.step_name or self.name)
        return self._out

    def _writer(self) -> Writer:
        if self._w is None:
            out = self._outfile()
            if self._resume_from is not None:  # the interrupted run's file moves aside, then is copied
                if not self._previous().exists():  # (it exists when a resume was itself killed mid-copy)
                    # PATH itself when the run was committed after its last checkpoint (the process
                    # died between the commit and the next save): the resumed run writes it again
                    os.replace(out.partial if out.partial.is_file() else out.path, self._previous())
            f = out.open()
            self._w = Writer(f, chunk_size=self.chunk_size, compression=_COMPRESSION[self.compression],
                             enable_data_crcs=True)
            self._w.start(profile="", library=f"streamosr {__version__}")
            records = self.metadata or {"streamosr": {"format": "streamosr-results",
                                                      "software": f"streamosr {__version__}"}}
            for name, value in records.items():
                self._w.add_metadata(str(name), {str(k): str(v) for k, v in value.items()})
            if self._resume_from is not None:
                n, self._resume_from = self._resume_from, None
                self._copy_previous(n)
        return self._w

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        key = (name, encoding, data)
        sid = self._schemas.get(key)
        if sid is None:
            sid = self._writer().register_schema(name, encoding, data)
            self._schemas[key] = sid
        return sid

    def process(self, msg: Message, emit: Emit) -> None:
        topic = msg.topic
        if (self._allow is not None and topic not in self._allow) or (self._exclude and topic.startswith(self._exclude)):
            return
        payload = msg.payload
        ch = getattr(payload, "channel", None)
        raw = ch is not None and hasattr(payload, "data") and hasattr(ch, "message_encoding")
        if (raw and self.raw == "skip") or (not raw and self.raw == "only"):
            self._skipped += 1
            return
        w = self._writer()
        if raw:
            key: tuple[str, Any] = (topic, ("raw", ch.schema_name, ch.schema_encoding, ch.message_encoding))
            cid = self._channels.get(key)
            if cid is None:
                sid = 0
                if ch.schema_name:
                    encoding, text = ch.schema_encoding, bytes(ch.schema_data)
                    if not text and ch.schema_name in self._raw_texts:
                        encoding, named = self._raw_texts[ch.schema_name]
                        text = named.encode() if isinstance(named, str) else bytes(named)
                    sid = self._schema(ch.schema_name, encoding, text)
                cid = w.register_channel(topic, ch.message_encoding, sid, dict(ch.metadata))
                self._channels[key] = cid
                self._channel_keys.append([topic, "raw", ch.schema_name, ch.schema_encoding, ch.message_encoding])
            data = bytes(payload.data)
            pub = int(getattr(payload, "publish_time", msg.log_time))
            seq = int(getattr(payload, "sequence", 0)) & 0xFFFFFFFF
        else:
            value = to_jsonable(payload)
            key = (topic, "json")
            cid = self._channels.get(key)
            if cid is None:
                declared = self._declared.get(topic)
                if declared is not None:
                    title, schema = declared
                else:
                    title = f"streamosr.{type(payload).__name__}"
                    schema = json.dumps(json_schema_of(title, value)).encode()
                cid = w.register_channel(topic, "json", self._schema(title, "jsonschema", schema))
                self._channels[key] = cid
                self._channel_keys.append([topic, "json"])
            data = json.dumps(value, separators=(",", ":"), allow_nan=False).encode()
            pub = msg.log_time
            seq = 0
        w.add_message(cid, int(msg.log_time), data, pub, seq)
        self._counts[topic] = self._counts.get(topic, 0) + 1

    def flush(self, emit: Emit) -> None:
        self._complete = True

    def close(self) -> None:
        if self._resume_from is not None:  # resumed, then nothing more came
            self._writer()
        if self._w is not None and not self._finished:
            self._finished = True
            self._w.finish()
        if self._out is not None:
            self._out.finish(self._complete)

    # -- state ---------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        if self._resume_from is not None and not self._finished:
            # restored, nothing written since: copy the resumed messages now, so this state counts
            # them (else it would say 0 written, and a run resumed from it would start the file
            # afresh, or copy an older run's file left aside by a copy a kill interrupted)
            self._writer()
        if self._w is not None and not self._finished and self._resume_from is None:
            self._w.flush()  # every message counted below is in the file, even if the process dies now
        return {"path": self.path, "written": sum(self._counts.values()), "per_topic": dict(self._counts),
                "channels": [list(k) for k in self._channel_keys]}

    def restore(self, state: dict[str, Any]) -> None:
        if not state:
            return
        self._outfile().check_same(state.get("path"))
        n = int(state.get("written", 0))
        if n > 0:
            out = self._outfile()
            partial = out.partial
            if not partial.is_file() and not self._previous().is_file() and not out.path.is_file():
                raise DataError(f"step {self.step_name or self.name!r}: cannot resume: {partial} is missing "
                                f"(the checkpoint says {n} messages were written there)")
            self._resume_from = n
            self._pending_keys = [list(k) for k in state.get("channels", [])]

    def _previous(self) -> Path:
        partial = self._outfile().partial
        return partial.with_name(partial.name + ".previous")

    def _copy_previous(self, n: int) -> None:
        """Copy the first ``n`` messages of the interrupted run's file (renamed aside) into this one.

        The file is read as a stream (schemas and channels as they come), so a file its process
        could not finish (killed: no summary, a cut last chunk) resumes as well as a closed one,
        as long as it holds the ``n`` messages the checkpoint counted.
        """
        from mcap.records import Channel, Schema
        from mcap.records import Message as McapMessage
        from mcap.stream_reader import StreamReader

        out = self._outfile()
        prev = self._previous()
        w = self._w
        assert w is not None
        where = f"step {self.step_name or self.name!r}: cannot resume from {out.partial}"
        sid_map: dict[int, int] = {}
        cid_map: dict[int, int] = {}
        copied = 0
        try:
            with open(prev, "rb") as f:
                records = StreamReader(f).records
                while copied < n:
                    try:
                        rec = next(records)
                    except StopIteration:
                        break
                    except READ_ERRORS:  # the cut end of a killed run's file
                        break
                    if isinstance(rec, Schema):
                        sid_map[rec.id] = self._schema(rec.name, rec.encoding, bytes(rec.data))
                    elif isinstance(rec, Channel) and rec.id not in cid_map:
                        if len(cid_map) >= len(self._pending_keys):
                            raise DataError(f"{where}: it has more channels before message {copied} than "
                                            f"the checkpoint's {len(self._pending_keys)}")
                        k = self._pending_keys[len(cid_map)]
                        new_id = w.register_channel(rec.topic, rec.message_encoding, sid_map.get(rec.schema_id, 0),
                                                    dict(rec.metadata))
                        cid_map[rec.id] = new_id
                        self._channel_keys.append(list(k))
                        self._channels[(k[0], tuple(k[1:]) if k[1] == "raw" else "json")] = new_id
                    elif isinstance(rec, McapMessage):
                        w.add_message(cid_map[rec.channel_id], rec.log_time, rec.data, rec.publish_time, rec.sequence)
                        topic = self._channel_keys[list(cid_map).index(rec.channel_id)][0]
                        self._counts[topic] = self._counts.get(topic, 0) + 1
                        copied += 1
        except DataError:
            raise
        except Exception as exc:
            raise DataError(f"{where}: {type(exc).__name__}: {exc}") from None
        if copied < n:
            raise DataError(f"{where}: it holds {copied} messages, the checkpoint says {n}")
        w.flush()  # the copy in the file before the old one goes: a kill now loses neither
        prev.unlink()

    def stats(self) -> dict[str, Any]:
        return {"path": self.path, "written": sum(self._counts.values()), "skipped": self._skipped,
                "per_topic": dict(self._counts)}

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        """Dict payloads (JSON channels) and raw records (copied as they came) into one file."""
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.builtins import example_messages
        from streamosr.records import ChannelInfo, RawRecord
        from streamosr.testing import Case

        ch = ChannelInfo(1, "/raw", "json", 1, "example.Raw", "jsonschema", b'{"type": "object"}')
        raw = [Message("/raw", i * 1000 + 500, RawRecord(ch, b'{"k": %d}' % i, i * 1000 + 500, i, 0)) for i in range(3)]
        msgs = sorted(example_messages(6) + raw, key=lambda m: m.log_time)
        return Case({"path": str(tmp_path / "out.mcap")}, msgs, sink=True)
