"""The Foxglove live view: a WebSocket client speaking the Foxglove protocol (``websockets``,
not the SDK) subscribes to every channel ``foxglove-sink`` advertises, decodes each binary
message-data frame and validates its payload against the channel's advertised JSON schema."""

from __future__ import annotations

import json
import re
import struct
import subprocess
import sys
import threading
import time

import jsonschema
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from streamosr.io.foxglove.server import serve
from streamosr.io.payload import to_jsonable
from streamosr.runner import Runner
from streamosr_haptics.operators.results_schemas import LIVE_VIEW_SCHEMAS, RESULTS_SCHEMAS
from streamosr_haptics.workflows.live.command import DEFAULT_SPEC, fit_recogniser, live_to_recording
from streamosr_haptics.workflows.live.sim_robot import publish_session
from streamosr_haptics.workflows.live.view import add_view

from .conftest import wait_for
from .test_live import ENV, ROOT, train_csv  # noqa: F401  (a fixture)

SAMPLE = str(ROOT / "recordings" / "sample.mcap")
SUBPROTOCOL = "foxglove.sdk.v1"  # the 0.30 server accepts only this one (not foxglove.websocket.v1)


class Client:
    """A Foxglove WebSocket client in a thread: subscribes to every channel advertised,
    keeps each decoded message as (topic, log time, payload) and checks it against its schema."""

    def __init__(self, url: str, timeout_s: float = 60.0):
        self.url = url
        self.server_info: dict = {}
        self.channels: dict[int, dict] = {}  # channel id -> advertised channel
        self.subscribed: dict[int, int] = {}  # subscription id -> channel id
        self.validators: dict[int, jsonschema.Draft202012Validator] = {}
        self.messages: list[tuple[str, int, dict]] = []
        self.invalid: list[str] = []
        self.stop = threading.Event()
        self.error: BaseException | None = None
        self.closed: ConnectionClosed | None = None
        self._deadline = time.monotonic() + timeout_s
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            with connect(self.url, subprotocols=[SUBPROTOCOL], open_timeout=10, close_timeout=1) as ws:
                assert ws.subprotocol == SUBPROTOCOL
                while not self.stop.is_set() and time.monotonic() < self._deadline:
                    try:
                        frame = ws.recv(timeout=0.1)
                    except TimeoutError:
                        continue
                    if isinstance(frame, str):
                        self._control(ws, json.loads(frame))
                    else:
                        self._data(frame)
        except ConnectionClosed as exc:  # the server stopped (end of the run), or went away
            self.closed = exc
        except BaseException as exc:  # reported by the test
            self.error = exc

    def _control(self, ws, msg: dict) -> None:
        if msg["op"] == "serverInfo":
            self.server_info = msg
        elif msg["op"] == "advertise":
            subs = []
            for ch in msg["channels"]:
                assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema", ch
                self.channels[ch["id"]] = ch
                self.validators[ch["id"]] = jsonschema.Draft202012Validator(json.loads(ch["schema"]))
                sid = len(self.subscribed) + 1
                self.subscribed[sid] = ch["id"]
                subs.append({"id": sid, "channelId": ch["id"]})
            ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def _data(self, frame: bytes) -> None:
        assert frame[0] == 0x01, frame[:1]  # message data: opcode, subscription id u32, log time u64
        sid, log_time = struct.unpack_from("<IQ", frame, 1)
        cid = self.subscribed[sid]
        payload = json.loads(frame[13:])
        for err in self.validators[cid].iter_errors(payload):
            self.invalid.append(f"{self.channels[cid]['topic']}: {err.message}")
        self.messages.append((self.channels[cid]["topic"], log_time, payload))

    def close(self) -> None:
        self.stop.set()
        self._thread.join(10)

    def per_topic(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for t, _, _ in self.messages:
            out[t] = out.get(t, 0) + 1
        return out


def _view_pipeline(port: int, train: str, robot: str = "sample"):
    p = live_to_recording(DEFAULT_SPEC, [SAMPLE], train_features=train, collect=True)
    producers = [i for i in p.steps["collect"].inputs]
    add_view(p, robot, ("127.0.0.1", port), producers, "source")
    built = p.build()
    fit_recogniser(built)
    return built


def test_sink_serves_every_topic_with_its_declared_schema(train_csv):  # noqa: F811
    srv = serve("127.0.0.1", 0, backlog=100_000)  # the test holds the server: no message dropped
    try:
        built = _view_pipeline(srv.port, train_csv)
        runner = Runner(built, handle_signals=False)
        runner.start()
        sink = built.operators["foxglove"]
        assert sink.open() == srv.url  # every declared channel advertised before the first message
        client = Client(srv.url)
        declared = sorted(f"/sample{t}" for t in LIVE_VIEW_SCHEMAS)
        assert wait_for(lambda: len(client.channels) == len(LIVE_VIEW_SCHEMAS), 10), client.error
        assert sorted(c["topic"] for c in client.channels.values()) == declared == sink.stats()["channels"]
        assert wait_for(lambda: all(sink.watched(t) for t in LIVE_VIEW_SCHEMAS), 10)
        for chunk in built.operators["source"].chunks():
            runner.feed("source", chunk)
        runner.finish()
        st = sink.stats()
        assert wait_for(lambda: len(client.messages) >= st["served"], 20)
        client.close()
        assert client.error is None and client.invalid == []
        assert client.server_info["name"] == "streamosr"
        got = client.per_topic()
        assert got == {f"/sample{t}": n for t, n in st["per_topic"].items()}  # every message served arrived
        assert st["skipped_undeclared"] == {} and st["unwatched"] == 0
        assert {"/sample/trial/samples", "/sample/estimate/indent", "/sample/features", "/sample/decisions",
                "/sample/metrics", "/sample/recognition/summary"} <= set(got)
        # the results are the pipeline's, message by message (log time and JSON payload)
        results = {}
        for m in built.operators["collect"].messages:
            if m.topic in LIVE_VIEW_SCHEMAS:
                results.setdefault(m.topic, []).append((m.log_time, to_jsonable(m.payload)))
        for topic in ("/decisions", "/features", "/metrics", "/estimate/indent", "/trial/end"):
            assert [(t, p) for tp, t, p in client.messages if tp == f"/sample{topic}"] == results[topic]
        points = [p for t, _, p in client.messages if t == "/sample/trial/samples"]
        ends = [p for t, _, p in client.messages if t == "/sample/trial/end"]
        for e in ends:  # a point every 10 ms of every trial whatever the decoder's batches
            mine = [p["t_ns"] for p in points if p["trial_id"] == e["trial_id"]]
            # (a decoder batch ending mid-window adds one point: a few %)
            assert e["n_samples"] / 10 - 1 <= len(mine) <= e["n_samples"] / 10 * 1.05 + 2 and mine == sorted(set(mine))
        assert any(p["force_n"] for p in points)
    finally:
        srv.release()
    assert srv.stopped


def test_a_client_that_goes_away_does_not_stop_the_run(train_csv):  # noqa: F811
    srv = serve("127.0.0.1", 0)
    try:
        built = _view_pipeline(srv.port, train_csv, robot="r-2")
        runner = Runner(built, handle_signals=False)
        runner.start()
        sink = built.operators["foxglove"]
        sink.open()
        first = Client(srv.url)
        chunks = list(built.operators["source"].chunks())
        assert wait_for(lambda: sink.watched("/trial/samples"), 10)
        half = len(chunks) // 2
        for chunk in chunks[:half]:
            runner.feed("source", chunk)
        assert wait_for(lambda: len(first.messages) > 0, 10)
        first.close()  # gone mid-run, without unsubscribing
        assert wait_for(lambda: not sink.watched("/trial/samples"), 10)
        second = Client(srv.url)
        assert wait_for(lambda: sink.watched("/decisions"), 10)
        for chunk in chunks[half:]:
            runner.feed("source", chunk)
        result = runner.finish()
        assert result.stopped == "end" and result.dead_letters == []
        assert len([m for m in built.operators["collect"].messages if m.topic == "/decisions"]) == 8
        assert wait_for(lambda: any(t == "/r-2/recognition/summary" for t, _, _ in second.messages), 10)
        second.close()
        assert second.error is None and second.invalid == []
    finally:
        srv.release()


def test_live_command_serves_a_robot(router, train_csv):  # noqa: F811
    """End to end: `streamosr live --foxglove 127.0.0.1:0` in its own process, a robot on zenoh,
    the protocol client subscribed to the channels the worker advertises for it."""
    from streamosr.io.zenoh.config import open_session

    p = subprocess.Popen([sys.executable, "-m", "streamosr", "live", "--robots", "fx-1", "--mode", "client",
                          "--connect", router[0], "--listen", "none", "--exit-when-done", "--json",
                          "--train-features", train_csv, "--foxglove", "127.0.0.1:0"],
                         cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url, seen = None, []
        for _ in range(200):  # the line saying where the view is served comes before the worker opens zenoh
            seen.append(p.stderr.readline())
            m = re.search(r"Foxglove live view on (ws://127\.0\.0\.1:\d+)", seen[-1])
            if m or not seen[-1]:
                url = m.group(1) if m else None
                break
        assert url, f"no 'Foxglove live view on ws://...' line on stderr: {seen}"
        client = Client(url)
        s = open_session(mode="client", connect=router)
        try:
            publish_session(s, "fx-1", objects=1, trials=1, seed=3, realtime=True, short=True, wait_s=20)
        finally:
            s.close()
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    client.close()
    assert p.returncode == 0, err[-2000:]
    summary = json.loads(out)
    r = summary["robots"]["fx-1"]
    assert r["errors"] == [] and r["dead_letters"] == 0 and url.endswith(summary["foxglove"].split(":")[-1])
    assert client.error is None and client.invalid == []
    got = client.per_topic()
    # the tap trial (the robot's first 150 ms) may be over before the client has subscribed to the
    # channels the robot's pipeline advertised when it started: a live view shows what comes after
    want = {"/fx-1/trial/samples", "/fx-1/trial/end", "/fx-1/estimate/indent", "/fx-1/estimate/slide",
            "/fx-1/features", "/fx-1/decisions", "/fx-1/metrics"}
    assert want <= set(got), got
    assert got["/fx-1/decisions"] == 1 and got["/fx-1/trial/end"] >= 2 and got["/fx-1/trial/samples"] > 50
    assert len(client.channels) == len(LIVE_VIEW_SCHEMAS)
    assert r["steps"]["foxglove"]["in"] > got["/fx-1/trial/samples"] / 2


def test_cli_errors_name_the_option(tmp_path):
    busy = serve("127.0.0.1", 0)
    try:
        for value, want in ((f"127.0.0.1:{busy.port}", f"--foxglove 127.0.0.1:{busy.port}: cannot serve Foxglove "
                             f"WebSocket on 127.0.0.1:{busy.port}: Failed to bind port: Address already in use"),
                            ("8765", "--foxglove must be HOST:PORT"), ("host:99999", "--foxglove must be HOST:PORT")):
            p = subprocess.run([sys.executable, "-m", "streamosr", "live", "--foxglove", value, "--listen", "none",
                                "--max-wait-s", "0.1"], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=60)
            assert p.returncode == 2 and want in p.stderr, p.stderr
            assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) <= 2, p.stderr
    finally:
        busy.release()


def _make_layout():
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_layout", ROOT / "docs" / "foxglove" / "make_layout.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", ["streamosr-layout.json", "streamosr-results-layout.json"])
def test_layouts_plot_only_served_fields(name):
    """The committed layouts are make_layout.py's output, and every path they plot names a topic
    served (live: under /arm-1; a results file: the results topics) and a field of its schema."""
    mod = _make_layout()
    prefix = mod.FILES[name]
    text = (ROOT / "docs" / "foxglove" / name).read_text()
    assert text == mod.text(prefix)
    layout = json.loads(text)
    schemas = LIVE_VIEW_SCHEMAS if prefix else RESULTS_SCHEMAS
    paths = [p["value"] for cfg in layout["configById"].values() for p in cfg.get("paths", [])]
    paths += [cfg["topicPath"] for cfg in layout["configById"].values() if "topicPath" in cfg]
    assert len(paths) >= (16 if prefix else 12)
    for path in paths:
        topic, _, field = path.partition(".")
        assert topic.startswith(f"{prefix}/"), path
        schema = schemas[topic[len(prefix):]]
        for part in field.split(".") if field else []:
            assert part in schema["properties"], path
            schema = schema["properties"][part]
    panels = set(layout["configById"])
    def leaves(node):
        return {node} if isinstance(node, str) else leaves(node["first"]) | leaves(node["second"])
    assert leaves(layout["layout"]) == panels  # every panel placed, none missing


@pytest.mark.parametrize("value", ["127.0.0.1:0", "[::1]:0"])
def test_parse_hostport_accepts_addresses(value):
    from streamosr.io.foxglove.server import parse_hostport

    host, port = parse_hostport(value, "--foxglove")
    assert port == 0 and host in ("127.0.0.1", "::1")


def test_sink_settings_errors():
    from streamosr.errors import ConfigError
    from streamosr.io.foxglove.sink import FoxgloveSink

    with pytest.raises(ConfigError, match="setting 'max_rate_hz' must be a table of topic -> messages per second"):
        FoxgloveSink(port=0, max_rate_hz={"/x": 0})
    with pytest.raises(ConfigError, match="setting 'prefix' must be empty or a topic prefix"):
        FoxgloveSink(port=0, prefix="arm-1")
    with pytest.raises(ConfigError, match="setting 'encoders' must be 'module:attribute'.*no 'nosuch'"):
        FoxgloveSink(port=0, encoders="streamosr.io.foxglove.sink:nosuch")
    with pytest.raises(ConfigError, match="setting 'schemas' must be 'module:attribute'"):
        FoxgloveSink(port=0, schemas="nosuch_module:X")


def test_rate_cap_counts_on_log_time():
    from streamosr.io.foxglove.sink import FoxgloveSink
    from streamosr.message import Message
    from streamosr.operator import collect

    sink = FoxgloveSink(port=0, undeclared="derive", max_rate_hz={"/x": 10.0})
    try:
        collect(sink, [Message("/x", i * 10_000_000, {"i": i}) for i in range(100)])  # 1 s at 100 Hz
        st = sink.stats()
        assert st["rate_dropped"] == 90 and st["unwatched"] == 10  # 10 kept; nobody watches them
    finally:
        sink.close()


def test_a_port_in_use_is_a_user_error():
    from streamosr.errors import UserError

    busy = serve("127.0.0.1", 0)
    try:
        with pytest.raises(UserError, match=r"cannot serve Foxglove WebSocket on 127\.0\.0\.1:\d+: .*in use"):
            from streamosr.io.foxglove.server import FoxgloveServer

            FoxgloveServer("127.0.0.1", busy.port)
    finally:
        busy.release()



def test_undeclared_topics_are_skipped_and_counted_and_a_topic_keeps_one_schema():
    from streamosr.errors import DataError
    from streamosr.io.foxglove.sink import FoxgloveSink
    from streamosr.message import Message
    from streamosr.operator import collect

    sink = FoxgloveSink(port=0, schemas="streamosr_haptics.operators.results_schemas:LIVE_VIEW_SCHEMAS",
                        prefix="/arm-9")
    try:
        collect(sink, [Message("/not/declared", 1, {"x": 1}), Message("/not/declared", 2, {"x": 2})], flush=False)
        st = sink.stats()
        assert st["skipped_undeclared"] == {"/not/declared": 2}
        assert "/arm-9/decisions" in st["channels"] and "/arm-9/not/declared" not in st["channels"]
        srv = serve("127.0.0.1", int(sink.url.rsplit(":", 1)[1]))  # the same server, one more user
        try:
            with pytest.raises(DataError, match="topic '/arm-9/decisions' is already served with schema "
                                                "'streamosr.Decision'; cannot serve it with 'other' too"):
                srv.channel("/arm-9/decisions", "other", b"{}")
        finally:
            srv.release()
    finally:
        sink.close()
    assert sink.url is not None and not sink.watched("/decisions")
