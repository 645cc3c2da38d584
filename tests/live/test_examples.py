"""The shipped zenoh examples work: a router process, two workers splitting robots, mTLS."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import wait_for
from .test_live import ENV, ROOT, cli, finish, results

EX = ROOT / "examples" / "zenoh"


def start_router(*args: str) -> tuple[subprocess.Popen, str]:
    p = subprocess.Popen([sys.executable, "-m", "streamosr", "router", *args, "--json"], cwd=ROOT, env=ENV,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    text = ""
    while True:
        line = p.stdout.readline()
        if not line:
            raise AssertionError(f"router exited: {p.stderr.read()[-2000:]}")
        text += line
        if line.startswith("}"):
            return p, json.loads(text)["locators"][0]


def stop(p: subprocess.Popen) -> None:
    p.terminate()
    try:
        p.wait(15)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait(5)


def test_router_and_two_workers_from_the_example_configs(tmp_path):
    from streamosr_haptics.simulator.truth import true_features, write_features_csv

    train = tmp_path / "train.csv"
    write_features_csv(true_features(20, 5, seed=100), train)
    router, ep = start_router("--zenoh-config", str(EX / "router.json5"), "--listen", "tcp/127.0.0.1:0")
    try:
        workers = [cli("live", "--zenoh-config", str(EX / "worker.json5"), "--connect", ep,
                       "--robots", f"lab-{w}-$*", "--worker-id", f"worker-{w}", "--train-features", str(train),
                       "--exit-when-done", "--expect-robots", "2", "--json",
                       "--out", str(tmp_path / "res-{robot}.mcap")) for w in "ab"]
        robots = ["lab-a-1", "lab-a-2", "lab-b-1", "lab-b-2"]
        sim = cli("sim-robot", "--zenoh-config", str(EX / "robot.json5"), "--connect", ep, "--short",
                  "--max-rate", "--wait-s", "30", "--json", *sum((["--robot", r] for r in robots), []))
        sent = {r["robot"]: r["messages"] for r in finish(sim)["robots"]}
        a, b = (finish(w) for w in workers)
    finally:
        stop(router)
    assert sorted(a["robots"]) == ["lab-a-1", "lab-a-2"] and sorted(b["robots"]) == ["lab-b-1", "lab-b-2"]
    for robot, r in {**a["robots"], **b["robots"]}.items():
        assert r["messages"] == sent[robot] and r["gaps"] == 0 and r["errors"] == []
        outcomes = [t for t, _, _ in results(tmp_path / f"res-{robot}.mcap")
                    if t in ("/decisions", "/recognition/rejected")]
        # sim-robot explores 2 objects by default, once each: one outcome each (a decision, or a
        # rejection when an estimate did not converge, as the wooden block's short indentation may)
        assert len(outcomes) == 2 and "/decisions" in outcomes


def _certs(d: Path) -> None:
    ssl = shutil.which("openssl")
    if ssl is None:
        pytest.skip("openssl not installed")

    def run(*args: str) -> None:
        subprocess.run([ssl, *args], cwd=d, check=True, capture_output=True)

    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca-key.pem", "-out", "ca.pem",
        "-days", "2", "-subj", "/CN=streamosr test CA")
    for name in ("router", "client"):
        run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}-key.pem", "-out", f"{name}.csr",
            "-subj", f"/CN={name}")
        (d / f"{name}.ext").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
        run("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca-key.pem", "-CAcreateserial",
            "-out", f"{name}.pem", "-days", "2", "-extfile", f"{name}.ext")


def _localise(src: Path, dst: Path, certs: Path) -> Path:
    text = re.sub(r'"certs/', f'"{certs}/', src.read_text())
    dst.write_text(text)
    return dst


def test_mtls_example_configs(tmp_path):
    from streamosr.errors import UserError
    from streamosr.io.zenoh.config import open_session
    from streamosr.io.zenoh.streams import RobotPublisher

    certs = tmp_path / "certs"
    certs.mkdir()
    _certs(certs)
    rcfg = _localise(EX / "tls-router.json5", tmp_path / "r.json5", certs)
    ccfg = _localise(EX / "tls-client.json5", tmp_path / "c.json5", certs)
    router, ep = start_router("--zenoh-config", str(rcfg), "--listen", "tls/127.0.0.1:0")
    try:
        assert ep.startswith("tls/")
        sub_s = open_session(ccfg, connect=[ep])
        got: list[bytes] = []
        sub = sub_s.declare_subscriber("streamosr/tls-1/force", lambda s: got.append(s.payload.to_bytes()))
        pub_s = open_session(ccfg, connect=[ep])
        pub = RobotPublisher(pub_s, "tls-1")
        assert wait_for(lambda: pub._publisher("force").matching_status.matching, 10)
        pub.put("force", b"over mTLS", 1)
        assert wait_for(lambda: got == [b"over mTLS"], 10)
        # without a client certificate the router refuses the link (a client cannot open)
        plain = tmp_path / "plain.json5"
        plain.write_text(re.sub(r'connect_(private_key|certificate): "[^"]*",', "", ccfg.read_text()))
        with pytest.raises(UserError, match=r"cannot open a zenoh session .*Unable to connect"):
            open_session(plain, connect=[ep])
        assert got == [b"over mTLS"]
        pub.close()
        sub.undeclare()
        pub_s.close()
        sub_s.close()
    finally:
        stop(router)
