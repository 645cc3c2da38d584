"""``streamosr estimate DIR``: a dataset of recordings to one table, incrementally, here or on Dask."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from streamosr.cli import main
from streamosr_haptics.workflows.commands.estimate import estimate_dataset

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "recordings" / "sample.mcap"


def _dataset(folder: Path, n: int, start: int = 0) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for k in range(start, start + n):
        shutil.copyfile(SAMPLE, folder / f"r{k:02d}.mcap")
        out.append(folder / f"r{k:02d}.mcap")
    return out


def _singles(paths: list[Path], tmp: Path) -> bytes:
    """The concatenation of one `estimate` run per input (the header once)."""
    parts = []
    for i, p in enumerate(sorted(paths)):
        out = tmp / f"single{i}.csv"
        assert main(["estimate", str(p), "--out", str(out)]) == 0
        lines = out.read_bytes().splitlines(keepends=True)
        parts += lines if i == 0 else lines[1:]
    return b"".join(parts)


def test_a_folder_is_the_concatenation_of_its_inputs_and_an_update_processes_only_the_new(tmp_path):
    d = tmp_path / "d"
    first = _dataset(d, 3)
    out = tmp_path / "f.csv"
    s = estimate_dataset([str(d)], str(out), quiet=True)
    assert (s["processed"], s["reused"]) == (3, 0)
    man = json.loads(Path(str(out) + ".manifest.json").read_text())
    assert [e["input"] for e in man["inputs"]] == [str(p) for p in first]
    assert all(e["status"] == "ok" and e["rows"] == 8 and len(e["sha256"]) == 64 for e in man["inputs"])
    assert man["config"]["pipeline"]["sha256"] and man["complete"] is True
    # five recordings more: only they are processed; the table is the one a fresh run writes
    added = _dataset(d, 5, start=3)
    s = estimate_dataset([str(d)], str(out), quiet=True)
    assert (s["processed"], s["reused"], s["rows"]) == (5, 3, 64)
    assert out.read_bytes() == _singles(first + added, tmp_path)
    # a changed input is processed again; another configuration reuses nothing
    shutil.copyfile(tmp_path / "single0.csv", d / "notes.txt")  # not an input: ignored
    with open(d / "r01.mcap", "ab") as f:
        f.write(b"\0")
    s = estimate_dataset([str(d)], str(out), quiet=True)
    assert (s["processed"], s["reused"]) == (1, 7)
    s = estimate_dataset([str(d)], str(out), quiet=True, overrides=["steady.window_s=1.5"])
    assert (s["processed"], s["reused"]) == (8, 0)


def test_a_damaged_input_is_flagged_the_others_processed_exit_2(tmp_path, capsys):
    d = tmp_path / "d"
    _dataset(d, 2)
    (d / "r02.mcap").write_bytes(SAMPLE.read_bytes()[:300_000])
    out = tmp_path / "f.csv"
    assert main(["estimate", str(d / "*.mcap"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"streamosr: error: 1 of 3 input(s) could not be processed: {d / 'r02.mcap'}: ")
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 17 and sum(r["valid"] == "True" for r in rows) == 16
    bad, = (r for r in rows if r["input"] == str(d / "r02.mcap"))
    assert bad["valid"] == "False" and bad["reason"].startswith("input: ")
    # the damage, not the task's temporary files (what one input run alone adds to its error)
    for said in (err[-1], bad["reason"]):
        assert "streamosr-estimate-" not in said and "on_damage" not in said
    # the failed input is tried again next time (the others are reused)
    assert main(["estimate", str(d), "--out", str(out), "--json"]) == 2
    said = json.loads(capsys.readouterr().out)
    assert (said["processed"], said["reused"]) == (1, 2)


def test_a_truncated_input_is_named_by_its_damage_not_by_its_task_s_temporary_files(tmp_path, capsys):
    """Run alone, a cut recording's error adds the .partial it wrote and the on_damage setting;
    in a dataset that file is the task's temporary one, so the dataset names the damage only."""
    d = tmp_path / "d"
    _dataset(d, 1)
    (d / "r01.mcap").write_bytes(SAMPLE.read_bytes()[: int(SAMPLE.stat().st_size * 0.7)])
    out = tmp_path / "f.csv"
    assert main(["estimate", str(d), "--out", str(out)]) == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    with open(out, newline="") as f:
        bad = [r for r in csv.DictReader(f) if r["input"] == str(d / "r01.mcap")]
    assert bad and all(r["valid"] == "False" for r in bad)
    for said in (last, bad[0]["reason"]):
        assert "truncated at byte" in said, said
        assert "streamosr-estimate-" not in said and ".partial" not in said and "on_damage" not in said


def test_a_list_file_and_user_mistakes(tmp_path, capsys):
    d = tmp_path / "d"
    paths = _dataset(d, 2)
    lst = tmp_path / "inputs.txt"
    lst.write_text(f"# two recordings\n{paths[1]}\nd/{paths[0].name}\n")
    out = tmp_path / "f.csv"
    assert main(["estimate", str(lst), "--out", str(out)]) == 0
    assert out.read_bytes() == _singles(paths, tmp_path)
    capsys.readouterr()
    assert main(["estimate", str(tmp_path / "none*.mcap"), "--out", str(out)]) == 2
    assert "the pattern matches no file" in capsys.readouterr().err
    assert main(["estimate", str(d), "--out", str(out), "--jobs", "0"]) == 2
    assert main(["estimate", str(d), "--out", str(tmp_path / "g.csv"), "--resume"]) == 2
    assert "no interrupted run to continue" in capsys.readouterr().err


def _workers_cluster():
    # deferred: dask only where a test runs a cluster
    import logging

    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address="127.0.0.1:0", silence_logs=logging.CRITICAL)
    return cluster, Client(cluster)


@pytest.mark.slow  # a 2-process cluster, one worker killed: the full tier (test_jobs_2_... stays fast)
def test_on_dask_a_killed_worker_leaves_every_input_exactly_once(tmp_path):
    d = tmp_path / "d"
    paths = _dataset(d, 6)
    ref = tmp_path / "ref.csv"
    estimate_dataset([str(d)], str(ref), quiet=True)
    cluster, client = _workers_cluster()
    try:
        pids = client.run(os.getpid)  # {worker address: pid}
        out = tmp_path / "f.csv"
        box: dict = {}
        run = threading.Thread(target=lambda: box.update(s=estimate_dataset(
            [str(d)], str(out), quiet=True, scheduler=cluster.scheduler_address)))
        run.start()
        killed = None
        deadline = time.monotonic() + 60
        while killed is None and time.monotonic() < deadline and run.is_alive():
            busy = {w: ts for w, ts in client.processing().items() if ts}
            if busy:  # a worker with a task of ours running: kill it mid-task
                victim = next(iter(busy))
                os.kill(pids[victim], signal.SIGKILL)
                killed = victim
            time.sleep(0.02)
        run.join(timeout=120)
        assert killed is not None and not run.is_alive()
    finally:
        client.close()
        cluster.close()
    assert box["s"]["processed"] == 6 and not box["s"]["failed"]
    assert out.read_bytes() == ref.read_bytes() == _singles(paths, tmp_path)


def test_jobs_2_runs_a_local_cluster_with_the_same_table(tmp_path, capsys):
    d = tmp_path / "d"
    _dataset(d, 3)
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert main(["estimate", str(d), "--out", str(a)]) == 0
    assert main(["estimate", str(d), "--out", str(b), "--jobs", "2"]) == 0
    assert "as tasks on Dask scheduler tcp://127.0.0.1:" in capsys.readouterr().err
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize("sig", [signal.SIGINT])
def test_stopped_then_resumed_keeps_the_inputs_done(tmp_path, sig):
    d = tmp_path / "d"
    _dataset(d, 8)
    ref = tmp_path / "ref.csv"
    estimate_dataset([str(d)], str(ref), quiet=True)
    out = tmp_path / "f.csv"
    man = Path(str(out) + ".partial.manifest.json")
    p = subprocess.Popen([sys.executable, "-m", "streamosr", "estimate", str(d), "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    deadline = time.monotonic() + 60
    while not man.exists() and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.01)
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    # the signal follows the first input's entry within one 10 ms poll; seven more inputs take
    # seconds: a run that ended anyway did not stop on it
    assert p.returncode != 0, f"the estimate ran to its end after SIGINT: {err}"
    assert p.returncode == 128 + sig, err
    line = err.strip().splitlines()[-1]
    assert line.startswith(f"streamosr: interrupted by {signal.Signals(sig).name} with ") and "--resume" in line
    done = json.loads(man.read_text())["inputs"]
    assert 1 <= len(done) < 8 and not out.exists()
    p = subprocess.run([sys.executable, "-m", "streamosr", "estimate", str(d), "--out", str(out), "--resume",
                        "--json"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 0, p.stderr
    said = json.loads(p.stdout)
    assert (said["reused"], said["processed"]) == (len(done), 8 - len(done))
    assert out.read_bytes() == ref.read_bytes()
    assert not Path(str(out) + ".partial").exists() and not man.exists()


def test_a_single_input_run_writes_the_manifest_a_dataset_run_reuses(tmp_path, capsys):
    d = tmp_path / "d"
    first, = _dataset(d, 1)
    out = tmp_path / "f.csv"
    assert main(["estimate", str(first), "--out", str(out)]) == 0
    man = json.loads(Path(str(out) + ".manifest.json").read_text())
    assert [(e["input"], e["rows"], e["status"]) for e in man["inputs"]] == [(str(first), 8, "ok")]
    _dataset(d, 2, start=1)
    capsys.readouterr()
    assert main(["estimate", str(d), "--out", str(out), "--json"]) == 0
    said = json.loads(capsys.readouterr().out)
    assert (said["processed"], said["reused"], said["rows"]) == (2, 1, 24)


def test_inputs_at_once_run_their_estimators_on_one_thread_each(capsys):
    """Inputs on workers of their own get one thread each (the spec's 2 would oversubscribe the
    cores the workers already share); a --set of a step's threads still wins."""
    import tomllib

    from streamosr_haptics.workflows.commands.estimate import estimate

    def threads(**kw):
        sample = Path(__file__).resolve().parents[2] / "recordings" / "sample.mcap"
        estimate([str(sample)], "unused.csv", print_spec=True, **kw)
        steps = tomllib.loads(capsys.readouterr().out)["steps"]
        return {n: s.get("settings", {}).get("threads") for n, s in steps.items() if n in ("tap", "indent", "slide")}

    assert threads() == {"tap": 2, "indent": 2, "slide": 2}  # pipelines/estimate.toml
    assert threads(threads=1) == {"tap": 1, "indent": 1, "slide": 1}
    assert threads(threads=1, overrides=["indent.threads=3"])["indent"] == 3
