"""A CPU wake-up latency request (Linux PM QoS): ``--cpu-latency-us`` of what a benchmark launches.

An idle CPU goes into the deepest idle state whose exit latency every open PM QoS request
allows. On a virtual machine the deeper state is a halt: the vCPU gives its host CPU back, and when
an interrupt (a packet, a timer) wakes it the host has to schedule it again. On a busy host that
takes milliseconds, and the guest counts the wait as stolen time (``/proc/stat``'s steal). A
worker woken 2000 times a second by its robots' batches waits each time. A request of 0 µs keeps
the idle CPUs polling instead, so a wake-up is the guest's own business (docs/LIVE.md, "Waking
up"). On bare metal it keeps the CPUs out of deep C-states, for the same reason.

The request is the one ``cyclictest`` and tuned's ``latency-performance`` profile make: a 32-bit
value written to ``/dev/cpu_dma_latency``, held as long as the file stays open, for every CPU
of the machine, and released when the process ends. A polling CPU is always busy for its host
(and draws power on bare metal): it is a setting for a dedicated worker host, not a default.
Opening the file needs root (it is ``crw-------``).

>>> import tempfile, os
>>> path = os.path.join(tempfile.mkdtemp(), "cpu_dma_latency")
>>> open(path, "wb").close()
>>> req = CpuLatencyRequest(0, path=path)
>>> open(path, "rb").read()
b'\\x00\\x00\\x00\\x00'
>>> req.us, req.held
(0, True)
>>> req.close(); req.held
False
>>> CpuLatencyRequest(-1, path=path)
Traceback (most recent call last):
...
streamosr.errors.UserError: --cpu-latency-us -1: expected a wake-up latency in microseconds, 0 (poll, never halt) or more
"""

from __future__ import annotations

import argparse
import os
import struct

from streamosr.errors import UserError

__all__ = ["PM_QOS_PATH", "CpuLatencyRequest", "add_cpu_latency_option", "apply_cpu_latency", "held_us", "may_request",
           "parse_cpu_latency"]

#: the PM QoS interface for the CPUs' wake-up latency (Documentation/power/pm_qos_interface.rst)
PM_QOS_PATH = "/dev/cpu_dma_latency"

_HELD: list[CpuLatencyRequest] = []  # the requests of this process's options: open until it exits


class CpuLatencyRequest:
    """A PM QoS request that no CPU take longer than ``us`` microseconds to wake up, held until
    :meth:`close` (or the process's end).

    Raises :class:`~streamosr.errors.UserError` naming ``option`` for a negative value, a kernel
    without the interface, or a user who may not open it."""

    def __init__(self, us: int, *, path: str = PM_QOS_PATH, option: str = "--cpu-latency-us") -> None:
        if int(us) < 0 or int(us) > 0x7FFFFFFF:
            raise UserError(f"{option} {us}: expected a wake-up latency in microseconds, 0 (poll, never halt) or more")
        self.us = int(us)
        self.path = path
        try:
            self._fd: int | None = os.open(path, os.O_WRONLY)
        except FileNotFoundError:
            raise UserError(f"{option} {us}: {path} is not there (a kernel without PM QoS, or not Linux); "
                            "leave out the option") from None
        except PermissionError:
            raise UserError(f"{option} {us}: this user may not open {path} (needs root); "
                            "leave out the option or run as root") from None
        try:
            os.write(self._fd, struct.pack("=i", self.us))
        except OSError as exc:
            os.close(self._fd)
            self._fd = None
            raise UserError(f"{option} {us}: {path} refused the request: {exc.strerror or exc}") from None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def close(self) -> None:
        """Release the request (the kernel drops it when the file closes)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> CpuLatencyRequest:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def parse_cpu_latency(value: str) -> int | None:
    """An option's value: microseconds (0 or more), or ``off`` for no request (argparse ``type``).

    >>> parse_cpu_latency("0"), parse_cpu_latency("off")
    (0, None)
    >>> parse_cpu_latency("fast")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: expected microseconds (0 or more) or 'off', got 'fast'
    """
    if str(value).strip().lower() == "off":
        return None
    try:
        us = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected microseconds (0 or more) or 'off', got {value!r}") from None
    if us < 0:
        raise argparse.ArgumentTypeError(f"expected microseconds (0 or more) or 'off', got {value!r}")
    return us


def may_request(path: str = PM_QOS_PATH) -> bool:
    """Whether this process may make a request (the file is there and it may write it).

    >>> may_request("/nonexistent/cpu_dma_latency")
    False
    """
    return os.path.exists(path) and os.access(path, os.W_OK)


def held_us() -> int | None:
    """The strictest request this process's option holds (µs), or None.

    >>> held_us() is None or held_us() >= 0
    True
    """
    us = [r.us for r in _HELD if r.held]
    return min(us) if us else None


def add_cpu_latency_option(parser: argparse.ArgumentParser, what: str) -> None:
    """The ``--cpu-latency-us N`` option of a launcher (:mod:`.host`); ``what`` names what it serves.

    >>> p = argparse.ArgumentParser()
    >>> add_cpu_latency_option(p, "the worker")
    >>> p.parse_args(["--cpu-latency-us", "0"]).cpu_latency_us
    0
    """
    parser.add_argument(
        "--cpu-latency-us", type=parse_cpu_latency, default=None, metavar="N",
        help=f"while {what} runs, ask Linux (PM QoS, {PM_QOS_PATH}; needs root) that no CPU take longer than N "
        "microseconds to wake up: 0 keeps idle CPUs polling instead of halting, which on a virtual machine "
        "spares every wake-up the host's scheduling delay. For a dedicated worker host "
        "(docs/LIVE.md, \"Waking up\")")


def apply_cpu_latency(args: argparse.Namespace) -> int | None:
    """Make and hold the request of ``args.cpu_latency_us`` (from :func:`add_cpu_latency_option`)
    if given, for the rest of the process; the latency requested, or None."""
    us = getattr(args, "cpu_latency_us", None)
    if us is None:
        return None
    _HELD.append(CpuLatencyRequest(us, path=PM_QOS_PATH))
    return int(us)
