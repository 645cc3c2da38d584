"""``--cpu-latency-us``: a PM QoS request written and held while the process runs; a request this
user may not make is the user's error, named, before anything starts.

The tests write to a file of their own, never to /dev/cpu_dma_latency: a request held by the test
process would change how every CPU of the machine idles for the rest of the suite.
"""

from __future__ import annotations

import argparse
import os
import struct

import pytest

from streamosr.bench import cpu_latency
from streamosr.bench.cpu_latency import (
    CpuLatencyRequest,
    apply_cpu_latency,
    held_us,
    parse_cpu_latency,
)
from streamosr.bench.host import main as host_main
from streamosr.cli import main
from streamosr.errors import UserError


@pytest.fixture
def qos_file(tmp_path, monkeypatch):
    """A stand-in for /dev/cpu_dma_latency; the requests the test's options made are released after."""
    path = tmp_path / "cpu_dma_latency"
    path.write_bytes(b"")
    monkeypatch.setattr(cpu_latency, "PM_QOS_PATH", str(path))
    yield path
    for req in cpu_latency._HELD:
        req.close()
    cpu_latency._HELD.clear()


def test_a_request_writes_the_latency_as_a_32_bit_value_and_holds_the_file_until_closed(qos_file):
    with CpuLatencyRequest(125, path=str(qos_file)) as req:
        assert req.held and req.us == 125
        assert struct.unpack("=i", qos_file.read_bytes()) == (125,)
        fd = req._fd
        os.fstat(fd)  # still open: the kernel keeps the request while it is
    assert not req.held
    with pytest.raises(OSError):
        os.fstat(fd)


@pytest.mark.parametrize("us", [-1, 2**31])
def test_a_latency_out_of_range_names_the_option(qos_file, us):
    with pytest.raises(UserError, match=rf"--cpu-latency-us {us}: expected a wake-up latency in microseconds"):
        CpuLatencyRequest(us, path=str(qos_file))


def test_no_interface_and_no_permission_are_user_errors_naming_the_file(tmp_path, monkeypatch):
    missing = tmp_path / "nope"
    with pytest.raises(UserError, match=rf"--cpu-latency-us 0: {missing} is not there"):
        CpuLatencyRequest(0, path=str(missing))

    def refuse(*_a, **_k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(os, "open", refuse)
    with pytest.raises(UserError, match=r"may not open .*needs root"):
        CpuLatencyRequest(0, path=str(missing))


def test_parse_takes_microseconds_or_off():
    assert parse_cpu_latency("0") == 0 and parse_cpu_latency(" OFF ") is None and parse_cpu_latency("50") == 50
    for bad in ("-3", "fast", "1.5"):
        with pytest.raises(argparse.ArgumentTypeError, match="expected microseconds"):
            parse_cpu_latency(bad)


def test_apply_holds_the_request_for_the_process_and_reports_it(qos_file):
    assert apply_cpu_latency(argparse.Namespace(cpu_latency_us=None)) is None and held_us() is None
    assert apply_cpu_latency(argparse.Namespace(cpu_latency_us=20)) == 20
    assert apply_cpu_latency(argparse.Namespace(cpu_latency_us=0)) == 0
    assert held_us() == 0  # the strictest one
    assert struct.unpack("=i", qos_file.read_bytes()) == (0,)  # (a file, not the device: the last one written)


def test_the_worker_reports_the_request_its_process_holds(qos_file):
    from streamosr_haptics.workflows.live.worker import Worker

    assert Worker(robots=["*"]).summary(0.0)["cpu_latency_us"] is None
    apply_cpu_latency(argparse.Namespace(cpu_latency_us=0))  # as streamosr.bench.host does before `live`
    assert Worker(robots=["*"]).summary(0.0)["cpu_latency_us"] == 0
    assert struct.unpack("=i", qos_file.read_bytes()) == (0,)


def test_host_errors_are_exit_2_one_line(tmp_path, monkeypatch, capsys):
    with pytest.raises(SystemExit) as exc:  # a usage error: argparse's exit 2
        host_main(["--cpu-latency-us", "fast", "--", "live", "--listen", "none", "--max-wait-s", "0.1"])
    assert exc.value.code == 2
    assert "--cpu-latency-us: expected microseconds (0 or more) or 'off', got 'fast'" in capsys.readouterr().err
    monkeypatch.setattr(cpu_latency, "PM_QOS_PATH", str(tmp_path / "nope"))
    assert host_main(["--cpu-latency-us", "0", "--", "live", "--listen", "none", "--max-wait-s", "0.1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--cpu-latency-us 0:" in err and "is not there" in err


def test_bench_live_asked_for_a_request_it_may_not_make_stops_before_anything_starts(monkeypatch, capsys):
    from streamosr.bench import priority

    monkeypatch.setattr(priority, "may_set_nice", lambda _value: True)
    monkeypatch.setattr(cpu_latency, "may_request", lambda *_a: False)
    assert main(["bench", "live", "--cpu-latency-us", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--cpu-latency-us 0: this user may not request" in err

