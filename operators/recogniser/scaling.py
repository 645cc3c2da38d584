"""Feature scaling shared by the gate, the classifier, the regression and the clusterer.

The paper does not say how features are scaled (``../shared/paper/README.md``).
Stiffness (N/m) spans orders of magnitude between household objects (a sponge
~1e2, a wooden block ~1e5) while restitution and friction live in [0, 1]. We

1. take the natural log of stiffness and viscosity (``log_columns``): their
   trial-to-trial spread is multiplicative (a slightly different spot changes
   stiffness by a few per cent of itself), so in log space a class is closer to
   the diagonal Gaussian every model here assumes, and a soft and a hard object
   are compared on the same relative footing;
2. standardise every column with the training mean and standard deviation, so
   that the Tikhonov penalty (eqs. 8-9) and GaussianNB's ``var_smoothing``
   (relative to the largest feature variance) treat all four properties alike.

Both steps use training statistics only. Values that cannot be logged (<= 0)
are reported by :meth:`FeatureScaler.usable`; callers flag those rows.

>>> import numpy as np
>>> X = np.array([[100.0, 1.0, 0.5, 0.2], [10000.0, 100.0, 0.7, 0.4]])
>>> s = FeatureScaler().fit(X)
>>> np.round(s.transform(X), 6).tolist()
[[-1.0, -1.0, -1.0, -1.0], [1.0, 1.0, 1.0, 1.0]]
>>> s.usable(np.array([[0.0, 1.0, 0.5, 0.2]])).tolist()
[False]
"""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr.params import Configurable, Param
from streamosr_haptics.operators.messages import PROPERTIES
from streamosr_haptics.operators.recogniser.checks import check_fitted

__all__ = ["FEATURES", "LOG_COLUMNS", "FeatureScaler"]


def _properties(cols: list[str]) -> str | None:
    bad = [c for c in cols if c not in PROPERTIES]
    if bad:
        return f"some of {', '.join(PROPERTIES)} (unknown property {bad[0]!r})"
    return None


def _subset(cols: list[str]) -> str | None:
    if not cols or len(set(cols)) != len(cols) or _properties(cols):
        return f"a non-empty list of distinct properties out of {', '.join(PROPERTIES)}"
    return None


#: the properties a model recognises on, in this order (a session with only some primitives
#: has only some of them: a model of those is the Gaussian models' marginal)
FEATURES = Param(list, list(PROPERTIES), items=str, check_fn=_subset,
                 doc="the properties recognised on (the columns of X, in this order)")

#: the columns logged before standardising (:class:`FeatureScaler`)
LOG_COLUMNS = Param(list, ["stiffness", "viscosity"], items=str, check_fn=_properties,
                    doc="properties log-transformed before standardising")


class FeatureScaler(Configurable):
    """Log (selected columns) then standardise with training statistics.

    Parameters
    ----------
    log_columns : list of str (a tuple is accepted)
        Properties to log-transform before standardising (default stiffness and
        viscosity); empty for plain standardisation.
    features : list of str
        The properties of the columns of X, in order (default all four; a subset for rows of
        a session with only some primitives).
    """

    params = {"log_columns": LOG_COLUMNS, "features": FEATURES}

    def setup(self) -> None:
        self.mean_: np.ndarray | None = None
        self._log = np.array([p in self.log_columns for p in self.features])

    def usable(self, X: np.ndarray) -> np.ndarray:
        """Rows that are finite and positive where a log is taken."""
        X = np.atleast_2d(np.asarray(X, float))
        ok = np.isfinite(X).all(axis=1)
        if self._log.any():
            ok &= (X[:, self._log] > 0).all(axis=1)
        return ok

    def _pre(self, X: np.ndarray) -> np.ndarray:
        X = np.array(X, dtype=float, ndmin=2)
        if self._log.any():
            with np.errstate(divide="ignore", invalid="ignore"):
                X[:, self._log] = np.log(X[:, self._log])
        return X

    def fit(self, X: np.ndarray) -> FeatureScaler:
        """Learn mean and standard deviation from training rows (all must be usable)."""
        X = np.asarray(X, float)
        if len(X) == 0:
            raise ValueError("FeatureScaler.fit: no training rows")
        if not self.usable(X).all():
            raise ValueError("FeatureScaler.fit: training rows must be finite and positive in "
                             f"{', '.join(self.log_columns)}")
        Z = self._pre(X)
        self.mean_ = Z.mean(axis=0)
        std = Z.std(axis=0)
        self.scale_ = np.where(std > 0, std, 1.0)
        return self

    def transform(self, X: np.ndarray) -> np.ndarray:
        """Scaled copy of ``X`` (shape kept for 2-d input; 1-d in, 1-d out)."""
        check_fitted(self, "mean_")
        one = np.ndim(X) == 1
        Z = (self._pre(X) - self.mean_) / self.scale_
        return Z[0] if one else Z

    def inverse_transform(self, Z: np.ndarray) -> np.ndarray:
        """Back to physical units."""
        check_fitted(self, "mean_")
        one = np.ndim(Z) == 1
        X = np.array(Z, dtype=float, ndmin=2) * self.scale_ + self.mean_
        if self._log.any():
            X[:, self._log] = np.exp(X[:, self._log])
        return X[0] if one else X

    def to_state(self) -> dict[str, Any]:
        check_fitted(self, "mean_")
        return {"log_columns": list(self.log_columns), "features": list(self.features),
                "mean": self.mean_, "scale": self.scale_}

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> FeatureScaler:
        s = cls(log_columns=state["log_columns"], features=state.get("features", list(PROPERTIES)))
        s.mean_ = np.asarray(state["mean"], float)
        s.scale_ = np.asarray(state["scale"], float)
        return s
