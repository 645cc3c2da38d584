"""mcap-sink: JSON with a jsonschema per topic, raw records copied, a valid file on any stop."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from streamosr.message import Message
from streamosr.operator import collect
from streamosr.pipeline import Pipeline
from streamosr.runner import Runner
from streamosr_haptics.operators.messages import TOPIC


def _read(path):
    with open(path, "rb") as f:
        return [(s, c, m) for s, c, m in make_reader(f).iter_messages()]


def test_decoder_outputs_written_as_json_foxglove_can_read(fmt, tmp_path):
    w = fmt.write(tmp_path / "rec.mcap", fmt.session(1, 1, 600))
    out = tmp_path / "out.mcap"
    p = Pipeline("sink")
    p.add("src", "mcap-source", paths=[str(w.path)])
    p.add("dec", "sensor-decoder", inputs=["src"])
    p.add("out", "mcap-sink", inputs=["dec"], path=str(out), topics=[TOPIC["end"]])
    built = p.build()
    Runner(built, handle_signals=False).run()
    recs = _read(out)
    assert len(recs) == 3
    schema, channel, msg = recs[0]
    assert channel.topic == TOPIC["end"] and channel.message_encoding == "json"
    assert schema.encoding == "jsonschema" and schema.name == "streamosr.TrialEnd"
    js = json.loads(schema.data)
    assert js["type"] == "object" and js["properties"]["valid"] == {"type": "boolean"}
    body = json.loads(msg.data)
    assert body["valid"] is True and body["n_samples"] == 600 and body["truth"]["stiffness"] == 100.0
    assert built.operators["out"].stats()["written"] == 3
    # zstd chunks with CRCs, a summary: the strict streaming reader accepts the file
    with open(out, "rb") as f:
        assert sum(1 for _ in StreamReader(f, validate_crcs=True).records) > 3


def test_raw_records_are_copied_with_their_schema(fmt, tmp_path):
    w = fmt.write(tmp_path / "rec.mcap", fmt.session(1, 1, 300))
    out = tmp_path / "cut.mcap"
    p = Pipeline("cut")
    p.add("src", "mcap-source", paths=[str(w.path)], topics=["/haptics/force", "/haptics/trial"])
    p.add("out", "mcap-sink", inputs=["src"], path=str(out), compression="lz4")
    Runner(p.build(), handle_signals=False).run()
    recs = _read(out)
    orig = [(c.topic, m.log_time, m.data) for s, c, m in _read(w.path) if c.topic in ("/haptics/force", "/haptics/trial")]
    assert [(c.topic, m.log_time, m.data) for s, c, m in recs] == orig
    assert {s.name for s, c, m in recs} == {"streamosr_msgs/msg/ForceBatch", "streamosr.TrialEvent"}
    # and the cut recording replays through the decoder (positions missing: flagged)
    _, dec, msgs = fmt.replay([str(out)])
    assert dec.stats()["trials"] == 3


def test_empty_run_and_interrupted_run_leave_valid_files(tmp_path):
    from streamosr.io.mcap.sink import McapSink

    empty = tmp_path / "empty.mcap"
    s = McapSink(path=str(empty))
    collect(s, [])
    s.close()
    assert not empty.exists() and not (tmp_path / "empty.mcap.partial").exists()  # nothing: no file
    # a run cut after N messages (as --max-messages does) finishes the file with what came
    from streamosr.builtins import ArraySource

    msgs = [Message("/x", i, {"i": i, "v": [1.0, float("nan")]}) for i in range(100)]
    path = tmp_path / "stopped.mcap"
    p = Pipeline("stop")
    p.add("src", ArraySource, messages=msgs, chunk=10)
    p.add("out", "mcap-sink", inputs=["src"], path=str(path))
    Runner(p.build(), handle_signals=False, max_messages=30, chunk_size=10).run()
    got = _read(path)
    assert 30 <= len(got) < 100
    assert json.loads(got[0][2].data) == {"i": 0, "v": [1.0, None]}  # NaN written as null


def test_numpy_payload_and_bad_path(tmp_path):
    from streamosr.errors import UserError
    from streamosr.io.mcap.sink import McapSink

    s = McapSink(path=str(tmp_path / "a.mcap"))
    collect(s, [Message("/arr", 1, np.arange(3))])
    s.close()
    (schema, _, m), = _read(tmp_path / "a.mcap")
    assert json.loads(m.data) == [0, 1, 2] and json.loads(schema.data)["type"] == "array"
    (tmp_path / "f").write_text("x")
    bad = McapSink(path=str(tmp_path / "f" / "out.mcap"))
    bad.step_name = "out"
    with pytest.raises(UserError, match=r"step 'out': cannot (create|write)"):
        collect(bad, [Message("/a", 1, {})])


def test_a_run_committed_after_its_checkpoint_resumes_from_the_committed_file(tmp_path):
    """Killed between committing PATH and saving the state that says so: the state still says
    mid-run, PATH.partial is gone; the resumed run copies the checkpoint's messages from PATH,
    writes the rest again and commits the same messages as an uninterrupted run."""
    from streamosr.io.mcap.sink import McapSink

    msgs = [Message("/n", i, {"i": i}) for i in range(10)]

    def read(p):
        with open(p, "rb") as f:
            return [(ch.topic, m.log_time, m.data) for _, ch, m in make_reader(f).iter_messages()]

    whole = tmp_path / "whole.mcap"
    ref = McapSink(path=str(whole))
    collect(ref, msgs)
    ref.close()
    path = tmp_path / "r.mcap"
    first = McapSink(path=str(path))
    collect(first, msgs[:4], flush=False)
    state = json.loads(json.dumps(first.snapshot()))  # the last checkpoint: 4 written
    collect(first, msgs[4:])  # the run goes on to its end and commits PATH, then the process dies
    first.close()
    assert path.is_file() and not (tmp_path / "r.mcap.partial").exists()
    again = McapSink(path=str(path))
    again.restore(state)
    collect(again, msgs[4:])  # what came after the checkpoint comes again (the publishers' caches)
    again.close()
    assert read(path) == read(whole)


def test_a_state_saved_before_the_resumed_run_writes_counts_the_resumed_messages(tmp_path):
    """A restored sink saved again before its first message (a live worker restarted, killed
    again soon) says the resumed messages are written: the next resume copies them, none lost."""
    from streamosr.io.mcap.sink import McapSink

    msgs = [Message("/n", i, {"i": i}) for i in range(6)]
    path = tmp_path / "r.mcap"
    first = McapSink(path=str(path))
    collect(first, msgs[:4], flush=False)
    state = json.loads(json.dumps(first.snapshot()))  # 4 written; then the process dies
    second = McapSink(path=str(path))
    second.restore(state)
    again = json.loads(json.dumps(second.snapshot()))  # saved before any new message; dies
    assert again["written"] == 4 and len(again["channels"]) == 1
    third = McapSink(path=str(path))
    third.restore(again)
    collect(third, msgs[4:])
    third.close()
    with open(path, "rb") as f:
        assert [m.log_time for _, _, m in make_reader(f).iter_messages()] == list(range(6))


def test_the_interrupted_runs_file_goes_only_once_its_copy_is_in_the_new_file(tmp_path):
    """A resumed run killed right after copying (before its next state) must leave the copy on
    disk: the next resume moves that file aside and copies it again (it held nothing: 'holds 0
    messages, the checkpoint says N' in fault_kills)."""
    from streamosr.io.mcap.reader import READ_ERRORS
    from streamosr.io.mcap.sink import McapSink

    msgs = [Message("/n", i, {"i": i}) for i in range(6)]
    path = tmp_path / "r.mcap"
    first = McapSink(path=str(path))
    collect(first, msgs[:4], flush=False)
    state = json.loads(json.dumps(first.snapshot()))
    second = McapSink(path=str(path))
    second.restore(state)
    collect(second, msgs[4:5], flush=False)  # copies the 4, then one new message; not closed (killed)
    assert not (tmp_path / "r.mcap.partial.previous").exists()
    on_disk = 0
    with open(tmp_path / "r.mcap.partial", "rb") as f:  # what the file holds without the process's buffers
        try:
            for rec in StreamReader(f).records:
                on_disk += type(rec).__name__ == "Message"
        except READ_ERRORS:
            pass
    assert on_disk >= 4
