"""Fixtures for the live (zenoh) tests: a zenoh router on 127.0.0.1, an ephemeral port."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import pytest


@pytest.fixture(scope="module")
def router() -> Iterator[list[str]]:
    """A zenoh router in this process, listening on loopback; yields its endpoints."""
    from streamosr.io.zenoh.config import listening_locators, open_session

    session = open_session(mode="router", listen=["tcp/127.0.0.1:0"], adminspace=True)
    try:
        yield listening_locators(session)
    finally:
        session.close()


def wait_for(cond: Callable[[], bool], timeout_s: float = 10.0, step_s: float = 0.02) -> bool:
    """Poll ``cond`` until it holds or ``timeout_s`` passes (a bounded loop)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(step_s)
    return cond()
