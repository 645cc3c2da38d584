"""A recording written from FORMAT.md alone replays through source + decoder."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from streamosr_haptics.operators.messages import TOPIC, SampleBatch, TrialEnd


def _by_trial(msgs):
    batches: dict[str, list[SampleBatch]] = {}
    ends: dict[str, TrialEnd] = {}
    for m in msgs:
        if m.topic == TOPIC["samples"]:
            batches.setdefault(m.payload.trial.trial_id, []).append(m.payload)
        elif m.topic == TOPIC["end"]:
            ends[m.payload.trial.trial_id] = m.payload
    return batches, ends


def _cat(bs, name):
    return np.concatenate([getattr(b, name) for b in bs])


def test_valid_recording_replays_sample_exact(fmt, tmp_path):
    w = fmt.write(tmp_path / "rec.mcap", fmt.session(2, 2, 1200))
    src, dec, msgs = fmt.replay([str(w.path)])
    batches, ends = _by_trial(msgs)
    assert list(ends) == [t.trial_id for t in w.trials]  # trial order kept
    for tr in w.trials:
        e = ends[tr.trial_id]
        assert e.valid and e.reasons == ()
        assert e.n_samples == tr.n
        assert e.truth == w.truth[tr.trial_id]
        assert (e.trial.object, e.trial.primitive, e.trial.repetition) == (tr.object, tr.primitive, tr.repetition)
        t, fn, ft, pn, pt = w.signals[tr.trial_id]
        bs = batches[tr.trial_id]
        np.testing.assert_array_equal(_cat(bs, "t_ns"), t)
        np.testing.assert_array_equal(_cat(bs, "force_n"), fn)
        np.testing.assert_array_equal(_cat(bs, "force_t"), ft)
        np.testing.assert_array_equal(_cat(bs, "pos_n"), pn)
        np.testing.assert_array_equal(_cat(bs, "pos_t"), pt)
        assert all(b.force_n.dtype == np.float64 and b.pos_t.dtype == np.float64 for b in bs)
        assert set(bs[0].command) == {"ref_normal", "ref_tangential", "force_normal", "force_tangential"}
        assert np.isnan(bs[0].command["ref_tangential"]).all()
    # emitted log times never go backwards and each batch ends at its last stamp
    times = [m.log_time for m in msgs]
    assert times == sorted(times)
    st = dec.stats()
    assert st["trials"] == st["valid_trials"] == 12 and st["invalid_trials"] == 0
    assert st["samples_emitted"] == 12 * 1200 and st["samples_withheld"] == 0
    assert st["skipped"] == {}
    assert src.metadata()[0]["metadata"]["robot"] == "test"


def test_output_does_not_depend_on_chunking(fmt, tmp_path):
    w = fmt.write(tmp_path / "rec.mcap", fmt.session(1, 2, 900), batch=120)
    ref = fmt.replay([str(w.path)], chunk_size=256)[2]
    for chunk in (1, 7, 1000):
        out = fmt.replay([str(w.path)], chunk_size=chunk)[2]
        assert len(out) == len(ref)
        for a, b in zip(out, ref):
            assert a.topic == b.topic and a.log_time == b.log_time
            if a.topic == TOPIC["samples"]:
                np.testing.assert_array_equal(a.payload.force_n, b.payload.force_n)


def test_position_between_force_stamps_is_interpolated(fmt, tmp_path):
    tr = fmt.Trial(n=600, position_offset_ns=fmt.PERIOD // 2)
    w = fmt.write(tmp_path / "rec.mcap", [tr])
    _, _, msgs = fmt.replay([str(w.path)])
    batches, ends = _by_trial(msgs)
    t, _, _, pn, pt = w.signals[tr.trial_id]
    bs = batches[tr.trial_id]
    assert ends[tr.trial_id].valid
    np.testing.assert_array_equal(_cat(bs, "t_ns"), t)
    # position was sampled half a period after each force stamp; between samples it is
    # interpolated, before the first one (0.5 ms away) the first is held
    p_t = t + fmt.PERIOD // 2
    p_val = np.asarray(fmt_signals(p_t)[3], float)
    ref = np.interp((t - t[0]).astype(float), (p_t - t[0]).astype(float), p_val)
    np.testing.assert_allclose(_cat(bs, "pos_t"), ref, rtol=0, atol=1e-6)
    assert _cat(bs, "pos_t")[0] == p_val[0]


def fmt_signals(t):
    from tests.mcap.conftest import signals_for

    return signals_for(0, t)


def test_topic_remapping(fmt, tmp_path):
    topics = {"force": "/ati/wrench_batch", "position": "/arm/ee", "command": "/arm/ref",
              "trial": "/protocol/trial", "ground_truth": "/sim/truth"}
    w = fmt.write(tmp_path / "rec.mcap", fmt.session(1, 1, 700), topics=topics)
    # without remapping: nothing decoded, every message skipped with a hint
    _, dec, msgs = fmt.replay([str(w.path)])
    assert msgs == []
    st = dec.stats()
    assert st["trials"] == 0
    assert any("set topics.force = '/ati/wrench_batch'" in h for h in st["hints"])
    assert any(k.startswith("/ati/wrench_batch [streamosr_msgs/msg/ForceBatch]") for k in st["skipped"])
    # with remapping: replays as if the topics were the defaults
    _, dec, msgs = fmt.replay([str(w.path)], decoder={"topics": topics})
    _, ends = _by_trial(msgs)
    assert len(ends) == 3 and all(e.valid for e in ends.values())
    assert dec.stats()["samples_emitted"] == 3 * 700


def test_partial_remapping_keeps_defaults(fmt, tmp_path):
    w = fmt.write(tmp_path / "rec.mcap", fmt.session(1, 1, 700), topics={"force": "/ft"})
    _, _, msgs = fmt.replay([str(w.path)], decoder={"topics": {"force": "/ft"}})
    assert sum(1 for m in msgs if m.topic == TOPIC["end"] and m.payload.valid) == 3


def test_bad_topics_setting_is_a_clear_error():
    from streamosr.errors import ConfigError
    from streamosr.registry import resolve

    with pytest.raises(ConfigError, match=r"setting 'topics' must be a table with keys among .*'wrench'"):
        resolve("sensor-decoder").build("dec", {"topics": {"wrench": "/w"}})
    with pytest.raises(ConfigError, match="distinct topic names"):
        resolve("sensor-decoder").build("dec", {"topics": {"force": "/a", "position": "/a"}})


def test_multi_file_merge_by_log_time(fmt, tmp_path):
    # two recordings whose trials interleave in time
    a = fmt.write(tmp_path / "a.mcap", [fmt.Trial("a", "tap", 0, 300), fmt.Trial("a", "slide", 0, 300)],
                  pause_ns=1000 * fmt.PERIOD)
    b = fmt.write(tmp_path / "b.mcap", [fmt.Trial("b", "tap", 0, 300)], start=fmt.T0 + 500 * fmt.PERIOD)
    src, dec, msgs = fmt.replay([str(a.path), str(b.path)])
    _, ends = _by_trial(msgs)
    assert list(ends) == ["test/a/tap/0", "test/b/tap/0", "test/a/slide/0"]
    assert all(e.valid for e in ends.values())
    # the raw stream is in log-time order and says which file each record came from
    from streamosr.io.mcap.source import McapSource

    s = McapSource(paths=[str(a.path), str(b.path)])
    s.open()
    raw = [m for c in s.chunks() for m in c]
    assert [m.log_time for m in raw] == sorted(m.log_time for m in raw)
    assert {m.payload.file_index for m in raw} == {0, 1}
    assert s.stats()["messages"] == len(raw)


def test_reading_from_a_pipe(fmt, tmp_path):
    w = fmt.write(tmp_path / "rec.mcap", fmt.session(1, 1, 500))
    code = (
        "import json, sys\n"
        "from streamosr_haptics.workflows.commands.inspect import inspect_recording\n"
        "r = inspect_recording(['-'])\n"
        "print(json.dumps([r['trials'], r['valid_trials'], r['samples_emitted'], r['ok'], r['bytes']]))\n"
    )
    with open(w.path, "rb") as f:
        cat = subprocess.Popen(["cat"], stdin=f, stdout=subprocess.PIPE)
        out = subprocess.run([sys.executable, "-c", code], stdin=cat.stdout, capture_output=True, text=True,
                             timeout=120)
        cat.wait()
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[3, 3, 1500, true, null]"


def test_missing_file_is_a_user_error(tmp_path):
    from streamosr.errors import UserError
    from streamosr.io.mcap.source import McapSource

    with pytest.raises(UserError, match=r"nope\.mcap: no such file"):
        McapSource(paths=[str(tmp_path / "nope.mcap")]).open()


def test_position_and_resume_after_a_log_time(fmt, tmp_path):
    from streamosr.io.mcap.source import McapSource

    w = fmt.write(tmp_path / "rec.mcap", fmt.session(1, 1, 900), batch=100)
    s = McapSource(paths=[str(w.path)], chunk=10)
    s.open()
    it = s.chunks()
    first = next(it) + next(it)
    pos = s.position()
    assert pos["file_index"] == 0 and pos["messages"] == 20 and pos["log_time"] == first[-1].log_time
    rest = [m for c in it for m in c]
    s2 = McapSource(paths=[str(w.path)], start_after_ns=pos["log_time"])
    s2.open()
    resumed = [m for c in s2.chunks() for m in c]
    assert [m.log_time for m in resumed] == [m.log_time for m in rest if m.log_time > pos["log_time"]]
    assert s2.stats()["skipped_before_resume"] == 20 + sum(1 for m in rest if m.log_time <= pos["log_time"])


def test_progress_reports_bytes(fmt, tmp_path):
    from streamosr.io.mcap.source import McapSource

    w = fmt.write(tmp_path / "rec.mcap", fmt.session(1, 1, 900), chunk_size=4000)
    seen = []
    s = McapSource(paths=[str(w.path)])
    s.on_progress(lambda done, total: seen.append((done, total)))
    s.open()
    for _ in s.chunks():
        pass
    size = w.path.stat().st_size
    assert len(seen) > 3 and all(t == size for _, t in seen)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen) and seen[-1][0] == size
