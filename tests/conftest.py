"""Suite-wide hooks."""

from __future__ import annotations

import os
import sys
import threading
from pathlib import Path

import pytest

_HERE = Path(__file__).resolve().parent

#: One BLAS / OpenMP thread per test process unless the caller chose (``make test-kernels`` sets
#: ``OPENBLAS_NUM_THREADS`` itself): xdist already runs a process per core, and a scikit-learn
#: K-means whose OpenMP threads spin beside the other process's took 100 s instead of 2 s here.
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_CHOSEN = any(v in os.environ for v in _THREAD_VARS)
if not _CHOSEN:
    for _v in _THREAD_VARS:
        os.environ[_v] = "1"  # subprocesses (the CLI tests) inherit it
#: tests that run a live zenoh session in real time (robots, routers, worker processes): under
#: ``pytest -n 2`` they all go to one xdist worker, one after another, so two live sessions never
#: share the two cores and their bounded waits see the timing they were written for
_LIVE = ("live",)
_LIVE_FILES = ("test_rmw_zenoh_live.py",)
#: the slow tier beside the live tests (``make test-all``; tests/test_documents.py marks its fresh-clone
#: tests itself): a wheel built and installed into a
#: fresh virtual environment
_SLOW_FILES = ("test_install.py",)


def pytest_collection_modifyitems(config, items) -> None:
    """Markers by place (README, "Tests"): ``live`` for the real-time zenoh tests (one xdist
    worker runs them, one after another), ``slow`` for them and the install tests. ``make test``
    deselects both; ``make test-all`` runs everything."""
    for item in items:
        path = Path(str(item.path)).resolve()
        try:
            rel = path.relative_to(_HERE)
        except ValueError:
            continue
        if rel.parts[0] in _LIVE or rel.name in _LIVE_FILES:
            item.add_marker(pytest.mark.xdist_group("live"))
            item.add_marker(pytest.mark.live)
        if rel.name in _SLOW_FILES:
            item.add_marker(pytest.mark.slow)


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    """With ``STREAMOSR_NO_SKIPS=1`` (``.ci/run`` sets it) a skipped test fails the run: on CI
    every test runs, none is skipped silently."""
    skipped = terminalreporter.stats.get("skipped", [])
    if os.environ.get("STREAMOSR_NO_SKIPS") == "1" and skipped:
        names = ", ".join(sorted({r.nodeid for r in skipped}))[:2000]
        terminalreporter.write_line(f"conftest: {len(skipped)} test(s) skipped, and "
                                    f"STREAMOSR_NO_SKIPS=1 says none may be: {names}", red=True)
        session = config._streamosr_session
        if session.exitstatus == pytest.ExitCode.OK:
            session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_sessionstart(session) -> None:
    session.config._streamosr_session = session


@pytest.fixture(scope="session", autouse=True)
def _one_thread_per_process():
    """The same limit for libraries this process loaded before this file set the variables."""
    if _CHOSEN:
        yield
        return
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        yield


@pytest.fixture(scope="session", autouse=True)
def _compiled_kernels() -> None:
    """The estimators' numba kernels compiled once, into numba's cache on disk, before the first
    test: the live workers that tests start as subprocesses then load them (0.4 s) instead of
    each compiling them (10-20 s on a fresh clone, more beside the other test process), which
    the tests' bounded waits (a robot's ``--wait-s 30``) do not allow for."""
    from streamosr_haptics.operators.estimators.fast import warm_up

    warm_up()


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
