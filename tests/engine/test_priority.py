"""``--nice`` of the benchmark's launcher (``streamosr.bench.host``): every thread of the process gets
the nice value, and a refusal is the user's error. The everyday commands have no ``--nice``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from streamosr.bench.host import host_args
from streamosr.bench.host import main as host_main
from streamosr.bench.priority import current_nice, may_set_nice, set_nice
from streamosr.cli import main
from streamosr.errors import UserError

ROOT = Path(__file__).resolve().parents[2]

_CHILD = """
import json, os, threading
from streamosr.bench.priority import current_nice, set_nice

started, go, recorded = threading.Event(), threading.Event(), threading.Event()
seen = {}

def early():  # a thread that exists before set_nice (numpy's BLAS threads do)
    started.set(); go.wait(); seen["early"] = current_nice(); recorded.set()

t = threading.Thread(target=early); t.start(); started.wait()
base = current_nice()
before = set_nice(base + 3)
go.set(); recorded.wait(5)

def late():  # one started after: inherits it
    seen["late"] = current_nice()

t2 = threading.Thread(target=late); t2.start(); t2.join(); t.join()
tasks = []
for k in os.listdir("/proc/self/task"):
    try:  # a joined thread's OS thread may still be listed, then gone, for an instant
        tasks.append(int(open(f"/proc/self/task/{k}/stat").read().rsplit(")", 1)[1].split()[16]))
    except (FileNotFoundError, ProcessLookupError):
        pass
print(json.dumps({"base": base, "before": before, "main": current_nice(), "tasks": tasks, **seen}))
"""


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="per-thread nice values are Linux's")
def test_set_nice_reaches_the_threads_already_running_and_those_started_after():
    # in a child: a raised nice value cannot be undone without privileges
    out = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, timeout=60,
                         cwd=ROOT)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    want = got["base"] + 3
    assert got["before"] == got["base"]
    assert got["main"] == got["early"] == got["late"] == want
    assert set(got["tasks"]) == {want}


def test_a_nice_value_out_of_range_names_the_option_and_the_range():
    with pytest.raises(UserError, match=r"--nice 20: expected a nice value from -20 .* to 19"):
        set_nice(20)
    with pytest.raises(UserError, match=r"--level -21: expected"):
        set_nice(-21, "--level")


def test_a_priority_this_user_may_not_set_is_a_user_error(monkeypatch):
    def refuse(*_args):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(os, "setpriority", refuse)
    with pytest.raises(UserError, match=r"--nice -10: this user may not raise its scheduling priority "
                                        r"above nice -?\d+ \(needs root, CAP_SYS_NICE"):
        set_nice(-10)


def test_host_nice_errors_are_exit_2_one_line(monkeypatch, capsys):
    assert host_main(["--nice", "40", "--", "live", "--listen", "none", "--max-wait-s", "0.1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--nice 40: expected a nice value from -20" in err

    def refuse(*_args):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(os, "setpriority", refuse)
    assert host_main(["--nice", "-5", "--", "live", "--listen", "none", "--max-wait-s", "0.1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--nice -5: this user may not raise its scheduling priority" in err


def test_may_set_nice_asks_no_child_for_a_lower_priority(monkeypatch):
    def no_child(*_a, **_k):
        raise AssertionError("a child was started")

    monkeypatch.setattr(subprocess, "run", no_child)
    assert may_set_nice(current_nice()) and may_set_nice(min(19, current_nice() + 5))


def test_may_set_nice_is_false_when_the_child_is_refused(monkeypatch):
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: subprocess.CompletedProcess(a, 1))
    assert may_set_nice(current_nice() - 1) is False


def test_bench_live_nice_errors_come_before_anything_starts(monkeypatch, capsys):
    from streamosr.bench import priority

    assert main(["bench", "live", "--nice", "25"]) == 2
    assert "--nice 25: expected a nice value from -20" in capsys.readouterr().err
    monkeypatch.setattr(priority, "may_set_nice", lambda _value: False)
    assert main(["bench", "live", "--nice", "-5"]) == 2  # asked for: not run at another priority
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--nice -5: this user may not raise its scheduling priority" in err


@pytest.mark.parametrize("command", [["router", "--listen", "tcp/127.0.0.1:0", "--duration-s", "0.1"],
                                     ["recogniser-service", "--listen", "none", "--max-wait-s", "0.1"],
                                     ["live", "--listen", "none", "--max-wait-s", "0.1"]])
@pytest.mark.parametrize("option", [["--nice", "5"], ["--cpu-latency-us", "0"]])
def test_the_everyday_commands_leave_host_settings_to_the_host(command, option, capsys):
    """systemd ``Nice=`` and a tuned profile set them (docs/howto/deploy-workers.md)."""
    with pytest.raises(SystemExit) as exc:
        main([*command, *option])
    assert exc.value.code == 2 and f"unrecognized arguments: {' '.join(option)}" in capsys.readouterr().err


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="per-thread nice values are Linux's")
def test_the_router_runs_every_thread_at_its_nice_value_and_says_so():
    nice = min(19, current_nice() + 2)
    p = subprocess.Popen([*host_args(nice), "router", "--listen", "tcp/127.0.0.1:0",
                          "--duration-s", "20", "--json"], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        text = ""
        while not text.rstrip().endswith("}"):
            line = p.stdout.readline()
            assert line, p.stderr.read()[-2000:]
            text += line
        assert json.loads(text)["nice"] == nice
        tasks = Path(f"/proc/{p.pid}/task")
        # field 19 of a thread's stat is its nice value (after the command name in parentheses)
        seen = {int((t / "stat").read_text().rsplit(")", 1)[1].split()[16]) for t in tasks.iterdir()}
        assert seen == {nice} and len(list(tasks.iterdir())) > 1  # zenoh's threads too
    finally:
        p.terminate()
        p.wait(15)
    assert p.returncode == 143
