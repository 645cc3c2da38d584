"""``python -m streamosr`` runs the CLI."""

from streamosr.cli import console

console()
