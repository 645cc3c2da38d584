"""The README's live quick start, run as written: router, worker, robot, monitor, four processes.

Each command of the README's "Live quick start" block runs as its own process, in the order
written, from a folder holding the ``known.csv`` the usage block makes (here from the simulator's
true features, the wooden block held out). The well-known endpoint is moved to a free loopback
port (``STREAMOSR_ENDPOINT``), so another set-up on this host is not disturbed; nothing else is
added to the commands. The robot ends by itself; the monitor, the worker and the router are then
stopped as a user stops them (Ctrl-C: SIGINT) and must exit 130. The monitor must have shown a
decision or a rejection for every exploration the worker decided.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
from pathlib import Path

from streamosr.cli import main
from tests.test_documents import README, blocks, commands, section

from .conftest import wait_for


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(cmd: str, cwd: Path, env: dict[str, str], log: Path) -> tuple[subprocess.Popen, Path]:
    out = log.with_suffix(".out")
    proc = subprocess.Popen(["bash", "-c", f"exec {cmd}"], cwd=cwd, env=env, stdout=open(out, "w"),
                            stderr=open(log, "w"), text=True)
    return proc, out


def _stop(proc: subprocess.Popen) -> int:
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise AssertionError("did not stop within 30 s of SIGINT") from None


def test_the_live_quick_start_runs_as_written(tmp_path):
    from streamosr_haptics.simulator.truth import true_features, write_features_csv

    cmds = commands(blocks(section(README.read_text(), "Live quick start"), "sh")[0])
    assert [c.split()[1] for c in cmds] == ["router", "live", "sim-robot", "monitor"]
    write_features_csv(true_features(20, 5, seed=100), tmp_path / "truth.csv")
    assert main(["split", str(tmp_path / "truth.csv"), "--hold-out", "wooden_block",
                 "--out", str(tmp_path / "known.csv"), "--json"]) == 0
    env = {k: v for k, v in os.environ.items() if not k.startswith("STREAMOSR_")}
    env.update(STREAMOSR_ENDPOINT=f"tcp/127.0.0.1:{_free_port()}", STREAMOSR_NO_PROGRESS="1",
               PATH=f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}")
    procs: dict[str, tuple[subprocess.Popen, Path, Path]] = {}
    try:
        for cmd in cmds:
            name = cmd.split()[1]
            err = tmp_path / f"{name}.err"
            proc, out = _start(cmd, tmp_path, env, err)
            procs[name] = (proc, out, err)
            if name == "router":  # as a user does: the next terminal once the router says it listens
                assert wait_for(lambda out=out: "listening on" in out.read_text(), 30), err.read_text()
            elif name == "live":  # the worker says when it is ready
                assert wait_for(lambda err=err: "ready for robots" in err.read_text(), 120), err.read_text()
        robot, _, robot_err = procs["sim-robot"]
        assert robot.wait(180) == 0, robot_err.read_text()
        worker_err = procs["live"][2]
        decided = lambda: re.findall(r"arm-1: exploration (\d+)[^:]*(?: decided| rejected)", worker_err.read_text())  # noqa: E731
        assert wait_for(lambda: "arm-1: robot went" in worker_err.read_text(), 30), worker_err.read_text()
        monitor_out = procs["monitor"][1]
        n = len(decided())
        assert n == 2, worker_err.read_text()  # the robot's two explorations (a sponge, a wooden block)
        shown = lambda: re.findall(r"^arm-1: exploration (\d+) (known|novel|rejected): ", monitor_out.read_text(), re.M)  # noqa: E731
        assert wait_for(lambda: len(shown()) == n, 20), monitor_out.read_text()
    finally:
        codes = {}
        for name in ("monitor", "live", "router", "sim-robot"):
            if name in procs and procs[name][0].poll() is None:
                codes[name] = _stop(procs[name][0])
    assert codes == {"monitor": 130, "live": 130, "router": 130}, codes
    said = dict((int(i), kind) for i, kind in shown())
    assert sorted(said) == [1, 2]
    assert said[1] == "known" and "arm-1: exploration 1 known: sponge" in monitor_out.read_text()
    assert said[2] in ("novel", "rejected")  # the wooden block was held out of known.csv
    assert "connecting to" in worker_err.read_text()  # the worker joined the router
    assert "Traceback" not in "".join(p[2].read_text() for p in procs.values())
