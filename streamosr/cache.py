"""The one folder where streamosr keeps what it computes once (simulated sessions, their features).

``$STREAMOSR_CACHE`` if set, else ``$XDG_CACHE_HOME/streamosr``, else ``~/.cache/streamosr``
(the XDG base directory rule): never the current folder, so a command gives the same result
and reuses the same files wherever it is run. Whoever uses the cache says so (:func:`note`),
naming the file.

>>> import os
>>> from unittest import mock
>>> with mock.patch.dict(os.environ, {"STREAMOSR_CACHE": "/tmp/c"}):
...     str(cache_dir())
'/tmp/c'
>>> with mock.patch.dict(os.environ, {"STREAMOSR_CACHE": "", "XDG_CACHE_HOME": "/tmp/x"}):
...     str(cache_dir())
'/tmp/x/streamosr'
>>> shown(Path.home() / ".cache" / "streamosr" / "a.mcap")
'~/.cache/streamosr/a.mcap'
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

__all__ = ["CACHE_ENV", "cache_dir", "note", "shown"]

#: the environment variable that moves the cache
CACHE_ENV = "STREAMOSR_CACHE"


def cache_dir() -> Path:
    """The cache folder (not created here)."""
    explicit = os.environ.get(CACHE_ENV, "").strip()
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "streamosr"


def shown(path: str | os.PathLike[str]) -> str:
    """``path`` as a person reads it: the home folder as ``~``."""
    p = Path(path)
    try:
        return str(Path("~") / p.relative_to(Path.home()))
    except ValueError:
        return str(p)


def note(text: str) -> None:
    """Say on stderr what the cache is used for (``streamosr: ...``)."""
    print(f"streamosr: {text} (the cache: ${CACHE_ENV}, else $XDG_CACHE_HOME/streamosr)", file=sys.stderr,
          flush=True)
