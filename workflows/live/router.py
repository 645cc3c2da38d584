"""``streamosr router``: a zenoh router (from the eclipse-zenoh package) for many workers.

Robots, workers and monitors connect to it (client or peer mode); workers
split the robots between them by key expression (``streamosr live --robots
'lab-a-$*'``). It listens on loopback unless told otherwise; use a JSON5
config (``--zenoh-config``) for other interfaces, TLS/mTLS and access control.

    streamosr router                                  # tcp/127.0.0.1:7447
    streamosr router --listen tcp/127.0.0.1:0 --json  # an ephemeral port, printed

Its scheduling priority is the host's (systemd ``Nice=``, docs/howto/deploy-workers.md); ``--json``
reports the nice value it runs at.
"""

from __future__ import annotations

import argparse
import os
import signal
import threading

from streamosr.cli import add_command, add_common, emit_json
from streamosr.io.zenoh.config import (
    DEFAULT_WORKER_ENDPOINT,
    add_zenoh_options,
    open_session,
    session_kwargs,
)

__all__ = ["add_parser"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "router",
                    "run a zenoh router (loopback by default) for robots, workers and monitors", __doc__)
    p.add_argument("--duration-s", type=float, default=0.0, help="exit after this long (0: until Ctrl-C)")
    add_zenoh_options(p, listen=[DEFAULT_WORKER_ENDPOINT])
    add_common(p)
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    # deferred: the CLI imports every command module to build its parser
    from streamosr.io.zenoh.config import listening_locators

    nice = os.getpriority(os.PRIO_PROCESS, 0)  # the host's setting (systemd Nice=): zenoh's threads inherit it
    kw = session_kwargs(args)
    if kw["mode"] is None:
        kw["mode"] = "router"
    session = open_session(kw.pop("config_file"), adminspace=True, **kw)
    stop = threading.Event()
    got: list[int] = []

    def on_signal(signum: int, _frame: object) -> None:
        got.append(signum)
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    try:
        locators = listening_locators(session)
        info = {"zid": str(session.info.zid()), "mode": kw["mode"], "locators": locators, "nice": nice}
        if args.json:
            emit_json(info)
        else:
            print(f"zenoh router {info['zid']} listening on {', '.join(locators)}", flush=True)
        import sys

        sys.stdout.flush()
        stop.wait(args.duration_s or None)
    finally:
        # a link that does not close cleanly must not keep the router from exiting
        closer = threading.Thread(target=session.close, daemon=True)
        closer.start()
        closer.join(5.0)
    if got:
        # deferred: the CLI imports every command module to build its parser
        from streamosr.errors import Interrupted

        raise Interrupted(got[0], "; the router stopped (it writes nothing)", json_emitted=args.json)
    return 0
