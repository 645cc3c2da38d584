"""What a ROS 2 bag path holds: its MCAP files and topics.

A rosbag2 bag is a folder: ``metadata.yaml`` (which storage, which files, which
topics) and the storage files; with MCAP storage each file is a plain MCAP file
(profile ``ros2``, schema encoding ``ros2msg``, message encoding ``cdr``).
:func:`resolve` turns what a user passes (the folder, its ``metadata.yaml`` or
one ``.mcap``) into the files to read and the topics they hold.

>>> resolve("/nonexistent")
Traceback (most recent call last):
...
streamosr.errors.UserError: /nonexistent: no such file or folder
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from streamosr.errors import UserError
from streamosr.io.mcap.records import READ_ERRORS

__all__ = ["BagInfo", "is_bag", "resolve"]


@dataclass
class BagInfo:
    """What a bag path resolves to: its MCAP files and its topics (topic -> message type)."""

    path: str
    files: list[str]
    topics: dict[str, str] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    metadata: bool = False  # True when read from metadata.yaml


def is_bag(path: str) -> bool:
    """Whether ``path`` is a rosbag2 folder, its metadata.yaml, or an MCAP file written by ROS 2.

    >>> is_bag("/nonexistent")
    False
    """
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file() or any(p.glob("*.mcap"))
    if p.name == "metadata.yaml" and p.is_file():
        return True
    if p.suffix == ".mcap" and p.is_file():
        return _mcap_profile(str(p)) == "ros2"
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


def _summary_topics(path: str) -> tuple[dict[str, str], dict[str, int]]:
    """Topics of one MCAP file from its summary (empty when it has none)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            s = make_reader(f).get_summary()
    except READ_ERRORS:
        return {}, {}
    if s is None:
        return {}, {}
    topics = {ch.topic: (s.schemas[ch.schema_id].name if ch.schema_id in s.schemas else "")
              for ch in s.channels.values()}
    counts: dict[str, int] = {}
    if s.statistics is not None:
        for cid, n in s.statistics.channel_message_counts.items():
            if cid in s.channels:
                counts[s.channels[cid].topic] = counts.get(s.channels[cid].topic, 0) + int(n)
    return topics, counts


def resolve(path: str) -> BagInfo:
    """The MCAP files and topics of a bag folder, its ``metadata.yaml`` or one ``.mcap`` file.

    Raises :class:`UserError` naming the path for anything that is not a readable bag.
    """
    p = Path(path)
    if p.name == "metadata.yaml" and p.is_file():
        p = p.parent
    if not p.exists():
        raise UserError(f"{path}: no such file or folder")
    if p.is_file():
        topics, counts = _summary_topics(str(p))
        return BagInfo(str(p), [str(p)], topics, counts)
    meta = p / "metadata.yaml"
    if not meta.is_file():
        files = sorted(str(f) for f in p.glob("*.mcap"))
        if not files:
            raise UserError(f"{path}: a folder without metadata.yaml or .mcap files: not a ROS 2 bag")
        info = BagInfo(str(p), files)
        for f in files:
            t, c = _summary_topics(f)
            info.topics.update(t)
            for k, v in c.items():
                info.counts[k] = info.counts.get(k, 0) + v
        return info
    from ruamel.yaml import YAML
    from ruamel.yaml.error import YAMLError

    try:
        doc = YAML(typ="safe").load(meta.read_text())
        md = doc["rosbag2_bagfile_information"]
        storage = str(md.get("storage_identifier", ""))
        rel = [str(x) for x in md["relative_file_paths"]]
    except (YAMLError, KeyError, TypeError, AttributeError) as exc:
        raise UserError(f"{meta}: not a rosbag2 metadata file ({type(exc).__name__}: {exc})") from None
    if storage != "mcap":
        raise UserError(f"{meta}: storage {storage!r}; only MCAP storage is read (convert a sqlite3 bag with "
                        "`ros2 bag convert` or rosbags-convert)")
    mode = str(md.get("compression_mode", "") or "").lower()
    if mode not in ("", "none"):
        raise UserError(f"{meta}: compression_mode {mode!r} is not read; MCAP chunk compression is "
                        "(record with --storage-preset-profile zstd_fast, or decompress the bag)")
    files = [str(p / Path(r).name) for r in rel]
    missing = [f for f in files if not os.path.isfile(f)]
    if missing:
        raise UserError(f"{meta}: listed file(s) missing: {', '.join(missing)}")
    info = BagInfo(str(p), files, metadata=True)
    for t in md.get("topics_with_message_count", []) or []:
        tm = t.get("topic_metadata", {})
        info.topics[str(tm.get("name"))] = str(tm.get("type"))
        info.counts[str(tm.get("name"))] = int(t.get("message_count", 0))
    return info
