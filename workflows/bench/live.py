"""``streamosr bench live``: how many 1 kHz robots one worker sustains, and its latency.

Set-up (all on loopback): a zenoh router in the benchmark process, one worker
(``streamosr live`` in its own process, the default ``pipelines/live.toml``),
and a publisher process that streams ``N`` simulated robots at the real rate
(``sim-robot --short`` sessions: 10-sample batches of force, position and
command every 10 ms per robot, plus trial events; robot ``i`` of ``N`` starts
``i * 3 s / N`` later, as robots of a lab do not move in lockstep). For N in a
ramp it checks:

- **zero loss**: every trial of every robot comes back exactly once, valid, with
  every sample (the decoder's ``n_samples``), and the worker counted no gap;
- **keeping up**: the publisher was never more than ``max_late_ms`` behind its
  1 kHz schedule (a worker that cannot keep up pushes back through zenoh's
  blocking congestion control, which shows here) and p99 latency < ``max_p99_ms``.

Latency: from a force batch's publication (the publisher's clock) to the
publication by the worker of the running estimate computed from it
(``/estimate/indent``, ``/estimate/slide``: one per 10-sample batch; the tap
estimator answers once per trial, when the trial closes, and is left out), or
of the decoder's sample batch (``/trial/samples``) for a pipeline without
estimators. A warm-up robot runs first (JIT compilation, first model fits).
Baseline, same run: the latency of a plain zenoh put -> subscriber callback of
the same bytes through the same router. Floor, same run (``floor``): the 20-robot step
(``--quick``: the last) against :mod:`.floor`, the worker's receive / queue / publish
path with no pipeline (one put per force batch), with its CPU per robot-second and the
share of the worker's that is: what is left above it is the per-robot pipeline's.

Priority: the headline ramp is one worker as a user starts ``streamosr live``: at the nice value
of this process and without a CPU wake-up latency request. ``--runs N`` runs that ramp ``N`` times,
each on a fresh worker, and reports every run (``runs``: its robots under a 10 ms p99, its step
of :data:`TARGET_ROBOTS`, the CPU time the hypervisor stole over it) and how many reached
:data:`TARGET_ROBOTS` (``runs_at_target``). The lockstep step, the floor and the two workers run
the same way. ``host_settings`` is the second line: the one-worker ramp again with the worker at
nice ``--nice`` (default :data:`WORKER_NICE`; started through :mod:`streamosr.bench.host`) and
holding a CPU wake-up latency request (``--cpu-latency-us``, default
:data:`WORKER_CPU_LATENCY_US`; idle CPUs poll instead of halting,
:mod:`streamosr.bench.cpu_latency`), as the deploy guide (docs/howto/deploy-workers.md) sets a
dedicated host; the simulated robots and the router share the two cores with it. Where this user
may not raise a priority or make the request, that line runs without what it may not have, and
the JSON says so (``host_settings.nice``, ``host_settings.cpu_latency_us``,
``host_settings_notes``); ``host_settings`` is ``null`` when it may have neither.

Machine: every step, the floor and the whole run report ``machine``, the share of all CPUs'
time that the hypervisor stole, that anything on this machine used, and that was idle, over
that step (:mod:`streamosr.bench.machine`). On a shared virtual machine a run whose steps had much
stolen time measured the hypervisor as much as the worker. Beside the workers' CPU, each step
reports the CPU seconds of the others on the same cores: the publisher of the simulated robots
(``publisher_cpu_s``, its publishing loop) and this process (``harness_cpu_s``: the router and
the collector of the results).

``--json`` gives ``{"robots_sustained": N, "p50_ms": ..., "p99_ms": ..., ...}``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from streamosr.bench import cpu_latency as pm_qos
from streamosr.bench import priority
from streamosr.bench.host import host_args, setting_args
from streamosr.bench.machine import machine_share, read_cpu_times
from streamosr.errors import UserError
from streamosr.io.zenoh.config import listening_locators, open_session
from streamosr.io.zenoh.streams import RobotPublisher, decode_attachment
from streamosr.latency import merge, percentile
from streamosr_haptics.operators.codec import SCHEMAS
from streamosr_haptics.workflows.live.sim_robot import session_messages

__all__ = ["bench_live"]

#: robots start spread over this many seconds (0: lockstep, every trial ends at the same instant)
STAGGER_S = 3.0
#: robot ``i`` of ``N`` also has its batches ``i / N`` of a batch period later: robots of a lab
#: each have their own sensor clock, so their 10 ms batch boundaries do not coincide (without it
#: 3 s / N is a whole number of periods for N = 5 ... 40 and every robot's batch arrives at the
#: same instant; the benchmark also measures that worst case, ``lockstep``)
PHASE_SPREAD = True
#: the host-settings worker's nice value (``--nice`` of streamosr.bench.host): ahead of the simulated
#: robots and the router
WORKER_NICE = -10
#: the CPU wake-up latency the host-settings worker asks for (``--cpu-latency-us`` of
#: streamosr.bench.host): idle CPUs poll
WORKER_CPU_LATENCY_US = 0
#: the robots one worker at default priority keeps under a 10 ms p99 in a run that reaches the target
TARGET_ROBOTS = 20


def _shift(kind: str, data: bytes, offset: int) -> bytes:
    """The same message with every stamp moved by ``offset`` ns."""
    if kind in ("trial", "ground_truth"):
        doc = json.loads(data)
        if "stamp_ns" in doc:
            doc["stamp_ns"] += offset
        return json.dumps(doc, separators=(",", ":")).encode()
    buf = bytearray(data)
    n = int(np.frombuffer(buf, "<u4", 1, 4)[0])
    stamps = np.frombuffer(buf, "<i8", n, 12)
    buf[12 : 12 + 8 * n] = (stamps + offset).astype("<i8").tobytes()
    return bytes(buf)


def _publisher(ep: str, robots: list[str], conn: Any, lead_s: float, stagger_s: float,
               spread: bool = PHASE_SPREAD) -> None:
    """Publisher process: the same short session for every robot, at 1 kHz, robot ``i``
    starting ``i * stagger_s / N`` later and, with ``spread``, ``i / N`` of a batch period
    more (without it, robots whose batches fall at the same instant: the worst case)."""
    start = time.time_ns() + int((lead_s + 2.0) * 1e9)
    base = list(session_messages(1, 1, 0, start_ns=start, short=True, session="bench"))
    n_r = len(robots)
    force = [stamp for kind, stamp, _ in base if kind == "force"]
    period = int(np.median(np.diff(force))) if spread and len(force) > 1 else 0  # a batch's span
    offsets = [int(i * stagger_s * 1e9) // n_r + i * period // n_r for i in range(n_r)]
    plan = sorted(((stamp + offsets[i], i, kind, _shift(kind, data, offsets[i]) if offsets[i] else data)
                   for i in range(n_r) for kind, stamp, data in base), key=lambda x: (x[0], x[1]))
    session = open_session(mode="client", connect=[ep], listen=[])
    pubs = [RobotPublisher(session, r) for r in robots]
    deadline = time.monotonic() + 30
    for p in pubs:
        fp = p._publisher("force")
        while not fp.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
    enc = {"trial": "json", "ground_truth": "json"}
    force_pub: dict[str, list[tuple[int, int]]] = {r: [] for r in robots}
    late = 0
    n = 0
    cpu0 = time.process_time()
    for stamp, i, kind, data in plan:
        now = time.time_ns()
        if stamp > now:
            time.sleep((stamp - now) / 1e9)
        else:
            late = max(late, now - stamp)
        p = pubs[i]
        p.put(kind, data, stamp, schema=SCHEMAS[kind], encoding=enc.get(kind, "cdr"))
        n += 1
        if kind == "force":
            force_pub[p.robot].append((stamp, time.time_ns()))
    time.sleep(0.2)
    for p in pubs:
        p.close()
    session.close()
    conn.send({"cpu_s": time.process_time() - cpu0, "start": start, "late_ms": late / 1e6, "messages": n,
               "force_pub": {r: np.array(v, np.int64) for r, v in force_pub.items()}})
    conn.close()


def _baseline(session_a: Any, session_b: Any, n: int = 2000) -> dict[str, float]:
    """Latency of a plain put -> callback through the router, same payload size."""
    import zenoh

    data = next(d for k, _, d in session_messages(1, 1, 0, start_ns=0, short=True) if k == "force")
    lat: list[int] = []
    done = threading.Event()

    def cb(s: Any) -> None:
        lat.append(time.time_ns() - int.from_bytes(s.attachment.to_bytes(), "little"))
        if len(lat) >= n:
            done.set()

    sub = session_b.declare_subscriber("bench-baseline/x", cb)
    pub = session_a.declare_publisher("bench-baseline/x", congestion_control=zenoh.CongestionControl.BLOCK)
    time.sleep(0.3)
    for _ in range(n):
        pub.put(data, attachment=time.time_ns().to_bytes(8, "little"))
        time.sleep(0.001)
    done.wait(10)
    sub.undeclare()
    pub.undeclare()
    a = np.array(lat[100:], float) / 1e6
    return {"baseline_p50_ms": float(np.percentile(a, 50)), "baseline_p99_ms": float(np.percentile(a, 99))}


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (Linux ``/proc``; NaN elsewhere)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return float("nan")


def _breakdown(docs: dict[str, dict], gcs: dict[str, list[dict]]) -> dict[str, Any]:
    """The step's latency stages from its robots' last worker metrics (:mod:`streamosr.latency`)."""
    out: dict[str, Any] = {}
    for stage in ("transport", "queue", "compute", "snapshot"):
        hs = [d["latency"][stage] for d in docs.values() if d.get("latency")]
        counts = merge(h["counts"] for h in hs)
        n = sum(h["n"] for h in hs)
        top = max((h["max_ms"] for h in hs), default=float("nan"))
        out[stage] = {"n": n, "p50_ms": min(percentile(counts, 50), top), "p99_ms": min(percentile(counts, 99), top),
                      "max_ms": top,
                      "mean_ms": sum(h["sum_ms"] for h in hs) / n if n else float("nan")}
    if gcs:  # per worker process: its last report minus its first of the step, summed
        out["gc"] = {k: sum(g[-1].get(k, 0) - g[0].get(k, 0) for g in gcs.values())
                     for k in ("collections", "pause_s", "over_1ms", "full", "freezes", "compactions")}
        out["gc"]["max_ms_since_start"] = max(g[-1]["max_ms"] for g in gcs.values())
        out["gc"]["full_max_ms_since_start"] = max(g[-1].get("full_max_ms", float("nan")) for g in gcs.values())
    return out


def covered(force_pub: np.ndarray, first: int, last: int) -> np.ndarray:
    """Publication times of the force batches whose last sample is stamped ``first`` to ``last``
    (``force_pub``: rows of (last stamp, publication time), sorted by stamp): the batches a result
    computed from the samples ``first`` to ``last`` stands for.

    >>> fp = np.array([[10, 100], [20, 200], [30, 300]])
    >>> covered(fp, 11, 20).tolist(), covered(fp, 1, 30).tolist(), covered(fp, 21, 25).tolist()
    ([200], [100, 200, 300], [])
    """
    lo, hi = np.searchsorted(force_pub[:, 0], [first, last], side="left")
    hi += hi < len(force_pub) and force_pub[hi, 0] == last
    return force_pub[lo:hi, 1]


def _step(ep: str, session: Any, n: int, tag: str, expect: dict[str, int], worker_pid: int | list[int],
          session_s: float, stagger_s: float = STAGGER_S, robots: list[str] | None = None,
          spread: bool = PHASE_SPREAD, floor: bool = False, publisher: Callable[..., None] | None = None
          ) -> dict[str, Any]:
    """One step of ``n`` robots; ``floor``: against the transport floor (:mod:`.floor`),
    which publishes no trial ends and no metrics (not waited for; loss is not judged).
    ``publisher``: the publisher process's function (:func:`_publisher`'s arguments and
    result; :mod:`.live_ros2`'s publishes ROS 2 robots)."""
    robots = robots or [f"{tag}-{i}" for i in range(n)]
    pids = worker_pid if isinstance(worker_pid, list) else [worker_pid]
    outs: list[tuple[str, str, bytes, int]] = []
    lock = threading.Lock()

    def cb(s: Any) -> None:
        key = str(s.key_expr)
        att = s.attachment
        pub_ns = decode_attachment(att.to_bytes()).pub_ns if att is not None else time.time_ns()
        with lock:
            outs.append((key, key.split("/", 3)[3], s.payload.to_bytes(), pub_ns))

    sub = session.declare_subscriber("streamosr/*/out/**", cb)
    ctx = mp.get_context("spawn")
    rx, tx = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=publisher or _publisher, args=(ep, robots, tx, 0.3, stagger_s, spread), daemon=True)
    machine0 = read_cpu_times()
    proc.start()
    cpu0 = sum(_cpu_s(p) for p in pids)
    own0 = time.process_time()
    res = rx.recv() if rx.poll(120) else None
    proc.join(10)
    if res is None:
        sub.undeclare()
        return {"robots": n, "ok": False, "error": "publisher did not finish"}

    mine = set(robots)

    def n_ends() -> int:
        with lock:
            return sum(1 for key, t, _, _ in outs if t == "trial/end" and key.split("/")[1] in mine)

    end = time.monotonic() + (0.0 if floor else 15.0)
    while n_ends() < len(expect) * n and time.monotonic() < end:
        time.sleep(0.05)
    time.sleep(0.3)
    cpu = sum(_cpu_s(p) for p in pids) - cpu0
    own = time.process_time() - own0
    machine = machine_share(machine0)
    ended_ns = time.time_ns()

    def last_metrics() -> dict[str, dict]:
        docs: dict[str, dict] = {}
        with lock:
            for key, t, data, _ in outs:
                if t == "worker" and key.split("/")[1] in mine:
                    docs[key.split("/")[1]] = json.loads(data)
        return docs

    # the worker publishes its metrics every second while a robot runs, and once when it ends
    end = time.monotonic() + (0.0 if floor else 3.0)
    while time.monotonic() < end and not (len(docs := last_metrics()) == n and all(
            d.get("t_ns", 0) >= ended_ns or d.get("running") is False for d in docs.values())):
        time.sleep(0.1)
    docs = last_metrics()
    sub.undeclare()
    with lock:
        got = [o for o in outs if o[0].split("/")[1] in mine]
    gcs: dict[str, list[dict]] = {}
    for _, t, d, _ in got:
        if t == "worker" and (doc := json.loads(d)).get("gc"):
            gcs.setdefault(str(doc.get("worker")), []).append(doc["gc"])
    ends: dict[str, list[dict]] = {r: [] for r in robots}
    lat: list[float] = []
    lat_topic = None
    # per robot, its force batches' last stamps (sorted) and publication times
    by_robot = {r: res["force_pub"][r][np.argsort(res["force_pub"][r][:, 0], kind="stable")]
                if len(res["force_pub"][r]) else np.zeros((0, 2), np.int64) for r in robots}
    gaps = 0
    for key, topic, data, pub_ns in got:
        robot = key.split("/")[1]
        doc = json.loads(data)
        if topic == "trial/end":
            ends[robot].append(doc)
        elif topic == "worker":
            gaps = max(gaps, int((doc.get("source") or {}).get("gaps") or 0))
        elif topic.startswith("estimate/tap"):
            continue  # one estimate per tap, when the trial closes: not a running estimate
        elif topic.startswith("estimate") or topic == "trial/samples":
            kind = "estimate" if topic.startswith("estimate") else "trial/samples"
            if lat_topic is None or (kind == "estimate" and lat_topic != "estimate"):
                lat_topic, lat = kind, []
            if not topic.startswith(lat_topic):
                continue
            # the force batches it covers: their samples' stamps (1 kHz) from first to last
            if topic.startswith("estimate"):
                last = doc.get("t_ns")
                first = None if last is None else last - (max(int(doc.get("n") or 1), 1) - 1) * 1_000_000
            else:
                first = doc.get("t0_ns")
                last = None if first is None else first + (doc["n"] - 1) * 1_000_000
            if last is None:
                continue
            # every batch it covers counts, each from its own publication: a worker that
            # fell behind and took several at once (the decoder's coalesce) is not flattered
            lat.extend(((pub_ns - covered(by_robot[robot], int(first), int(last))) / 1e6).tolist())
    lossless = gaps == 0 and all(
        sorted((e["trial_id"].split("/", 1)[1], e["n_samples"], e["valid"]) for e in ends[r])
        == sorted((k, v, True) for k, v in expect.items()) for r in robots)
    a = np.array(lat, float) if lat else np.array([np.nan])
    # how far behind the publisher the worker finished: its last trial end after the last put
    end_pubs = [pub_ns for _, topic, _, pub_ns in got if topic == "trial/end"]
    behind_ms = ((max(end_pubs) - res["end_ns"]) / 1e6 if end_pubs and res.get("end_ns") else None)
    return {
        "robots": n, "lossless": bool(lossless), "publisher_late_ms": res["late_ms"],
        "messages": res["messages"], "latency_samples": len(lat), "latency_to": f"/{lat_topic}" if lat_topic else None,
        "p50_ms": float(np.nanpercentile(a, 50)) if lat else float("nan"),
        "p99_ms": float(np.nanpercentile(a, 99)) if lat else float("nan"),
        "max_ms": float(np.nanmax(a)) if lat else float("nan"), "behind_ms": behind_ms,
        "force_messages": sum(len(v) for v in by_robot.values()),
        # worker CPU per robot and second of 1 kHz data: with the GIL a worker has about
        # one core, so 1 / this is the robots one otherwise idle core could serve
        "worker_cpu_per_robot_s": cpu / (n * session_s),
        "workers": len(pids),
        # the nice values the workers reported in their metrics (as streamosr.bench.host set them)
        "worker_nice": sorted({d["nice"] for d in docs.values() if d.get("nice") is not None}),
        # the CPU wake-up latency requests they held (streamosr.bench.host; none: [])
        "worker_cpu_latency_us": sorted({d["cpu_latency_us"] for d in docs.values()
                                         if d.get("cpu_latency_us") is not None}),
        # where the time goes, per force batch (the worker's own clocks; streamosr.latency)
        "latency_breakdown": _breakdown(docs, gcs),
        # the machine's CPUs over the step (streamosr.bench.machine): the hypervisor's steal, how busy
        "machine": machine,
        # who else used them: the simulated robots' publisher (its publishing loop), and this
        # process (the router, the collector of the results)
        "publisher_cpu_s": res.get("cpu_s"),
        "harness_cpu_s": own,
    }


def expected_session() -> tuple[dict[str, int], float]:
    """The benchmark's session: each trial's samples (trial id -> count, what the worker's trial
    end must say) and its length in seconds."""
    expect: dict[str, int] = {}
    start = 0
    stamps = []
    for kind, lt, data in session_messages(1, 1, 0, start_ns=0, short=True, session="bench"):
        stamps.append(lt)
        if kind == "trial":
            ev = json.loads(data)
            if ev["event"] == "start":
                start = ev["stamp_ns"]
            else:
                expect[ev["trial_id"].split("/", 1)[1]] = (ev["stamp_ns"] - start) // 1_000_000
    return expect, (max(stamps) - min(stamps)) / 1e9


def _start_worker(ep: str, robots: str, worker_id: str, train: str, nice: int | None = None,
                  cpu_latency_us: int | None = None, extra: Sequence[str] = ()) -> subprocess.Popen:
    env = {**os.environ, "STREAMOSR_NO_PROGRESS": "1"}
    return subprocess.Popen(
        # the worker at the host settings asked for (streamosr.bench.host), then `streamosr live`
        [*host_args(nice, cpu_latency_us), "live", "--robots", robots, "--mode", "client", "--connect", ep,
         "--listen", "none", "--json", "--worker-id", worker_id, "--train-features", train, *extra],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _stop_workers(workers: list[subprocess.Popen]) -> None:
    for w in workers:
        w.send_signal(signal.SIGTERM)
    for w in workers:
        try:
            w.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            w.kill()


def _ramp(ep: str, session: Any, ramp: list[int], expect: dict[str, int], pids: list[int], session_s: float,
          max_late_ms: float, max_p99_ms: float, tag: str) -> list[dict[str, Any]]:
    """Steps of ``ramp`` robots until one is not sustained; with two workers, robot ``i`` is
    named for worker ``i % 2`` (``w0-...``, ``w1-...``: each worker serves its own)."""
    w = len(pids)
    names = (lambda n, t: [f"w{i % w}-{t}-{i}" for i in range(n)]) if w > 1 else (lambda n, t: None)
    _step(ep, session, max(w, 1), f"{tag}warmup", expect, pids, 1.0, robots=names(max(w, 1), f"{tag}warmup"))
    steps: list[dict[str, Any]] = []
    for n in ramp:
        r = _step(ep, session, n, f"{tag}b{n}", expect, pids, session_s, robots=names(n, f"{tag}b{n}"))
        r["sustained"] = bool(r.get("lossless") and r["publisher_late_ms"] <= max_late_ms
                              and r["p99_ms"] <= max_p99_ms)
        steps.append(r)
        if not r["sustained"]:
            break
    return steps


def _floor(ep: str, session: Any, n: int, expect: dict[str, int], session_s: float,
           steps: list[dict[str, Any]], nice: int | None = None, cpu_latency_us: int | None = None) -> dict[str, Any]:
    """The ``n``-robot step against the transport floor (:mod:`.floor`: the worker's hub,
    queue and dispatcher, one put per force sample, no pipeline), beside the worker's step of
    ``n`` robots in ``steps`` (if the ramp reached it)."""
    proc = subprocess.Popen([sys.executable, "-m", "streamosr_haptics.workflows.bench.floor", ep,
                             *setting_args(nice, cpu_latency_us)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(1.0)
        _step(ep, session, 1, "floorwarmup", expect, [proc.pid], 1.0, floor=True)
        r = _step(ep, session, n, f"floor{n}", expect, [proc.pid], session_s, floor=True)
        try:
            floor_nice: int | None = os.getpriority(os.PRIO_PROCESS, proc.pid)
        except OSError:
            floor_nice = None
    finally:
        _stop_workers([proc])
    out = {k: r.get(k) for k in ("robots", "p50_ms", "p99_ms", "max_ms", "publisher_late_ms",
                                 "latency_samples", "force_messages", "machine")}
    out["cpu_per_robot_s"] = r.get("worker_cpu_per_robot_s")
    out["nice"] = floor_nice
    out["cpu_latency_us"] = cpu_latency_us
    # every force batch came back (a step whose publisher failed has neither count: not echoed)
    out["echoed_all"] = r.get("force_messages") is not None and r.get("latency_samples") == r["force_messages"]
    same = next((x for x in steps if x["robots"] == n), None)
    if same is not None:  # the worker above the floor: the per-robot pipeline's share
        out["worker_p99_ms"] = same["p99_ms"]
        out["worker_cpu_per_robot_s"] = same["worker_cpu_per_robot_s"]
        out["floor_share_of_worker_cpu"] = (out["cpu_per_robot_s"] or float("nan")) / same["worker_cpu_per_robot_s"]
    return out


def _summary(steps: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [s for s in steps if s["sustained"]]
    best = ok[-1] if ok else (steps[0] if steps else {})
    return {
        "robots_sustained": best["robots"] if ok else 0,
        "p50_ms": best.get("p50_ms"),
        "p99_ms": best.get("p99_ms"),
        "latency_to": best.get("latency_to"),
        # the target: the most robots with zero loss and p99 under 10 ms
        "robots_p99_under_10ms": max([x["robots"] for x in steps if x.get("lossless") and x["p99_ms"] < 10.0],
                                     default=0),
        "latency_breakdown": best.get("latency_breakdown"),
        "robots_per_core_estimate": 1.0 / float(np.nanmedian([s["worker_cpu_per_robot_s"] for s in steps]))
        if steps else None,
    }


def _run_summary(steps: list[dict[str, Any]], machine: dict[str, Any]) -> dict[str, Any]:
    """One run of the headline ramp, for ``runs``: its robots under a 10 ms p99, its step of
    :data:`TARGET_ROBOTS` and the hypervisor's share over it."""
    one = _summary(steps)
    at = next((x for x in steps if x["robots"] == TARGET_ROBOTS), None)
    return {"robots_p99_under_10ms": one["robots_p99_under_10ms"], "robots_sustained": one["robots_sustained"],
            f"p99_ms_at_{TARGET_ROBOTS}": at["p99_ms"] if at else None,
            f"lossless_at_{TARGET_ROBOTS}": at.get("lossless") if at else None,
            "stolen_of_wanted_pct": machine.get("stolen_of_wanted_pct"), "steal_pct": machine.get("steal_pct"),
            "idle_pct": machine.get("idle_pct")}


def _host_settings(args: argparse.Namespace) -> tuple[int | None, int | None, list[str]]:
    """The host-settings line's nice value and wake-up latency request (``None``: not set), and
    notes for what this user may not have. An explicit ``--nice`` or ``--cpu-latency-us`` that
    cannot be had is an error (:class:`UserError`), before anything starts."""
    notes: list[str] = []
    given = getattr(args, "nice", None)
    asked = WORKER_NICE if given is None else priority.check_nice(given)
    nice: int | None = None
    if priority.may_set_nice(asked):
        nice = asked
    elif given is not None:  # asked for: not run at another priority than the one asked
        raise priority.refused(given)
    else:
        notes.append(f"nice {asked} not allowed for this user (needs root or CAP_SYS_NICE): "
                     f"the host-settings worker ran at the current nice value {priority.current_nice()}")
    given_lat = getattr(args, "cpu_latency_us", "default")
    cpu_latency: int | None = WORKER_CPU_LATENCY_US if given_lat == "default" else given_lat
    if cpu_latency is not None and not pm_qos.may_request():
        if given_lat != "default":  # asked for: not measured without it
            raise UserError(f"--cpu-latency-us {cpu_latency}: this user may not request a CPU wake-up latency "
                            f"({pm_qos.PM_QOS_PATH} is not there or needs root); give --cpu-latency-us off")
        notes.append(f"no CPU wake-up latency request ({pm_qos.PM_QOS_PATH} is not there or needs root): "
                     "the host-settings worker ran without it")
        cpu_latency = None
    if nice == priority.current_nice():
        nice = None  # the same as the headline's
    for note in notes:
        print(f"streamosr: warning: bench live: {note}", file=sys.stderr)
    return nice, cpu_latency, notes


def bench_live(args: argparse.Namespace) -> dict[str, Any]:
    """Ramp the number of robots on one worker at default priority (``--runs`` times), then on
    two worker processes, then on one worker with the host settings; see the module
    documentation (``--ros2``: :mod:`.live_ros2`)."""
    import shutil
    import tempfile

    # deferred: simulator.truth loads numba (~0.1 s); the publishers this spawns import this module
    from streamosr_haptics.simulator.truth import true_features, write_features_csv

    quick = bool(getattr(args, "quick", False))
    ramp = [2, 5] if quick else [5, 10, 20, 30, 40]
    ramp2 = [4] if quick else [10, 20, 30, 40]
    ramp_host = [2, 5] if quick else [5, 10, 20, 30, 40]
    max_late_ms, max_p99_ms = 50.0, 100.0
    runs_asked = getattr(args, "runs", None)
    n_runs = 1 if runs_asked is None else int(runs_asked)
    if n_runs < 1:
        raise UserError(f"--runs {n_runs}: expected a number of runs of at least 1")
    nice, cpu_latency, notes = _host_settings(args)
    expect, session_s = expected_session()
    machine0 = read_cpu_times()
    router = open_session(mode="router", listen=["tcp/127.0.0.1:0"], adminspace=True)
    ep = listening_locators(router)[0]
    session = open_session(mode="client", connect=[ep], listen=[])
    tmp = tempfile.mkdtemp(prefix="streamosr-bench-live-")
    train = os.path.join(tmp, "train.csv")
    write_features_csv(true_features(20, 5, seed=100), train)
    workers: list[subprocess.Popen] = []
    runs: list[list[dict[str, Any]]] = []
    run_machines: list[dict[str, Any]] = []
    steps2: list[dict[str, Any]] = []
    steps_host: list[dict[str, Any]] = []
    lockstep: dict[str, Any] = {}
    floor: dict[str, Any] = {}
    try:
        other = open_session(mode="client", connect=[ep], listen=[])
        try:
            base = _baseline(session, other)
        finally:
            other.close()
        for k in range(n_runs):
            # as a user starts `streamosr live`: this process's priority, no wake-up latency request
            workers = [_start_worker(ep, "*", f"bench-{k}", train)]
            time.sleep(1.0)
            m0 = read_cpu_times()
            runs.append(_ramp(ep, session, ramp, expect, [workers[0].pid], session_s, max_late_ms, max_p99_ms,
                              f"r{k}-" if k else ""))
            run_machines.append(machine_share(m0))
            if k == 0:
                # the worst case, reported beside the ramp: every robot's batch at the same instant
                n_lock = ramp[min(2, len(ramp) - 1)]
                lockstep = _step(ep, session, n_lock, f"lock{n_lock}", expect, [workers[0].pid], session_s,
                                 spread=False)
                lockstep["sustained"] = bool(lockstep.get("lossless") and lockstep["publisher_late_ms"] <= max_late_ms
                                             and lockstep["p99_ms"] <= max_p99_ms)
            _stop_workers(workers)
            workers = []
        steps = runs[0]
        # the machine's and zenoh's share: the same step with no pipeline behind the transport
        floor = _floor(ep, session, TARGET_ROBOTS if TARGET_ROBOTS in ramp else ramp[-1], expect, session_s, steps)
        # the same ramp on two worker processes (one per core), each serving half the robots
        workers = [_start_worker(ep, f"w{k}-$*", f"bench-w{k}", train) for k in range(2)]
        time.sleep(1.0)
        steps2 = _ramp(ep, session, ramp2, expect, [w.pid for w in workers], session_s, max_late_ms, max_p99_ms,
                       "two-")
        _stop_workers(workers)
        workers = []
        if nice is not None or cpu_latency is not None:
            # the second line: one worker with the host settings of a dedicated worker host
            workers = [_start_worker(ep, "*", "bench-host", train, nice, cpu_latency)]
            time.sleep(1.0)
            steps_host = _ramp(ep, session, ramp_host, expect, [workers[0].pid], session_s, max_late_ms,
                               max_p99_ms, "host-")
    finally:
        _stop_workers(workers)
        session.close()
        router.close()
        shutil.rmtree(tmp, ignore_errors=True)
    one = _summary(steps)
    per_run = [_run_summary(r, m) for r, m in zip(runs, run_machines)]
    host = None
    if steps_host:
        host = {**_summary(steps_host), "nice": priority.current_nice() if nice is None else nice,
                "cpu_latency_us": cpu_latency, "ramp": steps_host}
    return {
        **one,
        **base,
        "ratio_p99_to_baseline": (one["p99_ms"] or float("nan")) / base["baseline_p99_ms"],
        # every run of the headline ramp (--runs), and how many kept TARGET_ROBOTS under 10 ms
        "runs": per_run,
        "runs_total": len(per_run),
        "target_robots": TARGET_ROBOTS,
        # (null when the ramp has no step of TARGET_ROBOTS: --quick)
        "runs_at_target": (sum(1 for r in per_run if r["robots_p99_under_10ms"] >= TARGET_ROBOTS)
                           if TARGET_ROBOTS in ramp else None),
        "two_workers": {**_summary(steps2), "ramp": steps2},
        # the headline's own priority: as `streamosr live` runs by default
        "worker_nice": priority.current_nice(),
        "worker_cpu_latency_us": None,
        "host_settings": host,
        **({"host_settings_notes": notes} if notes else {}),
        "floor": floor,
        "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        # the whole run's CPUs (per step: each step's "machine"): a run with much stolen time
        # measured the hypervisor as much as the worker
        "machine": machine_share(machine0),
        "stagger_s": STAGGER_S,
        "batch_phases": "spread" if PHASE_SPREAD else "lockstep",
        "lockstep": lockstep,
        "criteria": {"zero_loss": True, "max_publisher_late_ms": max_late_ms, "max_p99_ms": max_p99_ms},
        "ramp": steps,
        "cpus": os.cpu_count(),
    }
