"""What a bag path holds: its storage, its files and topics.

A rosbag2 bag is a folder: ``metadata.yaml`` (which storage, which files, which
topics) and the storage files; with MCAP storage each file is a plain MCAP file
(profile ``ros2``, schema encoding ``ros2msg``, message encoding ``cdr``), with
sqlite3 storage an SQLite database (``.db3``). A ROS 1 bag is one ``.bag`` file.
:func:`resolve` turns what a user passes (the folder, its ``metadata.yaml``, one
``.mcap``, ``.db3`` or ``.bag``, or a folder of them) into the files to read and the
topics they hold; a file's kind comes from its first bytes
(:mod:`streamosr.io.file_kind`), never from its name.

>>> resolve("/nonexistent")
Traceback (most recent call last):
...
streamosr.errors.UserError: /nonexistent: no such file or folder
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field
from pathlib import Path

from streamosr.errors import UserError
from streamosr.io.file_kind import KIND_NAMES, require_bag_file, sniff
from streamosr.io.mcap.records import READ_ERRORS
from streamosr.io.rosbag.db3 import sqlite3_state, sqlite3_topics
from streamosr.io.rosbag.unfinished import scan_mcap

__all__ = ["BagInfo", "is_bag", "resolve"]


@dataclass
class BagInfo:
    """What a bag path resolves to: its files and its topics (topic -> message type).

    ``storage`` is ``mcap``, ``sqlite3`` or ``ros1`` (every file of one bag has the same);
    ``undecodable`` names the topics whose messages cannot be decoded, with the reason;
    ``unfinished`` the files a recorder did not finish (an MCAP file without its summary, read as a
    stream; a ``.db3`` with its write-ahead log or journal beside it, or cut short; a ROS 1 bag
    without its index), one line each on why.
    """

    path: str
    files: list[str]
    topics: dict[str, str] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    metadata: bool = False  # True when read from metadata.yaml
    storage: str = "mcap"
    undecodable: dict[str, str] = field(default_factory=dict)
    #: files the recorder did not finish (cut, no summary or index, a log beside them): one line each
    unfinished: dict[str, str] = field(default_factory=dict)


def is_bag(path: str) -> bool:
    """Whether ``path`` is a rosbag2 folder, its metadata.yaml, an MCAP file written by ROS 2,
    a sqlite3 storage file or a ROS 1 bag.

    >>> is_bag("/nonexistent")
    False
    """
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file() or any(p.glob("*.mcap")) or any(p.glob("*.db3")) or any(
            p.glob("*.bag"))
    if p.name == "metadata.yaml" and p.is_file():
        return True
    if p.is_file():
        kind = sniff(p)
        return kind in ("sqlite3", "ros1") or (kind == "mcap" and _mcap_profile(str(p)) == "ros2")
    return False


def _mcap_profile(path: str) -> str:
    from mcap.stream_reader import StreamReader

    try:
        with open(path, "rb") as f:
            for rec in StreamReader(f, skip_magic=False).records:
                return str(getattr(rec, "profile", ""))
    except READ_ERRORS:
        return ""
    return ""


_MAGIC = b"\x89MCAP0\r\n"


def _ends_with_magic(path: str) -> bool:
    try:
        with open(path, "rb") as f:
            f.seek(max(0, os.fstat(f.fileno()).st_size - len(_MAGIC)))
            return f.read() == _MAGIC
    except OSError:
        return False


def _summary_topics(path: str) -> tuple[dict[str, str], dict[str, int], str]:
    """Topics of one MCAP file from its summary; a file without one (cut by a crash, or never
    closed) is read as a stream (:func:`~streamosr.io.rosbag.unfinished.scan_mcap`), and the third
    value then says where it ends (empty for a finished file)."""
    from mcap.reader import make_reader

    s = None
    if _ends_with_magic(path):
        try:
            with open(path, "rb") as f:
                s = make_reader(f).get_summary()
        except READ_ERRORS:
            s = None
    if s is None:
        scan = scan_mcap(path)
        return scan.topics, scan.counts, scan.describe()
    topics = {ch.topic: (s.schemas[ch.schema_id].name if ch.schema_id in s.schemas else "")
              for ch in s.channels.values()}
    counts: dict[str, int] = {}
    if s.statistics is not None:
        for cid, n in s.statistics.channel_message_counts.items():
            if cid in s.channels:
                counts[s.channels[cid].topic] = counts.get(s.channels[cid].topic, 0) + int(n)
    return topics, counts, ""


def _file_topics(path: str, storage: str) -> tuple[dict[str, str], dict[str, int], dict[str, str], str]:
    """(topics, counts, undecodable topics, where an unfinished file ends) of one storage file of kind
    ``storage`` (copies: the answer for a file unchanged since is remembered, as a command resolves
    its bags several times)."""
    st = os.stat(path)
    t, c, u, end = _file_topics_of(path, storage, st.st_size, st.st_mtime_ns)
    return dict(t), dict(c), dict(u), end


@functools.lru_cache(maxsize=64)
def _file_topics_of(path: str, storage: str, size: int, mtime_ns: int) -> tuple[dict[str, str], dict[str, int],
                                                                               dict[str, str], str]:
    if storage == "sqlite3":
        why = sqlite3_state(path)
        return (*sqlite3_topics(path), {}, f"{path}: unfinished bag file (the recorder did not close it: {why})"
                if why else "")
    if storage == "ros1":
        # deferred: rosbags' ROS 1 reader is 25 ms of every command's start-up, for ROS 1 bags only
        from streamosr.io.rosbag.ros1 import ros1_state, ros1_topics

        why = ros1_state(path)
        return (*ros1_topics(path), f"{path}: unfinished bag file (no index records: {why})" if why else "")
    t, c, end = _summary_topics(path)
    return t, c, {}, end


def _files(path: str, files: list[str], storage: str) -> BagInfo:
    info = BagInfo(path, files, storage=storage)
    for f in files:
        kind = require_bag_file(f)
        if kind != storage:
            raise UserError(f"{f}: {KIND_NAMES[kind]}, but the bag's other files are {storage} files")
        t, c, bad, end = _file_topics(f, storage)
        if end:
            info.unfinished[f] = end
        info.topics.update(t)
        info.undecodable.update(bad)
        for k, v in c.items():
            info.counts[k] = info.counts.get(k, 0) + v
    return info


def resolve(path: str) -> BagInfo:
    """The files and topics of a bag folder, its ``metadata.yaml``, one ``.mcap``, ``.db3`` or
    ``.bag`` file, or a folder of such files (taken in name order).

    Raises :class:`UserError` naming the path for anything that is not a readable bag.
    """
    p = Path(path)
    if p.name == "metadata.yaml" and p.is_file():
        p = p.parent
    if not p.exists():
        raise UserError(f"{path}: no such file or folder")
    if p.is_file():
        return _files(str(p), [str(p)], require_bag_file(p))
    meta = p / "metadata.yaml"
    if not meta.is_file():
        for ext, storage in ((".mcap", "mcap"), (".db3", "sqlite3"), (".bag", "ros1")):
            files = sorted(str(f) for f in p.glob("*" + ext))
            if files:
                return _files(str(p), files, storage)
        raise UserError(f"{path}: a folder without metadata.yaml or .mcap, .db3 or .bag files: not a bag")
    from ruamel.yaml import YAML
    from ruamel.yaml.error import YAMLError

    try:
        doc = YAML(typ="safe").load(meta.read_text())
        md = doc["rosbag2_bagfile_information"]
        storage = str(md.get("storage_identifier", ""))
        rel = [str(x) for x in md["relative_file_paths"]]
    except (YAMLError, KeyError, TypeError, AttributeError) as exc:
        raise UserError(f"{meta}: not a rosbag2 metadata file ({type(exc).__name__}: {exc})") from None
    if storage not in ("mcap", "sqlite3"):
        raise UserError(f"{meta}: storage {storage!r} is not read (MCAP and sqlite3 storage are)")
    mode = str(md.get("compression_mode", "") or "").lower()
    if mode not in ("", "none"):
        raise UserError(f"{meta}: compression_mode {mode!r} is not read; MCAP chunk compression is "
                        "(record with --storage-preset-profile zstd_fast, or decompress the bag)")
    files = [str(p / Path(r).name) for r in rel]
    missing = [f for f in files if not os.path.isfile(f)]
    if missing:
        raise UserError(f"{meta}: listed file(s) missing: {', '.join(missing)}")
    for f in files:
        kind = require_bag_file(f)
        if kind != storage:
            raise UserError(f"{f}: {KIND_NAMES[kind]}, but {meta} says storage {storage!r}")
    info = BagInfo(str(p), files, metadata=True, storage=storage)
    for f in files:
        if (storage == "mcap" and not _ends_with_magic(f) or storage == "sqlite3" and sqlite3_state(f)) and (
                end := _file_topics(f, storage)[3]):
            info.unfinished[f] = end
    for t in md.get("topics_with_message_count", []) or []:
        tm = t.get("topic_metadata", {})
        info.topics[str(tm.get("name"))] = str(tm.get("type"))
        info.counts[str(tm.get("name"))] = int(t.get("message_count", 0))
    return info
