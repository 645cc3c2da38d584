"""What a path given as a recording holds, told the same way by every command that reads one.

``inspect``, ``estimate``, ``replay`` (with or without ``--train-features``) and ``convert`` take
a **recording** of ours (``recordings/FORMAT.md``), a **ROS 2 bag** (its folder, its
``metadata.yaml`` or one of its ``.mcap`` or ``.db3`` files), a **ROS 1 bag** (``.bag``) or
``-`` (standard input, a recording). A file's kind comes from its first bytes
(:mod:`streamosr.io.file_kind`), never from its name.
:func:`resolve_inputs` looks at each path before any work starts (a file's first bytes and its
MCAP channels, never the whole file) and either says which it is or raises one
:class:`~streamosr.errors.UserError` line in a single style: the path, what was found there,
and what is read::

    features.csv: a features CSV (what `streamosr estimate` writes: give it to --train-features
    or `streamosr evaluate`); streamosr reads a recording (.mcap) or a bag (ROS 2: folder,
    metadata.yaml, .mcap or .db3; ROS 1: .bag)

A file of none of these kinds is named as such: ``not a bag or MCAP file: PATH starts with ...``.

>>> import os, tempfile
>>> d = tempfile.mkdtemp()
>>> path = os.path.join(d, "f.csv")
>>> _ = open(path, "w").write("object,repetition,stiffness\\n")
>>> describe(path)
'a features CSV (what `streamosr estimate` writes: give it to --train-features or `streamosr evaluate`)'
>>> resolve_inputs([d])
Traceback (most recent call last):
...
streamosr.errors.UserError: ...: a folder with no metadata.yaml, .mcap, .db3 or .bag file; streamosr reads a recording \
(.mcap) or a bag (ROS 2: folder, metadata.yaml, .mcap or .db3; ROS 1: .bag)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from streamosr.errors import UserError
from streamosr.io.file_kind import describe_head, sniff_bytes

__all__ = ["EXPECTED", "Inputs", "classify", "describe", "resolve_inputs"]

#: what the commands that take a recording read (the second half of every refusal)
EXPECTED = "streamosr reads a recording (.mcap) or a bag (ROS 2: folder, metadata.yaml, .mcap or .db3; ROS 1: .bag)"

#: records looked at in a file without a summary (a truncated recording): its channels come first
_SCAN_RECORDS = 256
_RESULTS_TOPICS = ("/decisions", "/features", "/trial/end", "/recognition/summary")


@dataclass
class Inputs:
    """The paths to read and how: ``bags`` is the ROS 2 bags (then every input is one), else None."""

    paths: list[str]
    bags: list[str] | None


def _channels(path: str) -> tuple[str, dict[str, str]]:
    """(the MCAP profile, {topic: schema name}) from the summary, else from the first records."""
    from mcap.reader import make_reader
    from mcap.records import Channel, Header, Schema
    from mcap.stream_reader import StreamReader

    topics: dict[str, str] = {}
    profile = ""
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
            if summary is not None and summary.channels:
                f.seek(0)
                header = next(iter(StreamReader(f, skip_magic=False).records), None)
                profile = str(getattr(header, "profile", ""))
                for ch in summary.channels.values():
                    sch = summary.schemas.get(ch.schema_id)
                    topics[ch.topic] = sch.name if sch is not None else ""
                return profile, topics
    except Exception:  # no summary (a truncated file): the stream's first records
        pass
    schemas: dict[int, str] = {}
    try:
        with open(path, "rb") as f:
            for i, rec in enumerate(StreamReader(f, skip_magic=False).records):
                if isinstance(rec, Header):
                    profile = str(rec.profile)
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    topics[rec.topic] = schemas.get(rec.schema_id, "")
                if i >= _SCAN_RECORDS:
                    break
    except Exception:  # damaged further on: what was read so far decides; the source reports the rest
        pass
    return profile, topics


def _mcap_kind(path: str) -> tuple[str, str]:
    """(kind, description) of an MCAP file: ``recording``, ``bag``, ``results`` or ``mcap`` (foreign)."""
    from streamosr_haptics.operators.codec import SCHEMAS, TOPICS

    profile, topics = _channels(path)
    if profile == "ros2":
        return "bag", "a ROS 2 bag's MCAP file"
    ours = set(TOPICS.values()) | set(SCHEMAS.values())
    if any(t in ours or s in ours for t, s in topics.items()):
        return "recording", "a recording"
    if any(t in _RESULTS_TOPICS for t in topics):
        return "results", (f"a results file (what `replay --out` and `live --out` write): "
                           f"`streamosr decisions {path}` lists its decisions")
    if not topics:
        return "mcap", "an MCAP file with no channels"
    shown = ", ".join(f"{t} [{s or 'no schema'}]" for t, s in list(topics.items())[:3])
    more = f" and {len(topics) - 3} more" if len(topics) > 3 else ""
    return "mcap", f"an MCAP file without a recording's topics (it has {shown}{more})"


def _file_kind(path: Path) -> tuple[str, str]:
    try:
        with open(path, "rb") as f:
            head = f.read(512)
    except OSError as exc:
        return "unreadable", f"cannot be read ({exc.strerror or exc})"

    if not head:
        return "empty", "an empty file"
    kind = sniff_bytes(head)
    if kind == "mcap":
        return _mcap_kind(str(path))
    if kind == "sqlite3":
        return "bag", "a ROS 2 bag's sqlite3 storage file"
    if kind == "ros1":
        return "bag", "a ROS 1 bag"
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        return "binary", f"not a bag or MCAP file: {path} starts with {describe_head(head)}"
    first = text.splitlines()[0] if text.splitlines() else ""
    if first.startswith("object,") or ",stiffness," in first:
        return "csv", ("a features CSV (what `streamosr estimate` writes: give it to --train-features or "
                       "`streamosr evaluate`)")
    if "start_s" in first or "start_ns" in first:
        return "csv", "a labels CSV (give it to --labels)"
    if first.count(",") >= 1:
        return "csv", f"a CSV file (columns {first[:60]})"
    return "text", f"not a bag or MCAP file: {path} starts with {describe_head(head)}"


def classify(path: str) -> tuple[str, str]:
    """(kind, what was found) for one path: ``stdin``, ``recording``, ``bag``, ``results``, ``folder``
    (recordings in a folder), or something streamosr does not read (its description says what)."""
    if path == "-":
        return "stdin", "standard input"
    p = Path(path)
    if p.is_dir():
        if (p / "metadata.yaml").is_file():
            return "bag", "a ROS 2 bag folder"
        mcaps = sorted(p.glob("*.mcap"))
        if not mcaps and (any(p.glob("*.db3")) or any(p.glob("*.bag"))):
            return "bag", "a folder of bag files"
        if not mcaps:
            return "none", "a folder with no metadata.yaml, .mcap, .db3 or .bag file"
        kinds = {_mcap_kind(str(m))[0] for m in mcaps}
        if kinds == {"bag"}:
            return "bag", "a ROS 2 bag folder (no metadata.yaml)"
        if kinds == {"recording"}:
            return "folder", f"a folder of {len(mcaps)} recording(s)"
        return "none", (f"a folder of {len(mcaps)} .mcap files that are not all recordings nor all one bag's "
                        f"({', '.join(sorted(kinds))})")
    if p.name == "metadata.yaml" and p.is_file():
        return "bag", "a ROS 2 bag's metadata.yaml"
    if not p.exists():
        return "missing", "no such file or folder"
    return _file_kind(p)


def describe(path: str) -> str:
    """What was found at ``path``, in words."""
    return classify(path)[1]


def resolve_inputs(paths: Sequence[str], *, accept: Sequence[str] = ("recording", "bag")) -> Inputs:
    """The inputs of a command that reads recordings, checked before any work starts.

    ``accept`` names what the command reads besides recordings and bags (``inspect`` also
    takes ``results`` files and foreign ``mcap``). A folder of recordings stands for its
    ``.mcap`` files in name order. Bags and recordings are not mixed. Anything else is one
    :class:`UserError` line: the path, what it is, and :data:`EXPECTED`.
    """
    if not paths:
        raise UserError(f"no recording given; {EXPECTED}")
    out: list[str] = []
    kinds: list[str] = []
    for path in paths:
        kind, found = classify(path)
        if kind == "folder":
            out += [str(m) for m in sorted(Path(path).glob("*.mcap"))]
            kinds.append("recording")
            continue
        if kind == "stdin" or kind in accept:
            out.append(path)
            kinds.append("recording" if kind in ("stdin", "mcap", "results") else kind)
            continue
        raise UserError(f"{found if found.startswith('not a bag') else f'{path}: {found}'}; {EXPECTED}")
    if "bag" in kinds and set(kinds) != {"bag"}:
        other = next(p for p, k in zip(paths, kinds) if k != "bag")
        raise UserError(f"{other}: a recording, but other inputs are bags; give bags or recordings, not both")
    return Inputs(out, out if kinds and set(kinds) == {"bag"} else None)
