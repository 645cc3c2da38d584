"""``streamosr live``: recognise objects while robots explore them, over zenoh.

A worker opens one zenoh session and one subscriber for every robot matching
``--robots`` (key expressions of the robot id: ``'*'``, ``arm-3``,
``'lab-a-$*'``). For each robot it sees it runs its own copy of
``pipelines/live.toml`` (decoder, estimators, recogniser: each robot's state
is its own, so a robot's decisions depend on its stream only and equal a
replay of its recording), publishing results under ``streamosr/<robot>/out/``.
Several workers split the robots between them by key expression, through a
zenoh router (``streamosr router``) or as peers.

A robot's pipeline ends when its publisher goes away (liveliness token gone)
or stays silent for the source's ``silence_s``: the open trial is then closed
as incomplete ("no end event") and the pipeline's state saved (``--state-dir``)
after its final flush. When the robot comes back its pipeline resumes from
that state; a restarted worker resumes each robot from its last state
(saved every ``--snapshot-every-s`` too) and counts what it missed as gaps.
A worker stopped by SIGINT / SIGTERM does not flush: a trial open at the stop
stays in the saved state (it is not reported incomplete) and a restarted
worker continues it.

``--record raw.mcap`` writes, per robot, the raw messages the pipeline saw as
a recording of ``recordings/FORMAT.md`` (``raw-<robot>.mcap``, or put
``{robot}`` in the path); ``streamosr run`` over it with ``mcap-source``
replays to the same decisions. ``--out results.mcap`` writes each robot's
results (trial ends, estimates, features, decisions, metrics) as JSON messages.
``--foxglove [HOST:PORT]`` serves each robot's signals and results live to Foxglove or
Lichtblick (loopback, port 8765 by default; docs/LIVE.md, docs/foxglove/).

    streamosr live --robots '*' --out build/live-{robot}.mcap
    streamosr live --robots 'lab-a-$*' --connect tcp/127.0.0.1:7447 --listen none
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Any

from streamosr.cli import add_command, add_common, emit_json, outputs_account
from streamosr.errors import Interrupted, UserError
from streamosr.io.zenoh.config import (
    AUTO,
    add_zenoh_options,
    describe_endpoints,
    session_kwargs,
)
from streamosr_haptics.workflows.live.spec import (
    DEFAULT_SPEC,
    add_method_option,
    check_training,
    fit_recogniser,
    live_recorder,
    live_to_recording,
    replay,
    replay_pipeline,
    results_recorder,
    robot_path,
)
from streamosr_haptics.workflows.live.view import add_view_option
from streamosr_haptics.workflows.live.worker import Worker

__all__ = ["DEFAULT_SPEC", "Worker", "add_parser", "check_training", "fit_recogniser", "live_recorder",
           "live_to_recording", "replay", "replay_pipeline", "results_recorder", "robot_path"]


# -- the command --------------------------------------------------------------------------


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "live",
                    "recognise objects live from robots on zenoh (one pipeline per robot)", __doc__)
    p.add_argument("--robots", action="append", default=None, metavar="KEYEXPR",
                   help="robot ids to serve, as key expressions ('*', 'arm-3', 'lab-a-$*'); repeatable")
    p.add_argument("--spec", default=DEFAULT_SPEC, help="per-robot pipeline (default pipelines/live.toml)")
    p.add_argument("--set", action="append", default=[], metavar="STEP.SETTING=VALUE",
                   help="override a step setting of the spec (repeatable)")
    p.add_argument("--out", metavar="RESULTS.mcap", default=None,
                   help="write each robot's results (JSON messages) to this MCAP ({robot} in the path, "
                   "else -<robot> is added)")
    p.add_argument("--record", metavar="RAW.mcap", default=None,
                   help="record each robot's raw messages as a replayable recording (same naming)")
    p.add_argument("--state-dir", default=None, metavar="DIR",
                   help="save each robot's pipeline state here and resume from it (restarts)")
    p.add_argument("--snapshot-every-s", type=float, default=5.0, help="state save period (default 5 s)")
    p.add_argument("--exit-when-done", action="store_true",
                   help="exit once --expect-robots robots were served and all went away")
    p.add_argument("--expect-robots", type=int, default=1, metavar="N", help="with --exit-when-done (default 1)")
    p.add_argument("--max-wait-s", type=float, default=0.0,
                   help="exit if no robot appears within this time (0: wait forever)")
    p.add_argument("--worker-id", default=None, help="id of this worker (liveliness tokens); default host-pid")
    p.add_argument("--train-features", metavar="FEATURES.csv", default=None,
                   help="features CSV the recogniser is trained on (e.g. `streamosr estimate` output); "
                   "without it the worker runs the estimators only")
    p.add_argument("--recogniser", choices=("per-robot", "service"), default="per-robot",
                   help="per-robot (default): each robot's pipeline recognises on its own; service: the "
                   "workers publish feature rows only and one `streamosr recogniser-service` decides for "
                   "every robot (docs/LIVE.md)")
    add_method_option(p, "the recognition method of each robot's recogniser (default: the spec's setting; "
                      "with --recogniser service, give it to `streamosr recogniser-service`)")
    add_view_option(p)
    p.add_argument("--rmw-zenoh", action="store_true",
                   help="serve ROS 2 robots running rmw_zenoh (their topics, liveliness tokens and attachments; "
                   "docs/ROS2.md) instead of streamosr's key layout")
    p.add_argument("--domain", type=int, default=None, metavar="N",
                   help="with --rmw-zenoh: the ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else 0)")
    p.add_argument("--profile", metavar="ROBOT.toml", default=None,
                   help="with --rmw-zenoh: the robot profile (topics, fields, several robots; docs/ROS2.md)")
    p.add_argument("--quiet", action="store_true",
                   help="say nothing on stderr while serving (by default one line when the worker is ready, "
                   "per robot appeared or gone and per exploration decided)")
    add_zenoh_options(p, listen=[AUTO])
    add_common(p)
    p.set_defaults(func=_cmd)


def _rmw_args(args: argparse.Namespace) -> dict[str, Any]:
    """``--rmw-zenoh``, ``--domain``, ``--profile`` as Worker arguments (errors name the option)."""
    if not args.rmw_zenoh:
        for opt, v in (("--domain", args.domain), ("--profile", args.profile)):
            if v is not None:
                raise UserError(f"{opt} is for ROS 2 robots on rmw_zenoh: add --rmw-zenoh")
        return {}
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.ros2_input import load_profile, rmw_robot_ids

    domain = args.domain
    if domain is None:
        env = os.environ.get("ROS_DOMAIN_ID", "0") or "0"
        if not env.isdigit():
            raise UserError(f"ROS_DOMAIN_ID={env!r}: expected a domain id 0-232 (or give --domain)")
        domain = int(env)
    if not 0 <= domain <= 232:
        raise UserError(f"--domain {domain}: expected a ROS domain id 0-232")
    profile = load_profile(args.profile)
    try:
        rmw_robot_ids(profile)
    except UserError as exc:
        raise UserError(f"{args.profile}: {exc}") from None
    return {"rmw_zenoh": True, "domain": domain, "profile": profile}


def _say(line: str) -> None:
    print(f"streamosr live: {line}", file=sys.stderr, flush=True)


def _say_ready(ready: threading.Event, worker: Worker, where: str) -> None:
    """The worker's first line, once it is subscribed (after compiling the estimators on a fresh install)."""
    if ready.wait(600) and not worker.stopped_by_user:
        robots = ", ".join(repr(r) for r in worker.robots)
        _say(f"worker {worker.worker_id} ready for robots {robots} ({where}); Ctrl-C stops it")


def _cmd(args: argparse.Namespace) -> int:
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.live.spec import check_method, method_overrides
    from streamosr_haptics.workflows.live.view import view_option

    if check_method(args.method) and args.recogniser == "service":
        raise UserError(f"--method {args.method}: with --recogniser service the workers run no recogniser; "
                        "give --method to `streamosr recogniser-service`")
    view = view_option(args.foxglove)
    overrides = method_overrides(args.spec, args.method, args.set)
    kw = session_kwargs(args)
    # deferred: the CLI imports every command module to build its parser
    from streamosr.io.outfile import check_writable

    for opt, path in (("--out", args.out), ("--record", args.record)):
        if path:  # before anything opens: the per-robot file names are made from this template
            check_writable(robot_path(path, "robot", 1), opt)
    if args.state_dir:
        check_writable(Path(args.state_dir) / "robot.npz", "--state-dir")
    worker = Worker(
        args.spec, robots=args.robots or ["*"], session=kw, overrides=overrides, out=args.out,
        record=args.record, state_dir=args.state_dir, snapshot_every_s=args.snapshot_every_s,
        exit_when_done=args.exit_when_done, expect_robots=args.expect_robots, max_wait_s=args.max_wait_s,
        worker_id=args.worker_id, train_features=None if args.recogniser == "service" else args.train_features,
        foxglove=view, log=None if args.quiet else _say, **_rmw_args(args),
    )
    if args.recogniser == "service":
        print("streamosr: note: --recogniser service: estimates and feature rows only; decisions come from "
              "`streamosr recogniser-service`", file=sys.stderr)
    elif not worker.recogniser:
        print("streamosr: note: no --train-features: estimates and features only, no decisions", file=sys.stderr)
    for w in worker.training_warnings:
        print(f"streamosr: warning: {w}", file=sys.stderr)
    if view:
        print(f"streamosr: Foxglove live view on {worker.open_view()} (layout docs/foxglove/streamosr-layout.json)",
              file=sys.stderr, flush=True)
    def stop(signum: int, _frame: Any) -> None:
        worker.stopped_by_user = signum
        worker.stop()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, stop)
    ready = threading.Event()
    if not args.quiet:
        where = describe_endpoints(kw, args.zenoh_auto)
        what = "recognising" if worker.recogniser else "estimating"
        threading.Thread(target=_say_ready, args=(ready, worker, f"{what}; {where}"), daemon=True).start()
    summary = worker.run(ready=ready)
    if not summary["robots"] and not worker.stopped_by_user:
        where = f"ROS 2 domain {worker.domain} (rmw_zenoh)" if worker.rmw_zenoh else f"key root {worker.root!r}"
        raise UserError(f"no robot published anything within {summary['wall_s']:.1f} s: nothing reached the "
                        f"estimators (listening for robots {', '.join(worker.robots)} under "
                        f"{where}; zenoh mode {kw.get('mode') or 'peer'}, listening on "
                        f"{', '.join(kw.get('listen') or []) or 'nothing'}, connecting to "
                        f"{', '.join(kw.get('connect') or []) or 'nothing (scouting only)'})")
    if args.json:
        emit_json(summary)
    else:
        for robot, r in summary["robots"].items():
            print(f"{robot}: {r['messages']} messages, {r['gaps']} gaps ({r['missing']} missing), "
                  f"{r['runs']} run(s), {r['dead_letters']} dead letters"
                  + (f"; errors: {'; '.join(r['errors'])}" if r["errors"] else ""))
            for h in r["hints"]:
                print(f"{robot}: note: {h}", file=sys.stderr)
        print(f"worker {summary['worker']}: {len(summary['robots'])} robot(s) in {summary['wall_s']:.1f} s")
    if worker.stopped_by_user:
        n = sum(r["messages"] for r in summary["robots"].values())
        raise Interrupted(worker.stopped_by_user, f"after {n:,} messages from {len(summary['robots'])} robot(s); "
                          + outputs_account([args.out, args.record]) + (f"; state in {args.state_dir}"
                                                                       if args.state_dir else ""),
                          json_emitted=args.json)
    return 1 if any(r["errors"] for r in summary["robots"].values()) else 0
