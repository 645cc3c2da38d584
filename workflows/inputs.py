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

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from streamosr.errors import UserError
from streamosr.io.file_kind import describe_head, sniff_bytes
from streamosr.io.remote import basename, is_url, join, url_fs
from streamosr_haptics.operators.codec import SCHEMAS, TOPICS

__all__ = ["EXPECTED", "Inputs", "check_folder", "classify", "dataset_inputs", "describe", "expand_inputs",
           "output_names", "resolve_inputs"]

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


def expand_inputs(paths: Sequence[str], *, members: bool = False,
                  accept: Sequence[str] = ("recording", "bag")) -> list[str]:
    """The inputs of a dataset: files and bag folders as given; a folder of recordings stands for its
    ``.mcap`` files and bag folders; a glob pattern for its matches; ``LIST.txt`` for the inputs it
    names (one a line, ``#`` comments; relative to the list's folder). Sorted, each once.

    A URL fsspec reads (``file://``, ``s3://``, ...; :mod:`streamosr.io.remote`) is expanded the same
    way on its file system (a pattern, a folder, a list file) and its inputs stay URLs, read by
    the tasks; a file named by URL is an input whatever it holds (its task says why if it is none).

    A file found in a folder, by a pattern or in a list (``members``) that turns out damaged is an
    input like any other: its task says why. A path that names nothing, or a file given by name
    that is no recording (a CSV, ...; ``accept`` says what else is read), is the user's mistake
    (:class:`UserError`).
    """
    import glob

    out: list[str] = []
    for path in paths:
        if is_url(path):
            out += _expand_url(path, members=members)
            continue
        p = Path(path)
        if path == "-":
            raise UserError("standard input ('-') is one recording: give it alone, not among other inputs")
        if any(c in path for c in "*?[") and not p.exists():
            found = sorted(glob.glob(path, recursive=True))
            if not found:
                raise UserError(f"{path}: the pattern matches no file or folder; {EXPECTED}")
            out += expand_inputs(found, members=True, accept=accept)
            continue
        if p.is_file() and p.suffix in (".txt", ".list"):
            try:
                lines = p.read_text().splitlines()
            except (OSError, UnicodeDecodeError) as exc:
                raise UserError(f"{path}: cannot read the list of inputs ({exc})") from None
            named = _listed(path, lines)
            out += expand_inputs([s if Path(s).is_absolute() or is_url(s) else str(p.parent / s) for s in named],
                                 members=True, accept=accept)
            continue
        if p.is_dir() and not (p / "metadata.yaml").is_file() and classify(path)[0] != "bag":
            found = sorted(str(m) for m in p.glob("*.mcap"))
            found += sorted(str(d) for d in p.iterdir() if d.is_dir() and (d / "metadata.yaml").is_file())
            if found:
                out += found
                continue
        if members and p.is_file():
            out.append(path)
            continue
        kind, what = classify(path)
        if kind not in ("recording", "bag", "folder") and kind not in accept:
            raise UserError(f"{what if what.startswith('not a bag') else f'{path}: {what}'}; {EXPECTED}")
        out.append(path)
    return sorted(dict.fromkeys(out))


def _listed(path: str, lines: list[str]) -> list[str]:
    named = [ln.strip() for ln in lines if ln.strip() and not ln.strip().startswith("#")]
    if not named:
        raise UserError(f"{path}: the list of inputs names none")
    return named


def _expand_url(url: str, *, members: bool) -> list[str]:
    """:func:`expand_inputs` of one URL, on its fsspec file system."""
    fs, path = url_fs(url)
    try:
        if any(c in path for c in "*?["):
            found = sorted(fs.glob(path))
            if not found:
                raise UserError(f"{url}: the pattern matches no file or folder; {EXPECTED}")
            return sorted(dict.fromkeys(u for f in found for u in _expand_url(join(url, fs, f), members=True)))
        if not fs.exists(path):
            raise UserError(f"{url}: no such file or folder; {EXPECTED}")
        if fs.isdir(path):
            entries = fs.ls(path, detail=True)
            names = {basename(e["name"]) for e in entries}
            if "metadata.yaml" in names:
                return [url]  # a ROS 2 bag folder
            found = sorted(join(url, fs, e["name"]) for e in entries
                           if e.get("type") == "file" and e["name"].endswith(".mcap"))
            found += sorted(join(url, fs, e["name"]) for e in entries
                            if e.get("type") == "directory" and fs.exists(e["name"].rstrip("/") + "/metadata.yaml"))
            return found or [url]  # a folder of bag files (.db3, .bag) is one input
        if path.endswith((".txt", ".list")):
            try:
                with fs.open(path, "rt") as f:
                    lines = f.read().splitlines()
            except (OSError, UnicodeDecodeError) as exc:
                raise UserError(f"{url}: cannot read the list of inputs ({exc})") from None
            base = url.rsplit("/", 1)[0]
            named = [s if "://" in s or s.startswith("/") else f"{base}/{s}" for s in _listed(url, lines)]
            return expand_inputs(named, members=True)
    except OSError as exc:
        raise UserError(f"{url}: cannot list ({exc.strerror or exc})") from None
    return [url]


def dataset_inputs(given: Sequence[str], *, jobs: int = 1, scheduler: str | None = None, resume: bool = False,
                   accept: Sequence[str] = ("recording", "bag")) -> tuple[list[str], bool]:
    """(the inputs, whether they run as a dataset) of a command given ``given``.

    A dataset (``streamosr.batch``) is more than one input (several paths, a folder of recordings,
    a pattern, a list file), any URL, or one input with ``--jobs N > 1``, ``--scheduler`` or
    ``--resume`` (alone). Otherwise the one input runs in the command's process as the command has
    always run it: the inputs are then ``given`` itself when it is one path (standard input, a path
    that is no input: the command's own message tells it), else the one input a pattern or a list
    names.
    """
    if jobs < 1:
        raise UserError(f"--jobs must be an integer >= 1; got {jobs}")
    alone = jobs == 1 and not scheduler and not resume
    if list(given) == ["-"]:
        if not alone:
            raise UserError("standard input runs in this process: --jobs, --scheduler and --resume (alone) are "
                            "for datasets of recordings and bags")
        return list(given), False
    try:
        found = expand_inputs(list(given), accept=accept)
    except UserError:
        if alone and len(given) == 1 and not is_url(given[0]):
            return list(given), False
        raise
    if alone and len(found) == 1 and not is_url(found[0]):
        return (list(given) if len(given) == 1 and not any(c in given[0] for c in "*?[")
                and Path(given[0]).suffix not in (".txt", ".list") else found), False
    return found, True


def output_names(inputs: Sequence[str], suffix: str) -> dict[str, str]:
    """Each input's output file name in a folder: its name without ``.mcap`` / ``.db3`` / ``.bag``,
    then ``suffix``; inputs of the same name get their folders' names in front, until unique.

    >>> output_names(["a/r1.mcap", "b/r1.mcap", "c/r2.mcap", "s3://x/bag"], ".results.mcap")
    {'a/r1.mcap': 'a_r1.results.mcap', 'b/r1.mcap': 'b_r1.results.mcap', 'c/r2.mcap': 'r2.results.mcap', \
's3://x/bag': 'bag.results.mcap'}
    """
    import re

    def parts(name: str) -> list[str]:
        bare = re.sub(r"^[A-Za-z][A-Za-z0-9+.-]+://", "", name).rstrip("/")
        ps = [p for p in re.split(r"[/\\]", bare) if p]
        if ps:
            ps[-1] = re.sub(r"\.(mcap|db3|bag)$", "", ps[-1]) or ps[-1]
        return ps or ["input"]

    split = {n: parts(n) for n in inputs}
    depth = dict.fromkeys(inputs, 1)
    for _ in range(64):
        names = {n: "_".join(split[n][-depth[n]:]) for n in inputs}
        clash = [n for n in inputs if list(names.values()).count(names[n]) > 1 and depth[n] < len(split[n])]
        if not clash:
            break
        for n in clash:
            depth[n] += 1
    names = {n: "_".join(split[n][-depth[n]:]) for n in inputs}
    seen: dict[str, int] = {}
    out = {}
    for n in sorted(inputs):  # the same full name twice (other protocols): numbered, in input order
        k = seen[names[n]] = seen.get(names[n], 0) + 1
        out[n] = names[n] + (f"-{k}" if k > 1 else "") + suffix
    return {n: out[n] for n in inputs}


def check_folder(folder: str, inputs: Sequence[str], what: str = "--out") -> None:
    """Check up front that a dataset's output folder can be made and holds none of the inputs."""
    p = Path(folder)
    if p.exists() and not p.is_dir():
        raise UserError(f"{what} {folder}: a file; a dataset writes one output per input into a folder: "
                        f"give {what} a folder")
    if not p.exists() and p.suffix == ".mcap":
        raise UserError(f"{what} {folder}: a file name; a dataset writes one results file per input into a "
                        f"folder: give {what} a folder")
    if p.exists():
        mine = p.resolve()
        for i in inputs:
            q = Path(i)
            if "://" not in i and (q.resolve() == mine or q.resolve().parent == mine):
                raise UserError(f"{what} {folder}: holds the input {i}; give another folder")
    try:  # where the folder and its .partial sibling go (made by the run)
        p.absolute().parent.mkdir(parents=True, exist_ok=True)
        probe = p.absolute().parent / f".{p.name}.{os.getpid()}.probe"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise UserError(f"{what} {folder}: cannot write there ({exc.strerror or exc})") from None
