"""All 416 files of the MCAP conformance suite through the source and ``inspect``.

Each ``<variant>.json`` lists the records a streamed reader must yield; the
source must yield exactly its messages (data, times, sequence, in file order)
and know its channels and schemas. The chunk parser must equal mcap's own.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.records import Chunk
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader, breakup_chunk

from streamosr.io.mcap.records import decompress_chunk, split_chunk
from streamosr.io.mcap.source import McapSource
from streamosr_haptics.workflows.commands.inspect import format_report, inspect_recording

ROOT = Path(__file__).resolve().parents[2].parent / "shared" / "mcap-conformance"
if not ROOT.exists():  # CI lays shared/ beside the clone
    ROOT = Path(os.environ.get("STREAMOSR_SHARED", "../shared")) / "mcap-conformance"
FILES = sorted(ROOT.glob("*/*.mcap"))

pytestmark = pytest.mark.skipif(not FILES, reason=f"no conformance corpus at {ROOT}")


def _expected(path: Path) -> dict:
    recs = json.loads(path.with_suffix(".json").read_text())["records"]
    out: dict = {"messages": [], "channels": {}, "schemas": {}}
    for r in recs:
        f = dict(r["fields"])
        if r["type"] == "Message":
            out["messages"].append((int(f["channel_id"]), bytes(int(b) for b in f["data"]), int(f["log_time"]),
                                    int(f["publish_time"]), int(f["sequence"])))
        elif r["type"] == "Channel":
            out["channels"][int(f["id"])] = f
        elif r["type"] == "Schema":
            out["schemas"][int(f["id"])] = f
    return out


def test_corpus_is_complete():
    assert len(FILES) == 416


def test_source_yields_exactly_the_expected_messages():
    for path in FILES:
        exp = _expected(path)
        src = McapSource(paths=[str(path)])
        src.open()
        got = [m for c in src.chunks() for m in c]
        st = src.stats()
        assert st["damage"] == [], path
        assert [(m.payload.channel.id, bytes(m.payload.data), m.log_time, m.payload.publish_time,
                 m.payload.sequence) for m in got] == exp["messages"], path
        for m in got:
            ch = exp["channels"][m.payload.channel.id]
            assert m.topic == ch["topic"] and m.payload.message_encoding == ch["message_encoding"], path
            assert m.payload.channel.metadata == ch["metadata"], path
            sid = int(ch["schema_id"])
            if sid:
                assert m.payload.schema_name == exp["schemas"][sid]["name"], path
                assert m.payload.schema_encoding == exp["schemas"][sid]["encoding"], path
            else:
                assert m.payload.schema_name == "", path
        if "TenMessages" in path.name:
            assert st["log_time_regressions"] == 2, path


def test_chunk_parser_equals_mcap_breakup_chunk():
    chunked = [p for p in FILES if "-ch" in p.name]
    assert chunked
    seen = 0
    for path in chunked:
        with open(path, "rb") as f:
            for rec in StreamReader(f, emit_chunks=True, validate_crcs=True).records:
                if not isinstance(rec, Chunk):
                    continue
                seen += 1
                theirs = breakup_chunk(rec, validate_crc=True)
                ours = list(split_chunk(decompress_chunk(rec)))
                assert len(ours) == len(theirs), path
                for (kind, o), t in zip(ours, theirs):
                    if kind == "message":
                        assert isinstance(t, McapMessage)
                        assert (o[0], o[1], o[2], o[3], bytes(o[4])) == (
                            t.channel_id, t.sequence, t.log_time, t.publish_time, t.data), path
                    else:
                        assert o == t, path
    assert seen > 100


def test_inspect_gives_a_clear_account_of_every_file():
    accounts = set()
    for path in FILES:
        r = inspect_recording([str(path)])
        assert r["ok"], path
        assert r["account"], path
        assert "trial" not in r["account"] or r["trials"] == 0
        format_report(r)  # the text report renders
        accounts.add(r["account"].split(";")[0])
    assert accounts == {"no messages", "no streamosr sensor topics"}


@pytest.mark.parametrize("name", ["TenMessages/TenMessages-ch-mx-st-sum.mcap", "NoData/NoData.mcap",
                                  "OneSchemalessMessage/OneSchemalessMessage-pad.mcap"])
def test_inspect_cli_on_conformance_files(name):
    path = ROOT / name
    out = subprocess.run([sys.executable, "-m", "streamosr", "inspect", str(path)], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr
    assert "account:" in out.stdout
    js = subprocess.run([sys.executable, "-m", "streamosr", "inspect", "--json", str(path)],
                        capture_output=True, text=True, timeout=120)
    assert js.returncode == 0
    assert json.loads(js.stdout)["ok"] is True
