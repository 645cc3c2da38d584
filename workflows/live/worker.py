"""The live worker: one pipeline per robot, fed from one zenoh hub, results published.

The rules (what a robot's run is, resume, gaps, stops) are in
:mod:`streamosr_haptics.workflows.live.command`; the spec each robot runs is built by
:mod:`streamosr_haptics.workflows.live.spec`.

(Why this module is over 400 lines: it is the worker's one class and the two small
records it keeps per robot; its dispatcher thread, snapshots and metrics share the
worker's state.)
"""

from __future__ import annotations

import gc
import hashlib
import json
import os
import re
import secrets
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from streamosr import __version__
from streamosr.errors import SpecError, UserError
from streamosr.io.payload import to_jsonable
from streamosr.io.rmw_zenoh.layout import dds_type_name, decode_attachment
from streamosr.io.zenoh.config import (
    open_session,
)
from streamosr.io.zenoh.streams import (
    KEY_ROOT,
    ZenohHub,
    attachment_pub_ns,
    check_robot_expr,
    encode_attachment,
    output_key,
)
from streamosr.latency import GcPauses, StageHistogram
from streamosr.message import Message
from streamosr.operator import PushSource, Source
from streamosr.pipeline import Pipeline
from streamosr.runner import Runner
from streamosr.state import dumps_state, load_state, loads_state, save_state
from streamosr_haptics.workflows.commands.label import LiveLabels
from streamosr_haptics.workflows.live.log import LOG_STEP, appeared, lines, went
from streamosr_haptics.workflows.live.spec import (
    DEFAULT_SPEC,
    PER_RUN,
    TRAINED,
    check_training,
    fit_recogniser,
    live_recorder,
    result_steps,
    results_recorder,
    robot_path,
    train_or_drop,
)
from streamosr_haptics.workflows.live.view import add_view, open_view
from streamosr_haptics.workflows.ros2_input import wire_rmw

__all__ = ["Worker"]


#: a robot's metrics that did not change (its run ended) are published again this often
METRICS_REPEAT_S = 10.0
#: a robot catching up on its caches' history saves its state at most this often (a save costs a
#: few ms per robot; a restarted worker killed again soon after keeps what it caught up)
CATCH_UP_SAVE_S = 0.25
#: a full collection at least this long freezes what survived it (``GcPauses.freeze_if_due``): the
#: pipelines built, modules imported and functions compiled since start-up, which each full
#: collection scanned again (23-77 ms at 20 robots; docs/LIVE.md, "Garbage collection")
GC_FREEZE_AFTER_MS = 5.0
#: what exists is also frozen this often (``GcPauses(freeze_every_s=...)``): a robot's pipeline
#: keeps objects for a fraction of a second (the batches since a rollback checkpoint, a trial's
#: estimates), and each young collection scanned all of them again (pauses of 2-5 ms at 20
#: robots, every second); frozen, they are freed by reference counting as before. The pipelines
#: make next to no cyclic garbage (7 objects in 49 s of one robot's stream), which waits for
#: ``GcPauses.compact`` (docs/LIVE.md, "Garbage collection")
GC_FREEZE_EVERY_S = 0.1
#: after a robot's run ended, the frozen heap is collected once (``GcPauses.compact``) as soon as
#: no robot is served, or after this long at the latest: what an ended run left as cyclic garbage
#: among frozen objects is freed, at the cost of one full pause
GC_COMPACT_WITHIN_S = 600.0


class _RobotRun:
    """One robot's pipeline runs (one after another) and what they did."""

    def __init__(self, robot: str, force_dds: str = ""):
        self.robot = robot
        self.runs = 0
        self.resumed = 0
        self.running = False
        self.runner: Runner | None = None
        self.results: list[dict[str, Any]] = []
        self.errors: list[str] = []
        self.back = threading.Event()
        self.back.set()
        self.metrics: dict[str, Any] | None = None  # the latest robot_metrics(), set by the dispatcher
        self.latency = _Stages(force_dds)


class _Stages:
    """Where a robot's force batches spend their time in this worker (``bench live``'s
    ``latency_breakdown``): ``transport`` from the robot's put (its attachment's clock) to
    the hub's subscriber callback (publisher, router hop, zenoh's delivery; live samples only,
    not the history a robot's cache replays when it appears), ``queue`` from
    there until the dispatcher takes it, ``compute`` until the pipeline has processed (and
    published the outputs of) the group it came in; ``snapshot`` times the state saves
    (made after a group is processed: counted in that group's ``compute`` too).

    A ROS 2 robot on rmw_zenoh (``force_dds``: its force type as rmw_zenoh names it,
    ``geometry_msgs::msg::dds_::WrenchStamped_``): one observation per lot of its force topic
    that a drain took, timed for the lot's last message (``transport`` from its attachment's
    source timestamp, rmw_zenoh's time of the put, to the drain; the lot's earlier messages
    waited longer in the channel, up to ``drain_ms``)."""

    __slots__ = ("transport", "queue", "compute", "snapshot", "force_dds")
    STAGES = ("transport", "queue", "compute", "snapshot")

    def __init__(self, force_dds: str = "") -> None:
        self.transport = StageHistogram()
        self.queue = StageHistogram()
        self.compute = StageHistogram()
        self.snapshot = StageHistogram()
        self.force_dds = force_dds + ";" if force_dds else ""

    def observe(self, items: list[tuple], taken_ns: int, done_ns: int) -> None:
        dds = self.force_dds
        for item in items:
            if dds:  # (robot, topic, payloads, attachments, "<dds type>;<hash>", recv_ns)
                if not (item[4].startswith(dds) and item[3]):
                    continue
                try:
                    pub: int | None = decode_attachment(item[3][-1]).source_ts
                except ValueError:  # the source counts and drops it
                    continue
            elif item[1] == "force" and not (len(item) > 6 and item[6]):  # history replies: not live
                pub = attachment_pub_ns(item[3])
            else:
                continue
            if pub is not None:
                self.transport.add_ns(item[5] - pub)
                self.queue.add_ns(taken_ns - item[5])
                self.compute.add_ns(done_ns - taken_ns)

    def to_json(self) -> dict[str, Any]:
        return {k: getattr(self, k).to_json() for k in self.STAGES}


class _Pipe:
    """One run of one robot's pipeline, driven by the worker's dispatcher thread."""

    def __init__(self, worker: Worker, rr: _RobotRun):
        self.rr = rr
        self.worker = worker
        state = worker._load(rr.robot)
        self.run, continuing = worker.run_of(state, rr.runs)
        self.built = worker.build(rr.robot, self.run)
        self.runner = Runner(self.built, handle_signals=False)
        self.src_name = self.built.sources[0]
        if state is not None:
            worker._restore(self.runner, state, per_run=continuing)
            rr.resumed += 1
        else:
            worker._restore_model(self.runner)
        self.runner.start(open_sources=False)  # the worker's dispatcher feeds the source's messages
        assert worker._hub is not None
        self.src: PushSource = self.runner.attach(self.src_name, worker._hub)
        self.log = self.built.operators.get(LOG_STEP) if worker.log is not None else None
        if worker.log is not None:
            worker.log(appeared(rr.robot, self.run, state is not None))
        self.t0 = time.perf_counter()
        self.last_save = time.monotonic()
        self.saved_log: int | None = None  # log time of the data at the last save (or the first seen)
        self.error: BaseException | None = None
        rr.runner = self.runner
        rr.runs += 1
        rr.running = True

    def _pass(self, msgs: list[Message]) -> None:
        if self.worker._labels is not None and self.error is None:
            self.worker._labels.apply(self.rr.robot, self.runner)  # label commands, between batches
        if not msgs or self.error is not None:
            return
        try:
            self.runner.feed(self.src_name, msgs)
        except Exception as exc:  # a failing step ends this robot's run, not the worker
            self.error = exc
        self._say()
        every = self.worker.snapshot_every_s
        if every:
            # every `every` seconds of wall clock or of the robot's data, whichever comes first (but
            # not twice within CATCH_UP_SAVE_S): a worker catching up on a cache's history saves as
            # it goes, so one killed again soon after its restart does not fall back to a snapshot
            # older than the cache holds
            now = time.monotonic()
            log = msgs[-1].log_time
            if self.saved_log is None:
                self.saved_log = log
            since = now - self.last_save
            if since >= every or (since >= CATCH_UP_SAVE_S and log - self.saved_log >= every * 1e9):
                self.last_save, self.saved_log = now, log
                t0 = time.perf_counter_ns()
                self.worker._save(self.runner, self.rr.robot, self.run)
                self.rr.latency.snapshot.add_ns(time.perf_counter_ns() - t0)

    def _say(self) -> None:
        """The worker's lines for what the pipeline decided since the last batch (``live --quiet``: none)."""
        if self.log is None or not self.log.messages:  # type: ignore[attr-defined]
            return
        for line in lines(self.rr.robot, self.log.messages):  # type: ignore[attr-defined]
            self.worker.log(line)  # type: ignore[misc]
        self.log.messages.clear()  # type: ignore[attr-defined]

    def feed(self, items: list[tuple]) -> None:
        self._pass(self.src.convert(items))

    def tick(self) -> bool:
        """Timers; True when the run is over (robot gone or silent, or a step failed)."""
        msgs, done = self.src.tick()
        self._pass(msgs)
        return done or self.error is not None

    def finish(self, stopped: str = "end") -> None:
        """End the run (flushed unless ``stopped == "signal"``), save the state after it, record the result."""
        r = self.runner
        if stopped == "signal":
            r.stop("signal", signal.SIGTERM)
        err = self.error
        result = r.finish(err)
        self.rr.results.append(result.to_json())
        if err is not None:
            self.rr.errors.append(f"{type(err).__name__}: {err}")
        self._say()  # what the final flush decided (the exploration open when the robot went)
        if self.worker.log is not None and stopped != "signal":
            st = self.src.stats()
            self.worker.log(went(self.rr.robot, int(st.get("messages") or 0), int(st.get("gaps") or 0),
                                 int(st.get("missing") or 0), self.rr.errors))
        try:  # after a final flush the next run writes new files; after a stop it continues these
            self.worker._save(r, self.rr.robot, self.run, final=stopped != "signal")
        except Exception as exc:
            self.rr.errors.append(f"cannot save the state: {type(exc).__name__}: {exc}")
        self.rr.running = False


def _held_cpu_latency_us() -> int | None:
    """The CPU wake-up latency request this process holds: one only when ``bench live`` started it
    through :mod:`streamosr.bench.host` (a deployed host sets it outside the process)."""
    held = sys.modules.get("streamosr.bench.cpu_latency")  # loaded only by the bench's launcher
    return held.held_us() if held is not None else None


class Worker:
    """Serve every robot matching ``robots``: one pipeline per robot, one zenoh session.

    Parameters
    ----------
    spec
        The per-robot pipeline (``pipelines/live.toml``); it has one ``zenoh-source``.
    robots
        Robot-id key expressions this worker serves.
    session
        ``open_session`` keyword arguments (``config_file``, ``mode``, ``connect``, ``listen``).
    exit_when_done
        Return once ``expect_robots`` robots have been served and every one of
        them has gone (bounded runs, tests); otherwise run until :meth:`stop`.
    """

    def __init__(
        self,
        spec: str = DEFAULT_SPEC,
        *,
        robots: list[str] | None = None,
        session: dict[str, Any] | None = None,
        overrides: list[str] | None = None,
        out: str | None = None,
        record: str | None = None,
        state_dir: str | None = None,
        snapshot_every_s: float = 5.0,
        metrics_every_s: float = 1.0,
        exit_when_done: bool = False,
        expect_robots: int = 1,
        max_wait_s: float = 0.0,
        worker_id: str | None = None,
        root: str = KEY_ROOT,
        train_features: str | None = None,
        exit_grace_s: float = 1.0,
        foxglove: tuple[str, int] | None = None,
        rmw_zenoh: bool = False,
        domain: int = 0,
        profile: dict[str, Any] | None = None,
        log: Callable[[str], None] | None = None,
    ):
        self.spec = spec
        self.robots = [check_robot_expr(r) for r in (robots or ["*"])]
        self.session_kw = dict(session or {})
        self.overrides = list(overrides or [])
        self.out = out
        self.record = record
        self.state_dir = state_dir
        self.snapshot_every_s = snapshot_every_s
        self.metrics_every_s = metrics_every_s
        self.exit_when_done = exit_when_done
        self.expect_robots = expect_robots
        self.max_wait_s = max_wait_s
        host = re.sub(r"[^A-Za-z0-9_.-]", "-", socket.gethostname()) or "host"
        self.worker_id = worker_id or f"{host}-{os.getpid()}-{secrets.token_hex(2)}"
        self.root = root
        self.exit_grace_s = exit_grace_s
        self.foxglove = foxglove  # (host, port) of the live view; the bound port once open_view() ran
        self._view: Any = None
        self.rmw_zenoh = rmw_zenoh  # ROS 2 robots on rmw_zenoh (docs/ROS2.md) instead of streamosr's layout
        self.domain = domain
        self.profile = dict(profile or {})
        self.log = log  # the worker's lines (robot appeared / went, each exploration decided); None: silent
        self._model: Any = None  # npz bytes of the fitted recogniser steps; False: fit per robot
        self._model_error = ""
        self.train_features = train_features
        if train_features and not Path(train_features).is_file():
            raise UserError(f"--train-features {train_features}: no such file")
        self.hub_name = f"live-{self.worker_id}"
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._robots: dict[str, _RobotRun] = {}
        self._session: Any = None
        self._hub: ZenohHub | None = None
        self._labels: Any = None  # streamosr_haptics.workflows.commands.label.LiveLabels: the cmd/label topic
        self._metric_pubs: dict[str, Any] = {}
        self._metric_seq = 0
        self._metrics_sent: dict[str, tuple[dict[str, Any], float, str]] = {}  # robot -> (doc, when, its JSON)
        self._gc = GcPauses(freeze_after_ms=GC_FREEZE_AFTER_MS, freeze_every_s=GC_FREEZE_EVERY_S)
        self._nice = os.getpriority(os.PRIO_PROCESS, 0)  # the host's (systemd Nice=, or bench live's)
        self._cpu_latency = _held_cpu_latency_us()
        self._epoch = secrets.randbits(63)
        self.recogniser = True
        self.warm_up_s = 0.0  # what warm_up() took at the start of run()
        self.stopped_by_user = 0  # the signal number when SIGINT / SIGTERM stopped the worker
        self.build("check-robot")  # validate the spec before anything opens
        self.training_warnings = self._check_training() if train_features else []

    def _check_training(self) -> list[str]:
        """:func:`check_training` (fit every recogniser step on ``train_features``: seconds, most
        of a worker's start), once per training file, spec and version: the result is kept in
        ``<state-dir>/training.checked``, so a restarted worker serves its robots sooner."""
        assert self.train_features is not None
        marker = Path(self.state_dir) / "training.checked" if self.state_dir else None
        h = hashlib.sha256()
        spec = Path(self.spec)
        for part in (Path(self.train_features).read_bytes(), spec.read_bytes() if spec.is_file() else self.spec.encode(),
                     json.dumps(self.overrides).encode(), __version__.encode()):
            h.update(len(part).to_bytes(8, "little") + part)
        key = h.hexdigest()
        if marker is not None:
            try:
                doc = json.loads(marker.read_text())
                if doc.get("key") == key:
                    return [str(w) for w in doc.get("warnings", [])]
            except (OSError, ValueError, AttributeError):
                pass  # none yet, or unreadable: check again
        warnings = check_training(self.train_features, self.spec, self.overrides)
        if marker is not None:
            try:
                marker.parent.mkdir(parents=True, exist_ok=True)
                tmp = marker.with_name(marker.name + ".tmp")
                tmp.write_text(json.dumps({"key": key, "warnings": warnings}))
                os.replace(tmp, marker)
            except OSError:
                pass  # checked again next time
        return warnings

    # -- pipelines --------------------------------------------------------------------
    def build(self, robot: str, run: int = 1, *, warm: bool = False) -> Any:
        """The per-robot pipeline for ``robot`` (its ``run``-th run), built (raises :class:`SpecError`);
        for ``robot == "check-robot"`` only validated (``warm``: the pipeline, unbuilt, no hub)."""
        check = robot == "check-robot"  # the hub does not exist yet: only validate the spec
        # what was published, so a restored pipeline publishes it once
        ledger = str(Path(self.state_dir) / f"{robot}.published") if self.state_dir else ""
        p = Pipeline.from_toml(self.spec, self.overrides, params={
            "robots": [robot], "hub": "" if check else self.hub_name, "pipeline_id": self.worker_id,
            "root": self.root, "robot": robot, "ledger": ledger})
        sources = [s for s in p.steps.values() if s.operator == "zenoh-source"]
        if len(sources) != 1:
            raise UserError(f"{self.spec}: a live pipeline needs exactly one 'zenoh-source' step; "
                            f"found {len(sources)}")
        src = sources[0]
        recorded = src.name
        if self.rmw_zenoh:  # rmw-zenoh-source -> ros2-haptics -> decode; the recording is the adapter's output
            hub = self._hub
            topics = hub.topics(robot) if hub is not None and hasattr(hub, "topics") else {}
            recorded = wire_rmw(p, self.profile, robot, topics, domain=self.domain)
        if not train_or_drop(p, self.train_features):
            self.recogniser = False  # no model: the recogniser cannot decide live; estimators only
        if self.log is not None and robot not in ("check-robot", "model-template"):
            said = [s.name for s in p.steps.values() if s.operator in TRAINED] or \
                [s.name for s in p.steps.values() if s.operator == "steady-state"]
            if said:
                p.add(LOG_STEP, "memory-sink", inputs=said)
        if self.record:
            rec = live_recorder(robot_path(self.record, robot, run), robot)
            p.add("record", "mcap-sink", inputs=[recorded], **rec.get_params())
        if self.out:
            producers = result_steps(p, src.name)
            res = results_recorder(robot_path(self.out, robot, run), robot)
            p.add("results", "mcap-sink", inputs=producers, **res.get_params())
        if self.foxglove:
            add_view(p, robot, self.foxglove, result_steps(p, src.name), src.name)
        if check:
            problems = [x for x in p.problems()]
            if problems:
                raise SpecError(problems, source=self.spec)
            return p if warm else None
        return p.build()

    def warm_up(self) -> float:
        """Every step's :meth:`~streamosr.operator.Operator.warm_up` on a pipeline that serves no
        robot, before the worker subscribes; returns the seconds it took.

        On a fresh install that is numba compiling the estimators' kernels, 10-30 s. Done at the
        first robot's first message instead, it held up the dispatcher while the robots' data
        filled the hub's queue and zenoh's blocking congestion control closed the router's link
        to the worker (after ``wait_before_close``, 5 s): samples of a fast robot were lost
        (found by the suite on a fresh clone with a cold numba cache). Now a robot waiting for
        a subscriber (``sim-robot --wait-s``) waits for a worker that is ready."""
        t0 = time.perf_counter()
        for op in self.build("check-robot", warm=True).build().operators.values():
            op.warm_up()
        return time.perf_counter() - t0

    def _state_path(self, robot: str) -> Path | None:
        return Path(self.state_dir) / f"{robot}.npz" if self.state_dir else None

    def _save(self, runner: Runner, robot: str, run: int, final: bool = False) -> None:
        """Save ``robot``'s state atomically (written aside, then renamed: a kill mid-write leaves
        the previous one); ``final``: after the run's final flush (the next run is a new one)."""
        path = self._state_path(robot)
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        state = runner.snapshot()
        state["worker"] = {"run": int(run), "final": bool(final)}
        save_state(path, state)  # atomic: written aside as PATH.tmp, then renamed

    def _load(self, robot: str) -> dict[str, Any] | None:
        path = self._state_path(robot)
        if path is None or not path.exists():
            return None
        return load_state(path)

    @staticmethod
    def run_of(state: dict[str, Any] | None, runs_here: int) -> tuple[int, bool]:
        """(the run number a new pipeline run of a robot gets, whether it continues the saved run).

        A state saved mid-run (periodic snapshots, a stop by signal; the process may have been
        killed since) is continued: same run, same files, resumed. After a final flush the
        next run is the next number.

        >>> Worker.run_of(None, 0), Worker.run_of({"worker": {"run": 2, "final": False}}, 0)
        ((1, False), (2, True))
        >>> Worker.run_of({"worker": {"run": 2, "final": True}}, 0)
        (3, False)
        """
        info = (state or {}).get("worker") or {}
        if not info:
            return runs_here + 1, False
        final = bool(info.get("final"))
        return int(info["run"]) + (1 if final else 0), not final

    def _restore(self, runner: Runner, state: dict[str, Any], *, per_run: bool = False) -> None:
        """Restore each step; the run's own files (``--out``, ``--record``) only when continuing it."""
        steps = state.get("steps", {})
        for name in runner.p.order:
            if name in PER_RUN and not per_run:  # a new run starts its files afresh
                continue
            if name in PER_RUN and (steps.get(name) or {}).get("path") != getattr(runner.p.operators[name], "path", None):
                continue  # continued with another --out / --record path: that file starts afresh
            if name in steps and steps[name]:
                runner.p.operators[name].restore(steps[name])

    def _restore_model(self, runner: Runner) -> None:
        """Start a new robot's recogniser from a model fitted once per worker.

        Fitting from ``train_features`` does not depend on the stream, so fitting it once and
        restoring a copy into each new robot's pipeline gives the state the pipeline would
        reach by fitting at its first feature row, without every robot fitting its own (a
        burst of work that stalls every robot's dispatcher). Any problem: fit lazily as usual.
        """
        if not self.train_features or self._model is False:
            return

        try:
            if self._model is None:
                self._model = dumps_state(fit_recogniser(self.build("model-template", 1)))
            model = loads_state(self._model)
            for name, state in model.items():
                runner.p.operators[name].restore(state)
        except Exception as exc:  # the recogniser changed: fit per robot, as without a template
            self._model = False
            self._model_error = f"{type(exc).__name__}: {exc}"

    # -- metrics ------------------------------------------------------------------------
    def _force_dds(self, robot: str) -> str:
        """A ROS 2 robot's force type as rmw_zenoh names it (for its latency stages); "" for ours."""
        if not self.rmw_zenoh:
            return ""
        # deferred: ROS 2 robots on rmw_zenoh only (--rmw-zenoh)
        from streamosr_haptics.operators.ros2_profile import DEFAULT_TYPE, parse_profile
        from streamosr_haptics.workflows.ros2_input import rmw_robot_ids

        # (parse_profile refuses a type that is not package/msg/Name, so dds_type_name takes it)
        types = {rid: r.force.type for rid, r in zip(rmw_robot_ids(self.profile), parse_profile(self.profile))}
        return dds_type_name(types.get(robot) or DEFAULT_TYPE["force"])

    def robot_metrics(self, rr: _RobotRun) -> dict[str, Any]:
        """What the worker knows of one robot's pipeline (published as ``out/worker``)."""
        m: dict[str, Any] = {"robot": rr.robot, "worker": self.worker_id, "running": rr.running,
                             "runs": rr.runs, "resumed": rr.resumed, "errors": rr.errors[-3:],
                             "t_ns": time.time_ns()}
        runner = rr.runner
        if runner is not None:
            for name in runner.p.order:
                op = runner.p.operators[name]
                st = op.stats()
                if isinstance(op, Source):
                    m["source"] = {k: st.get(k) for k in ("messages", "gaps", "missing", "bad_attachment", "silences",
                                                          "duplicates", "reordered", "zenoh_missed")}
                elif op.name == "sensor-decoder":
                    m["decoder"] = {k: v for k, v in st.items() if isinstance(v, (int, float))}
            m["dead_letters"] = runner.dead_letter_count
        m["latency"] = rr.latency.to_json()
        m["gc"] = self._gc.to_json()  # the worker process's, every robot's the same
        m["nice"] = self._nice
        m["cpu_latency_us"] = self._cpu_latency
        return m

    def _publish_metrics(self, force: bool = False) -> None:
        """Publish each robot's metrics that are new since the last call; unchanged ones (a
        robot whose run ended) again every :data:`METRICS_REPEAT_S`, for a monitor that joins
        late. Serialising is what costs (about 0.1 ms per robot, holding the GIL the dispatcher
        needs): republishing every robot ever seen each second made the p99 of ``bench live``
        grow with the robots of earlier steps; a repeat puts the JSON made when the metrics were
        new again (a worker that served a thousand robots repeats them for the puts alone)."""
        if self._session is None:
            return
        import zenoh

        now = time.monotonic()
        for robot, rr in list(self._robots.items()):
            metrics = rr.metrics  # made by the dispatcher thread, the only one touching the pipeline
            if metrics is None:
                continue
            last = self._metrics_sent.get(robot)
            same = last is not None and last[0] is metrics
            if not force and same and now - last[1] < METRICS_REPEAT_S:
                continue
            key = output_key(robot, "/worker", self.root)
            pub = self._metric_pubs.get(key)
            if pub is None:
                pub = self._session.declare_publisher(key, encoding=zenoh.Encoding.APPLICATION_JSON,
                                                      congestion_control=zenoh.CongestionControl.DROP)
                self._metric_pubs[key] = pub
            data = last[2] if same else json.dumps(to_jsonable(metrics), separators=(",", ":"))
            self._metrics_sent[robot] = (metrics, now, data)
            self._metric_seq += 1
            pub.put(data, attachment=encode_attachment(self._epoch, self._metric_seq, time.time_ns(), time.time_ns()))

    # -- run --------------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop.set()

    def _done(self) -> bool:
        with self._lock:
            runs = list(self._robots.values())
        if len(runs) < self.expect_robots:
            return False
        return all(r.runs > 0 and not r.running and not r.back.is_set() for r in runs)

    def _dispatcher(self) -> None:
        """One thread for every robot: drain the hub's merged queue, pass each robot's
        messages through its own pipeline (started on its first message)."""
        import queue as _queue

        hub = self._hub
        assert hub is not None
        q = hub.claim(None)
        pipes: dict[str, _Pipe] = {}
        next_tick = next_metrics = time.monotonic()
        idle_since: float | None = None
        gcp = self._gc
        compact_by: float | None = None  # a run ended: compact the frozen heap by then
        try:
            while not self._stop.is_set():
                groups: dict[str, list[tuple]] = {}
                try:
                    item = q.get(timeout=0.05)
                except _queue.Empty:
                    item = None
                if item is not None:
                    groups[item[0]] = [item]
                    for _ in range(4096):
                        try:
                            item = q.get_nowait()
                        except _queue.Empty:
                            break
                        groups.setdefault(item[0], []).append(item)
                for robot, items in groups.items():
                    pipe = pipes.get(robot)
                    if pipe is None:
                        with self._lock:
                            rr = self._robots.get(robot)
                            if rr is None:
                                rr = self._robots[robot] = _RobotRun(robot, self._force_dds(robot))
                                rr.back.clear()
                        try:
                            pipe = pipes[robot] = _Pipe(self, rr)
                        except Exception as exc:
                            why = f"cannot start the pipeline: {type(exc).__name__}: {exc}"
                            if why not in rr.errors:  # said once, not at every message of the robot
                                rr.errors.append(why)
                                rr.metrics = self.robot_metrics(rr)  # says why
                            continue
                    taken = time.time_ns()
                    pipe.feed(items)
                    pipe.rr.latency.observe(items, taken, time.time_ns())
                gcp.freeze_if_due()
                now = time.monotonic()
                # timers only once the queue is drained: a robot whose last messages still wait in
                # it is not ended (under load its token can go before its data is processed)
                if self.metrics_every_s and now >= next_metrics:
                    next_metrics = now + self.metrics_every_s
                    # robots being served; an ended run's metrics were made when it ended
                    for pipe in pipes.values():
                        pipe.rr.metrics = self.robot_metrics(pipe.rr)
                if now >= next_tick and q.empty():
                    next_tick = now + 0.05
                    for robot, pipe in list(pipes.items()):
                        if pipe.tick():
                            del pipes[robot]
                            pipe.finish()
                            pipe.rr.metrics = self.robot_metrics(pipe.rr)  # its final ones
                            if compact_by is None:
                                compact_by = now + GC_COMPACT_WITHIN_S
                    if compact_by is not None and (not pipes or now >= compact_by):
                        compact_by = None
                        gcp.compact()
                    if (self.exit_when_done and not pipes and q.empty()
                            and len(self._robots) >= self.expect_robots):
                        # done once nothing came back for exit_grace_s (a robot may return)
                        idle_since = now if idle_since is None else idle_since
                        if now - idle_since >= self.exit_grace_s:
                            self._dispatch_done.set()
                    else:
                        idle_since = None
        finally:
            for pipe in pipes.values():
                pipe.finish("signal")
            hub.release(None)

    def open_view(self) -> str | None:
        """Start the ``--foxglove`` server now (:meth:`run` does, first, otherwise); its ws:// URL."""
        if self.foxglove and self._view is None:
            self._view = open_view(self.foxglove)
            self.foxglove = (self.foxglove[0], self._view.port)  # the bound port (asked 0: any free one)
        return self._view.url if self._view is not None else None

    def run(self, ready: threading.Event | None = None) -> dict[str, Any]:
        """Serve until stopped (or done, with ``exit_when_done``); returns a summary."""
        self.open_view()  # first: a port in use stops the worker before anything opens
        try:
            self.warm_up_s = self.warm_up()  # before subscribing: nothing waits behind a compilation
            if self._stop.is_set():  # SIGINT / SIGTERM during it (numba compiles to the end): no session
                if self._view is not None:
                    self._view.release()
                    self._view = None
                return self.summary(self.warm_up_s)
            kw = dict(self.session_kw)
            self._session = open_session(kw.pop("config_file", None), **kw)
        except BaseException:  # (Ctrl-C during a fresh install's compilation, a bad config)
            if self._view is not None:
                self._view.release()
                self._view = None
            raise
        self._gc.start()  # (after anything that can fail before the `finally` below stops it)
        t0 = time.monotonic()
        token: Any = None
        dispatcher: threading.Thread | None = None
        self._dispatch_done = threading.Event()
        try:
            if self.rmw_zenoh:
                # deferred: ROS 2 robots on rmw_zenoh only (--rmw-zenoh)
                from streamosr.io.rmw_zenoh.hub import RmwZenohHub
                from streamosr_haptics.workflows.ros2_input import rmw_route

                self._hub = RmwZenohHub(self._session, self.robots, domain=self.domain,
                                        route=rmw_route(self.profile), root=self.root)
            else:
                self._hub = ZenohHub(self._session, self.robots, root=self.root)
            self._hub.register(self.hub_name)

            self._labels = LiveLabels(self._session, self.robots, self.root)
            token = self._session.liveliness().declare_token(f"{self.root}/_workers/{self.worker_id}")
            # what exists now lives as long as the worker (modules, numba's and zenoh's objects, the
            # hub): out of the collector's sight, a full collection scans only what came since
            # (measured: start-up collections of up to 170 ms; docs/LIVE.md, "Benchmark")
            gc.collect()
            gc.freeze()
            dispatcher = threading.Thread(target=self._dispatcher, name="dispatcher", daemon=True)
            dispatcher.start()
            if ready is not None:
                ready.set()
            next_metrics = time.monotonic()
            while not self._stop.is_set():
                time.sleep(0.05)
                now = time.monotonic()
                if self.metrics_every_s and now >= next_metrics:
                    next_metrics = now + self.metrics_every_s
                    try:
                        self._publish_metrics()
                    except Exception:
                        pass
                if self.exit_when_done and (self._dispatch_done.is_set() if dispatcher else self._done()):
                    break
                if self.max_wait_s and not self._robots and now - t0 > self.max_wait_s:
                    break
        finally:
            self._stop.set()
            if dispatcher is not None:
                dispatcher.join(60)
            for rr in list(self._robots.values()):  # the dispatcher is done: this thread may read them
                rr.metrics = self.robot_metrics(rr)
            try:
                self._publish_metrics(force=True)
            except Exception:
                pass
            for pub in self._metric_pubs.values():
                try:
                    pub.undeclare()
                except Exception:
                    pass
            if token is not None:
                try:
                    token.undeclare()
                except Exception:
                    pass
            if self._labels is not None:
                self._labels.close()
            if self._hub is not None:
                self._hub.close()
            self._session.close()
            self._session = None
            if self._view is not None:
                self._view.release()
                self._view = None
            self._gc.stop()
        return self.summary(time.monotonic() - t0)

    def summary(self, wall_s: float) -> dict[str, Any]:
        robots = {}
        for robot, rr in sorted(self._robots.items()):
            res = rr.results
            src = [r["steps"]["source"].get("operator_stats", {}) for r in res if "source" in r.get("steps", {})]
            robots[robot] = {
                "runs": rr.runs, "resumed": rr.resumed, "errors": rr.errors,
                "messages": sum(s.get("messages", 0) for s in src),
                "gaps": sum(s.get("gaps", 0) for s in src),
                "missing": sum(s.get("missing", 0) for s in src),
                "dead_letters": sum(r.get("dead_letters", 0) for r in res),
                "dropped_messages": sum(r.get("dropped_messages", 0) for r in res),
                "steps": {k: {"in": v["messages_in"], "out": v["messages_out"]}
                          for k, v in (res[-1]["steps"].items() if res else [])},
                # what a step says of the input (a topic read without schema, one skipped)
                "hints": sorted({h for r in res for v in r.get("steps", {}).values()
                                 for h in v.get("operator_stats", {}).get("hints", [])}),
            }
        out = {"worker": self.worker_id, "robots_expr": self.robots, "wall_s": wall_s,
               "warm_up_s": round(self.warm_up_s, 3), "nice": self._nice,
               "cpu_latency_us": self._cpu_latency, "robots": robots,
               **({"foxglove": f"{self.foxglove[0]}:{self.foxglove[1]}"} if self.foxglove else {})}
        if self.rmw_zenoh and self._hub is not None and hasattr(self._hub, "discovery"):
            out["rmw_zenoh"] = self._hub.discovery()  # robots appeared / gone, topics not used
        return out
