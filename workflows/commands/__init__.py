"""Register the haptic commands with the ``streamosr`` CLI.

Each command lives in its own module exposing ``add_parser(sub)``; this module
only lists them, so a broken command shows as a warning, not a dead CLI.
"""

from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ["COMMANDS", "module_name", "register"]

#: modules under ``workflows`` that provide ``add_parser(subparsers)``: the commands on
#: recordings and feature tables here (``commands/``), the live ones in ``live/`` and ``service/``
COMMANDS: list[str] = [
    "commands.convert",
    "commands.decisions",
    "commands.estimate",
    "commands.evaluate",
    "commands.experiment",
    "commands.replay",
    "commands.inspect",
    "commands.label",
    "live.command", "commands.monitor", "service.command", "live.router", "live.sim_robot",
    "commands.simulate",
    "commands.split",
]


def module_name(name: str) -> str:
    """The module of command module ``name`` of :data:`COMMANDS`."""
    return f"streamosr_haptics.workflows.{name}"


def register(sub: argparse._SubParsersAction) -> None:
    for name in COMMANDS:
        try:
            mod = importlib.import_module(module_name(name))
        except Exception as exc:  # keep the rest of the CLI usable
            print(f"streamosr: warning: command module {module_name(name)} failed to load: "
                  f"{type(exc).__name__}: {exc}", file=sys.stderr)
            continue
        mod.add_parser(sub)
