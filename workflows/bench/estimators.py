"""``streamosr bench estimators``: the estimators' throughput against the filterpy reference.

A workload of simulated trials (one exploration per object by default, the primitive mix of
a real session: tap 1.5 s, indent 20 s, slide 5.5 s) replayed as decoder-style SampleBatch messages through the engine
(array source -> tap / indent / slide estimators -> steady state) with the fast backend; in
the same run the filterpy reference is timed on a subset (one whole tap, ``ref_samples``
samples of one indentation and of one slide). Reports samples/s, the real-time factor
(1 kHz samples per wall second), the ratio to the reference (reference time of the same
workload, extrapolated per primitive from the subset, over the engine time), the
projected time of the full 20 x 25 session, and the same workload with the indentation on one
thread (``ratio_one_thread_to_threads``: what the operator's ``threads``, 2 as
``pipelines/estimate.toml`` sets, buy on this machine).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from streamosr.builtins import ArraySource
from streamosr.message import Message
from streamosr.pipeline import Pipeline
from streamosr.runner import Runner
from streamosr_haptics.operators.estimators import IndentEstimator, SlideEstimator, TapEstimator
from streamosr_haptics.operators.estimators.fast import warm_up
from streamosr_haptics.operators.estimators.operators import (
    IndentEstimatorOperator,
    SlideEstimatorOperator,
    SteadyStateOperator,
    TapEstimatorOperator,
)
from streamosr_haptics.operators.messages import TOPIC, SampleBatch, TrialEnd, TrialInfo
from streamosr_haptics.simulator.objects import object_names
from streamosr_haptics.simulator.session import simulate_trial

__all__ = ["bench", "bench_estimators"]

_FULL_SESSION = {"tap": 500 * 1500, "indent": 500 * 20000, "slide": 500 * 5500}
#: the smoother's lags timed (``lag_samples``; 20 is the default)
LAGS = (0, 10, 20, 30)


def _workload(objects: int, repetitions: int) -> tuple[list, dict[str, int], dict[str, dict]]:
    msgs: list[Message] = []
    counts = dict.fromkeys(("tap", "indent", "slide"), 0)
    first: dict[str, dict] = {}
    t0 = 1_700_000_000_000_000_000
    for obj in object_names(objects):
        for rep in range(repetitions):
            for prim in ("tap", "indent", "slide"):
                tr = simulate_trial(obj, prim, rep, seed=0, t0_ns=t0)
                first.setdefault(prim, tr)
                n = len(tr["t_ns"])
                ti = TrialInfo(f"bench/{obj}/{prim}/{rep}", "bench", obj, prim, rep, t0)
                for a in range(0, n, 2000):
                    b = min(n, a + 2000)
                    sb = SampleBatch(ti, tr["t_ns"][a:b], tr["force_n"][a:b], tr["force_t"][a:b],
                                     tr["pos_n"][a:b], tr["pos_t"][a:b])
                    msgs.append(Message(TOPIC["samples"], int(tr["t_ns"][b - 1]), sb))
                end = int(tr["t_ns"][-1])
                msgs.append(Message(TOPIC["end"], end, TrialEnd(ti, end, n, truth=tr["truth"])))
                counts[prim] += n
                t0 = end + 1_000_000_000
    return msgs, counts, first


def _engine(msgs: list[Message], threads: int, repeats: int) -> tuple[float, int, dict[str, float]]:
    """Best-of-``repeats`` wall time of the workload under the runner, its rows and step times."""
    best = float("inf")
    rows = 0
    step_s: dict[str, float] = {}
    for _ in range(repeats):
        p = Pipeline("bench-estimators")
        p.add("src", ArraySource, messages=msgs, chunk=256)
        p.add("tap", TapEstimatorOperator, inputs=["src"])
        p.add("indent", IndentEstimatorOperator, inputs=["src"], threads=threads)
        p.add("slide", SlideEstimatorOperator, inputs=["src"])
        p.add("steady", SteadyStateOperator, inputs=["tap", "indent", "slide"])
        built = p.build()
        t0 = time.perf_counter()
        res = Runner(built, handle_signals=False).run()
        wall = time.perf_counter() - t0
        if wall < best:
            best = wall
            rows = res.stats["steady"].messages_out
            step_s = {k: v.time_ns / 1e9 for k, v in res.stats.items() if k != "src"}
    return best, rows, step_s


def bench_estimators(*, objects: int = 20, repetitions: int = 1, ref_samples: int = 2000,
                     repeats: int = 3, threads: int = 2) -> dict[str, Any]:
    """Best-of-``repeats`` engine timing of the fast path with the indentation on ``threads``
    threads and, in the same run, on one; the reference on a subset."""
    warm_up()
    msgs, counts, first = _workload(objects, repetitions)
    total = sum(counts.values())
    best, rows, step_s = _engine(msgs, threads, repeats)
    one, _, one_step_s = _engine(msgs, 1, repeats) if threads > 1 else (best, rows, step_s)
    # the reference (and the fast kernels alone) on the same subset of each primitive
    ref_us: dict[str, float] = {}
    fast_us: dict[str, float] = {}
    for prim, cls in (("tap", TapEstimator), ("indent", IndentEstimator), ("slide", SlideEstimator)):
        tr = first[prim]
        # a whole tap (its filters run only around the impact); the others' first samples
        m = len(tr["t_ns"]) if prim == "tap" else min(ref_samples, len(tr["t_ns"]))
        sl = slice(0, m) if prim != "slide" else slice(len(tr["t_ns"]) - m, len(tr["t_ns"]))
        args = [tr[k][sl] for k in ("t_ns", "force_n", "force_t", "pos_n", "pos_t")]
        ref = cls(backend="filterpy")
        t0 = time.perf_counter()
        ref.update(*args)
        ref_us[prim] = (time.perf_counter() - t0) / m * 1e6
        best_fast = float("inf")
        for _ in range(max(repeats, 3)):
            est = cls()
            t0 = time.perf_counter()
            est.update(*args)
            best_fast = min(best_fast, time.perf_counter() - t0)
        fast_us[prim] = best_fast / m * 1e6
    # what the dual's smoother costs per sample, by lag (its accuracy by lag: docs/ESTIMATORS.md)
    tr = first["indent"]
    args = [tr[k] for k in ("t_ns", "force_n", "force_t", "pos_n", "pos_t")]
    lag_us: dict[str, float] = {}
    for lag in LAGS:
        best_lag = float("inf")
        for _ in range(max(repeats, 3)):
            est = IndentEstimator(lag_samples=lag)
            t0 = time.perf_counter()
            est.update(*args)
            best_lag = min(best_lag, time.perf_counter() - t0)
        lag_us[str(lag)] = best_lag / len(args[0]) * 1e6
    ref_workload_s = sum(counts[p] * ref_us[p] * 1e-6 for p in counts)
    ref_session_s = sum(_FULL_SESSION[p] * ref_us[p] * 1e-6 for p in counts)
    rate = total / best
    return {
        "workload": f"{objects} objects x {repetitions} explorations (tap 1.5 s, indent 20 s, slide 5.5 s)",
        "samples": total,
        "feature_rows": rows,
        "engine_s": best,
        "engine_samples_per_s": rate,
        "real_time_factor": rate / 1000.0,
        "step_s": step_s,
        "indent_threads": threads,
        "engine_one_thread_s": one,
        "one_thread_step_s": one_step_s,
        "ratio_one_thread_to_threads": one / best,
        "reference_subset_samples": ref_samples,
        "reference_us_per_sample": ref_us,
        "fast_kernel_us_per_sample": fast_us,
        "kernel_speedup": {p: ref_us[p] / fast_us[p] for p in ref_us},
        "indent_us_per_sample_by_lag": lag_us,
        "smoother_share_at_default_lag": 1.0 - lag_us["0"] / lag_us["20"],
        "reference_workload_s": ref_workload_s,
        "ratio_reference_to_engine": ref_workload_s / best,
        "projected_full_session_s": 13_500_000 / rate,
        "reference_full_session_s": ref_session_s,
    }


def bench(args: argparse.Namespace) -> dict[str, Any]:
    """Entry point of ``streamosr bench estimators`` (``--quick``: 4 objects, small subset)."""
    quick = bool(getattr(args, "quick", False))
    objects = 4 if quick else 20
    reps = 1
    if getattr(args, "samples", None):
        per_exploration = 27_000
        want = max(1, int(np.ceil(args.samples / per_exploration)))
        objects = min(20, want)
        reps = max(1, int(np.ceil(want / objects)))
    return bench_estimators(objects=objects, repetitions=reps, ref_samples=500 if quick else 2000,
                            repeats=1 if quick else max(1, int(getattr(args, "repeats", 3))))
