"""Scheduling priority of this process: ``--nice`` of what a benchmark launches (:mod:`.host`).

A live worker shares its host's cores with other work (on a test bench: the simulated robots and
the router). Its latency then depends on how soon it gets a core back each time it wakes up, and
a lower nice value puts it ahead of the rest (docs/LIVE.md, "A worker with scheduling priority").
Lowering a nice value (raising the priority) needs root, ``CAP_SYS_NICE`` or an ``RLIMIT_NICE``
that allows it (``ulimit -e``); raising it is always allowed.

Linux keeps a nice value per thread, and a thread inherits its creator's: :func:`set_nice` sets
every thread the process already has (numpy's BLAS threads start at import) so that the threads
started later (zenoh's, the dispatcher) inherit it.

>>> current_nice() == set_nice(current_nice())
True
>>> set_nice(25)
Traceback (most recent call last):
...
streamosr.errors.UserError: --nice 25: expected a nice value from -20 (highest priority) to 19 (lowest)
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

from streamosr.errors import UserError

__all__ = ["NICE_RANGE", "add_nice_option", "apply_nice", "check_nice", "current_nice", "may_set_nice", "refused",
           "set_nice"]

#: the nice values Linux and the BSDs accept
NICE_RANGE = (-20, 19)


def current_nice() -> int:
    """The calling thread's nice value."""
    return os.getpriority(os.PRIO_PROCESS, 0)


def _threads() -> list[int]:
    """The thread ids of this process (``0``, the calling thread, where /proc is not there)."""
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


def check_nice(value: int, option: str = "--nice") -> int:
    """``value`` if it is a nice value; else a :class:`~streamosr.errors.UserError` naming ``option``.

    >>> check_nice(-10)
    -10
    """
    lo, hi = NICE_RANGE
    if not lo <= int(value) <= hi:
        raise UserError(f"{option} {value}: expected a nice value from {lo} (highest priority) to {hi} (lowest)")
    return int(value)


def set_nice(value: int, option: str = "--nice") -> int:
    """Give every thread of this process the nice ``value``; the calling thread's value before.

    Raises :class:`~streamosr.errors.UserError` (naming ``option``) for a value out of range or one
    this user may not set."""
    value = check_nice(value, option)
    before = current_nice()
    for tid in _threads():
        try:
            os.setpriority(os.PRIO_PROCESS, tid, int(value))
        except ProcessLookupError:
            continue  # a thread that ended meanwhile
        except PermissionError:
            raise refused(value, option) from None
    return before


def refused(value: int, option: str = "--nice") -> UserError:
    """The error for a nice ``value`` this user may not set (``option`` names where it came from)."""
    return UserError(
        f"{option} {value}: this user may not raise its scheduling priority above nice {current_nice()} "
        "(needs root, CAP_SYS_NICE or an RLIMIT_NICE that allows it: `ulimit -e`); "
        "leave out the option or grant it")


def may_set_nice(value: int) -> bool:
    """Whether a new process of this user may set nice ``value`` (tried in a child process).

    >>> may_set_nice(current_nice())
    True
    """
    if int(value) >= current_nice():
        return True
    code = f"import os; os.setpriority(os.PRIO_PROCESS, 0, {int(value)})"
    try:
        return subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=30).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


def add_nice_option(parser: argparse.ArgumentParser, what: str) -> None:
    """The ``--nice N`` option of a launcher (:mod:`.host`); ``what`` names what runs at it.

    >>> p = argparse.ArgumentParser()
    >>> add_nice_option(p, "the router")
    >>> p.parse_args(["--nice", "-10"]).nice
    -10
    """
    parser.add_argument(
        "--nice", type=int, default=None, metavar="N",
        help=f"run {what} at this nice value, -20 (highest priority) to 19; below the current one needs "
        "root or CAP_SYS_NICE. On a host shared with other work, -10 keeps the latency down "
        "(docs/LIVE.md, \"A worker with scheduling priority\")")


def apply_nice(args: argparse.Namespace) -> int:
    """Set ``args.nice`` (from :func:`add_nice_option`) if given, before any thread starts; the
    nice value the process then runs at."""
    if getattr(args, "nice", None) is not None:
        set_nice(args.nice)
    return current_nice()
