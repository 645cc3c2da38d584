"""Interrupted and resumed runs with the real file sinks: the output equals an uninterrupted run's.

A run is stopped as SIGINT stops it (``Runner.stop("signal")`` between chunks), its
checkpoint saved; a new run restored from the checkpoint continues the same files. The
CSV must be identical byte for byte, the JSON lines too, and the MCAP message for
message, at many cut points, including cuts inside an exploration. Nothing is reported
as invalid because of the stop.
"""

from __future__ import annotations

import csv
import signal
from pathlib import Path

import pytest

from streamosr.pipeline import Pipeline
from streamosr.runner import Runner
from streamosr.state import load_state

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "recordings" / "sample.mcap"
SPEC = ROOT / "pipelines" / "estimate.toml"


def _pipeline(out: Path) -> Pipeline:
    p = Pipeline.from_toml(SPEC)
    p.steps["source"].settings.update(paths=[str(SAMPLE)], chunk=32)
    p.steps["out"].settings["path"] = str(out / "f.csv")
    p.add("rows", "jsonl-sink", inputs=["steady"], path=str(out / "f.jsonl"))
    p.add("results", "mcap-sink", inputs=["tap", "indent", "slide", "steady"], path=str(out / "r.mcap"))
    return p


def _run(out: Path, *, cut: int | None = None, resume: Path | None = None) -> Runner:
    runner = Runner(_pipeline(out).build(), chunk_size=32, handle_signals=False,
                    checkpoint=str(out / "state.npz") if cut is not None else None)

    def progress(read: int) -> None:
        if cut is not None and read >= cut:
            runner.stop("signal", signal.SIGINT)

    runner.progress = progress
    if resume is not None:
        runner.restore(load_state(resume))
    runner.run()
    return runner


def _mcap(path: Path) -> list[tuple[str, str, int, bytes]]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [(c.topic, s.name if s else "", m.log_time, bytes(m.data))
                for s, c, m in make_reader(f).iter_messages(log_time_order=False)]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reference")
    _run(out)
    return out


# the sample holds 1,368 messages in 24 trials (8 explorations); chunks of 32 messages
CUTS = [32, 96, 160, 416, 704, 1024, 1312]


# exact: the engine replays the same messages through the same operators; outputs are compared as bytes
@pytest.mark.exact
@pytest.mark.parametrize("cut", CUTS)
def test_interrupt_then_resume_equals_an_uninterrupted_run(tmp_path, reference, cut):
    first = _run(tmp_path, cut=cut)
    res = first.result
    assert res.stopped == "signal" and res.signal == signal.SIGINT and res.messages_read == cut
    # an interrupted run never looks finished: every file is PATH.partial (or absent if empty)
    for name in ("f.csv", "f.jsonl", "r.mcap"):
        assert not (tmp_path / name).exists()
    partial = tmp_path / "f.csv.partial"
    if partial.exists():  # nothing reported invalid because of the stop
        with open(partial, newline="") as f:
            assert all(r["valid"] == "True" for r in csv.DictReader(f))
    _run(tmp_path, resume=tmp_path / "state.npz")
    assert (tmp_path / "f.csv").read_bytes() == (reference / "f.csv").read_bytes()
    assert (tmp_path / "f.jsonl").read_bytes() == (reference / "f.jsonl").read_bytes()
    assert _mcap(tmp_path / "r.mcap") == _mcap(reference / "r.mcap")
    assert not list(tmp_path.glob("*.partial*"))


def test_a_cut_inside_an_exploration_is_among_the_cuts(tmp_path):
    # the decoder holds an open trial at the cut: the resumed run must finish that trial
    first = _run(tmp_path, cut=160)
    st = first.result.operator_stats["decode"]
    assert st["trials"] > st["valid_trials"] + st["invalid_trials"]  # started, not ended: open
    assert st["invalid_trials"] == 0


def test_resume_needs_the_partial_file_and_the_same_paths(tmp_path, reference):
    from streamosr.errors import DataError

    _run(tmp_path, cut=416)
    (tmp_path / "f.csv.partial").unlink()
    with pytest.raises(DataError, match=r"cannot resume: .*f\.csv\.partial is missing"):
        runner = Runner(_pipeline(tmp_path).build(), handle_signals=False)
        runner.restore(load_state(tmp_path / "state.npz"))
        runner.run()
    other = tmp_path / "other"
    other.mkdir()
    runner = Runner(_pipeline(other).build(), handle_signals=False)
    with pytest.raises(DataError, match=r"the checkpoint was written for .*f\.csv.*resume with the same output path"):
        runner.restore(load_state(tmp_path / "state.npz"))


def test_a_failed_flush_keeps_the_sinks_after_it_partial(tmp_path):
    p = _pipeline(tmp_path)
    p.add("split", "open-set-split", inputs=["steady"], known_classes=12)  # 4 objects: fails at flush
    p.add("after", "jsonl-sink", inputs=["split"], path=str(tmp_path / "after.jsonl"))
    runner = Runner(p.build(), handle_signals=False)
    res = runner.run()
    assert res.stopped == "error" and "known_classes=12" in (res.error or "")
    # sinks whose input was complete before the failure are finished; the one after it is not
    assert (tmp_path / "f.csv").is_file() and not (tmp_path / "f.csv.partial").exists()
    assert not (tmp_path / "after.jsonl").exists()
