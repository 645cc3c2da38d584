"""``streamosr recogniser-service``: one recogniser for every robot of the lab, over zenoh.

The live path in two stages. Per-robot workers (``streamosr live --recogniser service``)
run the decoder, the estimators and the steady state, and publish each exploration's feature
row on ``streamosr/<robot>/out/features``. This service subscribes every robot's rows
(``--robots``), puts them in one deterministic order (by exploration end log time, robot,
session, object, repetition; a row waits until every live robot has shown progress past it:
:mod:`~streamosr_haptics.workflows.service.order`), passes them through one recogniser
(``--method``: ``paper`` or ``bayes``; default the spec's) and monitor (``pipelines/recogniser.toml``,
the same steps as the per-robot ``pipelines/live.toml``) and publishes each row's decision, metrics and gate routing
back under the row's robot: ``streamosr/<robot>/out/decisions``, ``.../metrics``,
``.../recognition/...``, the topics and payloads of the per-robot mode (``streamosr monitor``
works unchanged). A novel object clustered from arm-1's explorations is the same cluster
when arm-2 touches it.

State: ``--state-dir`` holds the whole pipeline state (the order's pending rows included),
saved atomically after every change; a restarted service resumes from it. A second service
with the same ``--group`` is a **standby**: it subscribes the same rows but decides nothing
until the active one's liveliness token (``streamosr/_recogniser/<group>/active/<id>``) goes
away; it then loads the state the active one last saved (same ``--state-dir``), adds the rows it
saw meanwhile, re-decides silently those whose results the active one had already published
(it watched the decisions' indices) and publishes the rest.

    streamosr recogniser-service --train-features train.csv --state-dir state/
    streamosr recogniser-service --train-features train.csv --state-dir state/   # a standby
    streamosr recogniser-service --train-features train.csv --replay res-arm-1.mcap --replay res-arm-2.mcap
"""

from __future__ import annotations

import argparse
import json
import signal
from pathlib import Path
from typing import Any

from streamosr.cli import add_command, add_common, emit_json
from streamosr.errors import Interrupted
from streamosr.io.zenoh.config import (
    AUTO,
    add_zenoh_options,
    session_kwargs,
)
from streamosr_haptics.workflows.live.spec import add_method_option
from streamosr_haptics.workflows.service.core import SERVICE_SPEC, replay_service
from streamosr_haptics.workflows.service.live import RecogniserService

__all__ = ["RecogniserService", "add_parser", "replay_service"]


# -- the command ------------------------------------------------------------------------------


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "recogniser-service",
                    "one recogniser for every robot: feature rows in, decisions back per robot", __doc__)
    p.add_argument("--train-features", metavar="FEATURES.csv", default=None,
                   help="features CSV the recogniser starts from (unless --state-dir holds a state)")
    p.add_argument("--robots", action="append", default=None, metavar="KEYEXPR",
                   help="robots whose rows to take, as key expressions ('*', 'lab-a-$*'); repeatable")
    p.add_argument("--spec", default=SERVICE_SPEC, help="the service pipeline (default pipelines/recogniser.toml)")
    p.add_argument("--set", action="append", default=[], metavar="STEP.SETTING=VALUE",
                   help="override a step setting of the spec (repeatable)")
    p.add_argument("--state-dir", default=None, metavar="DIR",
                   help="save the state here after every change and resume from it (restarts, standby)")
    add_method_option(p, "the recognition method of the service's recogniser (default: the spec's setting; "
                      "a saved state of another method is refused)")
    p.add_argument("--group", default="lab", help="services of one group: one active, the others standbys")
    p.add_argument("--service-id", default=None, help="id of this service (liveliness tokens); default host-pid")
    p.add_argument("--progress-topic", action="append", default=None, metavar="TOPIC",
                   help="output topics advancing a robot's watermark (default trial/end; add 'estimate/**' "
                   "for less latency)")
    p.add_argument("--exit-when-done", action="store_true",
                   help="exit once --expect-robots robots were seen and every one's pipeline is gone")
    p.add_argument("--expect-robots", type=int, default=1, metavar="N",
                   help="decide nothing before N robots' pipelines appeared; with --exit-when-done, exit once "
                   "N were seen and all are gone (default 1)")
    p.add_argument("--max-wait-s", type=float, default=0.0, help="exit if no robot appears within this time")
    p.add_argument("--replay", action="append", default=None, metavar="RESULTS.mcap",
                   help="no zenoh: decide the /features of these results files (of several robots) in the "
                   "service's order and print the results as JSON lines (robot, topic, log_time, payload)")
    add_zenoh_options(p, listen=[AUTO])
    add_common(p)
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    # deferred: the CLI imports every command module to build its parser
    from streamosr.io.payload import to_jsonable
    from streamosr_haptics.workflows.live.spec import method_overrides

    overrides = method_overrides(args.spec, args.method, args.set)
    if args.replay:
        out = replay_service(list(args.replay), train_features=args.train_features, spec=args.spec,
                             overrides=overrides)
        for robot, topic, log_time, payload in out:
            print(json.dumps({"robot": robot, "topic": topic, "log_time": log_time, "payload": to_jsonable(payload)},
                             separators=(",", ":")))
        return 0
    kw = session_kwargs(args)
    if args.state_dir:
        # deferred: the CLI imports every command module to build its parser
        from streamosr.io.outfile import check_writable

        check_writable(Path(args.state_dir) / "recogniser.npz", "--state-dir")
    svc = RecogniserService(
        train_features=args.train_features, spec=args.spec, robots=args.robots, session=kw, overrides=overrides,
        state_dir=args.state_dir, group=args.group, service_id=args.service_id, progress=args.progress_topic,
        exit_when_done=args.exit_when_done, expect_robots=args.expect_robots, max_wait_s=args.max_wait_s)

    def stop(signum: int, _frame: Any) -> None:
        svc.stopped_by_user = signum
        svc.stop()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, stop)
    summary = svc.run()
    if args.json:
        emit_json(summary)
    else:
        r = summary["rows"]
        print(f"recogniser {summary['service']} ({summary['role']}, {summary['takeovers']} takeover(s)): "
              f"{r['fed']} row(s) decided from {len(summary['robots'])} robot(s), {summary['published']} results "
              f"published; {r['late']} late, {r['duplicates']} duplicate, {summary['bad_rows']} bad row(s)")
    if svc.stopped_by_user:
        raise Interrupted(svc.stopped_by_user, f"after {summary['rows']['fed']} rows"
                          + (f"; state in {args.state_dir}" if args.state_dir else ""), json_emitted=args.json)
    return 0
