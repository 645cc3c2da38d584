"""``streamosr label`` on state files and results MCAPs; the live worker's label command topic."""

from __future__ import annotations

import json
import time

import pytest
from mcap.writer import Writer

from streamosr.cli import main
from streamosr.state import load_state, save_state
from streamosr_haptics.operators.recognition.operators import RT
from streamosr_haptics.workflows.commands.label import LiveLabels, label_state
from tests.recognition.test_promotion import _feed, _ops, _stream


@pytest.fixture(scope="module")
def fed():
    """Recogniser operators after part of a stream: several live clusters."""
    msgs = _stream()
    n_train = sum(m.topic == RT["train"] for m in msgs)
    ops = _ops()
    _feed(ops, msgs[: n_train + 50], {}, [])
    return ops


def _state_file(ops, path) -> str:
    save_state(path, {"pipeline": "replay", "positions": {},
                      "steps": {"source": {}, **{n: op.snapshot() for n, op in ops.items()}}})
    return str(path)


def _biggest(ops) -> dict:
    return max(ops["cluster"].clusters(), key=lambda c: (c["n"], -c["cluster"]))


def test_label_lists_then_promotes_in_a_state_file(fed, tmp_path, capsys):
    path = _state_file(fed, tmp_path / "s.npz")
    assert main(["label", path, "--json"]) == 0
    listing = json.loads(capsys.readouterr().out)
    big = _biggest(fed)
    assert big in listing["clusters"] and listing["promoted"] == []
    out = tmp_path / "new.npz"
    assert main(["label", path, "--cluster", str(big["cluster"]), "--name", "teapot",
                 "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["promotions"][0]["name"] == "teapot"
    assert report["promotions"][0]["indices"] == big["indices"]
    new = load_state(out)
    assert new["steps"]["source"] == {} and "teapot" in new["steps"]["gate"]["gate"]["train_y"]
    assert main(["label", str(out), "--json"]) == 0
    after = json.loads(capsys.readouterr().out)
    assert "teapot" in after["known_classes"]
    assert after["promoted"] == [{"cluster": big["cluster"], "name": "teapot"}]
    assert big["cluster"] not in [c["cluster"] for c in after["clusters"]]
    # the same state and command give the same new state
    again, _ = label_state(load_state(path), cluster=big["cluster"], name="teapot")
    assert again["steps"]["gate"]["gate"]["tau_nov_"] == new["steps"]["gate"]["gate"]["tau_nov_"]


def test_label_auto_rule_on_a_state_file(fed, tmp_path, capsys):
    path = _state_file(fed, tmp_path / "s.npz")
    big = _biggest(fed)
    assert main(["label", path, "--auto", str(big["n"]), "--json"]) == 0
    names = [p["name"] for p in json.loads(capsys.readouterr().out)["promotions"]]
    assert f"auto-{big['cluster']}" in names


def test_label_errors_are_one_line(fed, tmp_path, capsys):
    path = _state_file(fed, tmp_path / "s.npz")
    assert main(["label", path, "--cluster", "999", "--name", "x"]) == 2
    assert "no cluster 999" in capsys.readouterr().err
    assert main(["label", path, "--cluster", "1"]) == 2
    assert "--cluster and --name go together" in capsys.readouterr().err
    assert main(["label", path, "--cluster", "1", "--name", "novel-2"]) == 2
    assert "reserved" in capsys.readouterr().err
    bare = tmp_path / "bare.npz"
    save_state(bare, {"steps": {"source": {}}})
    assert main(["label", str(bare)]) == 2
    assert "expected one fitted recogniser step (open-set-recogniser) or one fitted gate step" in capsys.readouterr().err
    assert main(["label", str(tmp_path / "none.npz")]) == 2
    assert "no such file" in capsys.readouterr().err


def _results_mcap(path) -> None:
    """A results MCAP written with mcap's own writer (as a replay would hold it)."""
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("decision", "jsonschema", b"{}")
        ch = w.register_channel("/decisions", "json", sid)
        pr = w.register_channel("/recognition/promoted", "json", sid)
        rows = [(0, True, -1, "cup"), (1, False, 0, "box"), (2, False, 0, "box"),
                (3, False, 1, "ball"), (4, False, 0, "cup")]
        for i, known, c, truth in rows:
            d = {"index": i, "known": known, "label": f"novel-{c}", "cluster": c, "true_label": truth}
            w.add_message(ch, log_time=i, data=json.dumps(d).encode(), publish_time=i)
        w.add_message(pr, log_time=9, data=json.dumps({"cluster": 7, "name": "pen"}).encode(),
                      publish_time=9)
        w.finish()


def test_label_lists_clusters_of_a_results_mcap_and_refuses_to_promote_there(tmp_path, capsys):
    path = tmp_path / "results.mcap"
    _results_mcap(path)
    assert main(["label", str(path), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    c0 = got["clusters"][0]
    assert (c0["cluster"], c0["n"], c0["majority_true_label"], c0["first_index"], c0["last_index"]) \
        == (0, 3, "box", 1, 4)
    assert c0["majority_share"] == pytest.approx(2 / 3)
    assert got["promoted"] == [{"cluster": 7, "name": "pen"}]
    assert main(["label", str(path), "--cluster", "0", "--name", "box"]) == 2
    assert "holds the decisions, not the recogniser's state" in capsys.readouterr().err
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap")
    assert main(["label", str(bad)]) == 2
    assert "not a readable results MCAP" in capsys.readouterr().err
    # what a stopped or damaged replay leaves (results.mcap.partial) is a results MCAP too
    partial = tmp_path / "results.mcap.partial"
    partial.write_bytes(path.read_bytes())
    assert main(["label", str(partial), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["clusters"] == got["clusters"]


class _Runner:
    """What LiveLabels needs of a runner: the operators and ``emit_from`` (recorded)."""

    def __init__(self, ops):
        self.p = type("P", (), {"operators": ops, "order": list(ops)})()
        self.passed: list = []

    def emit_from(self, step, msgs):
        self.passed += [(step, m.topic, m.payload) for m in msgs]


def test_live_label_topic_on_loopback():
    from streamosr.io.zenoh.config import listening_locators, open_session
    from streamosr.io.zenoh.keys import command_key

    msgs = _stream()
    n_train = sum(m.topic == RT["train"] for m in msgs)
    ops = _ops()
    _feed(ops, msgs[: n_train + 50], {}, [])
    big = _biggest(ops)
    server = open_session(mode="router", listen=["tcp/127.0.0.1:0"], adminspace=True)
    client = open_session(mode="client", connect=listening_locators(server), listen=[])
    labels = LiveLabels(server, ["arm-$*"], "streamosr")
    try:
        runner = _Runner(ops)
        pub = client.declare_publisher(command_key("arm-1", "label"))
        deadline = time.monotonic() + 10
        while labels.received == 0 and time.monotonic() < deadline:  # bounded: subscription may lag
            pub.put(json.dumps({"cluster": big["cluster"], "name": "kettle"}))
            time.sleep(0.2)
        assert labels.received >= 1
        assert labels.apply("arm-1", runner) == labels.received
        assert labels.apply("arm-2", runner) == 0
        promoted = [p for _, t, p in runner.passed if t == RT["promoted"]]
        assert promoted[0]["name"] == "kettle" and promoted[0]["indices"] == big["indices"]
        assert all(step == "gate" for step, _, _ in runner.passed)
        assert "kettle" in ops["gate"]._gate.classes_
        n = labels.received
        client.put(command_key("arm-1", "label"), b'{"cluster": 12345, "name": "x"}')
        assert _wait(lambda: labels.received > n)
        labels.apply("arm-1", runner)
        assert runner.passed[-1][1] == "/recognition/label-rejected"
        assert "no cluster 12345" in runner.passed[-1][2]["reason"]
        assert labels.rejected and "12345" in labels.rejected[-1]
    finally:
        labels.close()
        client.close()
        server.close()


def _wait(cond, timeout_s: float = 10.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return cond()

