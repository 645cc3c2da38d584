"""``streamosr sim-robot``: a simulated robot publishing a session on zenoh.

Each robot publishes, under ``streamosr/<robot>/``, exactly the message
bytes a recording holds (``recordings/FORMAT.md``): per trial a ``trial``
start event, its ``ground_truth``, sensor batches of ``--batch`` samples
(``force``, ``position``, ``command``; 10 by default, as a live robot does)
and the ``trial`` end event, each put sequence-numbered, reliable and blocking.
Stamps start at the wall clock when the session starts. ``--realtime`` (the
default) publishes each batch when its last sample is due, so a robot
streams at 1 kHz; ``--max-rate`` publishes as fast as the subscribers take it.

By default the robot waits (``--wait-s``) until a subscriber matches its keys
(a worker), so nothing is published into the void.

    streamosr sim-robot --robot arm-1 --objects 2 --trials 1
    streamosr sim-robot --robot arm-1 --robot arm-2 --short --max-rate --json
"""

from __future__ import annotations

import argparse
import dataclasses
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from streamosr.cli import add_command, add_common, emit_json, make_progress
from streamosr.errors import Interrupted, UserError
from streamosr.io.zenoh.config import (
    AUTO,
    add_zenoh_options,
    session_kwargs,
)
from streamosr.io.zenoh.publisher import CACHE_S
from streamosr.io.zenoh.streams import RobotPublisher, check_robot_id
from streamosr_haptics.operators.codec import SCHEMAS

__all__ = ["SHORT_ROBOT", "add_parser", "publish_session", "session_messages"]

_ENC = {"force": "cdr", "position": "cdr", "command": "cdr", "trial": "json", "ground_truth": "json"}


def _short_robot() -> Any:
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.simulator.robot import HMAN

    # 1.5 s tap, 12 s indent, 3.5 s slide: an exploration in 17 s of samples (20 s with the gaps);
    # the shortest the estimators take on the simulated world (docs/results/motions.md: 12 s of
    # indentation gave 95 % valid estimates against 90 % at 8 s, where the wooden block's viscosity
    # did not converge; a slide needs more than 2 s of running estimate)
    return dataclasses.replace(HMAN, indent_s=12.0, slide_move_s=3.0)


#: the robot model of ``--short`` (built on first use)
SHORT_ROBOT: Any = None


def session_messages(
    objects: int, trials: int, seed: int, *, start_ns: int, batch: int = 10, short: bool = False,
    session: str | None = None,
) -> Iterator[tuple[str, int, bytes]]:
    """``(kind, log_time, bytes)`` of a simulated session, in publication order.

    The same order and bytes :class:`streamosr_haptics.simulator.writer.RecordingWriter` writes
    (start event, ground truth, batches, end event), with ``batch`` samples per
    sensor message and the timeline starting at ``start_ns``.
    """
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.simulator.session import session_plan, simulate_trial
    from streamosr_haptics.simulator.writer import trial_messages

    global SHORT_ROBOT
    kw: dict[str, Any] = {}
    if short:
        if SHORT_ROBOT is None:
            SHORT_ROBOT = _short_robot()
        kw["robot"] = SHORT_ROBOT
    plan = session_plan(objects, trials, seed, start_ns=start_ns, **kw)
    for p in plan:
        tr = simulate_trial(p.obj_index, p.primitive, p.repetition, seed=seed, t0_ns=p.start_ns, **kw)
        if session:
            p = dataclasses.replace(p, session=session)
        yield from trial_messages(p, tr, batch)


def publish_session(
    zsession: Any,
    robot: str,
    *,
    objects: int = 1,
    trials: int = 1,
    seed: int = 0,
    realtime: bool = True,
    batch: int = 10,
    short: bool = False,
    start_ns: int | None = None,
    wait_s: float = 10.0,
    stop: threading.Event | None = None,
    progress: Callable[[int], None] | None = None,
    cache_s: float = CACHE_S,
    linger_s: float = 0.1,
    release: threading.Event | None = None,
) -> dict[str, Any]:
    """Publish one robot's session on ``zsession``; returns what was sent.

    ``stop`` ends the session early (the robot then goes away mid-trial, as a
    killed publisher does, except that its liveliness token is undeclared).
    ``cache_s``: seconds of data each key's publisher cache keeps (at 1 kHz in
    batches of ``batch``), what a restarted worker can get back. ``linger_s``: stay
    up this long after the last put (a worker restarting then still gets it from the cache);
    ``release``, if given, ends that wait early when set (a robot that stays up until told).
    """
    check_robot_id(robot)
    pub = RobotPublisher(zsession, robot, cache_s=cache_s, puts_per_s=1000 / batch)
    try:
        if wait_s > 0:
            p = pub._publisher("force")
            end = time.monotonic() + wait_s
            while not p.matching_status.matching:
                if time.monotonic() > end:
                    raise UserError(
                        f"robot {robot!r}: no subscriber for streamosr/{robot}/force after {wait_s:g} s "
                        "(is `streamosr live` running and reachable? --wait-s 0 publishes anyway)")
                if stop is not None and stop.is_set():
                    return {"robot": robot, "messages": 0, "samples": 0, "late_ms_max": 0.0}
                time.sleep(0.02)
        t0_wall = time.time_ns()
        t0 = t0_wall + 20_000_000 if start_ns is None else int(start_ns)
        offset = t0_wall + 20_000_000 - t0  # wall time = stamp + offset
        n = 0
        samples = 0
        late_max = 0
        for kind, log_time, data in session_messages(objects, trials, seed, start_ns=t0, batch=batch, short=short,
                                                     session=f"{robot}-s{seed}"):
            if stop is not None and stop.is_set():
                break
            if realtime:
                due = log_time + offset
                now = time.time_ns()
                if due > now:
                    time.sleep((due - now) / 1e9)
                else:
                    late_max = max(late_max, now - due)
            pub.put(kind, data, log_time, schema=SCHEMAS[kind], encoding=_ENC[kind])
            n += 1
            if kind == "force":
                samples += int(np.frombuffer(data, "<u4", 1, 4)[0])
            if progress is not None and n % 100 == 0:
                progress(samples)
        return {"robot": robot, "messages": n, "samples": samples, "late_ms_max": late_max / 1e6}
    finally:
        # let the last puts leave (and be fetched from the cache) before the token goes
        if release is not None:
            release.wait(linger_s)
        else:
            time.sleep(linger_s)
        pub.close()


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "sim-robot",
                    "publish a simulated robot session on zenoh (streamosr/<robot>/...)", __doc__)
    p.add_argument("--robot", action="append", required=True, metavar="ID",
                   help="robot id (repeatable: several robots from one process, seeds seed, seed+1, ...)")
    p.add_argument("--objects", type=int, default=2, metavar="N", help="objects, 1..20 (default 2)")
    p.add_argument("--trials", type=int, default=1, metavar="N", help="explorations per object (default 1)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the first robot (default 0)")
    rate = p.add_mutually_exclusive_group()
    rate.add_argument("--realtime", dest="realtime", action="store_true", default=True,
                      help="publish at the sample rate, 1 kHz (default)")
    rate.add_argument("--max-rate", dest="realtime", action="store_false",
                      help="publish as fast as subscribers take it")
    p.add_argument("--batch", type=int, default=10, metavar="N", help="samples per sensor message (default 10)")
    p.add_argument("--short", action="store_true",
                   help="a shorter protocol (12 s indentation, 3 s slide) for demos and tests")
    p.add_argument("--cache-s", type=float, default=CACHE_S,
                   help=f"seconds of data each key's publisher cache keeps for a worker that restarts or "
                   f"missed some (default {CACHE_S:g}; at 1 kHz in batches of --batch)")
    p.add_argument("--wait-s", type=float, default=60.0,
                   help="wait this long for a subscriber before publishing (default 60 s: a worker starting on "
                   "a fresh install first compiles its estimators; 0: do not wait)")
    add_zenoh_options(p, listen=[AUTO])
    add_common(p)
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    # deferred: the CLI imports every command module to build its parser
    from streamosr.io.zenoh.config import open_session

    robots = [check_robot_id(r, "--robot") for r in args.robot]
    if len(set(robots)) != len(robots):
        raise UserError(f"--robot: each robot id once; got {robots}")
    if not 1 <= args.objects <= 20:
        raise UserError(f"--objects must be in 1..20; got {args.objects}")
    if args.trials < 1 or args.batch < 1:
        raise UserError(f"--trials and --batch must be >= 1; got {args.trials} and {args.batch}")
    if not args.cache_s > 0:
        raise UserError(f"--cache-s must be > 0 (seconds of data kept for late subscribers); got {args.cache_s}")
    kw = session_kwargs(args)
    zs = open_session(kw.pop("config_file"), **kw)
    stop = threading.Event()
    results: list[dict[str, Any]] = [{} for _ in robots]
    errors: list[BaseException] = []
    done = [0] * len(robots)

    def run(i: int, robot: str) -> None:
        try:
            results[i] = publish_session(
                zs, robot, objects=args.objects, trials=args.trials, seed=args.seed + i,
                realtime=args.realtime, batch=args.batch, short=args.short, wait_s=args.wait_s, stop=stop,
                cache_s=args.cache_s,
                progress=lambda s, i=i: done.__setitem__(i, s))
        except BaseException as exc:
            errors.append(exc)
            stop.set()

    threads = [threading.Thread(target=run, args=(i, r), daemon=True) for i, r in enumerate(robots)]
    t0 = time.perf_counter()
    interrupted = 0
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.simulator.session import session_plan

    robot_kw = {"robot": _short_robot()} if args.short else {}
    per_robot = sum(t.n_samples for t in session_plan(args.objects, args.trials, args.seed, **robot_kw))
    with make_progress("sim-robot", per_robot * len(robots), unit="samples", quiet=args.json) as bar:
        for t in threads:
            t.start()
        try:
            while any(t.is_alive() for t in threads):
                for t in threads:
                    t.join(0.2)
                bar.update(sum(done))
        except (KeyboardInterrupt, Interrupted) as exc:
            interrupted = exc.signum if isinstance(exc, Interrupted) else 2
            stop.set()
            for t in threads:
                t.join(5)
    zs.close()
    if errors:
        exc = errors[0]
        if isinstance(exc, UserError):
            raise exc
        raise UserError(f"sim-robot failed: {type(exc).__name__}: {exc}")
    wall = time.perf_counter() - t0
    out = {"robots": results, "wall_s": wall, "stopped": "signal" if stop.is_set() else "end"}
    if args.json:
        emit_json(out)
    else:
        for r in results:
            print(f"{r['robot']}: {r['messages']} messages, {r['samples']} samples"
                  + (f", at most {r['late_ms_max']:.1f} ms late" if args.realtime else ""))
        print(f"{wall:.1f} s")
    if interrupted:
        sent = sum(r.get("messages", 0) for r in results)
        raise Interrupted(interrupted, f"after publishing {sent:,} messages; the session is incomplete",
                          json_emitted=args.json)
    return 0
