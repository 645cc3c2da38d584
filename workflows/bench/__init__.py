"""Benchmarks registered with ``streamosr bench`` (loaded lazily).

Each value is a ``module:function`` path; the function takes the parsed
argparse namespace (``samples``, ``batch``, ``repeats``, ``quick``, ``json``)
and returns a dict of figures, always including a baseline measured in the
same run and the ratio to it.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable
from typing import Any

__all__ = ["BENCHMARKS"]

_PATHS: dict[str, str] = {
    # name: "module:function"
    "baselines": "streamosr_haptics.operators.baselines.bench:bench",
    "dataset": "streamosr_haptics.workflows.bench.dataset:bench",
    "estimators": "streamosr_haptics.workflows.bench.estimators:bench",
    "live": "streamosr_haptics.workflows.bench.live:bench_live",
    "recogniser": "streamosr_haptics.operators.recogniser.bench:bench",
    "ros2": "streamosr_haptics.workflows.bench.ros2:bench",
    "source": "streamosr_haptics.workflows.bench.source:bench_source",
    "simulate": "streamosr_haptics.simulator.bench:run",
}


def _lazy(path: str) -> Callable[[argparse.Namespace], dict[str, Any]]:
    def run(args: argparse.Namespace) -> dict[str, Any]:
        module, _, attr = path.partition(":")
        return getattr(importlib.import_module(module), attr)(args)

    return run


BENCHMARKS: dict[str, Callable[[argparse.Namespace], dict[str, Any]]] = {k: _lazy(v) for k, v in _PATHS.items()}
