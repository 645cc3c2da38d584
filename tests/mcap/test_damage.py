"""Truncated and corrupt files: a clear error naming the file, partial results kept."""

from __future__ import annotations

import subprocess
import sys

import pytest
from mcap.writer import CompressionType

from streamosr.errors import DataError
from streamosr.io.mcap.source import McapSource
from streamosr.pipeline import Pipeline
from streamosr.runner import Runner
from streamosr_haptics.operators.messages import TOPIC


@pytest.fixture
def chunked(fmt, tmp_path):
    """12 trials in many small chunks."""
    return fmt.write(tmp_path / "rec.mcap", fmt.session(2, 2, 1000), batch=250, chunk_size=16_000)


def _run(path, on_damage="error", **source):
    p = Pipeline("damage")
    p.add("src", "mcap-source", paths=[str(path)], on_damage=on_damage, **source)
    p.add("dec", "sensor-decoder", inputs=["src"])
    p.add("out", "memory-sink", inputs=["dec"])
    built = p.build()
    runner = Runner(built, handle_signals=False)
    err = None
    try:
        runner.run()
    except DataError as exc:
        err = exc
    return err, built.operators["src"], built.operators["out"].messages


def _ends(msgs):
    return [m.payload for m in msgs if m.topic == TOPIC["end"]]


@pytest.mark.parametrize("fraction", [0.0005, 0.1, 0.37, 0.5, 0.83, 0.999])
def test_truncation_reports_the_file_and_keeps_what_was_read(chunked, tmp_path, fraction):
    data = chunked.path.read_bytes()
    cut = max(9, int(len(data) * fraction))
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(data[:cut])
    ref = _ends(_run(chunked.path)[2])
    err, src, msgs = _run(bad)
    assert err is not None
    text = str(err)
    assert str(bad) in text and "truncated" in text and f"of {cut}" in text
    assert "messages" in text and "reading stopped" in text
    d = src.damage[0]
    assert d.kind == "truncated" and d.size == cut and 0 <= d.offset <= cut
    # every trial completed before the damage is identical to the intact replay
    got = _ends(msgs)
    complete = [e for e in got if e.valid]
    assert complete == ref[: len(complete)]
    # the trial cut by the damage (if any) is flagged, not passed off as valid
    assert all(not e.valid for e in got[len(complete):])
    if fraction > 0.3:
        assert len(complete) >= int(12 * fraction) - 2


def test_warn_policy_reports_damage_without_raising(chunked, tmp_path):
    data = chunked.path.read_bytes()
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(data[: len(data) // 2])
    err, src, msgs = _run(bad, on_damage="warn")
    assert err is None
    assert src.stats()["damage"][0]["kind"] == "truncated"
    assert _ends(msgs)


def test_flipped_byte_in_a_chunk_is_a_crc_error_and_reading_goes_on(fmt, chunked, tmp_path):
    data = bytearray(chunked.path.read_bytes())
    # find a chunk in the middle: flip a byte inside its compressed data
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    with open(chunked.path, "rb") as f:
        reader = StreamReader(f, emit_chunks=True)
        ends = []
        for rec in reader.records:
            if isinstance(rec, Chunk):
                ends.append((reader._stream.count, len(rec.data)))
    end, n = ends[len(ends) // 2]
    data[end - n // 2] ^= 0x5A
    bad = tmp_path / "flip.mcap"
    bad.write_bytes(bytes(data))
    err, src, msgs = _run(bad)
    assert err is not None
    text = str(err)
    assert str(bad) in text and "damaged chunk" in text and "skipped, reading went on" in text
    assert "CRC mismatch" in text or "decompression failed" in text
    st = src.stats()
    assert st["chunks_skipped"] == 1
    # results before and after the bad chunk are kept; the trials it touched are flagged
    ref = _ends(_run(chunked.path)[2])
    got = _ends(msgs)
    assert got[0] == ref[0] and got[-1] == ref[-1]
    assert sum(not e.valid for e in got) >= 1


def test_flipped_byte_uncompressed_is_caught_by_the_crc(fmt, tmp_path):
    w = fmt.write(tmp_path / "rec.mcap", fmt.session(1, 1, 900), compression=CompressionType.NONE,
                  chunk_size=8_000, batch=100)
    data = bytearray(w.path.read_bytes())
    i = len(data) // 2
    data[i] ^= 0x01
    bad = tmp_path / "flip.mcap"
    bad.write_bytes(bytes(data))
    src = McapSource(paths=[str(bad)], on_damage="warn")
    src.open()
    n = sum(len(c) for c in src.chunks())
    st = src.stats()
    assert st["damage"], "a flipped byte went unnoticed"
    assert n < st["messages"] + 1
    assert any(k in st["damage"][0]["detail"].lower() for k in ("crc", "cut off", "claims", "length"))


def test_not_an_mcap_file(tmp_path):
    bad = tmp_path / "notes.mcap"
    bad.write_text("hello world, not mcap at all")
    src = McapSource(paths=[str(bad)])
    src.open()
    with pytest.raises(DataError, match=r"notes\.mcap: not an MCAP file at byte \d+"):
        list(src.chunks())


def test_cli_run_exits_2_after_writing_results(chunked, tmp_path):
    data = chunked.path.read_bytes()
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(data[: int(len(data) * 0.6)])
    out = tmp_path / "ends.jsonl"
    spec = tmp_path / "spec.toml"
    spec.write_text(
        "[pipeline]\nname = 'damage'\n"
        f"[steps.src]\noperator = 'mcap-source'\nsettings = {{ paths = ['{bad}'] }}\n"
        "[steps.dec]\noperator = 'sensor-decoder'\ninputs = ['src']\n"
        f"[steps.out]\noperator = 'jsonl-sink'\ninputs = ['dec']\nsettings = {{ path = '{out}', topics = ['/trial/end'] }}\n"
    )
    res = subprocess.run([sys.executable, "-m", "streamosr", "run", str(spec)], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr
    assert f"{bad}: truncated at byte" in res.stderr
    assert f"wrote {out}.partial" in res.stderr and res.stderr.count("\n") == 1
    assert "(--set src.on_damage=warn keeps it as the finished output)" in res.stderr
    assert not out.exists()  # incomplete output never under the final name
    partial = (tmp_path / "ends.jsonl.partial").read_text()
    assert len(partial.splitlines()) >= 5  # the trials replayed before the damage were written
    # what the error says: the same run with on_damage = "warn" finishes that output
    res = subprocess.run([sys.executable, "-m", "streamosr", "run", str(spec), "--set", "src.on_damage=warn"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert out.read_text() == partial


def test_estimate_names_its_partial_rows_and_how_to_keep_them(chunked, tmp_path, capsys):
    """``estimate`` of a cut recording: exit 2, one line naming the rows it wrote (``.partial``)
    and the setting that keeps them; with that setting the same rows are the finished CSV."""
    from streamosr.cli import main

    data = chunked.path.read_bytes()
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(data[: int(len(data) * 0.7)])
    out = tmp_path / "f.csv"
    assert main(["estimate", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{bad}: truncated at byte" in err
    assert f"wrote {out}.partial (" in err and "(--set source.on_damage=warn keeps it as the finished output)" in err
    partial = (tmp_path / "f.csv.partial").read_text()
    assert len(partial.splitlines()) > 1 and not out.exists()
    assert main(["estimate", str(bad), "--out", str(out), "--set", "source.on_damage=warn"]) == 0
    assert out.read_text() == partial


def test_inspect_exits_2_on_damage(chunked, tmp_path):
    data = chunked.path.read_bytes()
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(data[: len(data) // 3])
    res = subprocess.run([sys.executable, "-m", "streamosr", "inspect", str(bad)], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert "damaged:" in res.stdout and "truncated" in res.stderr


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.NONE, CompressionType.LZ4])
def test_random_damage_never_escapes_as_anything_but_a_data_error(fmt, tmp_path, compression):
    import random

    w = fmt.write(tmp_path / "rec.mcap", fmt.session(1, 1, 300), batch=60, chunk_size=3000, compression=compression)
    data = w.path.read_bytes()
    rng = random.Random(1234)
    bad = tmp_path / "bad.mcap"
    kinds = set()
    for i in range(60):
        d = bytearray(data)
        if i % 3 == 0:
            d = d[: rng.randrange(0, len(d))]
        else:
            for _ in range(1 + i % 4):
                d[rng.randrange(len(d))] ^= 1 << rng.randrange(8)
        bad.write_bytes(bytes(d))
        err, src, msgs = _run(bad)
        if err is not None:
            assert str(bad) in str(err)
            kinds.update(x.kind for x in src.damage)
        for e in _ends(msgs):
            assert e.valid or e.reasons  # an invalid trial always says why
    assert "truncated" in kinds


@pytest.mark.parametrize("ahead", [2, 7])
def test_chunks_unpacked_ahead_read_as_one_at_a_time(fmt, chunked, tmp_path, ahead):
    """The reader unpacks chunks on a second thread ahead of the one it hands on: on a file with a
    damaged chunk in the middle and a cut end, what comes out (messages, order, counters, damage
    and its offsets) is what one chunk at a time gives."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    data = bytearray(chunked.path.read_bytes())
    with open(chunked.path, "rb") as f:
        sr = StreamReader(f, emit_chunks=True)
        ends = [(sr._stream.count, len(rec.data)) for rec in sr.records if isinstance(rec, Chunk)]
    end, n = ends[len(ends) // 3]
    data[end - n // 2] ^= 0x5A
    cut = ends[-3][0] + 40  # inside the third chunk from the end
    bad = tmp_path / "flip-cut.mcap"
    bad.write_bytes(bytes(data[:cut]))

    def read(k):
        err, src, msgs = _run(bad, on_damage="warn", read_ahead=k)
        return ([(m.topic, m.log_time, repr(m.payload)) for m in msgs], src.stats(),
                [d.to_json() for d in src.damage])

    one = read(1)
    assert [d["kind"] for d in one[2]] == ["damaged chunk", "truncated"]
    assert read(ahead) == one
