"""Small linear algebra that gives the same bits on every CPU, BLAS kernel and memory layout.

The recogniser promises bit-exact decisions across snapshot/restore, resume, live against replay
and its four decision paths. BLAS cannot keep that promise: OpenBLAS picks a kernel per CPU
(and per ``OPENBLAS_CORETYPE``), splits work over threads, and a kernel's result changes in the
last bits with an operand's memory order and alignment. A state restored from a snapshot holds
C-ordered copies of arrays that the uninterrupted run holds as transposed views, so
``a @ W.T`` there runs another kernel path (measured: 1 900 of 2 000 random 1 x 14 by 14 x 4
products differed in the last bit between an F-ordered ``W`` and its C-ordered copy, under the
Haswell, Prescott, Zen, SkylakeX and Sandybridge kernels alike).

These functions use only numpy's element-wise ufuncs and its reductions, whose order is fixed
by the array shapes: element-wise ``+ - * /`` are correctly rounded, and a reduction over an
axis adds in an order that depends on the shape alone (never on alignment, threads or the CPU's
SIMD width; numpy compiles no FMA contraction into them). They are for the recogniser's small
matrices (at most a few hundred rows, 14 columns); nothing here is a fast path.

>>> import numpy as np
>>> A = np.arange(6.0).reshape(3, 2)
>>> matmul(A.T, A).tolist()
[[20.0, 26.0], [26.0, 35.0]]
>>> bool(np.array_equal(matmul(A, A.T), matmul(np.asfortranarray(A), np.ascontiguousarray(A.T))))
True
>>> x = solve(np.array([[4.0, 1.0], [1.0, 3.0]]), np.array([[1.0], [2.0]]))
>>> np.round(x, 12).ravel().tolist()
[0.090909090909, 0.636363636364]
"""

from __future__ import annotations

import numpy as np

__all__ = ["gram", "matmul", "solve"]


def matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` for 2-D arrays, computed without BLAS (same bits on every CPU and layout).

    Each entry is ``sum_k A[i, k] * B[k, j]``: the products element-wise, then one reduction over
    ``k`` (an axis of a fresh C-ordered array, so its order depends on the shapes only).

    >>> shifted = np.empty(7)[1:].reshape(2, 3); shifted[:] = [[1, 2, 3], [4, 5, 6]]
    >>> matmul(shifted, np.eye(3)).tolist()
    [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    if A.ndim != 2 or B.ndim != 2 or A.shape[1] != B.shape[0]:
        raise ValueError(f"matmul: expected (n, k) and (k, m) arrays; got {A.shape} and {B.shape}")
    prod = np.multiply(A[:, None, :], np.ascontiguousarray(B.T)[None, :, :])  # (n, m, k), C order
    return prod.sum(axis=2)


def gram(A: np.ndarray) -> np.ndarray:
    """``A.T @ A`` without BLAS (numpy's ``A.T @ A`` calls ``syrk``, whose result moved with the
    array's alignment on an AVX-512 CPU).

    >>> gram(np.arange(6.0).reshape(3, 2)).tolist()
    [[20.0, 26.0], [26.0, 35.0]]
    """
    A = np.asarray(A, float)
    return matmul(A.T, A)


def solve(G: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``X`` with ``G X = B`` by Gaussian elimination with partial pivoting, without LAPACK.

    ``G`` is (k, k), ``B`` (k, m). The pivot of column j is the first row of largest magnitude at
    or below j; a zero pivot (a singular ``G``) is a ``numpy.linalg.LinAlgError``, as
    :func:`numpy.linalg.solve` says it.

    >>> rng = np.random.default_rng(0)
    >>> G = rng.normal(size=(14, 14)) + 14 * np.eye(14); B = rng.normal(size=(14, 4))
    >>> bool(np.allclose(solve(G, B), np.linalg.solve(G, B), rtol=1e-12, atol=1e-14))
    True
    >>> solve(np.zeros((2, 2)), np.ones((2, 1)))
    Traceback (most recent call last):
    ...
    numpy.linalg.LinAlgError: solve: singular matrix (no pivot in column 0)
    """
    M = np.array(G, dtype=float, order="C")
    X = np.array(B, dtype=float, order="C")
    k = M.shape[0]
    if M.ndim != 2 or M.shape != (k, k) or X.ndim != 2 or X.shape[0] != k:
        raise ValueError(f"solve: expected (k, k) and (k, m) arrays; got {M.shape} and {X.shape}")
    for j in range(k):
        p = j + int(np.argmax(np.abs(M[j:, j])))
        if M[p, j] == 0.0:
            raise np.linalg.LinAlgError(f"solve: singular matrix (no pivot in column {j})")
        if p != j:
            M[[j, p]] = M[[p, j]]
            X[[j, p]] = X[[p, j]]
        f = M[j + 1:, j] / M[j, j]
        M[j + 1:] -= f[:, None] * M[j][None, :]
        X[j + 1:] -= f[:, None] * X[j][None, :]
    for j in range(k - 1, -1, -1):
        acc = X[j] - (M[j, j + 1:, None] * X[j + 1:]).sum(axis=0) if j + 1 < k else X[j]
        X[j] = acc / M[j, j]
    return X
