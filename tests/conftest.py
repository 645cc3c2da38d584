"""Suite-wide hooks."""

from __future__ import annotations

import os
import sys
import threading


def pytest_sessionfinish(session, exitstatus) -> None:
    session.config._streamosr_exitstatus = int(exitstatus)


def pytest_unconfigure(config) -> None:
    """A test that fails before it closes a zenoh session leaves zenoh's callback threads
    (non-daemon ``pyo3-closure`` threads) behind, and the interpreter would wait for them at exit
    forever: a failing run must end with its failure, not hang. After the report, exit with the
    session's status when such threads are left."""
    status = getattr(config, "_streamosr_exitstatus", None)
    stuck = [t for t in threading.enumerate()
             if t is not threading.main_thread() and not t.daemon and t.is_alive()]
    if status is not None and stuck:
        print(f"\nconftest: {len(stuck)} non-daemon thread(s) left ({', '.join(sorted({t.name for t in stuck}))[:200]}); "
              f"exiting with the session's status {status}", file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
