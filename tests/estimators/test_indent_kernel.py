"""The indentation kernel's smoother ring: the same bytes as before it, and states written before it.

The fixed-lag smoother keeps its slots in a ring (``layout.INDENT_HEAD``), each field contiguous
over the ring (``layout.lag_view``), so a time update turns the ring instead of moving every slot
and a pass over the slots runs on vectors. That is a rearrangement only: the running estimates
are the bytes the kernel gave when it moved the slots one by one (the digest below was taken from
that kernel, on this input), and a state written then (layout 1: head 0, the slots one after
another) is converted on loading and continues as it did.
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
#: on each of ``OBJECTS``'s trials cut at ``CUTS``, for each of ``SETTINGS`` in order (three
#: objects: on one, some reassociations of the smoother's products happen to round the same)
BEFORE_THE_RING = "f6621d6838ab369976f73e70ce27c6c191e4f0778d3a890383027145a1d232cf"
OBJECTS = [(7, 1500.0, 12.0), (8, 300.0, 2.0), (9, 12000.0, 30.0)]  # seed, stiffness, viscosity
CUTS = (700, 2100, 2101, 3999)


def _trial(seed: int = 7, stiffness: float = 1500.0, viscosity: float = 12.0) -> dict:
    return indent_trial(np.random.default_rng(seed), stiffness=stiffness, viscosity=viscosity, duration=5.0)


def _run(est: IndentEstimator, tr: dict, a: int, b: int) -> bytes:
    out = est.update(*(tr[k][a:b] for k in CHANNELS))
    return b"".join(out.values[k].tobytes() + out.variances[k].tobytes() for k in ("stiffness", "viscosity"))


@pytest.mark.exact
def test_running_estimates_are_the_bytes_of_the_kernel_before_the_ring():
    h = hashlib.sha256()
    for obj in OBJECTS:
        for method, lag in SETTINGS:
            tr, est = _trial(*obj), IndentEstimator(method=method, lag_samples=lag)
            bounds = [0, *CUTS, len(tr["t_ns"])]
            for a, b in zip(bounds[:-1], bounds[1:]):
                h.update(_run(est, tr, a, b))
    assert h.hexdigest() == BEFORE_THE_RING


def _as_written_before(s: np.ndarray, lag: int) -> np.ndarray:
    """``s`` as the kernel before the ring kept it (layout 1): slot j at ``INDENT_LAG + j
    LAG_STRIDE``, its fields one after another, head 0."""
    out = s.copy()
    v = L.lag_view(s, lag)
    head = int(s[L.INDENT_HEAD])
    for j in range(lag + 1):
        o = L.INDENT_LAG + j * L.LAG_STRIDE
        out[o : o + L.LAG_STRIDE] = v[:, (head + j) % (lag + 1)]
    out[L.INDENT_HEAD] = 0.0
    return out


def _slots_in_order(s: np.ndarray, lag: int) -> np.ndarray:
    v = L.lag_view(s, lag)
    head = int(s[L.INDENT_HEAD])
    return np.concatenate([s[: L.INDENT_HEAD], *(v[:, (head + j) % (lag + 1)] for j in range(lag + 1))])


@pytest.mark.exact
@pytest.mark.parametrize("backend", ["fast", "filterpy"])
def test_a_state_written_before_the_ring_continues_as_the_current_one(backend):
    lag, cut, end = 20, 1234, 1800
    tr = _trial()
    est = IndentEstimator(method="dual", lag_samples=lag, backend=backend)
    _run(est, tr, 0, cut)
    assert est.state_[L.INDENT_HEAD] != 0.0  # the ring has turned: the two layouts differ
    state = est.to_state()
    assert state["layout"] == L.LAYOUT == 2
    written = {k: v for k, v in state.items() if k != "layout"}  # a checkpoint from before
    written["state"] = _as_written_before(est.state_, lag)
    old = IndentEstimator.from_state(written, method="dual", lag_samples=lag, backend=backend)
    assert not np.array_equal(old.state_, est.state_)
    np.testing.assert_array_equal(_slots_in_order(old.state_, lag), _slots_in_order(est.state_, lag))
    assert _run(old, tr, cut, end) == _run(est, tr, cut, end)
    np.testing.assert_array_equal(_slots_in_order(old.state_, lag), _slots_in_order(est.state_, lag))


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
