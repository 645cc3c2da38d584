"""scripts/bench_records.py: the summary of docs/bench/ renders offline from the JSON records, is
in step with them, and keeps every figure beside the baseline measured in the same run."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "docs" / "bench"


@pytest.fixture(scope="module")
def br():
    spec = importlib.util.spec_from_file_location("bench_records", ROOT / "scripts" / "bench_records.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _record(name: str, result: dict, quick: bool = False) -> dict:
    return {"benchmark": name, "command": f"streamosr bench {name} --json", "quick": quick,
            "generated_utc": "(test)", "commit": "abc1234", "changed": [], "host": {"cpus": 2},
            "wall_s": 1.0, "warnings": [], "result": result}


def test_the_committed_summary_is_the_rendering_of_the_committed_records(br):
    assert (BENCH / "README.md").read_text() == br.render(br.load_records(BENCH)), \
        "docs/bench/README.md is out of date: run `make bench-summary`"


def test_every_committed_record_is_a_bench_json_result_with_its_provenance(br):
    records = br.load_records(BENCH)
    assert records, "no record in docs/bench"
    for rec in records:
        assert rec["_file"] == br.record_name(rec["benchmark"], rec["quick"])
        bench, options = br.VARIANTS.get(rec["benchmark"], (rec["benchmark"], []))  # live-ros2: live --ros2
        assert rec["command"].startswith(" ".join(["streamosr bench", bench, "--json", *options]))
        assert rec["commit"] and rec["generated_utc"] and isinstance(rec["result"], dict)


def test_each_headline_is_shown_beside_its_same_run_baseline_and_the_ratio(br, tmp_path):
    rec = _record("engine", {"engine_samples_per_s": 2.0e8, "plain_samples_per_s": 4.0e8,
                             "ratio_engine_to_loop": 2.0})
    (row,) = br.rows(rec)
    assert row == ["engine, samples/s", "200,000,000", "plain loop, samples/s", "400,000,000",
                   "2 (time, engine / loop)"]
    # a headline without a ratio key: the ratio is computed from the figure and its baseline
    live = _record("live", {"p99_ms": 8.0, "baseline_p99_ms": 2.0, "p50_ms": 1.0, "baseline_p50_ms": 0.5,
                            "robots_sustained": 20}, quick=True)
    rows = br.rows(live)
    assert rows[1][4] == "2 (latency, worker / put)"
    assert ["robots sustained (default priority)", "20", "", "", ""] in rows
    (tmp_path / "engine.json").write_text(json.dumps(rec))
    (tmp_path / "live.quick.json").write_text(json.dumps(live))
    text = br.render(br.load_records(tmp_path))
    assert "baseline, same run" in text and "`live (quick)`" in text and "[engine.json](engine.json)" in text


def test_a_benchmark_the_script_does_not_know_shows_its_numbers(br):
    rows = br.rows(_record("new-thing", {"speed": 3.0, "label": "x"}))
    assert rows == [["`speed`", "3", "", "", ""]]


def test_every_headline_has_a_baseline(br):
    for name, (_what, headlines) in br.HEADLINES.items():
        assert headlines, name
        for _label, key, base_label, base_key, _ratio, ratio_doc in headlines:
            assert key and base_label and base_key and ratio_doc, name
