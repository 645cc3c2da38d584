"""The transport floor of ``bench live``: a worker's zenoh path with no pipeline behind it.

``python -m streamosr_haptics.workflows.bench.floor ENDPOINT`` connects to a router as a
client, subscribes to every robot with the worker's own :class:`~streamosr.io.zenoh.hub.ZenohHub`
(zenoh's ``AdvancedSubscriber``, the Python callback, the merged queue), and drains the
queue on one dispatcher thread, as ``streamosr live`` does. For each force sample it
publishes, where the worker publishes the running estimate computed from that batch
(``streamosr/<robot>/out/estimate/indent``), a small JSON document ``{"t_ns": <log time>}``
with the attachment and QoS ``zenoh-sink`` uses. Nothing is decoded or estimated.

What ``bench live`` measures against it (its ``floor`` entry) is what the machine, zenoh
and the worker's own receive / queue / publish code cost and how late they are, without the
per-robot pipeline: the worker's latency and CPU above the floor are the pipeline's.
``--nice N`` runs it at that nice value and ``--cpu-latency-us N`` holds that CPU wake-up latency
request (``bench live`` gives it the workers'). SIGTERM or
SIGINT ends it (exit 0).
"""

from __future__ import annotations

import argparse
import json
import queue
import signal
import sys
import threading
from typing import Any

from streamosr.bench.cpu_latency import add_cpu_latency_option, apply_cpu_latency
from streamosr.bench.priority import add_nice_option, apply_nice
from streamosr.errors import UserError
from streamosr.io.zenoh.config import open_session
from streamosr.io.zenoh.hub import ZenohHub
from streamosr.io.zenoh.keys import decode_attachment, encode_attachment, now_ns, output_key

__all__ = ["FloorWorker", "main"]

#: where the worker publishes the running estimate of an indentation batch
ESTIMATE_TOPIC = "/estimate/indent"


class FloorWorker:
    """Hub -> one dispatcher thread -> one put per force sample (see the module doc)."""

    def __init__(self, session: Any):
        self.session = session
        self.hub = ZenohHub(session, ["*"])
        self._q = self.hub.claim(None)
        self._pubs: dict[str, Any] = {}
        self._seq: dict[str, int] = {}
        self._stop = threading.Event()
        self.published = 0
        self._thread = threading.Thread(target=self._dispatch, name="dispatcher", daemon=True)

    def start(self) -> FloorWorker:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)

    def _publisher(self, key: str) -> Any:
        pub = self._pubs.get(key)
        if pub is None:
            import zenoh

            pub = self._pubs[key] = self.session.declare_publisher(
                key, encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=zenoh.CongestionControl.DROP, reliability=zenoh.Reliability.RELIABLE)
            self._seq[key] = 0
        return pub

    def _dispatch(self) -> None:
        q = self._q
        while not self._stop.is_set():
            try:
                items = [q.get(timeout=0.05)]
            except queue.Empty:
                continue
            for _ in range(4096):
                try:
                    items.append(q.get_nowait())
                except queue.Empty:
                    break
            for item in items:
                robot, kind, _data, att = item[:4]
                if kind != "force" or att is None:
                    continue
                try:
                    lt = decode_attachment(att).log_time
                except ValueError:
                    continue
                key = output_key(robot, ESTIMATE_TOPIC)
                pub = self._publisher(key)
                n = self._seq[key]
                self._seq[key] = n + 1
                pub.put(json.dumps({"t_ns": lt}).encode(), attachment=encode_attachment(0, n, lt, now_ns()))
                self.published += 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m streamosr_haptics.workflows.bench.floor",
                                     description="bench live's transport floor (see the module doc)")
    parser.add_argument("endpoint", metavar="ENDPOINT", help="a router's tcp/HOST:PORT")
    add_nice_option(parser, "the floor")
    add_cpu_latency_option(parser, "the floor")
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a usage error (argparse printed it): exit 2, returned for the tests
        return int(exc.code or 0)
    try:
        apply_nice(args)
        apply_cpu_latency(args)
    except UserError as exc:
        print(f"live_floor: {exc}", file=sys.stderr)
        return 2
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    try:
        session = open_session(mode="client", connect=[args.endpoint], listen=[])
    except UserError as exc:
        print(f"live_floor: {exc}", file=sys.stderr)
        return 2
    worker = FloorWorker(session).start()
    try:
        while not done.wait(0.1):
            pass
    finally:
        worker.stop()
        worker.hub.close()
        session.close()
    print(json.dumps({"published": worker.published}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
