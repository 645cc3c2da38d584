"""Elementwise ``log`` and ``exp`` from IEEE-754 basic operations only (the same bits on any CPU).

numpy's ``np.log`` / ``np.exp`` pick an implementation at run time (AVX-512, AVX2 or the C
library's, itself chosen by the CPU's features), and these may differ in the last bit. A
decision taken by comparing log densities is then not guaranteed to be the same on two
machines, or for a model saved on one and restored on another. These two functions use
only what IEEE 754 defines exactly -- ``+ - * /``, ``frexp``, ``ldexp``, ``rint`` and
comparisons -- elementwise, so every CPU computes the same bits:

* :func:`log`: ``x = m 2^e`` with ``m`` in ``[sqrt(1/2), sqrt(2))``, then
  ``log m = 2 atanh(s)``, ``s = (m - 1) / (m + 1)``, by its series to ``s^19``
  (``|s| <= 0.172``: truncation below 1e-16 relative), plus ``e ln 2`` in two parts;
* :func:`exp`: ``x = n ln 2 + r`` (``|r| <= ln(2)/2``, ``ln 2`` in two parts), ``exp r``
  by its Taylor series to ``r^13``, then ``ldexp``.

Both agree with numpy's to a few units in the last place (doctest). Domain: :func:`log`
takes positive finite values; :func:`exp` finite values (below about -745 it gives 0).

>>> import numpy as np
>>> x = np.geomspace(1e-300, 1e300, 20001)
>>> bool(np.all(np.abs(log(x) - np.log(x)) <= 4e-16 * np.maximum(1.0, np.abs(np.log(x)))))
True
>>> y = np.linspace(-700.0, 700.0, 20001)
>>> bool(np.all(np.abs(exp(y) / np.exp(y) - 1.0) <= 1e-15))
True
>>> float(log(np.array([1.0]))[0]), float(exp(np.array([0.0]))[0])
(0.0, 1.0)
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["exp", "log", "log_scalar"]

_SQRT_HALF = 0.70710678118654752440
# ln 2 split so that n * _LN2_HI is exact for |n| < 2^20 (fdlibm's constants)
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e+00
# 2 / (2k + 1), k = 9 .. 0 (Horner order)
_LOG_COEF = tuple(2.0 / (2 * k + 1) for k in range(9, -1, -1))
# 1 / k!, k = 13 .. 0 (Horner order)
_EXP_COEF = (1.0 / 6227020800.0, 1.0 / 479001600.0, 1.0 / 39916800.0, 1.0 / 3628800.0,
             1.0 / 362880.0, 1.0 / 40320.0, 1.0 / 5040.0, 1.0 / 720.0, 1.0 / 120.0,
             1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0)


def log(x: np.ndarray) -> np.ndarray:
    """Natural log of positive finite ``x``, elementwise, from basic IEEE operations.

    (In-place steps: numpy's per-call cost is most of the time at these sizes.)
    """
    a = np.asarray(x, dtype=float)
    m, e = np.frexp(a.reshape(-1))
    small = m < _SQRT_HALF
    m[small] *= 2.0
    e = e.astype(float)
    e[small] -= 1.0
    s = m - 1.0
    np.divide(s, m + 1.0, out=s)
    s2 = s * s
    p = s2 * _LOG_COEF[0]
    p += _LOG_COEF[1]
    for c in _LOG_COEF[2:]:
        p *= s2
        p += c
    p *= s
    p += e * _LN2_LO
    e *= _LN2_HI
    e += p
    return e.reshape(a.shape)


def log_scalar(x: float) -> float:
    """:func:`log` of one Python float, with Python's float operations (the same bits,
    without numpy's per-call cost).

    >>> xs = np.geomspace(1e-200, 1e200, 5001)
    >>> all(log_scalar(float(v)) == float(w) for v, w in zip(xs, log(xs)))
    True
    """
    m, e = math.frexp(float(x))
    if m < _SQRT_HALF:
        m, e = m + m, e - 1
    fe = float(e)
    s = (m - 1.0) / (m + 1.0)
    s2 = s * s
    p = _LOG_COEF[0]
    for c in _LOG_COEF[1:]:
        p = p * s2 + c
    return fe * _LN2_HI + (s * p + fe * _LN2_LO)


def exp(x: np.ndarray) -> np.ndarray:
    """``e ** x`` of finite ``x``, elementwise, from basic IEEE operations."""
    x = np.asarray(x, dtype=float)
    n = np.rint(x * _INV_LN2)
    r = x - n * _LN2_HI
    r -= n * _LN2_LO
    p = r * _EXP_COEF[0]
    p += _EXP_COEF[1]
    for c in _EXP_COEF[2:]:
        p *= r
        p += c
    return np.ldexp(p, np.clip(n, -1100, 1100).astype(np.int64))
