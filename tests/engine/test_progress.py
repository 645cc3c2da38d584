"""Progress bars: done / total with a unit, elapsed and time left; the input's bytes for a pipeline."""

from __future__ import annotations

import io
from pathlib import Path

from rich.console import Console

from streamosr import cli
from streamosr.pipeline import Pipeline
from streamosr.runner import Runner

SAMPLE = Path(__file__).resolve().parents[2] / "recordings" / "sample.mcap"


def _bar(monkeypatch, total, unit):
    out = io.StringIO()
    monkeypatch.setattr(cli, "_stderr_console", lambda: Console(file=out, force_terminal=True, width=120))
    return cli._Progress("estimate", total, True, unit), out


def test_a_bar_shows_the_total_its_unit_and_the_time_left(monkeypatch):
    bar, _ = _bar(monkeypatch, 200, "trials")
    bar.update(50)
    text = bar._bar.get_renderable()  # type: ignore[union-attr]
    console = Console(file=io.StringIO(), force_terminal=False, width=120)
    console.print(text)
    line = console.file.getvalue()
    bar.close()
    assert "50/200 trials" in line and "25%" in line and "ETA" in line


def test_a_pipeline_bar_follows_the_bytes_its_source_reads(monkeypatch):
    bar, _ = _bar(monkeypatch, None, "MB")
    p = Pipeline("t")
    p.add("source", "mcap-source", paths=[str(SAMPLE)])
    p.add("out", "memory-sink", inputs=["source"])
    built = p.build()
    seen = []
    orig = bar.update
    monkeypatch.setattr(bar, "update", lambda done, total=None: (seen.append((done, total)), orig(done, total)))
    bar.follow(built)
    Runner(built, handle_signals=False).run()
    bar.close()
    assert seen and seen[-1] == (SAMPLE.stat().st_size / 1e6, SAMPLE.stat().st_size / 1e6)
    assert all(t == seen[-1][1] for _, t in seen)  # the total known from the start


def test_no_bar_off_a_terminal(monkeypatch):
    assert cli.make_progress("x", 10)._bar is None  # pytest's stderr is not a terminal
