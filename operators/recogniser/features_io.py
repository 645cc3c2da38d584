"""Read and validate a features CSV (one row per exploration).

The CSV is the one ``streamosr estimate`` writes (see ``recordings/FORMAT.md``):
columns ``object,repetition,stiffness,viscosity,restitution,friction`` then
``valid``, ``reason`` and optional ``true_*`` and ``session`` columns. Only
``object`` and the four properties are required; a missing ``valid`` column
means every row is valid. Rows marked ``valid=False``, and rows whose
properties are not finite, are kept in the table but flagged (``valid`` False,
``reason`` says why) so that callers can exclude and count them.

Every error names the file, the row (1-based line number in the file) and the
column, says what was expected and what came.

>>> import tempfile, os
>>> path = os.path.join(tempfile.mkdtemp(), "f.csv")
>>> with open(path, "w") as f:
...     _ = f.write("object,repetition,stiffness,viscosity,restitution,friction,valid,reason\\n"
...                 "cup,0,900,4.0,0.5,0.3,True,\\n"
...                 "cup,1,nan,4.0,0.5,0.3,True,\\n"
...                 "box,0,300,2.0,0.2,0.6,False,tap aborted\\n")
>>> t = read_features(path)
>>> len(t), int(t.valid.sum()), sorted(t.invalid_reasons().items())
(3, 1, [('stiffness is not finite', 1), ('tap aborted', 1)])
>>> with open(path, "w") as f:
...     _ = f.write("object,stiffness,viscosity,restitution,friction\\ncup,abc,1,1,1\\n")
>>> read_features(path)
Traceback (most recent call last):
...
streamosr.errors.DataError: ...f.csv, row 2, column 'stiffness': expected a number; got 'abc'
"""

from __future__ import annotations

import csv
import math
import os
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from streamosr.errors import DataError
from streamosr_haptics.operators.messages import PROPERTIES, FeatureRow

__all__ = ["FeatureTable", "read_features", "write_features"]

_REQUIRED = ("object", *PROPERTIES)
_TRUE = {"true", "1", "yes", "t", "y"}
_FALSE = {"false", "0", "no", "f", "n"}


@dataclass(frozen=True)
class FeatureTable:
    """Feature rows as arrays.

    Attributes
    ----------
    X : ndarray, shape (n, 4)
        Raw properties in :data:`~streamosr_haptics.operators.messages.PROPERTIES` order
        (stiffness N/m, viscosity N s/m, restitution, friction).
    labels : ndarray of str, shape (n,)
        Object label of each row.
    repetition : ndarray of int, shape (n,)
    session : ndarray of str, shape (n,)
    valid : ndarray of bool, shape (n,)
        False for rows that must not be used; ``reason`` says why.
    reason : ndarray of str, shape (n,)
    source : str
        Where the table came from (file name), for messages.
    features : tuple of str
        The properties the rows carry (:data:`PROPERTIES` order): a session with only some
        primitives measures only theirs, and a property no valid row has is left out here, not
        flagged (:func:`measured`); a row lacking one of these is flagged.
    """

    X: np.ndarray
    labels: np.ndarray
    repetition: np.ndarray
    session: np.ndarray
    valid: np.ndarray
    reason: np.ndarray
    source: str = "<table>"
    features: tuple[str, ...] = PROPERTIES

    @property
    def Xf(self) -> np.ndarray:
        """The columns of :attr:`features` (what a model of those properties takes), C-ordered
        as :attr:`X` is (a column selection is F-ordered, and numpy sums it in another order)."""
        if self.features == PROPERTIES:
            return self.X
        return np.ascontiguousarray(self.X[:, [PROPERTIES.index(p) for p in self.features]])

    def __len__(self) -> int:
        return len(self.labels)

    def invalid_reasons(self) -> dict[str, int]:
        """Count of invalid rows by reason."""
        return dict(Counter(str(r) or "marked invalid" for r in self.reason[~self.valid]))

    def subset(self, mask: np.ndarray) -> FeatureTable:
        """The rows where ``mask`` is true (boolean mask or index array)."""
        return FeatureTable(
            self.X[mask], self.labels[mask], self.repetition[mask], self.session[mask],
            self.valid[mask], self.reason[mask], self.source, self.features,
        )

    def valid_rows(self) -> FeatureTable:
        """Only the valid rows."""
        return self.subset(self.valid)

    def flag(self, mask: np.ndarray, reason: str) -> FeatureTable:
        """A copy with the valid rows under ``mask`` flagged invalid for ``reason``."""
        mask = np.asarray(mask, bool) & self.valid
        valid = self.valid & ~mask
        reasons = self.reason.copy().astype(object)
        reasons[mask] = reason
        return FeatureTable(self.X, self.labels, self.repetition, self.session, valid,
                            reasons.astype(str), self.source, self.features)

    @classmethod
    def from_rows(cls, rows: Iterable[FeatureRow], *, source: str = "<stream>") -> FeatureTable:
        """Build from :class:`~streamosr_haptics.operators.messages.FeatureRow` objects (same flagging rules)."""
        rows = list(rows)
        X = np.array([r.x for r in rows], dtype=float).reshape(len(rows), len(PROPERTIES))
        valid = np.array([bool(r.valid) for r in rows], dtype=bool)
        reason = [r.reason or ("" if r.valid else "marked invalid") for r in rows]
        t = cls(
            X,
            np.array([r.object for r in rows], dtype=str) if rows else np.zeros(0, dtype=str),
            np.array([int(r.repetition) for r in rows], dtype=int),
            np.array([r.session for r in rows], dtype=str) if rows else np.zeros(0, dtype=str),
            valid,
            np.array(reason, dtype=str) if rows else np.zeros(0, dtype=str),
            source,
        )
        return _flag_nonfinite(t)


def measured(X: np.ndarray, valid: np.ndarray) -> tuple[str, ...]:
    """The properties some valid row of ``X`` has (finite): the others were not measured (a
    session with only some primitives), not measured badly. All four when no row is valid.

    >>> X = np.array([[np.nan, np.nan, np.nan, 0.3], [np.nan, np.nan, np.nan, 0.5]])
    >>> measured(X, np.array([True, True]))
    ('friction',)
    """
    ok = np.isfinite(X[np.asarray(valid, bool)])
    have = tuple(p for j, p in enumerate(PROPERTIES) if ok[:, j].any())
    return have or PROPERTIES


def _flag_nonfinite(t: FeatureTable) -> FeatureTable:
    t = FeatureTable(t.X, t.labels, t.repetition, t.session, t.valid, t.reason, t.source,
                     measured(t.X, t.valid))
    for j, name in enumerate(PROPERTIES):
        if name in t.features:
            t = t.flag(~np.isfinite(t.X[:, j]), f"{name} is not finite")
    return t


def _number(path: str, line: int, col: str, text: str) -> float:
    s = text.strip()
    if s == "" or s.lower() in ("nan", "none", "null"):
        return math.nan
    try:
        return float(s)
    except ValueError:
        raise DataError(f"{path}, row {line}, column {col!r}: expected a number; got {text!r}") from None


def read_features(path: str | os.PathLike[str]) -> FeatureTable:
    """Read a features CSV; raise :class:`~streamosr.errors.DataError` naming file, row, column."""
    p = Path(path)
    name = str(p)
    try:
        f = open(p, newline="")
    except FileNotFoundError:
        raise DataError(f"{name}: features file not found") from None
    except OSError as exc:
        raise DataError(f"{name}: cannot read features file ({exc.strerror or exc})") from None
    with f:
        reader = csv.reader(f)
        try:
            header = next(reader)
        except StopIteration:
            raise DataError(f"{name}: empty file; expected a header with columns "
                            f"{', '.join(_REQUIRED)}") from None
        except (csv.Error, UnicodeDecodeError) as exc:
            raise DataError(f"{name}, row 1: not a CSV file ({exc})") from None
        header = [h.strip() for h in header]
        missing = [c for c in _REQUIRED if c not in header]
        if missing:
            raise DataError(f"{name}, row 1 (header): missing column(s) {', '.join(missing)}; "
                            f"expected at least {', '.join(_REQUIRED)}; got {', '.join(header) or 'none'}")
        col = {h: i for i, h in enumerate(header)}
        X, labels, reps, sessions, valid, reasons = [], [], [], [], [], []
        line = 1
        try:
            for line, fields in enumerate(reader, start=2):
                if not fields or all(not x.strip() for x in fields):
                    continue
                if len(fields) != len(header):
                    raise DataError(f"{name}, row {line}: {len(fields)} fields; expected "
                                    f"{len(header)} (as in the header)")
                label = fields[col["object"]].strip()
                if not label:
                    raise DataError(f"{name}, row {line}, column 'object': expected an object "
                                    f"label; got an empty field")
                X.append([_number(name, line, c, fields[col[c]]) for c in PROPERTIES])
                labels.append(label)
                if "repetition" in col:
                    r = _number(name, line, "repetition", fields[col["repetition"]])
                    if not math.isfinite(r) or r != int(r) or r < 0:
                        raise DataError(f"{name}, row {line}, column 'repetition': expected an "
                                        f"integer >= 0; got {fields[col['repetition']]!r}")
                    reps.append(int(r))
                else:
                    reps.append(len(reps))
                sessions.append(fields[col["session"]].strip() if "session" in col else "")
                ok = True
                if "valid" in col:
                    v = fields[col["valid"]].strip().lower()
                    if v in _TRUE:
                        ok = True
                    elif v in _FALSE:
                        ok = False
                    else:
                        raise DataError(f"{name}, row {line}, column 'valid': expected true or "
                                        f"false; got {fields[col['valid']]!r}")
                valid.append(ok)
                why = fields[col["reason"]].strip() if "reason" in col else ""
                reasons.append(why or ("" if ok else "marked invalid"))
        except (csv.Error, UnicodeDecodeError) as exc:
            raise DataError(f"{name}, row {line}: cannot parse ({exc})") from None
    if not labels:
        raise DataError(f"{name}: no data rows after the header")
    t = FeatureTable(
        np.array(X, dtype=float), np.array(labels, dtype=str), np.array(reps, dtype=int),
        np.array(sessions, dtype=str), np.array(valid, dtype=bool), np.array(reasons, dtype=str),
        name,
    )
    return _flag_nonfinite(t)


def write_features(path: str | os.PathLike[str], table: FeatureTable) -> None:
    """Write ``table`` in the features-CSV layout (readable by :func:`read_features`)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["object", "repetition", *PROPERTIES, "valid", "reason", "session"])
        for i in range(len(table)):
            w.writerow([table.labels[i], int(table.repetition[i]),
                        *(repr(float(v)) for v in table.X[i]),
                        bool(table.valid[i]), table.reason[i], table.session[i]])
