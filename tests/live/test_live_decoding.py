"""The live path in process (no network): zenoh samples -> zenoh-source -> sensor-decoder,
and the raw recording ``--record`` writes of them.

The robot streams between trials in 10-sample batches (a live robot's batch), so
batches straddle start events: each trial gets exactly the samples stamped
start <= stamp <= end, live as in a replay. A robot whose zenoh encodings lack
the ``;<schema>`` suffix is read by its keys (and said so); its recording is not
empty and replays to the same trials.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from streamosr.io.mcap.source import McapSource
from streamosr.io.zenoh.streams import ZenohSource, encode_attachment
from streamosr.operator import collect
from streamosr.registry import resolve
from streamosr_haptics.operators.codec import SCHEMAS
from streamosr_haptics.operators.messages import TOPIC
from streamosr_haptics.workflows.commands.inspect import inspect_recording
from streamosr_haptics.workflows.live.command import live_recorder
from tests.mcap import streaming

ROBOT = "arm-1"
_MIME = {"force": "application/cdr", "position": "application/cdr", "command": "application/cdr",
         "trial": "application/json", "ground_truth": "application/json"}


@functools.lru_cache(maxsize=1)
def _stream() -> streaming.Stream:
    return streaming.stream(objects=1, idle_ms=95, pre_ms=33)


def _items(with_schema: bool) -> list[tuple]:
    """What the worker's hub hands the source: (robot, kind, data, attachment, encoding, recv_ns)."""
    seq: dict[str, int] = {}
    out = []
    for m in streaming.messages(_stream(), [10]):
        kind = m.topic.rsplit("/", 1)[1]
        n = seq.get(kind, 0)
        seq[kind] = n + 1
        enc = _MIME[kind] + (f";{SCHEMAS[kind]}" if with_schema else "")
        out.append((ROBOT, kind, bytes(m.payload.data), encode_attachment(7, n, m.log_time, m.log_time), enc,
                    m.log_time))
    return out


def _decode(msgs, **settings):
    dec = resolve("sensor-decoder")(**settings)
    out = collect(dec, msgs)
    return {m.payload.trial.trial_id: m.payload for m in out if m.topic == TOPIC["end"]}, dec


@pytest.mark.parametrize("with_schema", [True, False])
def test_live_trials_have_exactly_their_samples_and_the_recording_replays_them(with_schema, tmp_path):
    src = ZenohSource(robots=[ROBOT], topic_format="/haptics/{kind}")
    msgs = src.convert(_items(with_schema))
    assert src.stats()["gaps"] == 0 and len(msgs) == len(_items(True))
    ends, dec = _decode(msgs, batch_samples=10)  # pipelines/live.toml's decoder
    s = _stream()
    assert sorted(ends) == sorted(s.trials)
    for tid, e in ends.items():
        assert e.valid, e.reasons
        assert e.n_samples == len(streaming.inside(s, tid))  # 1501 for a 1.5 s tap, never 1510
    hints = dec.stats().get("hints", [])
    if with_schema:
        assert hints == []
    else:
        assert dec.stats()["topics_without_schema"] == 5
        assert any("topic '/haptics/force', key 'streamosr/arm-1/force', encoding 'application/cdr' names no "
                   "schema: read as streamosr_msgs/msg/ForceBatch because it is the force topic" in h for h in hints)
    # --record: every raw message written, and the recording replays to the same trials
    rec = live_recorder(str(tmp_path / "raw.mcap"), ROBOT)
    collect(rec, msgs)
    rec.close()
    assert rec.stats()["written"] == len(msgs) and rec.stats()["skipped"] == 0
    fsrc = McapSource(paths=[str(tmp_path / "raw.mcap")])
    fsrc.open()
    replayed, _ = _decode([m for c in fsrc.chunks() for m in c], batch_samples=10)
    assert {k: (e.n_samples, e.valid) for k, e in replayed.items()} == {k: (e.n_samples, e.valid)
                                                                      for k, e in ends.items()}
    report = inspect_recording([str(tmp_path / "raw.mcap")])
    assert {t["topic"]: t["kind"] for t in report["topics"]} == {f"/haptics/{k}": k for k in _MIME}
    assert len(report["hints"]) == (0 if with_schema else 5)


def test_a_robot_with_an_unusable_encoding_is_named_in_a_hint():
    items = [(r, k, d, a, "zenoh/bytes" if k == "force" else enc, t) for r, k, d, a, enc, t in _items(True)]
    src = ZenohSource(robots=[ROBOT], topic_format="/haptics/{kind}")
    ends, dec = _decode(src.convert(items))
    assert len(ends) == 3 and all(not e.valid for e in ends.values())  # no force: flagged, never silently empty
    (hint,) = dec.stats()["hints"]
    assert hint == ("topic '/haptics/force', key 'streamosr/arm-1/force', encoding 'zenoh/bytes': expected "
                    "message encoding 'cdr' with schema 'streamosr_msgs/msg/ForceBatch', got message encoding "
                    "'zenoh/bytes' and no schema; its messages are skipped")
    assert np.sum([e.n_samples for e in ends.values()]) == 0


def _by_trial(out) -> tuple[dict, dict, int]:
    """Per trial: its samples (every SampleBatch's columns joined) and its end; the batch count."""
    from streamosr_haptics.operators.messages import SampleBatch, TrialEnd

    cols: dict[str, list] = {}
    ends = {}
    n = 0
    for m in out:
        p = m.payload
        if isinstance(p, SampleBatch):
            n += 1
            cols.setdefault(p.trial.trial_id, []).append(np.stack([p.t_ns.astype(float), p.force_n, p.force_t,
                                                                  p.pos_n, p.pos_t]))
        elif isinstance(p, TrialEnd):
            ends[p.trial.trial_id] = (p.n_samples, p.valid, p.reasons)
    return {k: np.concatenate(v, axis=1) for k, v in cols.items()}, ends, n


def _fed(dec, msgs, sizes) -> list:
    out: list = []
    i = 0
    for k in sizes:
        dec.process_batch(msgs[i:i + k], out.append)
        i += k
        if i >= len(msgs):
            break
    dec.process_batch(msgs[i:], out.append)
    dec.flush(out.append)
    return out


@pytest.mark.parametrize("lose", [None, 40])
def test_coalesced_batches_carry_the_same_samples_and_trial_ends_however_the_messages_come(lose):
    items = _items(True)
    if lose is not None:  # the lose-th force message lost in transport: a gap marker, its trial flagged
        at = [i for i, it in enumerate(items) if it[1] == "force"][lose]
        items = items[:at] + items[at + 1:]
    msgs = ZenohSource(robots=[ROBOT], topic_format="/haptics/{kind}").convert(items)
    one_by_one = [1] * len(msgs)
    ref_cols, ref_ends, ref_n = _by_trial(_fed(resolve("sensor-decoder")(batch_samples=10), msgs, one_by_one))
    assert (lose is None) == all(valid for _, valid, _ in ref_ends.values())
    # one message at a time (a worker keeping up): the very same batches
    same = _by_trial(_fed(resolve("sensor-decoder")(batch_samples=10, coalesce=True), msgs, one_by_one))
    assert same[2] == ref_n and same[1] == ref_ends
    rng = np.random.default_rng(7)
    for _ in range(3):  # a worker behind: groups of up to 40 messages (13 batch periods)
        sizes = list(rng.integers(1, 41, size=len(msgs)))
        cols, ends, n = _by_trial(_fed(resolve("sensor-decoder")(batch_samples=10, coalesce=True), msgs, sizes))
        assert ends == ref_ends
        assert sorted(cols) == sorted(ref_cols)
        for tid, c in cols.items():
            assert np.array_equal(c, ref_cols[tid], equal_nan=True), tid
        assert n < ref_n / 3  # fewer, larger batches
