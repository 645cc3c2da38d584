"""Input checks shared by the baselines (one message format, naming what came).

Settings are not checked here: every baseline is a :class:`streamosr.params.Configurable`
with a ``params`` table. Bad data raises :class:`~streamosr.errors.DataError`; a model
used before ``fit`` (a programmer's mistake) :class:`~streamosr.errors.NotFittedError`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr.errors import DataError, NotFittedError

__all__ = ["check_matrix", "check_labels", "check_fitted"]


def check_matrix(X: Any, *, name: str = "X", n_features: int | None = None,
                 min_rows: int = 1) -> np.ndarray:
    """``X`` as a finite 2-D float array, or a :class:`DataError` saying what came.

    >>> check_matrix([[1, 2], [3, 4]]).shape
    (2, 2)
    >>> check_matrix([1, 2])
    Traceback (most recent call last):
    ...
    streamosr.errors.DataError: X must be a 2-D array (samples x features); got shape (2,)
    """
    arr = np.asarray(X, dtype=float)
    if arr.ndim != 2:
        raise DataError(f"{name} must be a 2-D array (samples x features); got shape {arr.shape}")
    if arr.shape[0] < min_rows:
        raise DataError(f"{name} must have at least {min_rows} row(s); got {arr.shape[0]}")
    if n_features is not None and arr.shape[1] != n_features:
        raise DataError(f"{name} must have {n_features} features (columns), as at fit; "
                        f"got {arr.shape[1]}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr).all(axis=1)))
        raise DataError(f"{name} has {bad} row(s) with NaN or infinite values; drop or impute "
                        "them first")
    return arr


def check_labels(y: Any, n: int, *, name: str = "y", min_classes: int = 1) -> np.ndarray:
    """``y`` as a 1-D array of ``n`` labels with at least ``min_classes`` classes."""
    arr = np.asarray(y)
    if arr.ndim != 1 or arr.shape[0] != n:
        raise DataError(f"{name} must be 1-D with one label per row of X ({n}); got shape "
                        f"{arr.shape}")
    k = len(np.unique(arr))
    if k < min_classes:
        raise DataError(f"{name} must contain at least {min_classes} classes; got {k}")
    return arr


def check_fitted(obj: Any, attr: str) -> None:
    """Raise :class:`~streamosr.errors.NotFittedError` when ``obj`` is used before ``fit``.

    >>> class Model: means_ = None
    >>> check_fitted(Model(), "means_")
    Traceback (most recent call last):
    ...
    streamosr.errors.NotFittedError: Model is not fitted yet; call fit(X, y) first
    """
    if getattr(obj, attr, None) is None:
        raise NotFittedError(f"{type(obj).__name__} is not fitted yet; call fit(X, y) first")
