"""``streamosr replay DIR`` and ``streamosr inspect DIR``: datasets through the dataset runner, URLs too."""

from __future__ import annotations

import hashlib
import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from streamosr.cli import main
from streamosr.errors import Interrupted

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.xdist_group("dataset-replay")  # the module's recordings are simulated once, on one worker


@pytest.fixture(scope="module")
def recs(tmp_path_factory) -> list[Path]:
    """Three small seeded sessions (3 objects, 2 explorations each, 100 Hz): different bytes, ~1 s to replay."""
    d = tmp_path_factory.mktemp("sims")
    out = []
    for seed in (1, 2, 3):
        p = d / f"s{seed}.mcap"
        assert main(["simulate", "--objects", "3", "--trials", "2", "--rate", "100", "--seed", str(seed),
                     "--jobs", "1", "--out", str(p)]) == 0
        out.append(p)
    return out


@pytest.fixture(scope="module")
def alone(recs, tmp_path_factory) -> dict[str, bytes]:
    """Each recording's results file, replayed alone (`streamosr replay REC --out R.mcap`)."""
    d = tmp_path_factory.mktemp("alone")
    out = {}
    for p in recs:
        res = d / f"{p.stem}.mcap"
        assert main(["replay", str(p), "--out", str(res)]) == 0
        out[p.stem] = res.read_bytes()
    return out


def _folder(d: Path, recs: list[Path]) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    for p in recs:
        shutil.copyfile(p, d / p.name)
    return d


def _results(folder: Path) -> dict[str, bytes]:
    return {p.name.removesuffix(".results.mcap"): p.read_bytes() for p in sorted(folder.glob("*.results.mcap"))}


def test_replay_of_a_folder_equals_each_input_alone_and_an_update_replays_only_the_new(recs, alone, tmp_path,
                                                                                       capsys):
    d = _folder(tmp_path / "d", recs[:2])
    out = tmp_path / "res"
    capsys.readouterr()
    assert main(["replay", str(d), "--out", str(out)]) == 0
    text = capsys.readouterr().out.splitlines()
    assert [ln.split(":")[0] for ln in text[:2]] == [str(d / "s1.mcap"), str(d / "s2.mcap")]
    assert text[2].startswith("total: 2 input(s), 2 replayed; 12 explorations")
    assert _results(out) == {k: alone[k] for k in ("s1", "s2")}  # byte for byte
    man = json.loads((tmp_path / "res.manifest.json").read_text())
    assert man["complete"] is True and man["layout"] == "files"
    for e, p in zip(man["inputs"], recs[:2]):
        assert e["sha256"] == hashlib.sha256(p.read_bytes()).hexdigest() and e["status"] == "ok"
        assert e["files"] == {f"{p.stem}.results.mcap": hashlib.sha256(alone[p.stem]).hexdigest()}
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    # a third recording: only it is replayed; the others' files are left as they were
    _folder(d, recs[2:])
    assert main(["replay", str(d), "--out", str(out), "--json"]) == 0
    said = json.loads(capsys.readouterr().out)
    assert (said["processed"], said["reused"], said["inputs"]) == (1, 2, 3)
    assert [(r["input"], r["reused"]) for r in said["replays"]] == [
        (str(d / "s1.mcap"), True), (str(d / "s2.mcap"), True), (str(d / "s3.mcap"), False)]
    assert said["replays"][0]["rows"] == said["replays"][0]["rows"] and said["explorations"] == 18
    assert _results(out) == alone
    assert {n: out.joinpath(n).stat().st_mtime_ns for n in before} == before
    assert not (tmp_path / "res.partial").exists() and not (tmp_path / "res.partial.manifest.json").exists()
    # another configuration replays everything
    assert main(["replay", str(d), "--out", str(out), "--seed", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["processed"] == 3


def test_a_damaged_input_is_named_the_others_replayed_exit_2_and_retried_next_time(recs, alone, tmp_path, capsys):
    d = _folder(tmp_path / "d", recs[:1])
    (d / "s9.mcap").write_bytes(recs[1].read_bytes()[:100_000])
    out = tmp_path / "res"
    capsys.readouterr()
    assert main(["replay", str(d / "*.mcap"), "--out", str(out)]) == 2
    cap = capsys.readouterr()
    assert f"{d / 's9.mcap'}: failed: " in cap.out
    last = cap.err.strip().splitlines()[-1]
    assert last.startswith(f"streamosr: error: 1 of 2 input(s) could not be replayed: {d / 's9.mcap'}: ")
    assert ".partial" not in last and "on_damage" not in last
    assert _results(out) == {"s1": alone["s1"]}
    man = json.loads((tmp_path / "res.manifest.json").read_text())
    assert [e["status"] for e in man["inputs"]] == ["ok", "failed"] and man["inputs"][1]["reason"]
    shutil.copyfile(recs[1], d / "s9.mcap")  # repaired: only it is replayed
    assert main(["replay", str(d), "--out", str(out), "--json"]) == 0
    said = json.loads(capsys.readouterr().out)
    assert (said["processed"], said["reused"], said["failed"]) == (1, 1, {})
    assert _results(out) == {"s1": alone["s1"], "s9": alone["s2"]}


@pytest.mark.slow  # a LocalCluster of 2 worker processes (about 20 s); the fast tier runs Dask in-process below
def test_a_list_file_of_file_urls_on_a_local_cluster_gives_the_same_bytes(recs, alone, tmp_path, capsys):
    lst = tmp_path / "inputs.txt"
    lst.write_text("# two recordings, as URLs the workers read\n" + "".join(f"{p.as_uri()}\n" for p in recs[:2]))
    out = tmp_path / "res"
    capsys.readouterr()
    assert main(["replay", str(lst), "--out", str(out), "--jobs", "2"]) == 0
    cap = capsys.readouterr()
    assert "as tasks on Dask scheduler tcp://127.0.0.1:" in cap.err
    assert _results(out) == {k: alone[k] for k in ("s1", "s2")}
    man = json.loads((tmp_path / "res.manifest.json").read_text())
    assert [e["input"] for e in man["inputs"]] == [p.as_uri() for p in recs[:2]]
    assert [e["sha256"] for e in man["inputs"]] == [hashlib.sha256(p.read_bytes()).hexdigest() for p in recs[:2]]


@pytest.fixture
def memfs(recs):
    """The recordings in fsspec's in-memory file system (this process only), removed afterwards."""
    import fsspec

    fs = fsspec.filesystem("memory")
    for p in recs[:2]:
        fs.pipe(f"/ds/{p.name}", p.read_bytes())
    fs.pipe("/ds/notes.txt", b"not an input")
    yield fs
    fs.rm("/ds", recursive=True)


def test_memory_urls_are_copied_and_read_by_the_tasks(memfs, recs, alone, tmp_path, capsys):
    out = tmp_path / "res"
    capsys.readouterr()
    assert main(["replay", "memory://ds/", "--out", str(out), "--json"]) == 0
    said = json.loads(capsys.readouterr().out)
    assert [r["input"] for r in said["replays"]] == ["memory:///ds/s1.mcap", "memory:///ds/s2.mcap"]
    assert said["replays"][0]["recordings"] == ["memory:///ds/s1.mcap"]
    assert _results(out) == {k: alone[k] for k in ("s1", "s2")}
    man = json.loads((tmp_path / "res.manifest.json").read_text())
    assert [e["sha256"] for e in man["inputs"]] == [hashlib.sha256(p.read_bytes()).hexdigest() for p in recs[:2]]
    # the same again: nothing is read but the digests; a changed object is replayed again
    assert main(["replay", "memory://ds/*.mcap", "--out", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["processed"] == 0
    memfs.pipe("/ds/s2.mcap", recs[2].read_bytes())
    assert main(["replay", "memory://ds/*.mcap", "--out", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["processed"] == 1
    assert _results(out) == {"s1": alone["s1"], "s2": alone["s3"]}


def test_inspect_a_dataset_of_memory_urls_on_an_in_process_cluster(memfs, recs, tmp_path, capsys):
    # deferred: dask only where a test runs a cluster
    import logging

    from distributed import LocalCluster

    memfs.pipe("/ds/s9.mcap", recs[2].read_bytes()[:100_000])
    assert main(["inspect", str(recs[0]), "--json"]) == 0
    one = json.loads(capsys.readouterr().out)
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp", host="127.0.0.1",
                      dashboard_address="127.0.0.1:0", silence_logs=logging.CRITICAL) as cluster:
        assert main(["inspect", "memory://ds", "--scheduler", cluster.scheduler_address, "--json"]) == 2
    cap = capsys.readouterr()
    said = json.loads(cap.out)
    assert (said["inputs"], said["inspected"], said["ok"]) == (3, 3, False)
    assert list(said["failed"]) == ["memory:///ds/s9.mcap"]
    first = said["reports"][0]
    assert first["input"] == first["paths"][0] == "memory:///ds/s1.mcap"
    assert {k: first[k] for k in ("messages", "trials", "valid_trials", "topics", "trials_per_object")} == \
        {k: one[k] for k in ("messages", "trials", "valid_trials", "topics", "trials_per_object")}
    assert said["reports"][2]["damage"] and said["trials"] == 2 * one["trials"]
    assert cap.err.strip().splitlines()[-1].startswith(
        "streamosr: error: 1 of 3 input(s) damaged or unreadable: memory:///ds/s9.mcap: ")


def test_inspect_of_one_input_is_unchanged_and_of_a_folder_a_report_each(recs, tmp_path, capsys):
    d = _folder(tmp_path / "d", recs[:2])
    capsys.readouterr()
    assert main(["inspect", str(recs[0])]) == 0
    one = capsys.readouterr().out
    assert one.startswith(f"files:      {recs[0]} (")
    assert main(["inspect", str(d / "s1*.mcap")]) == 0  # a pattern naming one input: that input, as always
    assert capsys.readouterr().out == one.replace(str(recs[0]), str(d / "s1.mcap"))
    assert main(["inspect", str(d)]) == 0
    text = capsys.readouterr().out
    parts = text.split("\n\n")
    assert parts[0].splitlines()[0] == f"== {d / 's1.mcap'} =="
    assert "\n".join(parts[0].splitlines()[1:]) == one.rstrip("\n").replace(str(recs[0]), str(d / "s1.mcap"))
    assert parts[-1].startswith("total: 2 of 2 input(s) inspected; ")


@pytest.mark.parametrize(("cmd", "said"), [
    (["replay", "s3://bucket/runs/"], "s3://bucket/runs/: reading s3:// URLs needs the s3fs package (pip install s3fs)"),
    (["inspect", "gs://bucket/r.mcap"], "gs://bucket/r.mcap: reading gs:// URLs needs the gcsfs package"),
    (["replay", "nosuch://x/r.mcap"], "nosuch://x/r.mcap: no fsspec file system reads nosuch:// URLs"),
    (["inspect", "memory://none/r.mcap"], "memory://none/r.mcap: no such file or folder"),
    (["replay", "memory://none/*.mcap"], "memory://none/*.mcap: the pattern matches no file or folder"),
    (["replay", "{d}", "--out", "{tmp}/r.mcap"], "a dataset writes one results file per input into a folder"),
    (["replay", "{d}", "--out", "{d}"], "holds the input"),
    (["replay", "{d}", "--out", "{tmp}/res", "--plot", "{tmp}/p.png"], "--plot is for one input"),
    (["replay", "{d}", "--out", "{tmp}/res", "--resume"], "no interrupted run to continue"),
    (["replay", "{d}", "--jobs", "0"], "--jobs must be an integer >= 1"),
    (["replay", "{d}/s1.mcap", "--resume"], "no interrupted run to continue"),
    (["inspect", "{d}", "{tmp}/none*.mcap"], "the pattern matches no file or folder"),
])
def test_user_mistakes_are_one_line_exit_2(recs, tmp_path, capsys, cmd, said):
    d = _folder(tmp_path / "d", recs[:2])
    capsys.readouterr()
    assert main([c.format(d=d, tmp=tmp_path) for c in cmd]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and said in err, err


def test_replay_stopped_by_sigterm_leaves_a_partial_run_that_resume_completes(recs, alone, tmp_path, capsys,
                                                                               monkeypatch):
    from streamosr_haptics.workflows.commands import replay as mod

    d = _folder(tmp_path / "d", recs)
    out = tmp_path / "res"
    real = mod.replay

    def stopped_at_s2(recordings, **kw):
        if Path(recordings[0]).name == "s2.mcap":
            raise Interrupted(signal.SIGTERM, "after 5 messages")
        return real(recordings, **kw)

    monkeypatch.setattr(mod, "replay", stopped_at_s2)
    capsys.readouterr()
    assert main(["replay", str(d), "--out", str(out)]) == 143
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("streamosr: interrupted by SIGTERM with 1 of 3 input(s) done; wrote ") and "--resume" in err
    assert not out.exists() and not (tmp_path / "res.manifest.json").exists()  # never looks finished
    man = json.loads((tmp_path / "res.partial.manifest.json").read_text())
    assert man["complete"] is False and [e["input"] for e in man["inputs"]] == [str(d / "s1.mcap")]
    assert _results(tmp_path / "res.partial") == {"s1": alone["s1"]}
    monkeypatch.setattr(mod, "replay", real)
    assert main(["replay", str(d), "--out", str(out), "--resume", "--json"]) == 0
    said = json.loads(capsys.readouterr().out)
    assert (said["reused"], said["processed"]) == (1, 2)
    assert _results(out) == alone
    assert not (tmp_path / "res.partial").exists() and not (tmp_path / "res.partial.manifest.json").exists()


def test_inspect_stopped_prints_the_reports_done_marked_partial(recs, tmp_path, capsys, monkeypatch):
    from streamosr_haptics.workflows.commands import inspect as mod

    d = _folder(tmp_path / "d", recs)
    real = mod.inspect_recording

    def stopped_at_s2(paths, **kw):
        if Path(paths[0]).name == "s2.mcap":
            raise Interrupted(signal.SIGINT)
        return real(paths, **kw)

    monkeypatch.setattr(mod, "inspect_recording", stopped_at_s2)
    capsys.readouterr()
    assert main(["inspect", str(d), "--json"]) == 130
    cap = capsys.readouterr()
    said = json.loads(cap.out)
    assert said["stopped"] == "signal" and [r["input"] for r in said["reports"]] == [str(d / "s1.mcap")]
    assert cap.err.strip().splitlines()[-1].startswith("streamosr: interrupted by SIGINT with 1 of 3 input(s) done")


@pytest.mark.slow  # a real signal to a subprocess; the fast tier stops a run in-process (SIGTERM test above)
def test_sigint_on_a_replay_of_a_folder_exits_130_and_resume_finishes_it(recs, alone, tmp_path):
    d = tmp_path / "d"
    d.mkdir()
    for k in range(8):  # the same recording eight times: results identical to it alone
        shutil.copyfile(recs[0], d / f"r{k}.mcap")
    out = tmp_path / "res"
    man = tmp_path / "res.partial.manifest.json"
    p = subprocess.Popen([sys.executable, "-m", "streamosr", "replay", str(d), "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    deadline = time.monotonic() + 120
    while not man.exists() and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.01)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    # the signal follows the first input's entry within one 10 ms poll; seven more inputs take
    # seconds: a run that ended anyway did not stop on it
    assert p.returncode != 0, f"the replay ran to its end after SIGINT: {err}"
    assert p.returncode == 130, err
    assert err.strip().splitlines()[-1].startswith("streamosr: interrupted by SIGINT with ")
    assert not (tmp_path / "res.manifest.json").exists()
    done = json.loads(man.read_text())["inputs"]
    assert 1 <= len(done) < 8
    r = subprocess.run([sys.executable, "-m", "streamosr", "replay", str(d), "--out", str(out), "--resume", "--json"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    said = json.loads(r.stdout)
    assert (said["reused"], said["processed"]) == (len(done), 8 - len(done))
    assert set(_results(out).values()) == {alone["s1"]} and len(_results(out)) == 8


def test_estimate_of_memory_urls_is_the_table_of_the_files_with_their_urls(memfs, recs, tmp_path):
    import csv

    from streamosr_haptics.workflows.commands.estimate import estimate_dataset

    d = _folder(tmp_path / "d", recs[:2])
    here, there = tmp_path / "here.csv", tmp_path / "there.csv"
    estimate_dataset([str(d)], str(here), quiet=True)
    s = estimate_dataset(["memory://ds/"], str(there), quiet=True)
    assert (s["processed"], s["failed"]) == (2, {})

    def rows(path: Path) -> list[dict[str, str]]:
        with open(path, newline="") as f:
            return list(csv.DictReader(f))

    a, b = rows(here), rows(there)
    assert sorted({r.pop("input") for r in a}) == [str(d / "s1.mcap"), str(d / "s2.mcap")]
    assert sorted({r.pop("input") for r in b}) == ["memory:///ds/s1.mcap", "memory:///ds/s2.mcap"]
    assert a == b and len(a) == 12


class _Listing:
    """A file system whose listing states a content checksum (as an object store's ETag)."""

    def __init__(self, info: dict):
        self._info = info

    def info(self, path: str) -> dict:
        return self._info

    def open(self, path: str, mode: str = "rb"):
        raise AssertionError("the checksum is in the listing: the object is not read")


def test_a_urls_digest_is_the_file_systems_checksum_when_it_states_one():
    from streamosr.io.remote import _file_digest

    assert _file_digest(_Listing({"ETag": '"9b2cf535f27731c974343645a3985328"'}), "b/k") == \
        "etag:9b2cf535f27731c974343645a3985328"
    assert _file_digest(_Listing({"crc32c": "AAAAAA=="}), "b/k") == "crc32c:AAAAAA=="


@pytest.mark.slow  # the fast tier under 3 minutes: CI's full tier runs it
def test_a_trained_replay_of_a_folder_equals_each_input_alone(recs, tmp_path, capsys):
    train = tmp_path / "train.csv"
    assert main(["estimate", str(recs[0]), "--out", str(train)]) == 0
    d = _folder(tmp_path / "d", recs[1:])
    want = {}
    for p in recs[1:]:
        res = tmp_path / f"{p.stem}.mcap"
        assert main(["replay", str(p), "--train-features", str(train), "--out", str(res)]) == 0
        want[p.stem] = res.read_bytes()
    capsys.readouterr()
    assert main(["replay", str(d), "--train-features", str(train), "--out", str(tmp_path / "res"), "--json"]) == 0
    said = json.loads(capsys.readouterr().out)
    assert [r["mode"] for r in said["replays"]] == ["streaming", "streaming"]
    assert _results(tmp_path / "res") == want
    man = json.loads((tmp_path / "res.manifest.json").read_text())
    assert man["config"]["train_features"]["sha256"] == hashlib.sha256(train.read_bytes()).hexdigest()


def test_an_input_whose_results_name_changes_is_replayed_again_and_its_old_file_removed(recs, alone, tmp_path,
                                                                                       capsys):
    a = _folder(tmp_path / "a", recs[:1])
    _folder(tmp_path / "c", recs[2:])
    out = tmp_path / "res"
    assert main(["replay", str(a), str(tmp_path / "c"), "--out", str(out)]) == 0
    assert _results(out) == {"s1": alone["s1"], "s3": alone["s3"]}
    b = tmp_path / "b"
    b.mkdir()
    shutil.copyfile(recs[1], b / "s1.mcap")  # another s1.mcap: both named by their folders now
    capsys.readouterr()
    assert main(["replay", str(a), str(b), str(tmp_path / "c"), "--out", str(out), "--json"]) == 0
    said = json.loads(capsys.readouterr().out)
    assert (said["processed"], said["reused"]) == (2, 1)
    assert _results(out) == {"a_s1": alone["s1"], "b_s1": alone["s2"], "s3": alone["s3"]}  # s1's old file gone
    assert [r["results"] for r in said["replays"]] == [
        str(out / "a_s1.results.mcap"), str(out / "b_s1.results.mcap"), str(out / "s3.results.mcap")]
    assert said["replays"][0]["input"] == str(a / "s1.mcap")
