"""Runner contract: ordering, flush, error policy, snapshot/restore, stats."""

from __future__ import annotations

import pytest

from streamosr import Message, Pipeline, Runner, StepError
from streamosr.message import DEAD_LETTER_TOPIC, DeadLetter
from streamosr.operator import Operator, Sink
from streamosr.state import load_state, save_state
from tests.engine.helpers import FailOn, Numbers, Slow, Summer


def run(p: Pipeline, **kw):
    built = p.build()
    res = Runner(built, handle_signals=False, **kw).run()
    return built, res


def test_sources_merged_in_log_time_order_whatever_the_chunking():
    for chunk in (1, 2, 7, 256):
        p = Pipeline("merge")
        p.add("a", Numbers, topic="/a", count=5, start=0, step=10, chunk=2)
        p.add("b", Numbers, topic="/b", count=5, start=5, step=10, chunk=3)
        p.add("c", Numbers, topic="/c", count=3, start=5, step=20, chunk=1)
        p.add("out", "memory-sink", inputs=["a", "b", "c"])
        built, res = run(p, chunk_size=chunk)
        msgs = built.operators["out"].messages
        times = [m.log_time for m in msgs]
        assert times == sorted(times)
        assert len(msgs) == 13
        # ties are broken by source declaration order
        at5 = [m.topic for m in msgs if m.log_time == 5]
        assert at5 == ["/b", "/c"]


def test_flush_runs_at_end_and_results_reach_downstream():
    p = Pipeline("flush")
    p.add("src", Numbers, count=4)
    p.add("sum", Summer, inputs=["src"])
    p.add("out", "memory-sink", inputs=["sum"])
    built, res = run(p)
    assert [m.payload for m in built.operators["out"].messages] == [0 + 1 + 2 + 3]
    assert res.stopped == "end"
    assert res.stats["sum"].messages_in == 4
    assert res.stats["sum"].messages_out == 1
    assert res.stats["src"].messages_out == 4


def test_fail_policy_raises_step_error_naming_step_topic_and_time_and_still_flushes():
    p = Pipeline("fail")
    p.add("src", Numbers, count=6)
    p.add("bad", FailOn, inputs=["src"], bad=[3])
    p.add("sum", Summer, inputs=["bad"])
    p.add("out", "memory-sink", inputs=["sum"])
    built = p.build()
    runner = Runner(built, handle_signals=False)
    with pytest.raises(StepError, match=r"step 'bad' failed on a message of topic '/n' at log time 30 ns: ValueError: bad payload 3"):
        runner.run()
    # nothing already computed is lost: the downstream sum was flushed with what arrived
    assert [m.payload for m in built.operators["out"].messages] == [0 + 1 + 2]
    assert runner.result.stopped == "error"


def test_skip_policy_counts_keeps_reason_and_dead_letters():
    p = Pipeline("skip")
    p.add("src", Numbers, count=6, chunk=4)
    p.add("bad", FailOn, inputs=["src"], bad=[1, 4], on_error="skip")
    p.add("sum", Summer, inputs=["bad"])
    p.add("out", "memory-sink", inputs=["sum"])
    p.add("dl", "memory-sink", inputs=["dead_letter"])
    built, res = run(p)
    assert [m.payload for m in built.operators["out"].messages] == [0 + 2 + 3 + 5]
    assert res.stats["bad"].errors == 2
    assert res.dead_letter_count == 2
    assert res.stats["bad"].error_reasons["ValueError: bad payload 1"] == 1
    dead = built.operators["dl"].messages
    assert [m.topic for m in dead] == [DEAD_LETTER_TOPIC] * 2
    assert all(isinstance(m.payload, DeadLetter) for m in dead)
    assert [m.payload.payload for m in dead] == [1, 4]
    assert dead[0].payload.step == "bad"
    assert res.to_json()["dead_letters"] == 2


# exact: the engine replays the same messages through the same operators; outputs are compared as bytes
@pytest.mark.exact
def test_snapshot_restore_round_trip_gives_identical_outputs(tmp_path):
    def pipeline(start: int, count: int) -> Pipeline:
        p = Pipeline("snap")
        p.add("src", Numbers, count=count, start=start)
        p.add("sum", Summer, inputs=["src"], every=2)
        p.add("out", "memory-sink", inputs=["sum"])
        return p

    full_built, _ = run(pipeline(0, 10))
    full = [m.payload for m in full_built.operators["out"].messages]

    first = pipeline(0, 4).build()
    runner = Runner(first, handle_signals=False)
    runner.run()
    save_state(tmp_path / "state.npz", runner.snapshot())

    second = Pipeline("snap")
    second.add("src", Numbers, count=6, start=40, first=4)
    second.add("sum", Summer, inputs=["src"], every=2)
    second.add("out", "memory-sink", inputs=["sum"])
    built2 = second.build()
    r2 = Runner(built2, handle_signals=False)
    r2.restore(load_state(tmp_path / "state.npz"))
    # the first run's flush emitted a partial sum; compare the periodic sums
    r2.run()
    first_out = [m.payload for m in first.operators["out"].messages if m.log_time >= 0]
    resumed = first_out + [m.payload for m in built2.operators["out"].messages if m.log_time >= 0]
    assert resumed == [x for x in full[:-1]]


def test_restore_rejects_missing_steps():
    p = Pipeline("x").add("src", Numbers).add("sum", Summer, inputs=["src"])
    r = Runner(p.build(), handle_signals=False)
    with pytest.raises(ValueError, match=r"no entry for steps \['sum'\]"):
        r.restore({"steps": {"src": {}}})


def test_stateless_operator_rejects_state():
    from streamosr.builtins import PassThroughOperator

    with pytest.raises(ValueError, match="stateless"):
        PassThroughOperator().restore({"x": 1})


def test_live_source_stops_cleanly_and_flushes():
    p = Pipeline("live")
    p.add("src", Slow, period=0.001)
    p.add("sum", Summer, inputs=["src"])
    p.add("out", "memory-sink", inputs=["sum"])
    built = p.build()
    runner = Runner(built, handle_signals=False, max_messages=20)
    res = runner.run()
    assert res.stopped == "limit"
    assert res.stats["src"].messages_out >= 20
    # flushed once at the end
    assert len(built.operators["out"].messages) == 1


def test_live_source_drop_oldest_counts_drops():
    import threading

    p = Pipeline("live")
    p.add("src", Slow, period=0.0, limit=2000)
    p.add("sum", Summer, inputs=["src"])
    p.add("out", "memory-sink", inputs=["sum"])
    built = p.build()
    gate = threading.Event()

    class Sleepy:
        def __call__(self, n):
            gate.wait(0.2)  # the consumer is slow once: the queue fills up

    runner = Runner(built, handle_signals=False, queue_size=4, chunk_size=1, backpressure="drop-oldest", progress=Sleepy())
    res = runner.run()
    got = res.stats["sum"].messages_in
    assert res.dropped_messages > 0
    assert got + res.dropped_messages == 2000


def test_runner_rejects_bad_settings():
    p = Pipeline("x").add("src", Numbers).add("out", "memory-sink", inputs=["src"])
    with pytest.raises(ValueError, match="backpressure must be"):
        Runner(p.build(), backpressure="lossy")
    with pytest.raises(ValueError, match="chunk_size must be >= 1"):
        Runner(p.build(), chunk_size=0)


def test_stats_json_shape():
    p = Pipeline("x").add("src", Numbers, count=3).add("out", "memory-sink", inputs=["src"])
    _, res = run(p)
    js = res.to_json()
    assert js["steps"]["out"]["messages_in"] == 3
    assert set(js["steps"]["out"]) >= {"operator", "messages_in", "messages_out", "errors", "time_s"}
    assert "out" in res.format_table()


def test_message_equality_and_repr():
    import numpy as np

    a = Message("/a", 1, np.arange(3))
    assert a == Message("/a", 1, np.arange(3))
    assert a != Message("/a", 2, np.arange(3))
    assert repr(Message("/a", 1, "x")) == "Message('/a', 1, 'x')"


# exact: the engine replays the same messages through the same operators; outputs are compared as bytes
@pytest.mark.exact
def test_checkpoint_is_written_before_flush_and_resumes(tmp_path):
    ck = tmp_path / "ck.npz"
    p = Pipeline("ck").add("src", Numbers, count=5).add("sum", Summer, inputs=["src"])
    p.add("out", "memory-sink", inputs=["sum"])
    built = p.build()
    Runner(built, handle_signals=False, checkpoint=str(ck)).run()
    state = load_state(ck)
    assert state["steps"]["sum"] == {"total": 10, "n": 5}
    p2 = Pipeline("ck").add("src", Numbers, count=2, first=5).add("sum", Summer, inputs=["src"])
    p2.add("out", "memory-sink", inputs=["sum"])
    built2 = p2.build()
    r2 = Runner(built2, handle_signals=False)
    r2.restore(state)
    r2.run()
    assert built2.operators["out"].messages[-1].payload == sum(range(7))
    p3 = Pipeline("other").add("src", Numbers).add("sum", Summer, inputs=["src"]).add("out", "memory-sink", inputs=["sum"])
    with pytest.raises(ValueError, match="state is of pipeline 'ck'"):
        Runner(p3.build(), handle_signals=False).restore(state)


class _BatchSum(Operator):
    """Vectorised only: a running sum over a batch, emitted per message; payload 'bad' fails the batch."""

    name = "test-batch-sum"

    def validate(self) -> None:
        self.total = 0

    def process_batch(self, msgs: list[Message], emit) -> None:
        for m in msgs:
            if m.payload == "bad":
                raise ValueError("bad payload")
            self.total += m.payload
            emit(m.with_payload(self.total))

    def snapshot(self) -> dict:
        return {"total": self.total}

    def restore(self, state: dict) -> None:
        self.total = int(state["total"])


@pytest.mark.parametrize("chunk,every", [(100, 64), (2, 64), (1, 2), (3, 1)])
def test_skip_policy_on_a_batch_step_dead_letters_only_the_failing_message(chunk, every, monkeypatch):
    """Whatever the batching and the checkpoint period: the step is rolled back to its last
    checkpoint, the batches since are redone without output, the failing one message by message."""
    import streamosr.runner as runner_mod
    from streamosr.builtins import ArraySource

    monkeypatch.setattr(runner_mod, "ROLLBACK_EVERY", every)
    msgs = [Message("/n", i, p) for i, p in enumerate([1, 2, "bad", 4, 5, "bad", 7])]
    p = Pipeline("batch-skip")
    p.add("src", ArraySource, messages=msgs, chunk=chunk)
    p.add("sum", _BatchSum, inputs=["src"], on_error="skip")
    p.add("out", "memory-sink", inputs=["sum"])
    p.add("dl", "memory-sink", inputs=["dead_letter"])
    built = p.build()
    res = Runner(built, handle_signals=False).run()
    # the batch failed, was rolled back and redone one message at a time: each good message once
    assert [m.payload for m in built.operators["out"].messages] == [1, 3, 7, 12, 19]
    assert [d.payload.log_time for d in built.operators["dl"].messages] == [2, 5]
    assert res.dead_letter_count == 2 and res.stats["sum"].errors == 2


class _BatchSink(Sink):
    """A vectorised sink that fails a batch holding 'bad' before writing any of it."""

    name = "test-batch-sink"

    def validate(self) -> None:
        self.written: list = []

    def process(self, msg: Message, emit) -> None:
        if msg.payload == "bad":
            raise ValueError("bad payload")
        self.written.append(msg.payload)

    def process_batch(self, msgs: list[Message], emit) -> None:
        if any(m.payload == "bad" for m in msgs):
            raise ValueError("bad payload in batch")
        self.written += [m.payload for m in msgs]


def test_skip_policy_on_a_batch_sink_writes_the_good_messages_once():
    from streamosr.builtins import ArraySource

    msgs = [Message("/n", i, p) for i, p in enumerate([1, 2, "bad", 4, 5, "bad", 7])]
    p = Pipeline("sink-skip")
    p.add("src", ArraySource, messages=msgs, chunk=3)
    p.add("out", _BatchSink, inputs=["src"], on_error="skip")
    p.add("dl", "memory-sink", inputs=["dead_letter"])
    built = p.build()
    Runner(built, handle_signals=False).run()
    assert built.operators["out"].written == [1, 2, 4, 5, 7]
    assert [d.payload.log_time for d in built.operators["dl"].messages] == [2, 5]


class _FreezeProbe(Operator):
    """Records the collector's frozen-object count at every message."""

    name = "test-freeze-probe"
    seen: list[int] = []

    def process(self, msg, emit):
        import gc

        _FreezeProbe.seen.append(gc.get_freeze_count())
        emit(msg)


def test_a_run_freezes_what_outlives_it_and_unfreezes_after_it_even_when_a_step_fails():
    """What exists when a run starts (and after its first chunk) is out of the collector's sight
    while it runs; nothing stays frozen after it, whether it ends or a step fails."""
    import gc

    gc.unfreeze()
    for bad in ([], [4]):
        _FreezeProbe.seen = []
        p = Pipeline("freeze")
        p.add("src", Numbers, count=9, chunk=3)
        p.add("probe", _FreezeProbe, inputs=["src"])
        p.add("bad", FailOn, inputs=["probe"], bad=bad)
        p.add("out", "memory-sink", inputs=["bad"])
        runner = Runner(p.build(), handle_signals=False)
        if bad:
            with pytest.raises(StepError):
                runner.run()
        else:
            runner.run()
        assert _FreezeProbe.seen and min(_FreezeProbe.seen) > 0
        # frozen again after the first chunk: the later chunks see at least as many frozen objects
        assert _FreezeProbe.seen[3] >= _FreezeProbe.seen[0]
        assert gc.get_freeze_count() == 0


def test_heap_frozen_blocks_nest_and_the_last_one_out_unfreezes():
    import gc
    import threading

    from streamosr.latency import heap_frozen

    gc.unfreeze()
    with heap_frozen():
        with heap_frozen():
            assert gc.get_freeze_count() > 0
        assert gc.get_freeze_count() > 0  # the outer block is still open
        inside = threading.Event()
        leave = threading.Event()

        def other() -> None:
            with heap_frozen():
                inside.set()
                leave.wait(10)

        t = threading.Thread(target=other)
        t.start()
        assert inside.wait(10)
    assert gc.get_freeze_count() > 0  # another thread's block is still open
    leave.set()
    t.join(10)
    assert gc.get_freeze_count() == 0
