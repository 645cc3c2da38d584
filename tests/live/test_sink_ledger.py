"""The zenoh sink's ledger records a result only once the router has it.

A put returns when zenoh has queued the sample; a process killed right after it loses the sample.
The ledger must then not say "published", or a restored pipeline skips the result for good (the
CI failure of ``test_worker_sigkill_mid_decision[bayes]``: the decision never arrived)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from streamosr.io.zenoh.config import open_session
from streamosr.io.zenoh.streams import ZenohSink, decode_attachment
from streamosr.message import Message

from .conftest import wait_for

ROOT = Path(__file__).resolve().parents[2]

# a sink publishes a batch of results, then the process is killed at once (no close, no flush)
CHILD = """
import os, signal, sys
from streamosr.io.zenoh.streams import ZenohSink
from streamosr.message import Message
sink = ZenohSink(robot="led-1", mode="client", connect=[sys.argv[1]], listen=[], ledger=sys.argv[2])
sink.process_batch([Message("/decisions", t, {"label": "mug", "pad": "x" * 2000}) for t in range(1, 41)],
                   lambda m: None)
os.kill(os.getpid(), signal.SIGKILL)
"""


def ledgered(path: Path) -> list[int]:
    if not path.exists():
        return []
    return [int(line.split("\t")[0]) for line in path.read_text().splitlines()]


def test_a_result_is_ledgered_only_once_the_router_has_it(router, tmp_path):
    session = open_session(mode="client", connect=router, listen=[])
    heard: list[int] = []
    sub = session.declare_subscriber("streamosr/led-1/out/**", lambda s: heard.append(
        decode_attachment(s.attachment.to_bytes()).log_time))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    try:
        for k in range(3):
            heard.clear()
            ledger = tmp_path / f"run{k}.published"
            p = subprocess.run([sys.executable, "-c", CHILD, router[0], str(ledger)], env=env,
                               capture_output=True, text=True, timeout=60)
            assert p.returncode == -signal.SIGKILL, p.stderr[-2000:]
            lines = ledgered(ledger)
            # whatever the ledger says the router had, the subscriber hears (within a bounded wait)
            assert wait_for(lambda lines=lines: set(lines) <= set(heard), 5.0), (k, len(lines), len(heard))
            assert lines == sorted(lines) and len(set(lines)) == len(lines)
    finally:
        sub.undeclare()
        session.close()


def test_what_no_fence_confirmed_is_in_the_snapshot_and_published_again(router, tmp_path):
    ledger = tmp_path / "led-2.published"
    alone = ZenohSink(robot="led-2", mode="peer", connect=[], listen=[], ledger=str(ledger))  # reaches nobody
    alone.process_batch([Message("/decisions", 7, {"label": "mug"}), Message("/estimate/tap", 8, {})],
                        lambda m: None)
    state = alone.snapshot()
    assert state["ledger_bytes"] == 0 and [u[3] for u in state["unconfirmed"]] == [7]
    alone.close()

    session = open_session(mode="client", connect=router, listen=[])
    heard: list[dict] = []
    sub = session.declare_subscriber("streamosr/led-2/out/**", lambda s: heard.append(json.loads(s.payload.to_bytes())))
    sink = ZenohSink(robot="led-2", mode="client", connect=router, listen=[], ledger=str(ledger))
    sink.restore(state)
    try:
        sink.process_batch([Message("/decisions", 9, {"label": "cup"})], lambda m: None)
        assert wait_for(lambda: len(heard) == 2, 5.0), heard
        assert heard == [{"label": "mug"}, {"label": "cup"}]
        assert sink.stats()["republished"] == 1
        after = sink.snapshot()  # the router confirmed both: nothing unconfirmed, both ledgered
        assert "unconfirmed" not in after and ledgered(ledger) == [7, 9]
    finally:
        sink.close()
        sub.undeclare()
        session.close()
