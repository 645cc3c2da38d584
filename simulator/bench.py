"""``streamosr bench simulate``: session generation speed and size on disk.

Measures, in one run, the simulator writing a session (physics, sensors,
encoding, zstd, CRCs) and a baseline: the plain ``mcap`` writer writing the
same number of messages of the same kinds from arrays computed once (the
I/O and compression floor). Reports wall time, samples/s, the real-time
factor (simulated seconds per wall second), bytes per sample and the ratio
to the baseline. ``--quick``: 4 objects x 5 explorations instead of 20 x 25.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from typing import Any

from streamosr_haptics.simulator.session import session_plan, simulate_trial
from streamosr_haptics.simulator.writer import RecordingWriter, write_session

__all__ = ["run"]


def _baseline(path: str, objects: int, trials: int) -> float:
    """Write the session's message layout with one exploration's arrays reused."""
    plan = session_plan(objects, trials, 0)
    cache = {p.primitive: simulate_trial(0, p.primitive, 0) for p in plan[:3]}
    t0 = time.perf_counter()
    with open(path, "wb") as f, RecordingWriter(f, session="baseline") as w:
        for p in plan:
            tr = dict(cache[p.primitive])
            tr["t_ns"] = cache[p.primitive]["t_ns"] + p.start_ns
            w.write_trial(p, tr)
    return time.perf_counter() - t0


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Benchmark entry point (see the module docstring)."""
    objects, trials = (4, 5) if getattr(args, "quick", False) else (20, 25)
    jobs = os.cpu_count() or 1
    runs: list[dict[str, Any]] = []
    bases: list[float] = []
    with tempfile.TemporaryDirectory() as d:
        write_session(os.path.join(d, "warm.mcap"), 1, 1, 0, jobs=1)  # compile / load the numba cache
        for _ in range(max(1, int(getattr(args, "repeats", 1) or 1))):
            runs.append(write_session(os.path.join(d, "s.mcap"), objects, trials, 0, jobs=jobs))
            bases.append(_baseline(os.path.join(d, "b.mcap"), objects, trials))
    best = min(runs, key=lambda r: r["seconds"])
    base_s = min(bases)
    return {
        "objects": objects,
        "trials_per_object": trials,
        "jobs": jobs,
        "samples": best["samples"],
        "seconds": best["seconds"],
        "samples_per_s": best["samples_per_s"],
        "realtime_factor": best["samples"] / 1000.0 / best["seconds"],
        "bytes_per_sample": best["bytes_per_sample"],
        "baseline_write_seconds": base_s,
        "ratio_to_baseline_write": best["seconds"] / base_s,
    }
