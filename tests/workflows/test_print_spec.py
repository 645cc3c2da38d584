"""``--print-spec``: the pipeline a command runs, written as a spec that ``streamosr run`` runs as
it is, with the same output. Covers every way a command rewrites its spec: parameters only (a
recording), a trial finder (``--trials auto``), a ROS 2 bag of two robots (one adapter and decoder
each), tables (their source and adapter), replay's seeded recogniser and the live spec over a
recording (``replay --train-features``)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from streamosr.cli import main
from tests.ros2.bagmaker import session, write_robots_bag
from tests.tables.simtables import profile_text, write_recording, write_tables

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "recordings" / "sample.mcap"


def _printed(capsys: pytest.CaptureFixture[str], tmp_path: Path, args: list[str]) -> tuple[Path, dict]:
    capsys.readouterr()
    assert main([*args, "--print-spec"]) == 0
    text = capsys.readouterr().out
    spec = tmp_path / "printed.toml"
    spec.write_text(text)
    return spec, tomllib.loads(text)


def _same_as_run(capsys, tmp_path: Path, args: list[str], out: Path) -> dict:
    """``args`` (a command writing ``out``) and ``streamosr run`` of its printed spec write the same bytes."""
    spec, doc = _printed(capsys, tmp_path, args)
    assert not out.exists()  # printing runs nothing
    assert main(["run", str(spec)]) == 0
    by_run = out.read_bytes()
    out.unlink()
    assert main(args) == 0
    assert out.read_bytes() == by_run
    return doc


def test_estimate_of_a_recording(capsys, tmp_path):
    out = tmp_path / "f.csv"
    doc = _same_as_run(capsys, tmp_path, ["estimate", str(SAMPLE), "--out", str(out)], out)
    assert doc["steps"]["source"]["settings"]["paths"] == [str(SAMPLE)]


def test_estimate_with_trials_found_from_the_signals(capsys, tmp_path):
    out = tmp_path / "f.csv"
    doc = _same_as_run(capsys, tmp_path, ["estimate", str(SAMPLE), "--out", str(out), "--trials", "auto"], out)
    assert doc["steps"]["trials"]["operator"] == "trial-finder"
    assert doc["steps"]["decode"]["inputs"] == ["trials"]


@pytest.mark.slow  # a simulated session or bag, and the command run twice
def test_estimate_of_a_bag_of_two_robots(capsys, tmp_path):
    trials = session(["sponge", "ceramic_mug"], 1)
    sponge = [t for t in trials if t["object"] == "sponge"]
    mug = [dict(t, session="right") for t in trials if t["object"] == "ceramic_mug"]
    bag = write_robots_bag(tmp_path / "two", {"left": (sponge, {}), "right": (mug, {"events": False})})
    prof = tmp_path / "p.toml"
    prof.write_text('[robots.left]\nforce = { topic = "/left/ft_sensor/wrench" }\nposition = { topic = "/left/tcp_pose" }\n'
                    '[robots.right]\nsession = "right"\nobject = "ceramic_mug"\nforce = { topic = "/right/ft_sensor/wrench" }\n'
                    'position = { topic = "/right/tcp_pose" }\ntrials = { mode = "auto" }\n')
    out = tmp_path / "f.csv"
    doc = _same_as_run(capsys, tmp_path, ["estimate", str(bag), "--profile", str(prof), "--out", str(out)], out)
    steps = doc["steps"]
    assert steps["source"]["operator"] == "rosbag-source" and "decode" not in steps
    assert [steps[f"adapt-{r}"]["operator"] for r in ("left", "right")] == ["ros2-haptics"] * 2
    assert steps["offset"]["inputs"] == ["decode-left", "decode-right"]
    head = (tmp_path / "printed.toml").read_text().splitlines()[:3]
    assert head[1:] == ["#   source: mcap-source -> rosbag-source", "#   decode: expanded into adapt-left, "
                        "decode-left, adapt-right, decode-right"]


def test_estimate_of_tables(capsys, tmp_path):
    write_tables(tmp_path / "si", 2, 1)
    prof = tmp_path / "si.toml"
    prof.write_text(profile_text())
    out = tmp_path / "f.csv"
    doc = _same_as_run(capsys, tmp_path, ["estimate", str(tmp_path / "si"), "--profile", str(prof), "--out", str(out)],
                       out)
    assert doc["steps"]["source"]["operator"] == "table-source"
    assert doc["steps"]["adapt"]["operator"] == "table-haptics" and doc["steps"]["decode"]["inputs"] == ["adapt"]


@pytest.mark.slow  # a simulated session or bag, and the command run twice
def test_replay_seeds_its_recogniser_in_the_printed_spec(capsys, tmp_path):
    rec = write_recording(tmp_path / "s.mcap", 6, 4)
    out = tmp_path / "r.mcap"
    spec, doc = _printed(capsys, tmp_path, ["replay", str(rec), "--out", str(out), "--seed", "3"])
    seeded = [s for s in doc["steps"].values() if s["operator"] == "open-set-recogniser"]
    assert len(seeded) == 1 and seeded[0]["settings"]["seed"] != 0
    assert spec.read_text().splitlines()[1].startswith("#   recognise: seed = ")
    assert main(["run", str(spec)]) == 0 and out.is_file()


@pytest.mark.slow  # a simulated session or bag, and the command run twice
def test_replay_of_the_live_spec_over_a_recording(capsys, tmp_path):
    rec = write_recording(tmp_path / "s.mcap", 6, 4)
    train = tmp_path / "train.csv"
    assert main(["estimate", str(rec), "--out", str(train)]) == 0
    out = tmp_path / "r.mcap"
    spec, doc = _printed(capsys, tmp_path, ["replay", str(rec), "--train-features", str(train), "--out", str(out)])
    kinds = {s["operator"] for s in doc["steps"].values()}
    assert "mcap-source" in kinds and "zenoh-source" not in kinds and "zenoh-sink" not in kinds
    assert doc["steps"]["results"]["operator"] == "mcap-sink"
    assert main(["run", str(spec)]) == 0 and out.is_file()
