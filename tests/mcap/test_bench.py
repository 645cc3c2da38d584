"""``streamosr bench source`` runs and reports its baseline and ratios (no timing asserted)."""

from __future__ import annotations

import argparse


def test_bench_source_on_a_small_recording(fmt, tmp_path, monkeypatch):
    w = fmt.write(tmp_path / "rec.mcap", fmt.session(1, 1, 600))
    monkeypatch.setenv("STREAMOSR_BENCH_RECORDING", str(w.path))
    from streamosr_haptics.workflows.bench.source import bench_source

    r = bench_source(argparse.Namespace(repeats=1, quick=False))
    assert r["samples"] == 3 * 600 and r["trials"] == 3
    assert r["messages"] == 3 * (2 + 1 + 3 * 2)  # events, truth, 2 batches x 3 sensor topics
    for k in ("mcap_seeking", "mcap_stream_crc", "source", "source_runner", "source_decoder"):
        assert r[f"{k}_s"] > 0 and r[f"{k}_samples_per_s"] > 0
    assert r["source_to_mcap"] > 0 and isinstance(r["acceptance_source_5M_per_s"], bool)


def test_bench_is_registered():
    from streamosr_haptics.workflows.bench import BENCHMARKS

    assert "source" in BENCHMARKS
