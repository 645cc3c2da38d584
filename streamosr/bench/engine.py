"""The engine benchmark: pass-through steps against a plain Python loop.

``streamosr bench engine`` moves ``samples`` samples in numpy batches of
``batch`` through a three-step pipeline of pass-through operators and, in the
same run, hands the same batches through three plain functions. It reports
samples/s for both and their ratio (the engine's cost relative to the loop).
Other benchmarks register under the ``streamosr.benchmarks`` entry point group.

>>> r = bench_engine(samples=10_000, batch=100, repeats=1)
>>> sorted(r)[:3]
['batch', 'chunk_size', 'engine_s']
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from streamosr.builtins import ArraySource
from streamosr.message import Message
from streamosr.operator import Emit, Operator
from streamosr.pipeline import Pipeline
from streamosr.runner import Runner

__all__ = ["bench_engine"]


class _PassOperator(Operator):
    name = "bench-pass"

    def process(self, msg: Message, emit: Emit) -> None:
        emit(msg)


def bench_engine(*, samples: int = 10_000_000, batch: int = 100, repeats: int = 3, chunk_size: int = 256) -> dict[str, Any]:
    """Best-of-``repeats`` timings of the engine and of the plain loop."""
    n_msgs = samples // batch
    data = np.zeros((batch, 6), dtype=np.float32)
    msgs = [Message("/bench", i * batch * 1_000_000, data) for i in range(n_msgs)]

    def f1(x: Message) -> Message:
        return x

    def f2(x: Message) -> Message:
        return x

    def f3(x: Message) -> Message:
        return x

    def plain() -> int:
        n = 0
        for m in msgs:
            out = f3(f2(f1(m)))
            n += out.payload.shape[0]
        return n

    engine_best = loop_best = float("inf")
    delivered = 0
    for _ in range(repeats):
        p = Pipeline("bench")
        p.add("src", ArraySource, messages=msgs, chunk=chunk_size)
        p.add("a", _PassOperator, inputs=["src"])
        p.add("b", _PassOperator, inputs=["a"])
        p.add("c", _PassOperator, inputs=["b"])
        built = p.build()
        runner = Runner(built, chunk_size=chunk_size, handle_signals=False)
        t0 = time.perf_counter()
        res = runner.run()
        engine_best = min(engine_best, time.perf_counter() - t0)
        delivered = res.stats["c"].messages_out
        t0 = time.perf_counter()
        plain()
        loop_best = min(loop_best, time.perf_counter() - t0)
    if delivered != n_msgs:
        raise RuntimeError(f"engine delivered {delivered} of {n_msgs} messages")
    return {
        "samples": n_msgs * batch,
        "batch": batch,
        "chunk_size": chunk_size,
        "engine_s": engine_best,
        "plain_loop_s": loop_best,
        "engine_samples_per_s": n_msgs * batch / engine_best,
        "plain_samples_per_s": n_msgs * batch / loop_best,
        "ratio_engine_to_loop": engine_best / loop_best,
    }
