"""The feature table an experiment runs on.

``--features F.csv`` reads a user's table (:func:`streamosr_haptics.operators.recogniser.features_io.read_features`;
rows flagged invalid, or that the scaler cannot use, are excluded and counted).

Without it, the default is the features *estimated* from the full simulated
session (20 objects x 25 explorations): the session recording is the one
``make demo`` simulates and caches (:func:`streamosr_haptics.workflows.commands.demo.simulated_session`,
its name carries a hash of the simulator's source), the features come from
:func:`streamosr_haptics.workflows.estimate.estimate` and are cached next to it under
the user's cache folder (:mod:`streamosr.cache`, ``$CACHE`` in the results) as
``experiment-features-<recording>-est<digest>.csv`` (the digest of
the estimating code: :func:`estimator_digest`), so both
are computed once. If simulation or estimation fails, the simulator's *true*
properties (:func:`simulator.true_features`) are used and the source says so
(``--features`` always wins).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from streamosr.cache import note, shown
from streamosr.errors import UserError
from streamosr_haptics import operators
from streamosr_haptics.operators.recogniser.features_io import FeatureTable, read_features
from streamosr_haptics.operators.recogniser.protocol import prepare_table
from streamosr_haptics.workflows.commands.demo import default_cache_dir, simulated_session
from streamosr_haptics.workflows.commands.estimate import DEFAULT_SPEC, estimate

__all__ = ["CACHE_DIR", "Features", "estimated_session_features", "load_features", "true_session_features"]

#: where the default features are cached (:func:`streamosr.cache.cache_dir`)
CACHE_DIR = default_cache_dir()


@dataclass(frozen=True)
class Features:
    """The valid rows of a table and where they came from."""

    table: FeatureTable
    source: str
    kind: str  # "user", "estimated" or "true"
    rows_total: int
    rows_excluded: dict[str, int]


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """Send fd 1 (and child processes' stdout) to stderr, so --json output stays clean."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def estimator_digest() -> str:
    """A digest of what turns a recording into features (the estimate spec, the decoder, the
    estimators' code): a cached features file is reused only by the code that made it."""
    import hashlib

    root = Path(operators.__file__).parent
    files = [Path(DEFAULT_SPEC), *sorted((root / "estimators").glob("*.py")), *sorted(root.glob("sensor*.py"))]
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:10]


def estimated_session_features(cache: Path = CACHE_DIR, *, quiet: bool = False, seed: int = 0,
                               indent_method: str = "dual") -> Path:
    """The cached features CSV estimated from the full simulated session of world ``seed`` (made
    on first use; its name carries :func:`estimator_digest`, so a changed estimator estimates
    afresh). ``indent_method="cascade"`` (or ``"projection"``) estimates indentation with that method
    instead of the dual filter (``docs/ESTIMATORS.md``)."""
    with _stdout_to_stderr():
        rec = simulated_session(cache, seed=seed)
        kind = "" if indent_method == "dual" else f"-{indent_method}"
        out = cache / f"experiment-features-{rec.stem}-est{estimator_digest()}{kind}.csv"
        if out.is_file():
            note(f"using the features cached in {shown(out)}")
        else:
            note(f"estimating the session's features once, into {shown(out)}")
            tmp = out.with_name(out.name + ".tmp")
            estimate([str(rec)], str(tmp), quiet=quiet,
                     overrides=[] if indent_method == "dual" else [f"indent.method={indent_method}"])
            os.replace(tmp, out)
    return out


def true_session_features(cache: Path = CACHE_DIR) -> Path:
    """The simulator's true properties of the 20 x 25 session as a features CSV (cached)."""
    cache.mkdir(parents=True, exist_ok=True)
    true = cache / "experiment-features-true.csv"
    if not true.is_file():
        # deferred: simulator.truth loads numba (~0.1 s); only a missing cache file needs it
        from streamosr_haptics.simulator.truth import true_features, write_features_csv

        write_features_csv(true_features(), true)
    return true


def _show(p: Path) -> str:
    """``p`` as the results name it: a cached file by its name in the cache (the same on every machine)."""
    try:
        return str(Path("$CACHE") / p.resolve().relative_to(CACHE_DIR.resolve()))
    except ValueError:
        return str(p)


def load_features(path: str | None = None, *, quiet: bool = False) -> Features:
    """The table for an experiment: ``path``, or the cached default (see module docstring)."""
    if path is not None:
        if not Path(path).is_file():
            raise UserError(f"--features {path}: no such file")
        table, kind, source = read_features(path), "user", str(path)
    else:
        CACHE_DIR.mkdir(parents=True, exist_ok=True)
        try:
            est: Path | None = estimated_session_features(CACHE_DIR, quiet=quiet)
            why = ""
        except (Exception, SystemExit) as exc:  # simulation / estimation are other areas
            est, why = None, f"estimation failed: {type(exc).__name__}: {exc}"
        if est is not None:
            table, kind = read_features(est), "estimated"
            source = f"{_show(est)} (estimated from the full simulated session, 20 objects x 25)"
        else:
            true = true_session_features(CACHE_DIR)
            table, kind = read_features(true), "true"
            source = (f"{_show(true)} (the simulator's true properties, 20 objects x 25; {why}; "
                      "pass --features for estimated ones)")
    prepared = prepare_table(table)
    valid = prepared.valid_rows()
    n_classes = len(set(valid.labels.tolist()))
    if n_classes < 4:
        raise UserError(f"{source}: the experiments need at least 4 object classes with valid rows; "
                        f"got {n_classes}")
    return Features(valid, source, kind, len(table), prepared.invalid_reasons())
