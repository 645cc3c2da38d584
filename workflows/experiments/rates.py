"""Estimator accuracy against the sample rate (issue #33, item 3: "any rate, real timing").

:func:`rate_rows` simulates a short seeded session sampled at one rate (optionally with stamp
jitter), runs ``streamosr estimate`` on it and returns the feature rows; :func:`error_summary`
reduces rows to the per-property median relative error (valid rows only) and the valid
fraction. ``scripts/rate_accuracy.py`` writes the table over several rates to
``docs/results/rate-accuracy.{md,json}``.
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import re
import sys
import tempfile
from typing import Any

import numpy as np

from streamosr_haptics.simulator.writer import write_session
from streamosr_haptics.workflows.commands.estimate import estimate

__all__ = ["PROPERTIES", "error_summary", "rate_rows"]

PROPERTIES = ("stiffness", "viscosity", "restitution", "friction")


def rate_rows(rate_hz: int, *, objects: int = 3, trials: int = 1, seed: int = 0, jitter: float = 0.0,
              jobs: int = 1, tmp: str | None = None, overrides: list[str] | None = None
              ) -> list[dict[str, Any]]:
    """The estimated feature rows of a session sampled at ``rate_hz`` (strings as in the CSV);
    ``overrides`` are ``estimate --set`` settings."""
    with tempfile.TemporaryDirectory(prefix="streamosr-rates-", dir=tmp) as d:
        rec = os.path.join(d, "session.mcap")
        write_session(rec, objects, trials, seed, jobs=jobs, rate_hz=rate_hz, jitter=jitter)
        out = os.path.join(d, "features.csv")
        with contextlib.redirect_stdout(sys.stderr):
            estimate([rec], out, quiet=True, overrides=overrides)
        with open(out, newline="") as f:
            return list(csv.DictReader(f))


def _num(v: str | None) -> float:
    try:
        return float(v) if v not in (None, "") else math.nan
    except ValueError:
        return math.nan


def row_errors(row: dict[str, Any]) -> dict[str, float]:
    """Relative error ``|est - true| / |true|`` per property of one row (NaN when either is missing)."""
    out = {}
    for k in PROPERTIES:
        est, true = _num(row.get(k)), _num(row.get(f"true_{k}"))
        out[k] = abs(est - true) / abs(true) if math.isfinite(est) and math.isfinite(true) and true else math.nan
    return out


def error_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Median relative error per property over the valid rows, valid / all rows, and the reasons
    (counted by kind: their figures as ``#``)."""
    valid = [r for r in rows if str(r.get("valid")) == "True"]
    errs = [row_errors(r) for r in valid]
    med = {}
    for k in PROPERTIES:
        vals = [e[k] for e in errs if math.isfinite(e[k])]
        med[k] = float(np.median(vals)) if vals else math.nan
    reasons: dict[str, int] = {}
    for r in rows:
        if str(r.get("valid")) != "True":
            for part in str(r.get("reason", "")).split("; "):
                key = re.sub(r"\d+(\.\d+)?", "#", part.split(" (")[0])  # the kind, not its figures
                reasons[key] = reasons.get(key, 0) + 1
    return {"rows": len(rows), "valid": len(valid), "median_relative_error": med, "reasons": reasons}
