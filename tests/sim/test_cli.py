"""``streamosr simulate``: a tiny session in a subprocess, and every user mistake as one line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from streamosr.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_tiny_session_in_a_subprocess(tmp_path):
    out = tmp_path / "tiny.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "STREAMOSR_NO_PROGRESS": "1"}
    r = subprocess.run([sys.executable, "-m", "streamosr", "simulate", "--out", str(out), "--objects", "1",
                        "--trials", "1", "--seed", "2", "--json"],
                       capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["samples"] == 27_000 and res["trials"] == 3 and res["path"] == str(out)
    assert out.stat().st_size == res["bytes"]
    assert res["bytes_per_sample"] < 32


def test_recording_to_a_pipe_equals_the_file(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "STREAMOSR_NO_PROGRESS": "1"}
    args = [sys.executable, "-m", "streamosr", "simulate", "--objects", "1", "--trials", "1", "--jobs", "1"]
    piped = subprocess.run([*args, "--out", "-"], capture_output=True, cwd=tmp_path, env=env, timeout=300)
    assert piped.returncode == 0, piped.stderr
    assert b"<stdout>: 3 trials" in piped.stderr
    assert subprocess.run([*args, "--out", "f.mcap"], cwd=tmp_path, env=env, timeout=300,
                          capture_output=True).returncode == 0
    assert piped.stdout == (tmp_path / "f.mcap").read_bytes()


def test_truth_csv_and_difficulty(tmp_path, capsys):
    csv_path = tmp_path / "truth.csv"
    assert main(["simulate", "--truth-csv", str(csv_path), "--objects", "3", "--trials", "2"]) == 0
    lines = csv_path.read_text().splitlines()
    assert lines[0] == "object,repetition,stiffness,viscosity,restitution,friction" and len(lines) == 7
    assert capsys.readouterr().out == f"{csv_path}: the true features of 6 explorations (3 objects x 2, seed 0)\n"
    # --difficulty on a features CSV (the full session's is reported in docs/SIMULATOR.md)
    rng = np.random.default_rng(1)
    feats = tmp_path / "features.csv"
    rows = ["object,repetition,stiffness,viscosity,restitution,friction,valid,reason"]
    for i in range(16):
        c = rng.normal(0, 1, 4)
        for r in range(12):
            z = c + rng.normal(0, 0.3, 4)
            rows.append(f"o{i},{r},{np.exp(z[0]):.6g},{np.exp(z[1]):.6g},{z[2]:.6g},{z[3]:.6g},True,")
    feats.write_text("\n".join(rows) + "\n")
    capsys.readouterr()
    assert main(["simulate", "--difficulty", "--features", str(feats), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)["difficulty"]
    assert set(res) == {"gnb_recognition", "kmeans_ari", "dbscan_ari", "protocol"}
    assert 0.5 < res["gnb_recognition"]["mean"] <= 1.0 and res["gnb_recognition"]["paper"] == 0.956
    assert res["protocol"]["rows"] == 16 * 12 and res["protocol"]["objects"] == 16
    assert res["kmeans_ari"]["within"] == (abs(res["kmeans_ari"]["mean"] - 0.64) <= 0.06)


@pytest.mark.parametrize(("args", "match"), [
    (["--out", "x.mcap", "--objects", "0"], r"--objects must be an integer in \[1, 20\]; got '0'"),
    (["--out", "x.mcap", "--objects", "many"], r"--objects must be an integer in \[1, 20\]; got 'many'"),
    (["--out", "x.mcap", "--trials", "-3"], r"--trials must be an integer >= 1; got '-3'"),
    (["--out", "x.mcap", "--seed", "1.5"], r"--seed must be an integer >= 0; got '1.5'"),
    (["--out", "x.mcap", "--jobs", "0"], r"--jobs must be an integer >= 1; got '0'"),
    ([], r"give --out FILE"),
    (["--out", "no/such/dir/x.mcap"], r"--out 'no/such/dir/x.mcap': directory .* does not exist"),
    (["--out", "."], r"--out '.' is a directory"),
    (["--difficulty", "--objects", "1"], r"--difficulty needs >= 14 objects \(12 known, 2 novel\)"),
    (["--difficulty", "--features", "nope.csv"], r"--features 'nope.csv': no such file"),
    (["--out", "x.mcap", "--features", "f.csv"], r"--features is used by --difficulty"),
    (["--out", "-", "--json"], r"--out - uses standard output for the recording"),
])
def test_bad_arguments_one_line_exit_2(args, match, capsys, tmp_path, monkeypatch):
    import re

    monkeypatch.chdir(tmp_path)
    assert main(["simulate", *args]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("streamosr: error: ") and re.search(match, err), err
    assert not list(tmp_path.glob("*.mcap*"))
