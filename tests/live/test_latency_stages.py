"""The worker's latency stages (``bench live``'s ``latency_breakdown``): what each stage counts."""

from __future__ import annotations

import math

from streamosr.io.zenoh.keys import encode_attachment
from streamosr.latency import BINS, StageHistogram, merge, percentile
from streamosr_haptics.workflows.bench.live import _breakdown
from streamosr_haptics.workflows.live.worker import _Stages

MS = 1_000_000


def _item(kind: str, pub_ms: float, recv_ms: float, history: bool = False) -> tuple:
    att = encode_attachment(1, 0, 0, int(pub_ms * MS), 0)
    return ("arm-1", kind, b"", att, "application/cdr", int(recv_ms * MS), history)


def test_stages_time_live_force_batches_only():
    st = _Stages()
    items = [_item("force", 0.0, 2.0), _item("position", 0.0, 2.0), _item("force", 1.0, 1.5),
             _item("force", -900.0, 1.0, history=True),  # a cache's history reply: not a live latency
             ("arm-1", "force", b"", None, "application/cdr", 1 * MS)]  # no attachment of ours
    st.observe(items, taken_ns=5 * MS, done_ns=9 * MS)
    assert st.transport.n == st.queue.n == st.compute.n == 2
    assert math.isclose(st.transport.sum_ms, 2.0 + 0.5)
    assert math.isclose(st.queue.sum_ms, 3.0 + 3.5)
    assert math.isclose(st.compute.max_ms, 4.0) and math.isclose(st.compute.sum_ms, 8.0)
    assert st.snapshot.n == 0


def test_a_clock_behind_counts_as_zero_and_the_bins_hold_everything():
    h = StageHistogram()
    h.add_ns(-5)
    h.add_ns(10**15)  # 11 days: the last bin
    assert h.counts[0] == 1 and h.counts[BINS - 1] == 1 and h.n == 2
    assert math.isnan(percentile([0] * BINS, 50))


def test_breakdown_merges_robots_and_sums_gc_per_worker():
    a, b = _Stages(), _Stages()
    a.observe([_item("force", 0.0, 1.0)] * 99, taken_ns=1 * MS, done_ns=2 * MS)
    b.observe([_item("force", 0.0, 30.0)], taken_ns=30 * MS, done_ns=31 * MS)
    docs = {"r1": {"latency": a.to_json()}, "r2": {"latency": b.to_json()}}
    gc = {"w0": [{"collections": 3, "pause_s": 0.01, "over_1ms": 0, "max_ms": 2.0},
                 {"collections": 5, "pause_s": 0.03, "over_1ms": 1, "max_ms": 4.0}],
          "w1": [{"collections": 1, "pause_s": 0.0, "over_1ms": 0, "max_ms": 1.0}] * 2}
    out = _breakdown(docs, gc)
    assert out["transport"]["n"] == 100
    assert 0.89 < out["transport"]["p50_ms"] < 1.13  # 99 of them at 1 ms: within its bin (10 per decade)
    assert out["transport"]["max_ms"] == 30.0 and out["transport"]["p99_ms"] <= 30.0
    assert out["gc"]["collections"] == 2 and math.isclose(out["gc"]["pause_s"], 0.02)
    assert out["gc"]["max_ms_since_start"] == 4.0
    assert merge([a.transport.counts, b.transport.counts]) == [x + y for x, y in zip(a.transport.counts,
                                                                                      b.transport.counts)]


class _Pub:
    def __init__(self, key: str, sent: list):
        self.key, self.sent = key, sent

    def put(self, data: str, attachment: bytes) -> None:
        self.sent.append((self.key, data))


def test_metrics_are_published_when_new_and_an_ended_runs_again_only_every_repeat(monkeypatch):
    """Republishing every robot ever seen each second cost the dispatcher the GIL for tens of ms
    (the p99 of ``bench live`` grew with the robots of earlier steps)."""
    import types

    from streamosr_haptics.workflows.live import worker as lw

    sent: list = []
    session = types.SimpleNamespace(declare_publisher=lambda key, **kw: _Pub(key, sent))
    runs = {r: lw._RobotRun(r) for r in ("arm-1", "arm-2")}
    w = types.SimpleNamespace(_session=session, _robots=runs, _metrics_sent={}, _metric_pubs={},
                              _metric_seq=0, _epoch=1, root="streamosr")
    clock = [100.0]
    monkeypatch.setattr(lw.time, "monotonic", lambda: clock[0])
    publish = lambda force=False: lw.Worker._publish_metrics(w, force)  # noqa: E731
    runs["arm-1"].metrics = {"robot": "arm-1", "running": True, "t_ns": 1}
    runs["arm-2"].metrics = {"robot": "arm-2", "running": False, "t_ns": 1}  # its run ended
    publish()
    assert [k for k, _ in sent] == ["streamosr/arm-1/out/worker", "streamosr/arm-2/out/worker"]
    clock[0] += 1.0
    runs["arm-1"].metrics = {"robot": "arm-1", "running": True, "t_ns": 2}  # the dispatcher's new ones
    publish()
    assert [k for k, _ in sent[2:]] == ["streamosr/arm-1/out/worker"]
    clock[0] += lw.METRICS_REPEAT_S
    encoded: list = []
    real_dumps = lw.json.dumps
    monkeypatch.setattr(lw.json, "dumps", lambda *a, **kw: encoded.append(1) or real_dumps(*a, **kw))
    publish()  # both unchanged for the repeat period: again, for a monitor that joined late
    assert len(sent) == 5 and sent[3:] == [sent[2], sent[1]]  # what each sent last, the same bytes
    assert encoded == []  # a repeat puts the JSON made when the metrics were new
    publish(force=True)  # the worker's last word
    assert len(sent) == 7 and encoded == []
    runs["arm-2"].metrics = {"robot": "arm-2", "running": False, "t_ns": 3}  # new ones are encoded anew
    publish()
    assert sent[-1] == ("streamosr/arm-2/out/worker", real_dumps(runs["arm-2"].metrics, separators=(",", ":")))


class _Cycle:
    def __init__(self) -> None:
        self.me = self


def test_gc_freezes_after_a_slow_full_collection_and_compaction_frees_frozen_cycles():
    """A full collection at least ``freeze_after_ms`` long freezes what survived it (the next
    full ones do not scan it again); cyclic garbage left among frozen objects waits for
    ``compact``, which collects it and freezes the survivors again."""
    import gc
    import weakref

    from streamosr.latency import GcPauses

    gc.collect()
    frozen0 = gc.get_freeze_count()
    try:
        with GcPauses(freeze_after_ms=0.0) as p:
            c = _Cycle()
            alive = weakref.ref(c)
            assert not p.freeze_if_due()  # no full collection yet: nothing frozen
            gc.collect(0)
            assert not p.freeze_if_due()  # a young collection does not count
            gc.collect()
            assert p.full >= 1 and p.freeze_if_due() and p.freezes == 1
            assert gc.get_freeze_count() > frozen0
            del c  # garbage now, but frozen: a collection does not see it
            gc.collect()
            assert alive() is not None
            p.compact()
            assert alive() is None and p.compactions == 1 and gc.get_freeze_count() > 0
            doc = p.to_json()
            assert doc["full"] == p.full and doc["freezes"] == 1 and doc["full_max_ms"] > 0
        with GcPauses(freeze_after_ms=1e9) as slow_only:  # full collections shorter than that
            gc.collect()
            assert slow_only.full >= 1 and not slow_only.freeze_if_due()
    finally:
        gc.unfreeze()
