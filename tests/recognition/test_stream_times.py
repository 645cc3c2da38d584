"""Every result of a live recogniser is stamped in the stream's time, even when no row was novel."""

from __future__ import annotations

from streamosr import Message
from streamosr.io.sinks import MemorySink
from streamosr.operator import Source
from streamosr.pipeline import Pipeline
from streamosr.runner import Runner
from streamosr_haptics.operators.recogniser.features_io import write_features
from streamosr_haptics.operators.recognition.operators import RT
from tests.recognition import synthetic

TABLE = synthetic.table(objects=4, trials=12, seed=0, spread=0.05)
T0 = 1_700_000_000_000_000_000


class KnownRows(Source):
    """The training objects' rows again, live, late in the clock (tests only)."""

    name = "known-rows"
    params = {}

    def chunks(self):
        rows = synthetic.rows(TABLE)[:6]
        for i, r in enumerate(rows):
            r.t_ns = T0 + i * 10**9
        yield [Message(RT["features"], r.t_ns, r) for r in rows]


def test_no_result_before_the_stream_when_every_row_is_known(tmp_path):
    train = tmp_path / "train.csv"
    write_features(train, TABLE)
    p = Pipeline("live-like")
    p.add("src", KnownRows)
    p.add("gate", "novelty-gate", inputs=["src"], train_features=str(train))
    p.add("clf", "nb-classifier", inputs=["gate"], train_features=str(train))
    p.add("clu", "online-clusterer", inputs=["gate"], train_features=str(train))
    p.add("mon", "recognition-monitor", inputs=["clf", "clu"])
    p.add("out", MemorySink, inputs=["gate", "clf", "clu", "mon"])
    built = p.build()
    for name in ("gate", "clf", "clu"):
        built.operators[name].fit()  # up front, as the live worker fits it
    assert Runner(built, handle_signals=False).run().stopped == "end"
    msgs = built.operators["out"].messages
    assert any(m.topic == RT["outliers"] for m in msgs)
    assert not any(m.topic == RT["decisions"] and not m.payload.known for m in msgs)  # none novel
    assert min(m.log_time for m in msgs) >= T0  # the outlier removal too (it was stamped 1 ns)
