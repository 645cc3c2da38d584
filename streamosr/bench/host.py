"""Run a ``streamosr`` command at the host settings a benchmark measures it under.

``python -m streamosr.bench.host [--nice N] [--cpu-latency-us N|off] -- COMMAND ARGS...`` sets
this process's nice value (every thread, :mod:`.priority`) and holds a CPU wake-up latency
request (:mod:`.cpu_latency`), then runs ``streamosr COMMAND ARGS...`` in this process, so that
every thread the command starts inherits the nice value and the request lasts until it exits.
``streamosr bench live`` starts its workers this way. A deployed worker gets the same settings
from its host instead (systemd ``Nice=``, a tuned profile: docs/howto/deploy-workers.md).

>>> main(["--nice", "40", "--", "--version"])
2
"""

from __future__ import annotations

import argparse
import sys

from streamosr.bench.cpu_latency import add_cpu_latency_option, apply_cpu_latency
from streamosr.bench.priority import add_nice_option, apply_nice
from streamosr.errors import UserError

__all__ = ["host_args", "main", "setting_args"]


def setting_args(nice: int | None = None, cpu_latency_us: int | None = None) -> list[str]:
    """The options that give a process ``nice`` and ``cpu_latency_us`` (either None: left as it is).

    >>> setting_args(-10, None)
    ['--nice', '-10']
    """
    return [*(["--nice", str(nice)] if nice is not None else []),
            *(["--cpu-latency-us", str(cpu_latency_us)] if cpu_latency_us is not None else [])]


def host_args(nice: int | None = None, cpu_latency_us: int | None = None) -> list[str]:
    """The command line of this module that runs a command at ``nice`` with ``cpu_latency_us``,
    up to the ``--`` before the command.

    >>> host_args(-10, 0)[-5:]
    ['--nice', '-10', '--cpu-latency-us', '0', '--']
    """
    return [sys.executable, "-m", "streamosr.bench.host", *setting_args(nice, cpu_latency_us), "--"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m streamosr.bench.host",
                                description="run a streamosr command at a nice value and CPU wake-up latency")
    add_nice_option(p, "the command")
    add_cpu_latency_option(p, "the command")
    p.add_argument("command", nargs=argparse.REMAINDER, help="-- then the streamosr command and its arguments")
    args = p.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    try:
        apply_nice(args)  # first: every thread started from here on inherits it
        apply_cpu_latency(args)  # held until the command exits
    except UserError as exc:
        print(f"streamosr: error: {exc}", file=sys.stderr)
        return exc.exit_code
    from streamosr.cli import (
        main as cli_main,  # deferred: the command's own start-up comes after the settings
    )

    return cli_main(command)


if __name__ == "__main__":
    sys.exit(main())
