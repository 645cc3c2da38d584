"""``--foxglove [HOST:PORT]``: the live view of ``streamosr live`` (and ``replay``) in Foxglove.

The command opens one Foxglove WebSocket server (:mod:`streamosr.io.foxglove.server`;
loopback, port 8765 unless told otherwise, 0 = any free port) before anything
else, so a port in use is a one-line error naming the option, and each robot's
pipeline gets a ``foxglove-sink`` step sharing it: every topic under
``/<robot>``, with the fixed schemas of
:data:`streamosr_haptics.operators.results_schemas.LIVE_VIEW_SCHEMAS`. The
layout ``docs/foxglove/streamosr-layout.json`` plots them (docs/LIVE.md).

>>> view_settings("arm-1", ("127.0.0.1", 0))["prefix"]
'/arm-1'
>>> view_option("127.0.0.1:0")
('127.0.0.1', 0)
>>> view_option("nohost")
Traceback (most recent call last):
...
streamosr.errors.UserError: --foxglove must be HOST:PORT (e.g. 127.0.0.1:8765, port 0 = any free port); got 'nohost'
"""

from __future__ import annotations

import argparse
from typing import Any

from streamosr.errors import UserError
from streamosr.io.foxglove.server import (
    DEFAULT_HOST,
    DEFAULT_PORT,
    FoxgloveServer,
    parse_hostport,
    serve,
)
from streamosr.pipeline import Pipeline

__all__ = ["DEFAULT_VIEW", "add_view", "add_view_option", "open_view", "view_option", "view_settings"]

DEFAULT_VIEW = f"{DEFAULT_HOST}:{DEFAULT_PORT}"
_SCHEMAS = "streamosr_haptics.operators.results_schemas:LIVE_VIEW_SCHEMAS"
_ENCODERS = "streamosr_haptics.operators.results_schemas:LIVE_VIEW_ENCODERS"


def add_view_option(p: argparse.ArgumentParser, what: str = "each robot's signals and results") -> None:
    p.add_argument("--foxglove", nargs="?", const=DEFAULT_VIEW, default=None, metavar="HOST:PORT",
                   help=f"serve {what} to Foxglove / Lichtblick over WebSocket (default {DEFAULT_VIEW}; "
                   "port 0: any free port; layout docs/foxglove/streamosr-layout.json)")


def view_option(text: str | None) -> tuple[str, int] | None:
    """``--foxglove``'s value as ``(host, port)`` (None when not given); one-line error otherwise."""
    return None if text is None else parse_hostport(text, "--foxglove")


def open_view(address: tuple[str, int]) -> FoxgloveServer:
    """The command's server (release it at the end); :class:`UserError` naming ``--foxglove``."""
    try:
        return serve(*address)
    except UserError as exc:
        raise UserError(f"--foxglove {address[0]}:{address[1]}: {exc}") from None


def view_settings(robot: str, address: tuple[str, int]) -> dict[str, Any]:
    """The ``foxglove-sink`` settings of one robot's pipeline (``address``: the bound one)."""
    return {"host": address[0], "port": address[1], "prefix": f"/{robot}" if robot else "",
            "schemas": _SCHEMAS, "encoders": _ENCODERS}  # the encoder decimates the signals to 100 Hz


def add_view(p: Pipeline, robot: str, address: tuple[str, int], producers: list[str], source: str) -> None:
    """Add the view to ``p``: a ``foxglove-sink`` step ``foxglove`` over the results' ``producers``
    and, through a ``topic-filter`` step ``foxglove-samples``, the decoder's sample batches (the
    steps feeding the producers; never the source's raw records). A failing view message is
    skipped and counted (``on_error = "skip"``): the view never stops a robot's pipeline."""
    feeding = list(dict.fromkeys(i for name in producers if name in p.steps for i in p.steps[name].inputs
                                 if i != source and i not in producers and i in p.steps))
    inputs = list(producers)
    if feeding:
        p.add("foxglove-samples", "topic-filter", inputs=feeding, topics=["/trial/samples"])
        inputs.insert(0, "foxglove-samples")
    p.add("foxglove", "foxglove-sink", inputs=inputs, on_error="skip", **view_settings(robot, address))
