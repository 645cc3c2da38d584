"""The compiled kernels of ``portable`` and ``conjugate.cholesky`` give their numpy references' bits."""

from __future__ import annotations

import numpy as np
import pytest

from streamosr_haptics.operators.recogniser import conjugate, portable


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float).view(np.int64)


# exact: both run the same IEEE-754 basic operations in the same order (numba compiles without
# fast-math: no reordering, no FMA contraction), so every bit must agree on every CPU path
@pytest.mark.exact
def test_log_and_exp_kernels_give_the_references_bits():
    rng = np.random.default_rng(5)
    x = np.concatenate([np.geomspace(5e-324, 1.7e308, 50001), rng.uniform(0.0, 10.0, 20000),
                        rng.uniform(0.5, 2.0, 20000), [1.0, 2.0, 0.5, np.sqrt(0.5), np.nextafter(np.sqrt(0.5), 1)]])
    assert np.array_equal(_bits(portable.log(x)), _bits(portable.log_reference(x)))
    y = np.concatenate([np.linspace(-745.0, 709.0, 50001), rng.normal(0.0, 5.0, 20000), [0.0, -0.0]])
    assert np.array_equal(_bits(portable.exp(y)), _bits(portable.exp_reference(y)))


# exact: as above
@pytest.mark.exact
def test_kernels_keep_shape_and_take_any_layout():
    x = np.arange(1.0, 13.0).reshape(3, 4)
    for v in (x, x.T, x[:, ::2], np.float64(3.0), np.array(3.0)):
        got, want = portable.log(v), portable.log_reference(v)
        assert got.shape == np.shape(v) and np.array_equal(_bits(got), _bits(want))
        got, want = portable.exp(-v), portable.exp_reference(-v)
        assert got.shape == np.shape(v) and np.array_equal(_bits(got), _bits(want))


# exact: as above (and sqrt is correctly rounded in IEEE 754)
@pytest.mark.exact
@pytest.mark.parametrize("d", [1, 2, 4, 6])
def test_cholesky_kernel_gives_the_references_bits(d):
    rng = np.random.default_rng(d)
    B = rng.normal(size=(3, 5, d, d))
    A = B @ np.swapaxes(B, -1, -2) + 1e-6 * np.eye(d)
    A[0, 0] = 0.0  # a non-positive pivot: clipped to 1e-300 in both
    for stack in (A, A[1, 2], A[:, 1]):
        L, inv = conjugate.cholesky(stack)
        L0, inv0 = conjugate.cholesky_reference(stack)
        assert L.shape == stack.shape and np.array_equal(_bits(L), _bits(L0))
        assert np.array_equal(_bits(inv), _bits(inv0))
