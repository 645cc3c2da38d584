"""``streamosr estimate``: the sample recording through the engine to a features CSV."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from streamosr.cli import main
from streamosr.errors import UserError
from streamosr_haptics.workflows.commands.estimate import BASE_COLUMNS, TRUE_COLUMNS, accuracy

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "recordings" / "sample.mcap"


def test_estimate_the_sample_with_accuracy(tmp_path, capsys):
    out, md = tmp_path / "f.csv", tmp_path / "acc.md"
    assert main(["estimate", str(SAMPLE), "--out", str(out), "--accuracy", str(md), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["rows"] == 8 and summary["valid"] == 8 and summary["samples"] == 216_000
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == BASE_COLUMNS + TRUE_COLUMNS + ["session", "input"]
    assert {r["input"] for r in rows} == {str(SAMPLE)}
    assert {r["object"] for r in rows} == {"sponge", "wooden_block", "rubber_ball", "ceramic_mug"}
    acc = summary["accuracy"]
    # the world is not Kelvin-Voigt: the dual filter (the default) misses the hard objects'
    # viscosity and the relaxing sponge's stiffness (measured in docs/ESTIMATOR_ACCURACY.md);
    # restitution and friction meet their targets, and the misses stay where they were measured
    assert acc["passed"]["restitution"] and acc["passed"]["friction"], acc["worst"]
    objs = acc["objects"]
    assert all(objs[o]["stiffness"] <= 0.05 for o in ("wooden_block", "rubber_ball", "ceramic_mug"))
    assert objs["sponge"]["stiffness"] < 0.08 and objs["sponge"]["viscosity"] <= 0.15
    assert all(objs[o]["viscosity"] < 0.6 for o in ("wooden_block", "ceramic_mug"))
    assert "| sponge | 2 | 2 |" in md.read_text()


def test_the_csv_is_what_the_evaluation_reads(tmp_path):
    from streamosr_haptics.operators.recogniser.features_io import read_features

    out = tmp_path / "f.csv"
    assert main(["estimate", str(SAMPLE), "--out", str(out)]) == 0
    table = read_features(out)
    assert len(table) == 8 and int(table.valid.sum()) == 8


def test_overrides_reach_the_steps(tmp_path, capsys):
    out = tmp_path / "f.csv"
    assert main(["estimate", str(SAMPLE), "--out", str(out), "--json",
                 "--set", "steady.window_s=30.0"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["valid"] == 0  # no trial holds 30 s of steady state: all flagged, none dropped
    assert summary["rows"] == 8
    assert any("only" in r for r in summary["invalid_reasons"])


def test_user_errors_are_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "streamosr", "estimate", str(tmp_path / "nope.mcap")],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    assert proc.stderr.strip() == (f"streamosr: error: {tmp_path / 'nope.mcap'}: no such file or folder; streamosr "
                                   "reads a recording (.mcap) or a bag (ROS 2: folder, metadata.yaml, .mcap or .db3; ROS 1: .bag)")
    assert main(["estimate", str(SAMPLE), "--out", str(tmp_path / "f.csv"), "--set", "nostep.x=1"]) == 2


def test_accuracy_needs_ground_truth(tmp_path):
    p = tmp_path / "f.csv"
    p.write_text("object,repetition,stiffness,viscosity,restitution,friction,valid,reason\ncup,0,1,1,1,1,True,\n")
    with pytest.raises(UserError, match="no ground truth columns"):
        accuracy(p)


def test_the_spec_runs_with_streamosr_run(tmp_path):
    out = tmp_path / "f.csv"
    proc = subprocess.run([sys.executable, "-m", "streamosr", "run", "pipelines/estimate.toml",
                           "--set", f"out.path={out}"], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 8 and all(r["valid"] == "True" for r in rows)


def _copy_without(src: Path, dst: Path, drop_topics: set[str]) -> None:
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as f, open(dst, "wb") as g:
        reader = make_reader(f)
        w = Writer(g)
        w.start()
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages():
            if channel.topic in drop_topics:
                continue
            if channel.id not in channels:
                if schema.id not in schemas:
                    schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                          schemas[schema.id])
            w.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
        w.finish()


def test_a_recording_without_ground_truth_has_no_true_columns(tmp_path):
    rec, out = tmp_path / "nogt.mcap", tmp_path / "f.csv"
    _copy_without(SAMPLE, rec, {"/haptics/ground_truth"})
    assert main(["estimate", str(rec), "--out", str(out)]) == 0
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == BASE_COLUMNS + ["session", "input"] and len(rows) == 8
    assert main(["estimate", str(rec), "--out", str(out), "--accuracy", str(tmp_path / "a.md")]) == 2


def test_a_recording_without_trials_is_an_error_naming_the_topics(tmp_path, capsys):
    rec, out = tmp_path / "empty.mcap", tmp_path / "f.csv"
    _copy_without(SAMPLE, rec, {"/haptics/trial", "/haptics/ground_truth"})
    assert main(["estimate", str(rec), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 2 and "nothing reached the estimators" in err
    assert "/haptics/force (432)" in err and "no trial started" in err
    assert not out.exists() and not (tmp_path / "f.csv.partial").exists()
