"""Subscribers of several keys see one publisher's samples in the order it put them.

zenoh delivers one link's samples in order, but zenoh-python runs each subscriber's Python
callback in a thread of its own by default, so callbacks of different keys interleave in any
order. The recogniser service merges feature rows and progress marks (trial ends) of each
worker and needs their order; :func:`streamosr.io.zenoh.config.in_arrival_order` keeps it.
"""

from __future__ import annotations

import threading
import time

import zenoh

from streamosr.io.zenoh.config import in_arrival_order, open_session

from .conftest import wait_for

KEYS = ("order/features", "order/trial/end", "order/decisions")


def _received(router: list[str], n: int) -> list[int]:
    pub_s = open_session(mode="client", connect=router, listen=[])
    sub_s = open_session(mode="client", connect=router, listen=[])
    got: list[int] = []
    lock = threading.Lock()

    def on(sample: zenoh.Sample) -> None:
        with lock:
            got.append(int(sample.payload.to_bytes()))

    subs = [sub_s.declare_subscriber(k, in_arrival_order(on)) for k in KEYS]
    pubs = [pub_s.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK,
                                    reliability=zenoh.Reliability.RELIABLE) for k in KEYS]
    try:
        assert wait_for(lambda: all(p.matching_status.matching for p in pubs), timeout_s=10)
        for i in range(n):
            pubs[i % len(pubs)].put(str(i).encode())
            if i % 1000 == 999:
                time.sleep(0.001)  # let batches of several keys interleave on the wire
        assert wait_for(lambda: len(got) >= n, timeout_s=30)
    finally:
        for e in subs + pubs:
            e.undeclare()
        pub_s.close()
        sub_s.close()
    return got


def test_callbacks_of_several_keys_run_in_the_order_the_samples_were_put(router):
    got = _received(router, 20_000)
    assert len(got) == 20_000
    inversions = [(a, b) for a, b in zip(got, got[1:]) if b < a]
    assert not inversions, f"{len(inversions)} samples reached their callback before an earlier one: {inversions[:5]}"
    assert got == list(range(20_000))
