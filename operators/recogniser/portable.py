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

import functools
import math
from typing import Any

import numpy as np

__all__ = ["cholesky_stack", "exp", "exp_reference", "log", "log_reference", "log_scalar"]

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

    A compiled loop (numba) of the same operations in the same order as
    :func:`log_reference`: the same bits (tested), without numpy's cost per call, which is
    most of the time at the sizes the recogniser uses.
    """
    a = np.asarray(x, dtype=float)
    return _kernels()[0](np.ascontiguousarray(a.reshape(-1)), _LOG_C, _SQRT_HALF, _LN2_HI, _LN2_LO).reshape(a.shape)


def log_reference(x: np.ndarray) -> np.ndarray:
    """:func:`log` in numpy operations (the specification the compiled kernel is tested against)."""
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
    """``e ** x`` of finite ``x``, elementwise, from basic IEEE operations (a compiled loop of
    :func:`exp_reference`'s operations: the same bits, tested)."""
    a = np.asarray(x, dtype=float)
    return _kernels()[1](np.ascontiguousarray(a.reshape(-1)), _EXP_C, _INV_LN2, _LN2_HI, _LN2_LO).reshape(a.shape)


def exp_reference(x: np.ndarray) -> np.ndarray:
    """:func:`exp` in numpy operations (the specification the compiled kernel is tested against)."""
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


_LOG_C = np.array(_LOG_COEF)
_EXP_C = np.array(_EXP_COEF)


@functools.cache
def _kernels() -> tuple[Any, Any, Any]:
    """The compiled loops of :func:`log`, :func:`exp` and :func:`cholesky_stack` (numba, compiled on first use or loaded
    from numba's cache). numba compiles without fast-math, so LLVM neither reorders nor fuses
    (no FMA contraction) these operations, and each is IEEE-754's correctly rounded one."""
    # deferred: numba's import and compilation cost is paid by the first model that decides
    from numba import njit

    @njit(cache=True, nogil=True)
    def log_kernel(flat, coef, sqrt_half, hi, lo):  # pragma: no cover - compiled
        out = np.empty(flat.size)
        for i in range(flat.size):
            m, e = math.frexp(flat[i])
            fe = float(e)
            if m < sqrt_half:
                m = m * 2.0
                fe = fe - 1.0
            s = m - 1.0
            s = s / (m + 1.0)
            s2 = s * s
            p = s2 * coef[0]
            p = p + coef[1]
            for k in range(2, coef.size):
                p = p * s2
                p = p + coef[k]
            p = p * s
            p = p + fe * lo
            out[i] = fe * hi + p
        return out

    @njit(cache=True, nogil=True)
    def exp_kernel(flat, coef, inv_ln2, hi, lo):  # pragma: no cover - compiled
        out = np.empty(flat.size)
        for i in range(flat.size):
            x = flat[i]
            n = np.rint(x * inv_ln2)
            r = x - n * hi
            r = r - n * lo
            p = r * coef[0]
            p = p + coef[1]
            for k in range(2, coef.size):
                p = p * r
                p = p + coef[k]
            out[i] = math.ldexp(p, int(min(max(n, -1100.0), 1100.0)))
        return out

    @njit(cache=True, nogil=True)
    def cholesky_kernel(A):  # pragma: no cover - compiled
        m, d = A.shape[0], A.shape[1]
        L = np.zeros_like(A)
        inv = np.zeros_like(A)
        for b in range(m):
            for i in range(d):
                for j in range(i + 1):
                    s = A[b, i, j]
                    for k in range(j):
                        s = s - L[b, i, k] * L[b, j, k]
                    if i == j:
                        if s < 1e-300:  # np.maximum(s, 1e-300), NaN kept
                            s = 1e-300
                        L[b, i, i] = math.sqrt(s)
                    else:
                        L[b, i, j] = s / L[b, j, j]
            for i in range(d):
                inv[b, i, i] = 1.0 / L[b, i, i]
                for j in range(i):
                    s = L[b, i, j] * inv[b, j, j]
                    for k in range(j + 1, i):
                        s = s + L[b, i, k] * inv[b, k, j]
                    inv[b, i, j] = -s / L[b, i, i]
        return L, inv

    return log_kernel, exp_kernel, cholesky_kernel


def cholesky_stack(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower Cholesky factors and their inverses of a C-contiguous stack ``A`` (m, D, D), entry
    by entry with IEEE basic operations and ``sqrt`` (a compiled loop of
    :func:`~streamosr_haptics.operators.recogniser.conjugate.cholesky_reference`'s steps)."""
    return _kernels()[2](A)
