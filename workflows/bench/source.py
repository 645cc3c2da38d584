"""``streamosr bench source``: replay speed of the MCAP source (and the decoder).

In one run, on the same recording, best of ``--repeats``:

- ``mcap_seeking``: the plain ``mcap`` library, ``make_reader(f).iter_messages()``
  (the seeking reader in log-time order, as a user would write it);
- ``mcap_stream_crc``: mcap's ``StreamReader(f, validate_crcs=True).records``,
  counting message records (what the source builds on, CRCs checked as the
  source does);
- ``source``: ``mcap-source`` alone, iterating its chunks of raw records;
- ``source_runner``: the source under the runner into a sink that discards;
- ``source_decoder``: source + ``sensor-decoder`` under the runner, emitting
  per-trial ``SampleBatch`` / ``TrialEnd``.

Samples are sensor samples (one time step of the force stream). The ratio
``source_to_mcap`` is the source's speed over the faster of the two plain
mcap baselines. The recording is ``$STREAMOSR_BENCH_RECORDING`` if set, else
the full simulated session (20 objects x 25 explorations, seed 0) generated
once into the cache folder (:mod:`streamosr.cache`); ``--quick``
writes a small synthetic recording instead.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from typing import Any

import numpy as np

from streamosr.io.mcap.source import McapSource
from streamosr.operator import Sink
from streamosr.pipeline import Pipeline
from streamosr.runner import Runner
from streamosr_haptics.operators.codec import (
    SCHEMA_TEXT,
    SCHEMAS,
    TOPICS,
    encode_batch,
    encode_json,
)
from streamosr_haptics.workflows.commands.demo import default_cache_dir, simulated_session

__all__ = ["bench_source", "synthetic_recording"]


def synthetic_recording(path: str, *, explorations: int = 500, durations: tuple[int, int, int] = (3000, 20000, 4000),
                        batch: int = 500, seed: int = 0) -> int:
    """Write a recording in the format (noise signals, all topics); returns the sample count.

    >>> import os, tempfile
    >>> synthetic_recording(os.path.join(tempfile.mkdtemp(), "s.mcap"), explorations=1, durations=(10, 20, 30))
    60
    """
    from mcap.writer import CompressionType, Writer

    rng = np.random.default_rng(seed)
    n_total = 0
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start("streamosr", "bench")
        ch = {}
        for k, topic in TOPICS.items():
            sensor = k in ("force", "position", "command")
            sid = w.register_schema(SCHEMAS[k], "ros2msg" if sensor else "jsonschema", SCHEMA_TEXT[k].encode())
            ch[k] = w.register_channel(topic, "cdr" if sensor else "json", sid)
        t = 1_700_000_000_000_000_000
        for e in range(explorations):
            obj, rep = f"obj{e // 25}", e % 25
            for prim, d in zip(("tap", "indent", "slide"), durations):
                tid = f"bench/{obj}/{prim}/{rep}"
                ev = {"event": "start", "stamp_ns": t, "session": "bench", "object": obj,
                      "primitive": prim, "repetition": rep, "trial_id": tid}
                w.add_message(ch["trial"], t, encode_json(ev), t)
                st = t + np.arange(d, dtype=np.int64) * 1_000_000
                x = rng.normal(size=(6, d)).astype(np.float32)
                for i in range(0, d, batch):
                    s = st[i : i + batch]
                    lt = int(s[-1])
                    w.add_message(ch["force"], lt, encode_batch(s, [x[0, i : i + batch], x[1, i : i + batch]]), lt)
                    w.add_message(ch["position"], lt, encode_batch(s, [x[2, i : i + batch], x[3, i : i + batch]]), lt)
                    w.add_message(ch["command"], lt, encode_batch(s, [x[4, i : i + batch], x[5, i : i + batch],
                                                                        x[4, i : i + batch], x[5, i : i + batch]]), lt)
                end = int(st[-1])
                w.add_message(ch["trial"], end, encode_json({**ev, "event": "end", "stamp_ns": end}), end)
                truth = {"trial_id": tid, "stiffness": 1.0, "viscosity": 1.0, "restitution": 0.5, "friction": 0.3}
                w.add_message(ch["ground_truth"], end, encode_json(truth), end)
                n_total += d
                t = end + 500_000_000
        w.finish()
    return n_total


def _recording(quick: bool) -> tuple[str, str]:
    env = os.environ.get("STREAMOSR_BENCH_RECORDING")
    if env:
        return env, "STREAMOSR_BENCH_RECORDING"
    if quick:
        path = os.path.join(tempfile.mkdtemp(prefix="streamosr-bench-"), "quick.mcap")
        synthetic_recording(path, explorations=50)
        return path, "synthetic (50 explorations)"

    return str(simulated_session(default_cache_dir())), "simulated session 20 objects x 25 (seed 0)"


def _best(fn: Any, repeats: int) -> tuple[float, float, Any]:
    best_wall = best_cpu = float("inf")
    out = None
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        best_wall = min(best_wall, time.perf_counter() - w0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    return best_wall, best_cpu, out


def bench_source(args: argparse.Namespace) -> dict[str, Any]:
    """Run the comparison; returns the figures (see the module docstring)."""
    from mcap.reader import make_reader
    from mcap.records import Message as McapMessage
    from mcap.stream_reader import StreamReader

    path, origin = _recording(bool(getattr(args, "quick", False)))
    repeats = max(1, int(getattr(args, "repeats", 3) or 3))

    def seeking() -> int:
        n = 0
        with open(path, "rb") as f:
            for _ in make_reader(f).iter_messages():
                n += 1
        return n

    def stream_crc() -> int:
        n = 0
        with open(path, "rb") as f:
            for r in StreamReader(f, validate_crcs=True).records:
                if type(r) is McapMessage:
                    n += 1
        return n

    def source() -> int:
        src = McapSource(paths=[path])
        src.open()
        n = 0
        for chunk in src.chunks():
            n += len(chunk)
        src.close()
        return n

    class _Discard(Sink):
        name = "bench-discard"

        def setup(self) -> None:
            self.samples = 0
            self.ends = 0

        def process_batch(self, msgs: list, emit: Any) -> None:
            for m in msgs:
                p = m.payload
                if hasattr(p, "t_ns"):
                    self.samples += len(p.t_ns)
                else:
                    self.ends += 1

    def run(decoder: bool) -> tuple[int, int]:
        p = Pipeline("bench-source")
        p.add("src", "mcap-source", paths=[path])
        if decoder:
            p.add("dec", "sensor-decoder", inputs=["src"])
            p.add("out", _Discard, inputs=["dec"])
        else:
            p.add("out", _Discard, inputs=["src"])
        built = p.build()
        Runner(built, handle_signals=False).run()
        out = built.operators["out"]
        return out.samples, out.ends  # type: ignore[attr-defined]

    figures: dict[str, Any] = {"recording": path, "origin": origin, "bytes": os.path.getsize(path), "repeats": repeats}
    walls: dict[str, float] = {}
    cpus: dict[str, float] = {}
    for name, fn in (
        ("mcap_seeking", seeking),
        ("mcap_stream_crc", stream_crc),
        ("source", source),
        ("source_runner", lambda: run(False)),
        ("source_decoder", lambda: run(True)),
    ):
        w, c, out = _best(fn, repeats)
        walls[name], cpus[name] = w, c
        if name == "source_decoder":
            figures["samples"] = out[0]
            figures["trials"] = out[1]
        elif name == "source":
            figures["messages"] = out
    n = figures["samples"]
    for name in walls:
        figures[f"{name}_s"] = walls[name]
        figures[f"{name}_cpu_s"] = cpus[name]
        figures[f"{name}_samples_per_s"] = n / walls[name]
    if origin.startswith("synthetic"):  # a temporary file of --quick
        import shutil

        shutil.rmtree(os.path.dirname(path), ignore_errors=True)
    baseline = min(walls["mcap_seeking"], walls["mcap_stream_crc"])
    figures["source_to_mcap"] = baseline / walls["source"]
    figures["source_to_mcap_cpu"] = min(cpus["mcap_seeking"], cpus["mcap_stream_crc"]) / cpus["source"]
    figures["source_runner_to_mcap"] = baseline / walls["source_runner"]
    figures["source_decoder_to_mcap"] = baseline / walls["source_decoder"]
    figures["acceptance_source_5M_per_s"] = figures["source_samples_per_s"] >= 5e6
    figures["acceptance_source_70pct_of_mcap"] = figures["source_to_mcap"] >= 0.7
    return figures
