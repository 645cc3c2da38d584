"""Write simulated sessions as recordings (``recordings/FORMAT.md``).

Plain ``mcap`` :class:`~mcap.writer.Writer` with zstd chunks and CRCs (chunk
and data section); the message bytes come from :mod:`streamosr_haptics.operators.codec`. A
recording is written to ``<out>.partial`` and renamed when complete, so an
interrupted run never leaves a truncated file under the final name.

>>> import tempfile, os
>>> from mcap.reader import make_reader
>>> d = tempfile.mkdtemp()
>>> stats = write_session(os.path.join(d, "s.mcap"), objects=1, trials=1, seed=0)
>>> stats["trials"], stats["samples"]
(3, 27000)
>>> with open(os.path.join(d, "s.mcap"), "rb") as f:
...     sorted({c.topic for c in make_reader(f).get_summary().channels.values()})
['/haptics/command', '/haptics/force', '/haptics/ground_truth', '/haptics/position', '/haptics/trial']
>>> import shutil; shutil.rmtree(d)
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

from streamosr.errors import ignore_interrupts
from streamosr_haptics.operators.codec import (
    CHANNELS,
    ENCODINGS,
    SCHEMA_TEXT,
    SCHEMAS,
    TOPICS,
    encode_batch,
    encode_json,
)
from streamosr_haptics.simulator.session import (
    PRIMITIVES,
    TrialPlan,
    session_id,
    session_plan,
    simulate_trial,
)

__all__ = ["BATCH", "RecordingWriter", "trial_messages", "write_session"]

#: samples per sensor message in files
BATCH = 500
_ENCODING = ENCODINGS  # kind -> (message encoding, schema encoding), from the codec


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("streamosr")
    except Exception:  # not installed (a source checkout)
        return "0.1.0"


def trial_messages(plan: TrialPlan, tr: dict[str, Any], batch: int = BATCH) -> list[tuple[str, int, bytes]]:
    """The ``(kind, log_time, bytes)`` messages of one trial, in log-time order.

    Start event, ground truth (both at the start stamp), then per ``batch``
    samples one force, one position and one command batch (log time = the
    last sample's stamp), then the end event (at the last sample's stamp).
    """
    ident = {"session": plan.session, "object": plan.object, "primitive": plan.primitive,
             "repetition": plan.repetition, "trial_id": plan.trial_id}
    out = [("trial", plan.start_ns, encode_json({"event": "start", "stamp_ns": plan.start_ns, **ident}))]
    truth = {"trial_id": plan.trial_id, "object": plan.object, "repetition": plan.repetition,
             "primitive": plan.primitive, **{k: float(v) for k, v in tr["truth"].items()}}
    out.append(("ground_truth", plan.start_ns, encode_json(truth)))
    t = tr["t_ns"]
    chans = {
        "force": [tr["force_n"], tr["force_t"]],
        "position": [tr["pos_n"], tr["pos_t"]],
        "command": [tr[c] for c in CHANNELS["command"]],
    }
    f32 = {k: [np.asarray(c, dtype=np.float32) for c in v] for k, v in chans.items()}
    for a in range(0, len(t), batch):
        b = min(a + batch, len(t))
        for kind in ("force", "position", "command"):
            out.append((kind, int(t[b - 1]), encode_batch(t[a:b], [c[a:b] for c in f32[kind]])))
    end = int(t[-1]) if len(t) else plan.start_ns
    out.append(("trial", end, encode_json({"event": "end", "stamp_ns": end, "status": "ok", **ident})))
    return out


def _encoded(args: tuple[TrialPlan, int, int, float]) -> tuple[list[tuple[str, int, bytes]], int]:
    """Worker job: simulate one planned trial and encode its messages."""
    p, seed, batch, jitter = args
    tr = simulate_trial(p.obj_index, p.primitive, p.repetition, seed=seed, t0_ns=p.start_ns,
                        rate_hz=p.rate_hz, jitter=jitter)
    return trial_messages(p, tr, batch), len(tr["t_ns"])


class RecordingWriter:
    """A recording being written: schemas, channels and metadata of the format.

    Use as a context manager; :meth:`write_trial` adds one trial (events,
    ground truth, sensor batches) in log-time order.
    """

    def __init__(self, stream: Any, *, session: str, robot: str = "hman-sim",
                 chunk_size: int = 4 * 1024 * 1024, batch: int = BATCH, sample_rate_hz: int = 1000):
        if batch < 1:
            raise ValueError(f"batch must be >= 1 sample; got {batch!r}")
        self.batch = int(batch)
        self.session = session
        self.samples = 0
        self.trials = 0
        self.messages = 0
        self._w = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD,
                         enable_crcs=True, enable_data_crcs=True)
        self._w.start(profile="", library=f"streamosr {_version()}")
        self._ch: dict[str, int] = {}
        for kind, topic in TOPICS.items():
            enc, schema_enc = _ENCODING[kind]
            sid = self._w.register_schema(SCHEMAS[kind], schema_enc, SCHEMA_TEXT[kind].encode())
            self._ch[kind] = self._w.register_channel(topic, enc, sid)
        self._w.add_metadata("streamosr", {
            "format": "streamosr-recording", "format_version": "1", "robot": robot,
            "sample_rate_hz": str(int(sample_rate_hz)), "units": "force=N,position=m,time=ns",
            "software": f"streamosr {_version()}", "session": session,
        })
        self._seq = dict.fromkeys(self._ch, 0)

    def _put(self, kind: str, t_ns: int, data: bytes) -> None:
        self._w.add_message(self._ch[kind], log_time=int(t_ns), data=data, publish_time=int(t_ns),
                            sequence=self._seq[kind])
        self._seq[kind] += 1
        self.messages += 1

    def write_trial(self, plan: TrialPlan, tr: dict[str, Any]) -> None:
        """Start event, ground truth, sensor batches, end event of one trial."""
        self.write_messages(trial_messages(plan, tr, self.batch), len(tr["t_ns"]))

    def write_messages(self, messages: list[tuple[str, int, bytes]], samples: int) -> None:
        """Add one trial's already encoded ``(kind, log_time, bytes)`` messages."""
        for kind, t_ns, data in messages:
            self._put(kind, t_ns, data)
        self.samples += int(samples)
        self.trials += 1

    def close(self) -> None:
        self._w.finish()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_session(out: str | os.PathLike[str], objects: int = 20, trials: int = 25, seed: int = 0, *,
                  jobs: int = 1, batch: int = BATCH,
                  progress: Callable[[int, int], None] | None = None, rate_hz: int = 1000,
                  jitter: float = 0.0, primitives: tuple[str, ...] = PRIMITIVES) -> dict[str, Any]:
    """Simulate a session and write it to ``out``; returns what was written.

    ``rate_hz`` and ``jitter`` (stamp jitter, a fraction of the period) as in
    :func:`~streamosr_haptics.simulator.session.simulate_trial`; the metadata declares the rate.
    ``primitives``: the ones the session performs (:func:`~streamosr_haptics.simulator.session.session_plan`).

    ``out = "-"`` writes to standard output (a pipe), without the
    ``.partial`` file. ``progress(done, total)`` is called after each trial. The result has
    ``path``, ``trials``, ``samples``, ``messages``, ``bytes``,
    ``bytes_per_sample`` (file size over sensor samples), ``seconds``.
    """
    plan = session_plan(objects, trials, seed, rate_hz=rate_hz, primitives=tuple(primitives))  # validates first
    if not 0.0 <= jitter < 0.5:
        raise ValueError(f"jitter must be a fraction of the period in [0, 0.5); got {jitter!r}")
    jobs = max(1, min(int(jobs), os.cpu_count() or 1))
    if str(out) == "-":
        stream = _Counting(sys.stdout.buffer)
        t0 = time.perf_counter()
        w = _write(stream, plan, seed, batch, jobs, progress, jitter)
        stream.flush()
        return _stats("-", stream.tell(), w, time.perf_counter() - t0, objects, trials, seed)
    path = Path(out)
    if path.is_dir():
        raise IsADirectoryError(f"--out {str(path)!r} is a directory; expected a file path")
    if not path.parent.exists():
        raise FileNotFoundError(f"--out {str(path)!r}: directory {str(path.parent)!r} does not exist")
    partial = path.with_name(path.name + ".partial")
    t0 = time.perf_counter()
    try:
        with open(partial, "wb") as f:
            w = _write(f, plan, seed, batch, jobs, progress, jitter)
        os.replace(partial, path)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    return _stats(str(path), path.stat().st_size, w, time.perf_counter() - t0, objects, trials, seed)


def _write(stream: Any, plan: list[TrialPlan], seed: int, batch: int, jobs: int,
           progress: Callable[[int, int], None] | None, jitter: float = 0.0) -> RecordingWriter:
    rate = plan[0].rate_hz if plan else 1000
    with RecordingWriter(stream, session=session_id(seed), batch=batch, sample_rate_hz=rate) as w:
        for i, (msgs, n) in enumerate(_encoded_session(plan, seed, batch, jobs, jitter)):
            w.write_messages(msgs, n)
            if progress is not None:
                progress(i + 1, len(plan))
    return w


def _stats(path: str, size: int, w: RecordingWriter, seconds: float, objects: int, trials: int,
           seed: int) -> dict[str, Any]:
    return {"path": path, "session": session_id(seed), "objects": objects,
            "trials_per_object": trials, "seed": seed, "trials": w.trials, "samples": w.samples,
            "messages": w.messages, "bytes": size, "bytes_per_sample": size / max(w.samples, 1),
            "seconds": seconds, "samples_per_s": w.samples / seconds if seconds > 0 else float("inf")}


class _Counting:
    """A write-only stream (a pipe) with the ``tell()`` the mcap writer needs."""

    def __init__(self, raw: Any):
        self._raw = raw
        self._n = 0

    def write(self, data: bytes) -> int:
        self._raw.write(data)
        self._n += len(data)
        return len(data)

    def tell(self) -> int:
        return self._n

    def flush(self) -> None:
        self._raw.flush()


def _encoded_session(plan: list[TrialPlan], seed: int, batch: int, jobs: int, jitter: float = 0.0
                     ) -> Iterator[tuple[list[tuple[str, int, bytes]], int]]:
    """Encoded trials in plan order; simulated and encoded in ``jobs`` worker processes."""
    jobs_args = [(p, seed, batch, jitter) for p in plan]
    if jobs == 1:
        yield from map(_encoded, jobs_args)
        return
    import multiprocessing as mp

    with mp.get_context("fork").Pool(jobs, initializer=ignore_interrupts) as pool:
        yield from pool.imap(_encoded, jobs_args, chunksize=2)
