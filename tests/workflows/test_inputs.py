"""Every command that reads recordings takes the same inputs and refuses the rest alike."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from streamosr.cli import main
from streamosr.errors import UserError
from streamosr_haptics.workflows.inputs import EXPECTED, classify, resolve_inputs

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "recordings" / "sample.mcap"


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    from streamosr_haptics.workflows.commands.convert import recording_to_bag

    out = tmp_path_factory.mktemp("bag") / "sample-bag"
    recording_to_bag([str(SAMPLE)], str(out))
    return out


@pytest.fixture(scope="module")
def training(tmp_path_factory):
    out = tmp_path_factory.mktemp("train") / "features.csv"
    assert main(["estimate", str(SAMPLE), "--out", str(out), "--json"]) == 0
    return out


def _foreign_mcap(path: Path) -> Path:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("Example", "jsonschema", b"{}")
        w.add_message(w.register_channel("/example", "json", sid), 1, b"{}", 1)
        w.finish()
    return path


def test_a_bag_is_told_by_its_folder_metadata_and_mcap(bag):
    mcap = next(bag.glob("*.mcap"))
    for p in (bag, bag / "metadata.yaml", mcap):
        assert classify(str(p))[0] == "bag", p
        assert resolve_inputs([str(p)]).bags == [str(p)]
    assert classify(str(SAMPLE)) == ("recording", "a recording")
    assert resolve_inputs([str(SAMPLE), "-"]).bags is None


def test_a_folder_of_recordings_stands_for_its_files(tmp_path):
    for name in ("b.mcap", "a.mcap"):
        shutil.copy(SAMPLE, tmp_path / name)
    assert resolve_inputs([str(tmp_path)]).paths == [str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap")]


def _file(name: str, data: bytes):
    def make(d: Path) -> Path:
        (d / name).write_bytes(data)
        return d / name

    return make


def _folder(d: Path) -> Path:
    (d / "sub").mkdir()
    return d / "sub"


@pytest.mark.parametrize("make, found", [
    (lambda d: d / "missing.mcap", "no such file or folder"),
    (_file("empty.mcap", b""), "an empty file"),
    (_file("f.csv", b"object,repetition,stiffness\n"), "a features CSV (what `streamosr estimate` writes"),
    (_folder, "a folder with no metadata.yaml, .mcap, .db3 or .bag file"),
    (lambda d: _foreign_mcap(d / "o.mcap"), "an MCAP file without a recording's topics (it has /example [Example])"),
])
def test_anything_else_is_one_line_naming_the_path_and_what_it_is(tmp_path, capsys, make, found):
    path = make(tmp_path)
    with pytest.raises(UserError) as err:
        resolve_inputs([str(path)])
    text = str(err.value)
    assert text.startswith(f"{path}: {found}") and text.endswith(f"; {EXPECTED}") and "\n" not in text
    for cmd in (["estimate", str(path)], ["replay", str(path)], ["replay", str(path), "--train-features", "x.csv"],
                ["inspect", str(path)], ["convert", str(path), str(tmp_path / "out")]):
        if cmd[0] == "inspect" and "MCAP file without" in found:
            continue  # inspect describes any MCAP file
        assert main(cmd) == 2
        out = capsys.readouterr().err
        assert out == f"streamosr: error: {text}\n", cmd


def test_a_results_file_points_to_the_decisions_command(tmp_path, training, capsys):
    res = tmp_path / "r.mcap"
    assert main(["replay", str(SAMPLE), "--train-features", str(training), "--out", str(res), "--json"]) == 0
    capsys.readouterr()
    assert main(["estimate", str(res)]) == 2
    assert f"a results file (what `replay --out` and `live --out` write): `streamosr decisions {res}`" in \
        capsys.readouterr().err
    assert main(["inspect", str(res), "--json"]) == 0  # inspect describes any MCAP file
    account = json.loads(capsys.readouterr().out)["account"]
    assert account.startswith(f"a results file, not a recording: each exploration's decision with `streamosr "
                              f"decisions {res}`")


def test_bags_and_recordings_are_not_mixed(bag):
    with pytest.raises(UserError, match="a recording, but other inputs are bags"):
        resolve_inputs([str(bag), str(SAMPLE)])


def _decisions(path: Path) -> list[tuple[str, bool]]:
    with open(path, "rb") as f:
        return [(d["label"], d["known"]) for d in
                (json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/decisions"]))]


@pytest.mark.slow  # the fast tier under 3 minutes: CI's full tier runs it
def test_a_trained_replay_takes_a_bag_as_a_recording(tmp_path, bag, training, capsys):
    want = tmp_path / "rec.mcap"
    assert main(["replay", str(SAMPLE), "--train-features", str(training), "--out", str(want), "--json"]) == 0
    for p in (bag, next(bag.glob("*.mcap"))):
        got = tmp_path / "bag.mcap"
        assert main(["replay", str(p), "--train-features", str(training), "--out", str(got), "--json"]) == 0
        assert _decisions(got) == _decisions(want) and len(_decisions(got)) == 8
    capsys.readouterr()


def test_nothing_reached_is_two_lines_at_most(tmp_path, training, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the replay's default --out results.mcap
    rec = tmp_path / "notrials.mcap"
    with open(SAMPLE, "rb") as f, open(rec, "wb") as o:
        w = Writer(o)
        w.start()
        ids: dict[int, int] = {}
        for sch, ch, m in make_reader(f).iter_messages():
            if ch.topic in ("/haptics/trial", "/haptics/ground_truth"):
                continue
            if ch.id not in ids:
                ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding,
                                                w.register_schema(sch.name, sch.encoding, sch.data))
            w.add_message(ids[ch.id], m.log_time, m.data, m.publish_time)
        w.finish()
    for cmd, what in ((["replay", str(rec), "--train-features", str(training)], "the recogniser"),
                      (["estimate", str(rec), "--out", str(tmp_path / "f.csv")], "the estimators")):
        assert main(cmd) == 2
        err = capsys.readouterr().err.splitlines()
        assert err[0] == (f"streamosr: error: nothing reached {what} from {rec}: no trial started: no trial events "
                          "(recordings/FORMAT.md); --trials auto finds the trials from the signals")
        assert len(err) == 2 and err[1].startswith("  topics read: /haptics/force (432)")
    assert not list(tmp_path.glob("results.mcap*"))  # nothing left that looks like a replay's output
