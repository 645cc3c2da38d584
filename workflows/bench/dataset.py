"""``streamosr bench dataset``: a dataset of simulated recordings estimated with ``--jobs 1`` and ``--jobs 2``.

Simulates ``streamosr simulate --seed k`` for k = 0..39 (``--quick``: 0..9), short sessions of
``OBJECTS`` objects x ``TRIALS`` explorations, into ``~/.cache/streamosr/bench-dataset/`` (kept for
the next run), then in the same run: one ``streamosr estimate REC`` per recording (their tables
concatenated, the header once), ``estimate DIR --jobs 1`` (in this process) and ``estimate DIR
--jobs 2`` (a Dask LocalCluster of 2 worker processes; its start-up is in the time), alternated
``--repeats`` times, the best of each kept. Reports both times, the speed-up, whether the tables
are the same bytes, how many inputs ran at once on average (their run times added up over the
wall time: 2 when both workers were busy throughout, whatever else slowed them), and the machine's
load average before and after (other processes count).

What the machine allows two processes is measured in the same run too: two plain ``streamosr
estimate`` processes with no Dask, started together, one on the even inputs and one on the odd
ones (``pair_s``; their start-up is in the time, as the cluster's is in ``--jobs 2``'s). The speed-up
they reach (``machine_speedup``: ``--jobs 1`` over ``pair_s``) is the ceiling of any scheduler here;
``dask_efficiency`` is ``--jobs 2``'s speed-up over it.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

__all__ = ["bench"]

OBJECTS, TRIALS = 10, 7


def _recordings(n: int) -> Path:
    folder = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "streamosr" / \
        f"bench-dataset-{OBJECTS}x{TRIALS}"
    folder.mkdir(parents=True, exist_ok=True)

    def make(k: int) -> None:
        path = folder / f"sim-{k:03d}.mcap"
        if path.is_file():
            return
        tmp = path.with_suffix(".tmp")
        subprocess.run([sys.executable, "-m", "streamosr", "simulate", "--seed", str(k), "--objects", str(OBJECTS),
                        "--trials", str(TRIALS), "--jobs", "1", "--out", str(tmp)], check=True,
                       capture_output=True, timeout=600)
        os.replace(tmp, path)

    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        list(pool.map(make, range(n)))
    return folder


def _pair(recordings: list[Path], tmp: Path) -> float:
    """Wall time of two ``streamosr estimate`` processes started together, on the even and the odd
    ``recordings`` (list files), each one after another in its process: no scheduler at all."""
    procs, t0 = [], time.perf_counter()
    for half in (0, 1):
        listing = tmp / f"pair-{half}.txt"
        listing.write_text("".join(f"{r}\n" for r in recordings[half::2]))
        out = tmp / f"pair-{half}.csv"
        out.unlink(missing_ok=True)
        Path(str(out) + ".manifest.json").unlink(missing_ok=True)
        procs.append(subprocess.Popen([sys.executable, "-m", "streamosr", "estimate", str(listing), "--out", str(out)],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
    for proc in procs:
        _, err = proc.communicate(timeout=3600)
        if proc.returncode != 0:
            raise RuntimeError(f"estimate of half the inputs failed: {err.decode(errors='replace')[-500:]}")
    return time.perf_counter() - t0


def bench(args: argparse.Namespace) -> dict[str, Any]:
    # deferred: the bench registry is loaded by the CLI; this loads the estimate command
    from streamosr.cli import main
    from streamosr_haptics.workflows.commands.estimate import estimate_dataset

    n = 10 if args.quick else 40
    src = _recordings(n)
    with tempfile.TemporaryDirectory(prefix="streamosr-bench-dataset-") as tmp:
        data = Path(tmp) / "recordings"
        data.mkdir()
        for k in range(n):  # exactly these n, whatever else the cache holds
            os.symlink(src / f"sim-{k:03d}.mcap", data / f"sim-{k:03d}.mcap")
        parts: list[bytes] = []
        t0 = time.perf_counter()
        for i, rec in enumerate(sorted(data.glob("*.mcap"))):
            out = Path(tmp) / f"single-{i}.csv"
            with contextlib.redirect_stdout(io.StringIO()):  # its one line per run: not the result
                code = main(["estimate", str(rec), "--out", str(out)])
            if code != 0:
                raise RuntimeError(f"estimate {rec} failed")
            lines = out.read_bytes().splitlines(keepends=True)
            parts += lines if i == 0 else lines[1:]
        singles_s = time.perf_counter() - t0
        times: dict[int, float] = {1: math.inf, 2: math.inf}
        pair_s = math.inf
        tables: dict[int, bytes] = {}
        busy: dict[int, float] = {}  # the inputs' run times added up over the wall time: inputs at once
        load = [os.getloadavg()[0]]
        for _ in range(max(1, args.repeats)):  # alternated, the best of each: a shared machine's noise
            for jobs in (1, 2):
                out = Path(tmp) / f"jobs{jobs}.csv"
                out.unlink(missing_ok=True)
                Path(str(out) + ".manifest.json").unlink(missing_ok=True)  # a fresh run: nothing reused
                t0 = time.perf_counter()
                s = estimate_dataset([str(data)], str(out), jobs=jobs, quiet=True)
                wall = time.perf_counter() - t0
                if wall < times[jobs]:
                    times[jobs], busy[jobs] = wall, s["task_s"] / wall
                if tables.setdefault(jobs, out.read_bytes()) != out.read_bytes():
                    raise RuntimeError(f"--jobs {jobs} wrote another table on a repeat")
                rows = s["rows"]
            pair_s = min(pair_s, _pair(sorted(data.glob("*.mcap")), Path(tmp)))
        load.append(os.getloadavg()[0])
    singles = b"".join(parts)
    return {
        "benchmark": "dataset",
        "inputs": n,
        "session": f"{OBJECTS} objects x {TRIALS} explorations per recording",
        "rows": rows,
        "cpus": os.cpu_count(),
        "repeats": max(1, args.repeats),
        "load_average_1min": load,  # before and after the timed runs (other processes' load included)
        "singles_s": singles_s,
        "jobs1_s": times[1],
        "jobs2_s": times[2],
        "speedup_jobs2_over_jobs1": times[1] / times[2],
        "pair_s": pair_s,
        "machine_speedup": times[1] / pair_s,
        "dask_efficiency": (times[1] / times[2]) / (times[1] / pair_s),
        "jobs1_inputs_at_once": busy[1],
        "jobs2_inputs_at_once": busy[2],
        "jobs2_equals_singles": tables[2] == singles,
        "jobs1_equals_singles": tables[1] == singles,
    }
