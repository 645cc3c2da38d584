"""``streamosr.bench.machine``: the machine's CPU accounting that benchmarks report beside their figures."""

from __future__ import annotations

import math
import os
import time

import pytest

from streamosr.bench.machine import CpuTimes, machine_share, read_cpu_times

STAT = "cpu  {u} 0 {s} {i} 0 0 0 {st} 0 0\ncpu0 0 0 0 0 0 0 0 0 0 0\ncpu1 0 0 0 0 0 0 0 0 0 0\n"


def test_shares_are_of_all_cpus_time_and_add_up_to_100():
    a = CpuTimes.parse(STAT.format(u=0, s=0, i=0, st=0))
    b = CpuTimes.parse(STAT.format(u=30, s=10, i=120, st=40))
    got = b.since(a)
    assert got == {"cpus": 2, "wall_cpu_s": 200 / os.sysconf("SC_CLK_TCK"), "steal_pct": 20.0,
                   "busy_pct": 20.0, "idle_pct": 60.0, "stolen_of_wanted_pct": 50.0}


def test_guest_time_is_not_counted_twice():
    # user already includes guest (field 9) and nice includes guest_nice (field 10)
    a = CpuTimes.parse("cpu  0 0 0 0 0 0 0 0 0 0\n")
    b = CpuTimes.parse("cpu  50 0 0 50 0 0 0 0 50 0\n")
    assert b.since(a)["busy_pct"] == 50.0


def test_no_time_passed_gives_nan_not_a_division_error():
    a = CpuTimes.parse(STAT.format(u=1, s=1, i=1, st=1))
    got = a.since(a)
    assert got["wall_cpu_s"] == 0.0 and all(math.isnan(got[k]) for k in ("steal_pct", "busy_pct", "idle_pct",
                                                                          "stolen_of_wanted_pct"))


def test_an_idle_machine_had_nothing_stolen_from_what_it_wanted():
    a = CpuTimes.parse(STAT.format(u=0, s=0, i=0, st=0))
    assert CpuTimes.parse(STAT.format(u=0, s=0, i=100, st=0)).since(a)["stolen_of_wanted_pct"] == 0.0


@pytest.mark.parametrize("text", ["", "intr 1 2 3\n", "cpu  1 2 3\n"])
def test_a_stat_without_a_full_cpu_line_names_the_file(text):
    with pytest.raises(ValueError, match=r"/proc/stat: expected a 'cpu' line"):
        CpuTimes.parse(text)


def test_an_unreadable_stat_file_gives_no_reading(tmp_path):
    assert read_cpu_times(str(tmp_path / "missing")) is None
    bad = tmp_path / "stat"
    bad.write_text("nothing here\n")
    assert read_cpu_times(str(bad)) is None
    assert machine_share(None) == {}


@pytest.mark.skipif(not os.path.exists("/proc/stat"), reason="needs Linux /proc/stat")
def test_this_machines_reading_covers_the_time_that_passed_on_every_cpu():
    before = read_cpu_times()
    t0 = time.monotonic()
    end = time.process_time() + 0.3
    while time.process_time() < end:  # this process is busy meanwhile: some busy time is seen
        pass
    got = machine_share(before)
    elapsed = time.monotonic() - t0
    assert got["cpus"] == os.cpu_count()
    assert got["busy_pct"] > 0
    assert math.isclose(got["steal_pct"] + got["busy_pct"] + got["idle_pct"], 100.0, abs_tol=0.05)
    # the counters advance in clock ticks on every CPU: about elapsed x CPUs, give or take a few ticks
    assert got["wall_cpu_s"] == pytest.approx(elapsed * got["cpus"], rel=0.25, abs=0.1)
