"""The CLI in a subprocess: results, --json, --stats, user mistakes, signals."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
H = "tests.engine.helpers"


def cli(*args: str, cwd: Path = ROOT, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "STREAMOSR_NO_PROGRESS": "1"}
    return subprocess.run([sys.executable, "-m", "streamosr", *args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=timeout)


def spec(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "p.toml"
    p.write_text(textwrap.dedent(text))
    return p


def test_help_on_every_command():
    out = cli("--help")
    assert out.returncode == 0
    commands = [c for c in ("run", "operators", "bench") if c in out.stdout]
    assert commands == ["run", "operators", "bench"]
    for c in commands:
        r = cli(c, "--help")
        assert r.returncode == 0, r.stderr
        assert "usage:" in r.stdout


def test_every_help_is_plain_text(capsys):
    """No reStructuredText or Markdown markup in any command's help (the haptic commands' too)."""
    import re

    from streamosr.cli import build_parser

    parser = build_parser()
    for name, sub in [("streamosr", parser), *parser.commands.items()]:
        text = sub.format_help()
        for mark in ("``", ":func:", ":mod:", ":class:", ">>>"):
            assert mark not in text, (name, mark)
        assert not re.search(r"(?<!\w)`[^`]+`", text), name
        assert not re.search(r"\*\*[A-Za-z][^*]*[A-Za-z]\*\*", text), name  # (key expressions keep their **)


def test_a_mistyped_option_shows_its_commands_usage():
    r = cli("run", "pipelines/example.toml", "--stast")
    assert r.returncode == 2
    assert r.stderr.startswith("usage: streamosr run ")
    assert r.stderr.rstrip().endswith("streamosr run: error: unrecognized arguments: --stast (did you mean --stats?)")


def test_run_json_and_stats(tmp_path):
    out_file = tmp_path / "out.jsonl"
    p = spec(tmp_path, f"""
        [steps.src]
        operator = "{H}:Numbers"
        settings = {{ count = 5 }}
        [steps.out]
        operator = "jsonl-sink"
        inputs = ["src"]
        settings = {{ path = "{out_file}" }}
    """)
    r = cli("run", str(p), "--json", "--set", "src.count=7")
    assert r.returncode == 0, r.stderr
    js = json.loads(r.stdout)
    assert js["stopped"] == "end"
    assert js["steps"]["out"]["messages_in"] == 7
    lines = out_file.read_text().splitlines()
    assert [json.loads(line)["payload"] for line in lines] == list(range(7))
    r = cli("run", str(p), "--stats")
    assert r.returncode == 0
    assert "messages" in r.stdout and "step" in r.stderr and "operator" in r.stderr


@pytest.mark.parametrize(
    "args, expected",
    [
        (("run", "missing.toml"), "missing.toml: pipeline spec not found"),
        (("run", "{bad}"), "unknown operator 'nope'"),
        (("run", "{good}", "--set", "src.count=-2"), "setting 'count' must be an integer >= 0; got -2"),
        (("run", "{good}", "--set", "count"), "expected STEP.SETTING=VALUE"),
        (("bench", "nothing"), "unknown benchmark 'nothing'"),
        (("bench", "engine", "--ros2"), "bench engine --ros2: engine has no ROS 2 variant"),
        (("bench", "source", "--ros2"), "bench source --ros2: source has no ROS 2 variant (those that have: live)"),
        (("bench", "engine", "--runs", "2"), "bench engine --runs: engine reports the best of --repeats"),
        (("bench", "source", "--runs", "2"), "bench source --runs: only live (not --ros2) reports every run"),
        (("bench", "live", "--ros2", "--runs", "2"), "bench live --ros2 --runs: only live (not --ros2)"),
        (("bench", "live", "--runs", "0"), "--runs 0: expected a number of runs of at least 1"),
    ],
)
def test_user_mistakes_are_one_line_exit_2(tmp_path, args, expected):
    bad = spec(tmp_path, '[steps.a]\noperator = "nope"\n')
    good = tmp_path / "good.toml"
    good.write_text(f'[steps.src]\noperator = "{H}:Numbers"\n[steps.o]\noperator = "memory-sink"\ninputs=["src"]\n')
    args = tuple(a.format(bad=bad, good=good) for a in args)
    r = cli(*args, cwd=tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    assert expected in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert r.stderr.startswith("streamosr: error: ")


def test_operators_lists_builtins_json():
    r = cli("operators", "--json")
    assert r.returncode == 0, r.stderr
    names = {row["name"] for row in json.loads(r.stdout)}
    assert {"passthrough", "jsonl-sink", "csv-sink", "mcap-source"} <= names


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_cleanly_says_so_and_leaves_a_partial_file(tmp_path, sig):
    out_file = tmp_path / "out.jsonl"
    p = spec(tmp_path, f"""
        [steps.src]
        operator = "{H}:Slow"
        settings = {{ period = 0.005 }}
        [steps.sum]
        operator = "{H}:Summer"
        inputs = ["src"]
        settings = {{ every = 10 }}
        [steps.out]
        operator = "jsonl-sink"
        inputs = ["sum"]
        settings = {{ path = "{out_file}" }}
    """)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "STREAMOSR_NO_PROGRESS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "streamosr", "run", str(p), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    time.sleep(1.5)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 128 + sig, err
    name = signal.Signals(sig).name
    line, = err.strip().splitlines()  # one line, no traceback
    assert line.startswith(f"streamosr: interrupted by {name} after ") and "out.jsonl.partial" in line
    js = json.loads(out)
    assert js["stopped"] == "signal" and js["signal"] == name and js["messages_read"] > 0
    assert not out_file.exists()  # an interrupted run never looks finished
    lines = (tmp_path / "out.jsonl.partial").read_text().splitlines()
    assert lines and all(json.loads(x)["topic"] == "/sum" for x in lines)  # whole lines, no flush


def test_bench_engine_runs_small():
    r = cli("bench", "engine", "--samples", "20000", "--repeats", "1", "--json")
    assert r.returncode == 0, r.stderr
    js = json.loads(r.stdout)
    assert js["samples"] == 20000
    assert js["ratio_engine_to_loop"] > 0


def test_bench_without_json_prints_aligned_text_of_the_same_figures():
    r = cli("bench", "engine", "--samples", "20000", "--repeats", "1")
    assert r.returncode == 0, r.stderr
    lines = dict(line.split(None, 1) for line in r.stdout.splitlines())
    assert lines["samples"].strip() == "20000" and float(lines["ratio_engine_to_loop"]) > 0
    assert "{" not in r.stdout  # no raw dict dumps
