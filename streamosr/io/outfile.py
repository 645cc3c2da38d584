"""Output files that are never left half-written under their final name.

A file sink writes to ``PATH.partial``; when the run reaches the end of its
input the file is renamed to ``PATH`` (:meth:`OutFile.commit`). A run that is
interrupted or fails leaves ``PATH.partial`` with everything completed before
the stop, and a run that wrote nothing leaves no file at all. The position
(bytes written, rows) is part of the sink's snapshot, so a run resumed from a
checkpoint truncates ``PATH.partial`` back to that position and continues it:
the resumed run's output equals an uninterrupted run's, byte for byte.

>>> import os, tempfile
>>> d = tempfile.mkdtemp()
>>> f = OutFile(os.path.join(d, "a.txt"), step="out")
>>> f.open().write(b"one\\n")
4
>>> pos = f.position()
>>> f.open().write(b"cut\\n")
4
>>> f.close(); sorted(os.listdir(d))
['a.txt.partial']
>>> g = OutFile(os.path.join(d, "a.txt"), step="out")
>>> g.resume(pos)
>>> g.open().write(b"two\\n")
4
>>> g.commit(); g.close(); open(os.path.join(d, "a.txt")).read()
'one\\ntwo\\n'
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import IO, Any

from streamosr.errors import DataError, UserError

__all__ = ["OutFile", "PARTIAL_SUFFIX", "check_writable", "write_text"]

PARTIAL_SUFFIX = ".partial"


def write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` through a temporary name; :class:`UserError` naming the path."""
    p = Path(path)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, p)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UserError(f"{p}: cannot write ({exc.strerror or exc})") from None


def check_writable(path: str | os.PathLike[str], what: str = "output") -> None:
    """Raise :class:`UserError` (naming ``path`` and why) unless ``path`` can be written.

    Creates missing parent folders (as the sinks do); leaves no file behind.

    >>> check_writable("/proc/none/f.csv", "--out")
    Traceback (most recent call last):
    ...
    streamosr.errors.UserError: --out /proc/none/f.csv: cannot write there (No such file or directory)
    """
    p = Path(path)
    if str(p) == "-":
        return
    if p.is_dir():
        raise UserError(f"{what} {p}: is a folder, expected a file name")
    try:
        if p.parent and not p.parent.exists():
            p.parent.mkdir(parents=True, exist_ok=True)
        probe = p.parent / f".{p.name}.{os.getpid()}.probe"
        with open(probe, "wb"):
            pass
        probe.unlink()
    except OSError as exc:
        raise UserError(f"{what} {p}: cannot write there ({exc.strerror or exc})") from None


class OutFile:
    """A binary output file written as ``PATH.partial`` and renamed on :meth:`commit`."""

    def __init__(self, path: str | os.PathLike[str], *, step: str = ""):
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + PARTIAL_SUFFIX)
        self.step = step
        self._f: IO[bytes] | None = None
        self._resume_at: int | None = None
        self.committed = False

    def _where(self) -> str:
        return f"step {self.step!r}: " if self.step else ""

    def open(self) -> IO[bytes]:
        """The open file (opened on first use: a run that writes nothing makes no file)."""
        if self._f is None:
            try:
                if self.path.parent and not self.path.parent.exists():
                    self.path.parent.mkdir(parents=True, exist_ok=True)
                if self._resume_at is not None:
                    self._f = open(self.partial, "r+b")  # noqa: SIM115 - closed in close()
                    self._f.truncate(self._resume_at)
                    self._f.seek(self._resume_at)
                else:
                    self._f = open(self.partial, "wb")  # noqa: SIM115 - closed in close()
            except OSError as exc:
                raise UserError(f"{self._where()}cannot write {self.partial} ({exc.strerror or exc})") from None
        return self._f

    def position(self) -> int:
        """Bytes written so far (after flushing Python's buffer)."""
        if self._f is None:
            return self._resume_at or 0
        self._f.flush()
        return self._f.tell()

    def resume(self, position: int) -> None:
        """Continue ``PATH.partial`` from byte ``position`` (a checkpoint's)."""
        position = int(position)
        if position <= 0:
            self._resume_at = None
            return
        try:
            size = self.partial.stat().st_size
        except OSError:
            raise DataError(f"{self._where()}cannot resume: {self.partial} is missing (the checkpoint "
                            f"says {position} bytes were written there)") from None
        if size < position:
            raise DataError(f"{self._where()}cannot resume: {self.partial} has {size} bytes, "
                            f"the checkpoint says {position} were written")
        self._resume_at = position

    def check_same(self, saved_path: Any) -> None:
        """Raise :class:`DataError` unless a checkpoint written for ``saved_path`` is this file's."""
        if saved_path != str(self.path):
            raise DataError(f"{self._where()}the checkpoint was written for {saved_path!r}, not "
                            f"{str(self.path)!r}: resume with the same output path")

    def commit(self) -> None:
        """The run is complete: close and give the file its final name (if anything was written)."""
        if self._resume_at is not None and self._f is None:
            self.open()  # resumed, then nothing more came: the resumed part is the output
        if self._f is None:
            return
        self._f.close()
        self._f = None
        os.replace(self.partial, self.path)
        self.committed = True

    def finish(self, complete: bool) -> None:
        """:meth:`commit` when the run is ``complete``, else :meth:`close` (``PATH.partial`` stays)."""
        if complete:
            self.commit()
        else:
            self.close()

    def close(self) -> None:
        """Close without committing: ``PATH.partial`` stays (if anything was written)."""
        if self._f is not None:
            empty = self._f.tell() == 0
            self._f.close()
            self._f = None
            if empty:
                self.partial.unlink(missing_ok=True)

