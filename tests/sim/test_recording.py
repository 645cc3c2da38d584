"""The committed sample recording and the writer: valid MCAP, the FORMAT.md layout, reproducible."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from streamosr_haptics.operators.codec import SCHEMA_TEXT, SCHEMAS, TOPICS
from streamosr_haptics.simulator.truth import true_features
from streamosr_haptics.simulator.writer import write_session

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "recordings" / "sample.mcap"
SAMPLE_ARGS = {"objects": 4, "trials": 2, "seed": 0}


def _read(path: Path):
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        header = reader.get_header()
        summary = reader.get_summary()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        msgs = [(ch.topic, m.log_time, m.publish_time, bytes(m.data))
                for _, ch, m in reader.iter_messages(log_time_order=False)]
    return header, summary, meta, msgs


def _floats(data: bytes, n_channels: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """Decode a sensor batch straight from the FORMAT.md byte layout (not our codec)."""
    assert data[:4] == b"\x00\x01\x00\x00"
    n = int(np.frombuffer(data, "<u4", 1, 4)[0])
    stamps = np.frombuffer(data, "<i8", n, 12)
    off = 12 + 8 * n
    chans = []
    for _ in range(n_channels):
        assert int(np.frombuffer(data, "<u4", 1, off)[0]) == n
        chans.append(np.frombuffer(data, "<f4", n, off + 4))
        off += 4 + 4 * n
    assert off == len(data)
    return stamps, chans


def test_sample_is_small_and_valid():
    assert SAMPLE.stat().st_size <= 5 * 1024 * 1024
    header, summary, meta, msgs = _read(SAMPLE)
    assert header.library.startswith("streamosr ")
    assert meta["streamosr"]["format"] == "streamosr-recording"
    assert meta["streamosr"]["sample_rate_hz"] == "1000"
    kinds = {topic: kind for kind, topic in TOPICS.items()}
    for ch in summary.channels.values():
        schema = summary.schemas[ch.schema_id]
        kind = kinds[ch.topic]
        assert schema.name == SCHEMAS[kind]
        assert schema.data.decode() == SCHEMA_TEXT[kind]
        assert ch.message_encoding == ("json" if kind in ("trial", "ground_truth") else "cdr")
    assert all(c.compression == "zstd" for c in summary.chunk_indexes)
    assert len(msgs) == summary.statistics.message_count


def test_sample_trials_truth_and_batches_follow_the_format():
    _, _, _, msgs = _read(SAMPLE)
    events = [json.loads(d) for t, *_, d in msgs if t == TOPICS["trial"]]
    truths = {json.loads(d)["trial_id"]: json.loads(d) for t, *_, d in msgs if t == TOPICS["ground_truth"]}
    starts = {e["trial_id"]: e for e in events if e["event"] == "start"}
    ends = {e["trial_id"]: e for e in events if e["event"] == "end"}
    assert len(starts) == len(ends) == len(truths) == 4 * 2 * 3
    force = defaultdict(list)
    for topic, log_time, pub, data in msgs:
        if topic in (TOPICS["force"], TOPICS["position"], TOPICS["command"]):
            n_ch = 4 if topic == TOPICS["command"] else 2
            stamps, chans = _floats(data, n_ch)
            assert len(stamps) == 500 and log_time == pub == stamps[-1]
            assert np.all(np.diff(stamps) == 1_000_000)
            if topic == TOPICS["force"]:
                force[int(stamps[0])].append(chans)
    expect = {(r["object"], r["repetition"]): r for r in true_features(**SAMPLE_ARGS)}
    counts = {"tap": 1500, "indent": 20000, "slide": 5500}
    first = sorted(force)
    for tid, s in starts.items():
        e = ends[tid]
        inside = [t for t in first if s["stamp_ns"] < t <= e["stamp_ns"]]
        assert len(inside) * 500 == counts[s["primitive"]] == (e["stamp_ns"] - s["stamp_ns"]) // 1_000_000
        truth = truths[tid]
        row = expect[(s["object"], s["repetition"])]
        for k in ("stiffness", "viscosity", "restitution", "friction"):
            assert truth[k] == pytest.approx(row[k], rel=1e-12)


def test_sample_reproduces_from_the_code(tmp_path):
    out = tmp_path / "again.mcap"
    stats = write_session(out, **SAMPLE_ARGS, jobs=1)
    assert stats["samples"] == 216_000
    again, committed = _read(out)[3], _read(SAMPLE)[3]
    stale = "recordings/sample.mcap is stale: regenerate it (recordings/README.md)"
    assert [m[:3] for m in again] == [m[:3] for m in committed], stale
    truth = TOPICS["ground_truth"]
    # the signals bit for bit; the ground truth is a least-squares fit (LAPACK), whose last bits
    # depend on the CPU's BLAS kernels (seen: 3e-15 relative between two machines)
    assert [m for m in again if m[0] != truth] == [m for m in committed if m[0] != truth], stale
    for a, b in ((json.loads(x[3]), json.loads(y[3])) for x, y in zip(again, committed) if x[0] == truth):
        assert a.keys() == b.keys(), stale
        for k, v in b.items():
            assert a[k] == (pytest.approx(v, rel=1e-12) if isinstance(v, float) else v), stale


def test_writer_reports_size_and_leaves_no_partial_file(tmp_path):
    out = tmp_path / "one.mcap"
    stats = write_session(out, objects=1, trials=1, seed=3)
    assert stats["bytes"] == out.stat().st_size
    assert stats["bytes_per_sample"] == pytest.approx(stats["bytes"] / 27_000)
    assert stats["bytes_per_sample"] < 32
    assert not (tmp_path / "one.mcap.partial").exists()
    with pytest.raises(ValueError, match=r"objects must be an integer in \[1, 20\]; got 0"):
        write_session(tmp_path / "bad.mcap", objects=0, trials=1)
    assert not list(tmp_path.glob("bad.mcap*"))


def test_bench_quick_reports_figures_and_a_baseline():
    import argparse

    from streamosr_haptics.simulator.bench import run

    res = run(argparse.Namespace(quick=True, repeats=1))
    assert res["samples"] == 4 * 5 * 27_000
    assert res["bytes_per_sample"] < 32
    assert res["baseline_write_seconds"] > 0 and res["ratio_to_baseline_write"] > 0
    assert res["realtime_factor"] == pytest.approx(res["samples"] / 1000 / res["seconds"])
