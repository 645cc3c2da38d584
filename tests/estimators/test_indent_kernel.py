"""The indentation kernel's smoother ring: the same bytes as before it, and states written before it.

The fixed-lag smoother keeps its slots in a ring (``layout.INDENT_HEAD``), so a time update turns
the ring instead of moving every slot. That is a rearrangement only: the running estimates are
the bytes the kernel gave when it moved the slots (the digest below was taken from that kernel,
on this input), and a state written then (head 0, the slots in order) continues as it did.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from streamosr_haptics.operators.estimators import layout as L
from streamosr_haptics.operators.estimators.indent import IndentEstimator
from streamosr_haptics.operators.estimators.testsignals import indent_trial

CHANNELS = ("t_ns", "force_n", "force_t", "pos_n", "pos_t")
#: every structure of the indentation: the dual with and without its smoother, the projection,
#: the cascade
SETTINGS = [("dual", 20), ("dual", 0), ("dual", 7), ("projection", 20), ("cascade", 0)]
#: sha256 of the running estimates and variances of the kernel before the ring (main 4b0d0ff),
#: on ``_trial()`` cut at ``CUTS``, for each of ``SETTINGS`` in order
BEFORE_THE_RING = "ecd04d8015a49f8093e46176e7de4b671c4a8f15deae8f7318b78495370d701b"
CUTS = (700, 2100, 2101, 3999)


def _trial() -> dict:
    return indent_trial(np.random.default_rng(7), stiffness=1500.0, viscosity=12.0, duration=5.0)


def _run(est: IndentEstimator, tr: dict, a: int, b: int) -> bytes:
    out = est.update(*(tr[k][a:b] for k in CHANNELS))
    return b"".join(out.values[k].tobytes() + out.variances[k].tobytes() for k in ("stiffness", "viscosity"))


@pytest.mark.exact
def test_running_estimates_are_the_bytes_of_the_kernel_before_the_ring():
    h = hashlib.sha256()
    for method, lag in SETTINGS:
        tr, est = _trial(), IndentEstimator(method=method, lag_samples=lag)
        bounds = [0, *CUTS, len(tr["t_ns"])]
        for a, b in zip(bounds[:-1], bounds[1:]):
            h.update(_run(est, tr, a, b))
    assert h.hexdigest() == BEFORE_THE_RING


def _in_order(s: np.ndarray, lag: int) -> np.ndarray:
    """``s`` as the kernel before the ring kept it: slot j at position j, head 0."""
    out = s.copy()
    head = int(s[L.INDENT_HEAD])
    for j in range(lag + 1):
        src = L.INDENT_LAG + ((head + j) % (lag + 1)) * L.LAG_STRIDE
        dst = L.INDENT_LAG + j * L.LAG_STRIDE
        out[dst : dst + L.LAG_STRIDE] = s[src : src + L.LAG_STRIDE]
    out[L.INDENT_HEAD] = 0.0
    return out


@pytest.mark.exact
@pytest.mark.parametrize("backend", ["fast", "filterpy"])
def test_a_state_with_the_slots_in_order_continues_as_the_turned_ring(backend):
    lag, cut, end = 20, 1234, 1800
    tr = _trial()
    est = IndentEstimator(method="dual", lag_samples=lag, backend=backend)
    _run(est, tr, 0, cut)
    assert est.state_[L.INDENT_HEAD] != 0.0  # the ring has turned: the two states differ
    old = IndentEstimator.from_state(est.to_state(), method="dual", lag_samples=lag, backend=backend)
    old.state_ = _in_order(est.state_, lag)
    assert not np.array_equal(old.state_, est.state_)
    assert _run(old, tr, cut, end) == _run(est, tr, cut, end)
    np.testing.assert_array_equal(_in_order(old.state_, lag), _in_order(est.state_, lag))


@pytest.mark.exact
def test_the_unrolled_updates_are_the_loop_bit_for_bit():
    from streamosr_haptics.operators.estimators import fast

    rng = np.random.default_rng(3)
    for trial in range(200):
        s = rng.normal(size=L.INDENT_SIZE) * 10.0 ** rng.integers(-12, 4, L.INDENT_SIZE)
        if trial % 10 == 0:  # signed zeros and a non-finite value
            s[rng.integers(0, L.INDENT_SIZE, 4)] = -0.0
            s[rng.integers(0, L.INDENT_SIZE)] = np.inf
        h = rng.normal(size=3)
        h[rng.integers(0, 3)] = rng.choice([0.0, -0.0, 1.0])
        z, r = float(rng.normal()), float(rng.uniform(1e-9, 1.0))
        a, b = s.copy(), s.copy()
        fast._update_into(a, L.INDENT_TH, L.INDENT_PTH, 3, h, z, r, np.empty(24))
        fast._theta_update(b, h[0], h[1], h[2], z, r)
        assert a.tobytes() == b.tobytes()
        a, b = s.copy(), s.copy()
        fast._update_into(a, L.X0, L.P00, 2, h[:2].copy(), z, r, np.empty(12))
        fast._state_update(b, h[0], h[1], z, r)
        assert a.tobytes() == b.tobytes()
