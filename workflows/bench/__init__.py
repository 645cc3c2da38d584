"""Benchmarks registered with ``streamosr bench`` (loaded lazily).

Each value is a ``module:function`` path; the function takes the parsed
argparse namespace (``samples``, ``batch``, ``repeats``, ``runs``, ``quick``, ``ros2``, ``json``)
and returns a dict of figures, always including a baseline measured in the
same run and the ratio to it. ``--ros2`` runs a benchmark's ROS 2 variant
(:data:`_ROS2_PATHS`) instead.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable
from typing import Any

from streamosr.errors import UserError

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


#: the benchmarks that take ``--runs`` (independent runs, every one reported)
_RUNS: frozenset[str] = frozenset({"live"})

#: the ROS 2 variants (``--ros2``)
_ROS2_PATHS: dict[str, str] = {
    "live": "streamosr_haptics.workflows.bench.live_ros2:bench_live_ros2",
}


def _lazy(name: str) -> Callable[[argparse.Namespace], dict[str, Any]]:
    def run(args: argparse.Namespace) -> dict[str, Any]:
        path = _PATHS[name]
        if getattr(args, "ros2", False):
            if name not in _ROS2_PATHS:
                raise UserError(f"bench {name} --ros2: {name} has no ROS 2 variant "
                                f"(those that have: {', '.join(sorted(_ROS2_PATHS))})")
            path = _ROS2_PATHS[name]
        if getattr(args, "runs", None) is not None and (name not in _RUNS or getattr(args, "ros2", False)):
            raise UserError(f"bench {name}{' --ros2' if getattr(args, 'ros2', False) else ''} --runs: "
                            f"only {', '.join(sorted(_RUNS))} (not --ros2) reports every run; "
                            "the others report the best of --repeats")
        module, _, attr = path.partition(":")
        return getattr(importlib.import_module(module), attr)(args)

    return run


BENCHMARKS: dict[str, Callable[[argparse.Namespace], dict[str, Any]]] = {k: _lazy(k) for k in _PATHS}
