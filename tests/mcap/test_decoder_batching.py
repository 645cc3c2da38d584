"""Samples belong to a trial by their own stamps, never by the batch they came in.

The robot streams between trials (tests/mcap/streaming.py), so sensor batches
straddle start and end events; the features and every trial's samples must not
depend on how the stream was cut into batches (nor on the runner's chunks).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from streamosr.operator import collect
from streamosr.registry import resolve
from streamosr.state import dumps_state, loads_state
from streamosr_haptics.operators.messages import TOPIC

from . import streaming

_SETTINGS = settings(derandomize=True, max_examples=12, deadline=None, database=None)


@functools.lru_cache(maxsize=1)
def _stream() -> streaming.Stream:
    return streaming.stream(objects=2)


def _run(msgs, chunk: int = 256, cut: int | None = None):
    """decoder -> tap/indent/slide estimators -> steady state: (feature rows, trial ends, samples, decoder).

    With ``cut``, the decoder is snapshotted after that many messages and a new one
    restored from the state goes on."""
    dec = resolve("sensor-decoder")()
    out: list = []
    bounds = sorted({0, len(msgs), *range(0, len(msgs), chunk), *([] if cut is None else [cut])})
    for a, b in zip(bounds, bounds[1:]):
        if a == cut:
            fresh = resolve("sensor-decoder")()
            fresh.restore(loads_state(dumps_state(dec.snapshot())))
            dec = fresh
        dec.process_batch(msgs[a:b], out.append)
    dec.flush(out.append)
    est: list = []
    for name in ("tap-estimator", "indent-estimator", "slide-estimator"):
        est += collect(resolve(name)(), out)
    est.sort(key=lambda m: m.log_time)  # stable: as the runner merges the three steps
    rows = [m.payload for m in collect(resolve("steady-state")(), est) if m.topic == TOPIC["features"]]
    ends = {m.payload.trial.trial_id: m.payload for m in out if m.topic == TOPIC["end"]}
    stamps: dict[str, list] = {}
    for m in out:
        if m.topic == TOPIC["samples"]:
            stamps.setdefault(m.payload.trial.trial_id, []).append(m.payload.t_ns)
    return rows, ends, {k: np.concatenate(v) for k, v in stamps.items()}, dec


def _key(rows):
    return [(r.session, r.object, r.repetition, r.x.tolist(), r.valid, r.reason) for r in rows]


@functools.lru_cache(maxsize=1)
def _reference():
    return _key(_run(streaming.messages(_stream(), [500]))[0])


def _check(sizes: list[int], chunk: int = 256, cut: float | None = None) -> None:
    s = _stream()
    msgs = streaming.messages(s, sizes)
    rows, ends, stamps, dec = _run(msgs, chunk, None if cut is None else int(cut * len(msgs)))
    assert _key(rows) == _reference()  # exactly the same features
    assert sorted(ends) == sorted(s.trials)
    for tid, e in ends.items():
        want = streaming.inside(s, tid)
        assert e.valid, (sizes, tid, e.reasons)
        assert e.n_samples == len(want)  # start <= stamp <= end, whatever the batching
        np.testing.assert_array_equal(stamps[tid], want)
    assert dec.stats()["samples_outside_trials"] == len(s.t) - sum(len(streaming.inside(s, t)) for t in s.trials)


def test_the_stream_straddles_every_start_event():
    """Sanity of the test data: at 500 samples per batch some batch begins before a start
    event and ends after it, and the robot streams outside the trials."""
    s = _stream()
    cuts = s.t[::500]
    for start, end in s.trials.values():
        assert start - s.t[0] > 0 and s.t[-1] - end > 0
    assert sum(bool(((cuts < start) & (cuts + 499 * streaming.PERIOD > start)).any())
               for start, _ in s.trials.values()) >= 3
    ref = _reference()  # the sponge's row valid; the wooden block's short indentation may not
    # converge (the row then says so): either way every batching must give the same row and reason
    assert len(ref) == 2 and ref[0][4] and all(r[4] or r[5].startswith("indent: viscosity unconverged") for r in ref)


# exact: the estimators' numba kernels are scalar loops in a fixed order, whatever the batching or the restore point
@pytest.mark.exact
def test_features_do_not_depend_on_the_batch_size():
    for n in (1, 7, 100, 500):
        _check([n])


@_SETTINGS
@given(sizes=st.lists(st.integers(1, 700), min_size=1, max_size=25),
       chunk=st.sampled_from([1, 3, 64, 256, 10_000]),
       cut=st.none() | st.floats(0.0, 1.0))
def test_features_do_not_depend_on_random_batch_splits(sizes, chunk, cut):
    """Random batch sizes, runner chunks, and a snapshot/restore of the decoder anywhere."""
    _check(sizes, chunk, cut)
