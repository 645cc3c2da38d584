"""Replay of the committed sample recording through pipelines/replay.toml."""

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from streamosr.cli import main
from streamosr_haptics.operators.recogniser.features_io import read_features
from streamosr_haptics.operators.recogniser.protocol import prepare_table, run_stream, split_at
from streamosr_haptics.workflows.commands.replay import replay

SAMPLE = Path(__file__).resolve().parents[2] / "recordings" / "sample.mcap"


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("replay")
    out, feats = tmp / "results.mcap", tmp / "features.csv"
    s = replay([str(SAMPLE)], seed=1, known_classes=2, out=str(out), features_out=str(feats),
               quiet=True, method="paper")  # (compared with the protocol's OpenSetRecogniser below)
    return s, out, feats


def test_replay_writes_a_readable_results_mcap(replayed):
    s, out, _ = replayed
    topics = {}
    with open(out, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            topics.setdefault(channel.topic, []).append(json.loads(message.data))
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
    for t in ("/estimate/tap", "/estimate/indent", "/estimate/slide", "/features", "/decisions",
              "/metrics", "/recognition/summary"):
        assert t in topics, t
    assert len(topics["/features"]) == s["rows"]["explorations"] == 8
    assert len(topics["/decisions"]) == s["split"]["test"]
    assert topics["/recognition/summary"][0]["known_accuracy"] == pytest.approx(
        s["metrics"]["known_accuracy"], nan_ok=True)


# exact: both paths call the same model code on the same rows in the same order (no BLAS in the decision code: operators/recogniser/exact_linalg.py)
@pytest.mark.exact
def test_replay_decides_as_the_protocol_on_its_features(replayed):
    s, out, feats = replayed
    table = prepare_table(read_features(feats)).valid_rows()
    split = split_at(table.labels, repetition=0, known_classes=2, seed=1)
    ref = run_stream(table.X, table.labels, split)
    assert s["known_classes"] == list(split.known)
    with open(out, "rb") as f:
        dec = sorted((json.loads(m.data) for _, c, m in make_reader(f).iter_messages()
                      if c.topic == "/decisions"), key=lambda d: d["index"])
    assert [d["true_label"] for d in dec] == table.labels[split.test].tolist()
    assert [d["known"] for d in dec] == ref.known.tolist()
    for key in ("known_accuracy", "novel_accuracy", "recognition_rate"):
        assert s["metrics"][key] == pytest.approx(ref.metrics[key], nan_ok=True)
    assert np.isclose(s["metrics"]["ari"], ref.metrics["ari"], equal_nan=True)
    assert len(s["curve"]["ari"]) == len(split.test)


def test_replay_cli_errors(capsys, tmp_path):
    assert main(["replay", str(tmp_path / "none.mcap")]) == 2
    assert "none.mcap: no such file or folder; streamosr reads a recording" in capsys.readouterr().err
    assert main(["replay", str(SAMPLE), "--set", "nosuch.x=1", "--out", str(tmp_path / "r.mcap")]) == 2
    assert "no step 'nosuch'" in capsys.readouterr().err


def test_replay_with_too_few_objects_is_a_clear_error(capsys, tmp_path):
    assert main(["replay", str(SAMPLE), "--out", str(tmp_path / "r.mcap"), "--known-classes", "12"]) == 2
    err = capsys.readouterr().err
    assert "the protocol needs more objects than known_classes=12" in err and "--known-classes" in err
    assert err.count("\n") == 1
    # what was computed before the failure is kept, but not under the final name
    assert (tmp_path / "r.mcap.partial").is_file() and not (tmp_path / "r.mcap").exists()


def test_replay_of_the_sample_chooses_feasible_known_classes_and_says_so(capsys, tmp_path):
    assert main(["replay", str(SAMPLE), "--out", str(tmp_path / "r.mcap")]) == 0
    cap = capsys.readouterr()
    assert "note: 2 of the recording's 4 objects drawn as known classes" in cap.err
    assert "training rows per known class (fewer than 10)" in cap.err
    assert "2 known classes" in cap.out and (tmp_path / "r.mcap").is_file()


def _built(start_after_ns=-1, method="paper"):
    from streamosr.io.sinks import MemorySink
    from streamosr.pipeline import Pipeline
    from streamosr_haptics.workflows.commands.replay import DEFAULT_SPEC

    p = Pipeline.from_toml(DEFAULT_SPEC, [f"recognise.method={method}"])
    p.steps["source"].settings.update(paths=[str(SAMPLE)], start_after_ns=start_after_ns)
    p.steps["split"].settings.update(known_classes=2, seed=1)
    del p.steps["results"]
    p.add("mem", MemorySink, inputs=["recognise", "monitor"])
    return p.build()


def _decisions(built):
    return [(m.topic, m.log_time, getattr(m.payload, "label", None), getattr(m.payload, "index", None))
            for m in built.operators["mem"].messages]


# exact: the restored run repeats the same element-wise operations in the same order on the bits the state kept (no BLAS in this code: operators/recogniser/exact_linalg.py)
@pytest.mark.exact
@pytest.mark.parametrize("method,cut", [*(("paper", c) for c in (1, 200, 700, 1200, 1201)),
                                        *(("bayes", c) for c in (700, 1201))])
def test_replay_checkpointed_mid_recording_resumes_to_the_same_decisions(tmp_path, method, cut):
    from streamosr.runner import Runner
    from streamosr.state import load_state

    ref = _built(method=method)
    Runner(ref, handle_signals=False).run()
    want = _decisions(ref)
    assert any(t == "/decisions" for t, *_ in want)
    first = _built(method=method)
    ckpt = tmp_path / "state.npz"
    Runner(first, handle_signals=False, max_messages=cut, checkpoint=str(ckpt)).run()
    state = load_state(ckpt)
    second = _built(method=method)  # the source resumes from its own snapshot (log time + ties emitted)
    runner = Runner(second, handle_signals=False)
    runner.restore(state)
    runner.run()
    assert _decisions(second) == want


def test_replay_with_a_trained_model_decides_each_exploration_when_it_ends(tmp_path, capsys):
    """--train-features: the live pipeline over the recording; decisions stream, as live makes them."""
    import json as _json

    from mcap.reader import make_reader

    feats, out = tmp_path / "f.csv", tmp_path / "r.mcap"
    assert main(["estimate", str(SAMPLE), "--out", str(feats)]) == 0
    capsys.readouterr()
    assert main(["replay", str(SAMPLE), "--train-features", str(feats), "--out", str(out), "--json"]) == 0
    s = _json.loads(capsys.readouterr().out)
    assert s["mode"] == "streaming" and s["explorations"] == 8 and s["decisions"] == 8
    with open(out, "rb") as f:
        msgs = [(c.topic, m.log_time, _json.loads(m.data)) for _, c, m in make_reader(f).iter_messages()]
    features = [(t, d) for topic, t, d in msgs if topic == "/features"]
    decisions = [(t, d) for topic, t, d in msgs if topic == "/decisions"]
    ends = [t for topic, t, _ in msgs if topic == "/trial/end"]
    assert len(decisions) == len(features) == 8
    # each decision carries its exploration's end time: the time of its feature row
    assert [t for t, _ in decisions] == [t for t, _ in features]
    # and they come while the recording goes on, not all after it
    assert decisions[0][0] < max(ends) and sorted(t for t, _ in decisions) == [t for t, _ in decisions]


def test_a_damaged_recording_keeps_its_feature_rows_as_partial_files(tmp_path, capsys):
    """The feature rows completed before the damage are written (``--features-out``, as
    ``.partial``) and named with the results; with ``on_damage=warn`` the same rows are the
    finished table, and the stale ``.partial`` goes."""
    data = SAMPLE.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.75)])
    out, feats = tmp_path / "r.mcap", tmp_path / "f.csv"
    args = ["replay", str(cut), "--seed", "1", "--known-classes", "2", "--out", str(out),
            "--features-out", str(feats), "--method", "paper"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{cut}: truncated at byte" in err
    assert f"wrote {out}.partial (" in err and f", {feats}.partial (" in err
    partial = (tmp_path / "f.csv.partial").read_text()
    assert len(partial.splitlines()) > 1 and not feats.exists() and not out.exists()
    assert main([*args, "--set", "source.on_damage=warn"]) == 0
    assert feats.read_text() == partial and not (tmp_path / "f.csv.partial").exists() and out.exists()
