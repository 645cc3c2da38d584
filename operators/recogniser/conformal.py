"""Split-conformal novelty thresholds: a false-novel rate you can promise.

A known sample is wrongly called novel when its score ln p(x|Y) falls below
tau_nov. Let s_1 .. s_n be the scores of n *held-out* known samples (samples the
model was not fitted on) and s the score of a new known sample, exchangeable
with them. Its rank among the n + 1 scores is uniform, so with tau the k-th
smallest calibration score, P(s < tau) = k / (n + 1) (no ties). The largest k
with k / (n + 1) <= eps is k = floor((n + 1) eps): in the conformal
formulation (nonconformity -s), the ceil((n + 1)(1 - eps))-th smallest
nonconformity. Then

    P(known sample called novel) <= eps           (in expectation over calibration sets)

and >= eps - 1 / (n + 1). When (n + 1) eps < 1 no finite threshold keeps the
promise and call anything novel: :func:`conformal_threshold` then returns the
smallest score (k = 1, rate 1 / (n + 1) > eps) and says so (``feasible=False``),
so a gate with too few calibration samples still detects novelty and the
violation is reported, not hidden.

Mondrian (class-conditional) calibration does this per known class y, with the
class score ln p(x|y) and the held-out samples of class y: tau_y. A sample is
known iff ln p(x|y) >= tau_y for some y; a known sample of class y is called
novel only if ln p(x|y) < tau_y, so the promise holds for every class
separately (and is conservative: another class may still accept it).

>>> import numpy as np
>>> s = np.arange(1.0, 100.0)           # 99 calibration scores 1 .. 99
>>> t = conformal_threshold(s, 0.05)    # floor(100 * 0.05) = 5th smallest
>>> t.tau, t.rank, t.feasible
(5.0, 5, True)
>>> conformal_threshold(np.arange(1.0, 10.0), 0.05).feasible   # 10 * 0.05 < 1
False
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Threshold", "conformal_rank", "conformal_threshold", "mondrian_thresholds"]


@dataclass(frozen=True)
class Threshold:
    """A calibrated threshold: value, the rank used, calibration size, whether eps is reachable."""

    tau: float
    rank: int
    n: int
    feasible: bool

    @property
    def bound(self) -> float:
        """The expected false-novel rate this threshold guarantees: rank / (n + 1)."""
        return self.rank / (self.n + 1)


def conformal_rank(n: int, epsilon: float) -> int:
    """floor((n + 1) eps), the rank of the calibration score used as tau (0: none fits).

    Computed with a small tolerance so that (n + 1) eps landing on an integer in
    exact arithmetic is not lost to rounding.

    >>> conformal_rank(19, 0.05), conformal_rank(18, 0.05), conformal_rank(99, 0.1)
    (1, 0, 10)
    """
    if n < 0:
        raise ValueError(f"n must be >= 0; got {n}")
    if not 0.0 < epsilon < 1.0:
        raise ValueError(f"epsilon must be in (0, 1); got {epsilon!r}")
    return min(n, int(math.floor((n + 1) * epsilon + 1e-9)))


def conformal_threshold(scores: np.ndarray, epsilon: float) -> Threshold:
    """tau = the floor((n + 1) eps)-th smallest held-out score (the smallest if that is 0).

    Known iff score >= tau. ``scores`` must be finite and non-empty.
    """
    s = np.sort(np.asarray(scores, float).ravel())
    if len(s) == 0:
        raise ValueError("conformal calibration needs at least one held-out score")
    if not np.isfinite(s).all():
        raise ValueError("conformal calibration scores must be finite")
    k = conformal_rank(len(s), epsilon)
    if k == 0:
        return Threshold(float(s[0]), 1, len(s), False)
    return Threshold(float(s[k - 1]), k, len(s), True)


def mondrian_thresholds(scores: np.ndarray, y: np.ndarray, classes: np.ndarray,
                        epsilon: float) -> list[Threshold]:
    """One :func:`conformal_threshold` per class of ``classes`` from its own held-out scores.

    ``scores[i]`` is sample i's class score ln p(x_i | y_i). A class with no
    held-out sample gets ``tau = -inf`` (it cannot be calibrated: it accepts
    everything) and ``feasible=False``.

    >>> t = mondrian_thresholds(np.array([1.0, 2, 3, 10, 20]), np.array(list("aaabb")),
    ...                         np.array(["a", "b", "c"]), 0.3)
    >>> [(x.tau, x.feasible) for x in t]
    [(1.0, True), (10.0, False), (-inf, False)]
    """
    y = np.asarray(y).astype(str)
    scores = np.asarray(scores, float)
    out = []
    for c in np.asarray(classes).astype(str):
        own = scores[y == c]
        out.append(conformal_threshold(own, epsilon) if len(own)
                   else Threshold(-math.inf, 0, 0, False))
    return out
