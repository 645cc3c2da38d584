"""Register the haptic commands with the ``streamosr`` CLI.

Each command lives in its own module exposing ``add_parser(sub)``; this module
only lists them, so a broken command shows as a warning, not a dead CLI.
"""

from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ["COMMANDS", "module_name", "register"]

#: module names under ``workflows`` that provide ``add_parser(subparsers)``
COMMANDS: list[str] = [
    "convert",
    "decisions",
    "estimate",
    "evaluate",
    "experiment",
    "replay",
    "inspect",
    "label",
    "live", "monitor", "recogniser_service", "router", "sim_robot",
    "simulate",
    "split",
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
