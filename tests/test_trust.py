"""Every stop tells the truth and loses nothing; every output error is one line, before any work.

The commands run in subprocesses as a user runs them. A stop is made deterministic by
freezing the process (SIGSTOP) once it has written something, sending the signal, then
letting it go on (SIGCONT): it cannot finish between the check and the signal.
"""

from __future__ import annotations

import csv
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from streamosr.cli import main

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "recordings" / "sample.mcap"
ENV = {**os.environ, "STREAMOSR_NO_PROGRESS": "1", "PYTHONPATH": str(ROOT)}


def streamosr(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "streamosr", *args], cwd=kw.pop("cwd", ROOT), env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def wait_for(path: Path, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        assert time.monotonic() < deadline, f"{path} did not appear"
        time.sleep(0.005)


def stop_now(proc: subprocess.Popen, sig: int) -> None:
    """Freeze, signal, thaw: the signal arrives while the command is mid-way."""
    proc.send_signal(signal.SIGSTOP)
    proc.send_signal(sig)
    proc.send_signal(signal.SIGCONT)


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    """A session long enough to stop mid-way (20 objects x 2 explorations)."""
    path = tmp_path_factory.mktemp("rec") / "s.mcap"
    p = streamosr("simulate", "--objects", "20", "--trials", "2", "--seed", "3", "--out", str(path))
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    return path


# exact: the engine replays the same messages through the same operators; outputs are compared as bytes
@pytest.mark.exact
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_estimate_stopped_then_resumed_writes_the_uninterrupted_csv(tmp_path, recording, sig):
    ref = tmp_path / "ref.csv"
    assert main(["estimate", str(recording), "--out", str(ref)]) == 0
    out, state = tmp_path / "f.csv", tmp_path / "c.npz"
    p = streamosr("estimate", str(recording), "--out", str(out), "--checkpoint", str(state))
    wait_for(tmp_path / "f.csv.partial", p)
    stop_now(p, sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 128 + sig
    line, = err.strip().splitlines()
    assert line.startswith(f"streamosr: interrupted by {signal.Signals(sig).name} after ")
    assert "feature rows written" in line and "f.csv.partial" in line and f"--resume {state}" in line
    assert not out.exists()
    with open(tmp_path / "f.csv.partial", newline="") as f:
        partial = list(csv.DictReader(f))
    with open(ref, newline="") as f:
        whole = list(csv.DictReader(f))
    # the rows written before the stop are the uninterrupted run's (the cut trial is not "invalid")
    assert partial and partial == whole[: len(partial)]
    p = streamosr("estimate", str(recording), "--out", str(out), "--resume", str(state))
    said, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    assert out.read_bytes() == ref.read_bytes()
    # the samples of this run are told apart from those estimated before the stop
    found = re.search(r"from ([\d,]+) samples \(([\d,]+) before the resume, ([\d,]+) in this run\)", said)
    total, before, now = (int(x.replace(",", "")) for x in found.groups())
    assert before > 0 and now > 0 and before + now == total
    assert not (tmp_path / "f.csv.partial").exists()


def test_replay_stopped_keeps_its_feature_rows_as_partial_not_as_a_finished_table(tmp_path, recording):
    """SIGINT mid-replay: exit 130, the rows so far in F.csv.partial (named in the one line),
    nothing under F.csv or the results' own name."""
    out, feats = tmp_path / "r.mcap", tmp_path / "f.csv"
    p = streamosr("replay", str(recording), "--out", str(out), "--features-out", str(feats),
                  "--known-classes", "12")
    wait_mid_way(p, recording, lo=0.5)  # explorations done (the reader runs a few chunks ahead)
    stop_now(p, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    line, = err.strip().splitlines()
    assert line.startswith("streamosr: interrupted by SIGINT after ") and f"{feats}.partial (" in line
    assert not feats.exists() and not out.exists()
    with open(tmp_path / "f.csv.partial", newline="") as f:
        assert list(csv.DictReader(f))


def _offset_in(pid: int, path: Path) -> int | None:
    """How far process ``pid`` has read ``path`` (its open descriptors' offsets), or None."""
    best = None
    try:
        for fd in os.listdir(f"/proc/{pid}/fd"):
            try:
                if os.path.realpath(f"/proc/{pid}/fd/{fd}") != str(path):
                    continue
                with open(f"/proc/{pid}/fdinfo/{fd}") as f:
                    pos = int(f.readline().split()[1])
            except (OSError, ValueError, IndexError):
                continue
            best = pos if best is None else max(best, pos)
    except OSError:
        return None
    return best


def wait_mid_way(p: subprocess.Popen, path: Path, lo: float = 0.1, hi: float = 0.8) -> None:
    """Return once process ``p`` is seen reading ``path`` between ``lo`` and ``hi`` of its size."""
    size = path.stat().st_size
    deadline = time.monotonic() + 60
    while True:
        assert p.poll() is None, f"the command ended before it was seen reading the middle of {path}"
        assert time.monotonic() < deadline, f"the command never reached the middle of {path}"
        pos = _offset_in(p.pid, path)
        if pos is not None and lo * size < pos < hi * size:
            return
        time.sleep(0.002)


def test_inspect_stopped_reports_a_partial_account_and_no_invalid_trial(tmp_path, recording):
    p = streamosr("inspect", str(recording), "--json")
    # inspect writes nothing while it reads: stop it once it is mid-way through the file
    wait_mid_way(p, recording)
    stop_now(p, signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    import json

    report = json.loads(out)
    assert report["stopped"] == "signal" and report["invalid_trials"] == 0
    assert report["account"].startswith("PARTIAL (interrupted)")
    assert err.count("\n") == 1 and "interrupted by SIGINT" in err


def test_ctrl_c_to_simulate_with_workers_exits_130_without_tracebacks(tmp_path):
    out = tmp_path / "s.mcap"
    p = streamosr("simulate", "--out", str(out), "--jobs", "2", start_new_session=True)
    wait_for(tmp_path / "s.mcap.partial", p)
    # Ctrl-C reaches the whole process group; the full session takes ~15 s, so no freeze is needed
    # (freezing the group with SIGSTOP can catch a pool worker mid-fork and leave it stopped)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "Traceback" not in err
    line, = err.strip().splitlines()
    assert "interrupted by SIGINT after" in line and "trials simulated; wrote nothing" in line
    assert not out.exists() and not (tmp_path / "s.mcap.partial").exists()


@pytest.mark.parametrize("argv,needle", [
    (["estimate", str(SAMPLE), "--out", "/proc/none/f.csv"], "--out /proc/none/f.csv: cannot write there"),
    (["estimate", str(SAMPLE), "--out", "{tmp}/f.csv", "--accuracy", "/proc/none/a.md"],
     "--accuracy /proc/none/a.md: cannot write there"),
    (["replay", str(SAMPLE), "--out", "/proc/none/r.mcap"], "--out /proc/none/r.mcap: cannot write there"),
    (["replay", str(SAMPLE), "--out", "{tmp}/r.mcap", "--plot", "/proc/none/p.png"], "--plot /proc/none/p.png"),
    (["replay", str(SAMPLE), "--out", "{tmp}/r.mcap", "--features-out", "/proc/none/f.csv"],
     "--features-out /proc/none/f.csv"),
    (["run", str(ROOT / "pipelines" / "example.toml"), "--set", "out.path='/proc/none/x.jsonl'"],
     "/proc/none/x.jsonl: cannot write there"),
    (["run", str(ROOT / "pipelines" / "example.toml"), "--set", "out.path='{tmp}/x.jsonl'",
      "--stats-json", "/proc/none/s.json"], "--stats-json /proc/none/s.json"),
    (["estimate", str(SAMPLE), "--out", "{tmp}/f.csv", "--checkpoint", "/proc/none/c.npz"], "--checkpoint"),
    (["experiment", "clustering", "--out", "/proc/none/exp"], "/proc/none/exp"),
    (["simulate", "--out", "/proc/none/s.mcap"], "/proc/none"),
])
def test_an_unwritable_output_is_one_line_exit_2_and_no_work(tmp_path, capsys, argv, needle):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # nothing done, nothing left


def test_live_with_an_unusable_training_csv_exits_2_with_the_reason(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("object,repetition,stiffness,viscosity,restitution,friction,valid,reason\n"
                   "cup,0,abc,1,0.5,0.3,True,\n")
    assert main(["live", "--train-features", str(bad), "--listen", "none", "--max-wait-s", "0.1"]) == 2
    assert "not a usable features CSV" in capsys.readouterr().err
    one = tmp_path / "one.csv"
    one.write_text("object,repetition,stiffness,viscosity,restitution,friction,valid,reason\n"
                   "cup,0,2000,10,0.5,0.3,True,\ncup,1,2100,11,0.5,0.3,True,\n")
    assert main(["live", "--train-features", str(one), "--listen", "none", "--max-wait-s", "0.1"]) == 2
    assert "needs at least 2 known classes" in capsys.readouterr().err


def test_evaluate_warns_when_training_rows_are_few(tmp_path, capsys):
    feats = tmp_path / "f.csv"
    assert main(["estimate", str(SAMPLE), "--out", str(feats)]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(feats), "--known-classes", "2", "--repetitions", "2"]) == 0
    err = capsys.readouterr().err
    assert "1 training rows per class" in err and "tau_nov and the class statistics are unreliable" in err


def test_replay_summary_states_the_ari_the_curve_ends_on(tmp_path, capsys):
    assert main(["replay", str(SAMPLE), "--out", str(tmp_path / "r.mcap"), "--json"]) == 0
    import json

    s = json.loads(capsys.readouterr().out)
    assert main(["replay", str(SAMPLE), "--out", str(tmp_path / "r2.mcap")]) == 0
    text = capsys.readouterr().out
    last = s["curve"]["ari"][-1]
    assert f"ARI online {last:.3f} over {s['metrics']['n_routed']} samples routed" in text


def test_worker_pools_end_quietly(tmp_path):
    """A pool's workers are ended with SIGTERM at its close: they must not print the parent's
    interrupt handling (a traceback) on a run that succeeds."""
    p = streamosr("simulate", "--objects", "2", "--trials", "2", "--jobs", "2", "--truth-csv", str(tmp_path / "t.csv"),
                  "--out", str(tmp_path / "s.mcap"))
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    assert "Traceback" not in err and (tmp_path / "t.csv").is_file()
