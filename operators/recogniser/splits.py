"""The protocol's splits (section V.B): which classes are known, which rows train, which stream.

Per repetition r the randomness comes from ``SeedSequence([seed, r])`` alone, so
one repetition can be rerun by itself (:func:`split_at`) and does not depend on
the others.

>>> import numpy as np
>>> labels = np.repeat([f"o{i}" for i in range(5)], 8)
>>> s = next(splits(labels, repetitions=1, known_classes=3, seed=0))
>>> len(s.known), len(s.train), len(s.test)
(3, 18, 22)
>>> sorted(set(labels[s.train])) == sorted(s.known)
True
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from streamosr_haptics.operators.recogniser.features_io import FeatureTable
from streamosr_haptics.operators.recogniser.scaling import FeatureScaler

__all__ = ["Split", "prepare_table", "split_at", "split_seed", "splits"]


def split_seed(seed: int, repetition: int) -> int:
    """The integer seed of repetition ``repetition`` (also seeds the recogniser)."""
    return int(np.random.SeedSequence([int(seed), int(repetition)]).generate_state(1)[0])


@dataclass(frozen=True)
class Split:
    """One repetition: which classes are known, which rows train, which rows stream (in order)."""

    repetition: int
    seed: int
    known: tuple[str, ...]
    train: np.ndarray
    test: np.ndarray


def splits(
    labels: np.ndarray,
    *,
    repetitions: int = 25,
    known_classes: int = 12,
    seed: int = 0,
    train_fraction: float = 0.75,
) -> Iterator[Split]:
    """Yield the protocol's splits over rows with these ``labels``.

    Indices refer to positions in ``labels``; pass the valid rows only.
    """
    labels = np.asarray(labels).astype(str)
    classes = np.unique(labels)
    if repetitions < 1:
        raise ValueError(f"repetitions must be >= 1; got {repetitions}")
    if not 1 <= known_classes <= len(classes):
        raise ValueError(f"known_classes must be in [1, {len(classes)}] (the table has "
                         f"{len(classes)} object classes); got {known_classes}")
    if not 0.0 < train_fraction < 1.0:
        raise ValueError(f"train_fraction must be in (0, 1); got {train_fraction}")
    for r in range(repetitions):
        yield _make_split(labels, classes, r, seed, known_classes, train_fraction)


def split_at(
    labels: np.ndarray,
    *,
    repetition: int = 0,
    known_classes: int = 12,
    seed: int = 0,
    train_fraction: float = 0.75,
) -> Split:
    """Repetition ``repetition`` of :func:`splits` alone (the same split)."""
    if repetition < 0:
        raise ValueError(f"repetition must be >= 0; got {repetition}")
    labels = np.asarray(labels).astype(str)
    return _make_split(labels, np.unique(labels), repetition, seed, known_classes, train_fraction)


def _make_split(labels: np.ndarray, classes: np.ndarray, r: int, seed: int, known_classes: int,
                train_fraction: float) -> Split:
    if not 1 <= known_classes <= len(classes):
        raise ValueError(f"known_classes must be in [1, {len(classes)}] (the table has "
                         f"{len(classes)} object classes); got {known_classes}")
    s = split_seed(seed, r)
    rng = np.random.default_rng(s)
    known = tuple(sorted(rng.choice(classes, size=known_classes, replace=False).tolist()))
    train, test = [], []
    for c in known:
        rows = np.flatnonzero(labels == c)
        rows = rows[rng.permutation(len(rows))]
        n_train = int(np.clip(round(train_fraction * len(rows)), 1, max(1, len(rows) - 1)))
        train.extend(rows[:n_train].tolist())
        test.extend(rows[n_train:].tolist())
    test.extend(np.flatnonzero(~np.isin(labels, known)).tolist())
    test_arr = np.array(test, dtype=int)
    test_arr = test_arr[rng.permutation(len(test_arr))]
    return Split(r, s, known, np.array(sorted(train), dtype=int), test_arr)


def prepare_table(table: FeatureTable, log_columns: tuple[str, ...] = ("stiffness", "viscosity")
                  ) -> FeatureTable:
    """Flag rows the scaler cannot use (non-positive where a log is taken)."""
    logs = [c for c in log_columns if c in table.features]
    usable = FeatureScaler(log_columns=logs, features=list(table.features)).usable(table.Xf)
    cols = " or ".join(logs) if logs else "a property"
    return table.flag(~usable, f"{cols} <= 0 (cannot be log-scaled)")
