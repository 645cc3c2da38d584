"""Inputs given as URLs that fsspec reads: ``file://``, ``memory://``, ``s3://``, ``gs://``, ...

A batch command's input may be a URL instead of a path. The command (the client) lists what a
URL stands for (a folder's recordings, a pattern's matches, a list file's lines) and computes each
input's digest; the task that processes it (on a Dask worker or in the command's process) reads it
through :func:`local_copy`: a ``file://`` URL is the local path it names, any other is copied into a
temporary folder of that process first (a bag folder with its files) and removed afterwards.

fsspec ships the local and in-memory file systems; a protocol whose package is missing (``s3://``
needs ``s3fs``, ``gs://`` ``gcsfs``, ...) is one :class:`~streamosr.errors.UserError` line naming
the URL and the package to install.

A URL's digest (:func:`url_digest`) is the sha256 of its bytes (of a folder: of its files'
relative names and digests), unless the file system states a checksum of the content itself (an
object store's ETag, MD5 or CRC32C): then that, prefixed with its name (``etag:...``), which costs
no read.

>>> import fsspec
>>> with fsspec.open("memory://doc/a.txt", "wb") as f:
...     _ = f.write(b"abc")
>>> is_url("memory://doc/a.txt"), is_url("/tmp/a.txt"), is_url("C:/x")
(True, False, False)
>>> url_digest("memory://doc/a.txt")[:16]
'ba7816bf8f01cfea'
>>> with local_copy("memory://doc/a.txt") as p:
...     open(p).read()
'abc'
>>> url_fs("nosuch://x/y.mcap")
Traceback (most recent call last):
...
streamosr.errors.UserError: nosuch://x/y.mcap: no fsspec file system reads nosuch:// URLs
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterator
from typing import Any

from streamosr.errors import UserError

__all__ = ["basename", "is_url", "join", "local_copy", "localise", "url_digest", "url_fs"]

_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]+://")
#: what a file system's info may state about a file's content (cheaper than reading it)
_CHECKSUMS = ("ETag", "etag", "md5Hash", "crc32c")


def is_url(text: str) -> bool:
    """Whether ``text`` is a URL (``PROTOCOL://...``, a protocol of two letters or more)."""
    return bool(_URL.match(str(text)))


def _package(exc: ImportError, protocol: str) -> str:
    """The package a protocol's file system needs (what the ImportError names, else fsspec's registry)."""
    cause = exc.__cause__ if isinstance(exc.__cause__, ImportError) else exc
    if getattr(cause, "name", None):
        return str(cause.name).split(".")[0]
    # deferred: fsspec only where a URL is given
    from fsspec.registry import known_implementations

    cls = known_implementations.get(protocol, {}).get("class", "")
    return cls.split(".")[0] if cls and not cls.startswith("fsspec.") else f"the fsspec backend for {protocol}://"


def url_fs(url: str) -> tuple[Any, str]:
    """(the fsspec file system, the path in it) of a URL; :class:`UserError` when none reads it."""
    # deferred: fsspec only where a URL is given
    import fsspec.core

    protocol = url.split("://", 1)[0]
    try:
        return fsspec.core.url_to_fs(url)
    except ImportError as exc:
        pkg = _package(exc, protocol)
        raise UserError(f"{url}: reading {protocol}:// URLs needs the {pkg} package (pip install {pkg})") from None
    except ValueError as exc:
        if "not known" in str(exc).lower() or "protocol" in str(exc).lower():
            raise UserError(f"{url}: no fsspec file system reads {protocol}:// URLs") from None
        raise UserError(f"{url}: {exc}") from None


def join(url: str, fs: Any, path: str) -> str:
    """The URL of ``path`` in ``fs``, written as the given ``url`` writes its protocol."""
    return fs.unstrip_protocol(path) if hasattr(fs, "unstrip_protocol") else f"{url.split('://', 1)[0]}://{path}"


def basename(url_or_path: str) -> str:
    """The last part of a path or URL (``s3://b/runs/r1.mcap`` -> ``r1.mcap``)."""
    return os.path.basename(str(url_or_path).rstrip("/"))


def url_digest(url: str, *, skip: Callable[[str], bool] = lambda _name: False) -> str:
    """The digest of a URL's content (module docstring): sha256, or the file system's own checksum.

    A folder's is over its files (relative names and digests, sorted); names for which ``skip`` is
    true are not part of it."""
    fs, path = url_fs(url)
    try:
        if fs.isdir(path):
            h = hashlib.sha256()
            root = path.rstrip("/")
            for f in sorted(fs.find(root)):
                rel = f[len(root):].lstrip("/")
                if not skip(os.path.basename(f)):
                    h.update(f"{rel}\0{_file_digest(fs, f)}\n".encode())
            return h.hexdigest()
        return _file_digest(fs, path)
    except FileNotFoundError:
        raise UserError(f"{url}: no such file or folder") from None
    except OSError as exc:
        raise UserError(f"{url}: cannot read input ({exc.strerror or exc})") from None


def _file_digest(fs: Any, path: str) -> str:
    info = fs.info(path)
    for key in _CHECKSUMS:
        value = info.get(key)
        if value:
            return f"{key.lower()}:{str(value).strip(chr(34))}"
    h = hashlib.sha256()
    with fs.open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@contextlib.contextmanager
def local_copy(url_or_path: str) -> Iterator[str]:
    """A local path holding the input: a path as it is, a ``file://`` URL's path, any other URL
    copied (a file, or a folder with everything in it) into a temporary folder, removed on leaving."""
    if not is_url(url_or_path):
        yield url_or_path
        return
    fs, path = url_fs(url_or_path)
    protocol = fs.protocol if isinstance(fs.protocol, str) else fs.protocol[0]
    if protocol in ("file", "local"):
        yield path
        return
    tmp = tempfile.mkdtemp(prefix="streamosr-url-")
    try:
        local = os.path.join(tmp, basename(path) or "input")
        try:
            if fs.isdir(path):
                fs.get(path.rstrip("/") + "/", local + "/", recursive=True)
            else:
                fs.get(path, local)
        except FileNotFoundError:
            raise UserError(f"{url_or_path}: no such file or folder") from None
        except OSError as exc:
            raise UserError(f"{url_or_path}: cannot read input ({exc.strerror or exc})") from None
        yield local
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def localise(obj: Any, local: str, name: str) -> Any:
    """``obj`` (a task's JSON-like report) with the local copy's path written as the input's name.

    >>> localise({"paths": ["/tmp/x/a.mcap"], "n": 1}, "/tmp/x/a.mcap", "s3://b/a.mcap")
    {'paths': ['s3://b/a.mcap'], 'n': 1}
    """
    if local == name:
        return obj
    if isinstance(obj, str):
        return obj.replace(local, name)
    if isinstance(obj, dict):
        return {localise(k, local, name): localise(v, local, name) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return type(obj)(localise(v, local, name) for v in obj)
    return obj
