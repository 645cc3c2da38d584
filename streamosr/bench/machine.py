"""What the machine did while a benchmark ran: CPU time stolen, busy and idle, from ``/proc/stat``.

A benchmark on a shared virtual machine measures the machine as much as the code. Its hypervisor
may take the virtual CPUs away (``steal``), and other work may keep them busy. A latency
figure is worth more when the run says how much of the machine it had, so the benchmarks
read the kernel's CPU accounting before and after each step:

>>> a = CpuTimes.parse("cpu  100 0 50 800 10 0 0 40 0 0\\ncpu0 50 0 25 400 5 0 0 20 0 0\\n")
>>> b = CpuTimes.parse("cpu  160 0 70 900 10 0 0 60 0 0\\ncpu0 80 0 35 450 5 0 0 30 0 0\\n")
>>> share = b.since(a)
>>> share["steal_pct"], share["busy_pct"], share["idle_pct"]
(10.0, 40.0, 50.0)
>>> share["cpus"], share["wall_cpu_s"], share["stolen_of_wanted_pct"]
(1, 2.0, 20.0)

``steal_pct`` is the part of all CPUs' time the hypervisor gave to someone else, ``busy_pct``
the part spent running anything on this machine (user, nice, system, interrupts), ``idle_pct``
the rest (idle and waiting for I/O). They add up to 100. A hypervisor can only take time that
the machine wanted (an idle virtual CPU has nothing to be stolen), so ``stolen_of_wanted_pct``,
steal over steal plus busy, is the share of the CPU time this machine asked for that it did not
get. Where ``/proc/stat`` is not there
(not Linux), :func:`read_cpu_times` gives None and :func:`machine_share` an empty dict.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

__all__ = ["CpuTimes", "machine_share", "read_cpu_times"]

#: clock ticks per second of /proc/stat (USER_HZ)
_HZ = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


@dataclass(frozen=True)
class CpuTimes:
    """The all-CPU line of ``/proc/stat`` in clock ticks, and the number of CPUs."""

    busy: int
    idle: int
    steal: int
    cpus: int

    @classmethod
    def parse(cls, text: str) -> CpuTimes:
        """From the text of ``/proc/stat`` (its ``cpu`` line and one ``cpuN`` line per CPU).

        >>> CpuTimes.parse("cpu  1 2 3 4 5 6 7 8 9 10\\n")
        CpuTimes(busy=19, idle=9, steal=8, cpus=0)
        """
        total = None
        cpus = 0
        for line in text.splitlines():
            if line.startswith("cpu "):
                total = [int(v) for v in line.split()[1:]]
            elif line.startswith("cpu"):
                cpus += 1
        if total is None or len(total) < 8:
            raise ValueError(f"/proc/stat: expected a 'cpu' line of at least 8 counters, got {text[:80]!r}")
        user, nice, system, idle, iowait, irq, softirq, steal = total[:8]
        # guest time is already counted in user (and guest_nice in nice): not added again
        return cls(busy=user + nice + system + irq + softirq, idle=idle + iowait, steal=steal, cpus=cpus)

    def since(self, before: CpuTimes) -> dict[str, Any]:
        """Shares (in %) of all CPUs' time between ``before`` and this reading."""
        busy, idle, steal = self.busy - before.busy, self.idle - before.idle, self.steal - before.steal
        total = busy + idle + steal
        if total <= 0:
            return {"cpus": self.cpus, "wall_cpu_s": 0.0, "steal_pct": float("nan"),
                    "busy_pct": float("nan"), "idle_pct": float("nan"), "stolen_of_wanted_pct": float("nan")}
        return {
            "cpus": self.cpus,
            "wall_cpu_s": total / _HZ,  # CPU-seconds that passed, all CPUs together
            "steal_pct": round(100.0 * steal / total, 2),
            "busy_pct": round(100.0 * busy / total, 2),
            "idle_pct": round(100.0 * idle / total, 2),
            "stolen_of_wanted_pct": round(100.0 * steal / (steal + busy), 2) if steal + busy else 0.0,
        }


def read_cpu_times(path: str = "/proc/stat") -> CpuTimes | None:
    """The machine's CPU times now, or None where ``path`` cannot be read (not Linux)."""
    try:
        with open(path) as f:
            return CpuTimes.parse(f.read())
    except (OSError, ValueError):
        return None


def machine_share(before: CpuTimes | None, after: CpuTimes | None = None) -> dict[str, Any]:
    """:meth:`CpuTimes.since` between two readings (``after``: now); empty where either is None.

    >>> machine_share(None)
    {}
    """
    after = read_cpu_times() if after is None else after
    if before is None or after is None:
        return {}
    return after.since(before)
