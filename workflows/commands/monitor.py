"""``streamosr monitor``: a terminal dashboard of live robots and their pipelines.

Subscribes to what workers publish (``streamosr/<robot>/out/**``: trial ends,
running estimates, decisions, recognition metrics, the worker's per-robot
counters) and to the liveliness tokens of robots and pipelines. It never
subscribes to the robots' 1 kHz inputs, so a slow terminal cannot slow a
robot down. Per robot it shows: whether the robot and a pipeline are alive,
the current trial and primitive, the latest estimates,
online ARI and accuracies (from the recogniser's metrics), input message
rate, sequence gaps and missing messages, the last decisions (rejected
explorations with their reason) and how many explorations were decided and
rejected. When its output is not a terminal (a pipe, a file), it prints one
line per decision or rejection instead of the table.

    streamosr monitor                      # until Ctrl-C
    streamosr monitor --duration-s 5 --json  # one snapshot, machine-readable
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from typing import Any

from streamosr.cli import add_command, add_common, emit_json
from streamosr.errors import Interrupted
from streamosr.io.zenoh.config import (
    AUTO,
    add_zenoh_options,
    describe_endpoints,
    session_kwargs,
)
from streamosr.io.zenoh.streams import KEY_ROOT, check_robot_expr

__all__ = ["MonitorState", "add_parser"]


class MonitorState:
    """What the dashboard knows, fed one zenoh sample at a time (thread-safe).

    >>> m = MonitorState()
    >>> m.on_output("streamosr/arm-1/out/decisions", b'{"label": "cup", "known": true, "true_label": "cup"}')
    >>> m.on_output("streamosr/arm-1/out/estimate/tap", b'{"trial_id": "s/cup/tap/0", "primitive": "tap", "estimate": {"restitution": 0.4}}')
    >>> r = m.to_json()["arm-1"]
    >>> r["decision"]["label"], r["trial"], r["primitive"], r["estimates"]["restitution"]
    ('cup', 's/cup/tap/0', 'tap', 0.4)
    >>> m.on_output("streamosr/arm-1/out/decisions", b"not json")
    >>> m.to_json()["arm-1"]["malformed"]
    1
    >>> m.on_output("streamosr/arm-1/out/recognition/rejected", b'{"index": 1, "object": "mug", "reason": "indent: unconverged"}')
    >>> r = m.to_json()["arm-1"]
    >>> r["decision"]["rejected"], r["rejected"], r["history"]
    (True, 1, ['known: cup (score ?)', 'rejected: indent: unconverged (mug)'])
    """

    def __init__(self, root: str = KEY_ROOT):
        self.root = root
        self._lock = threading.Lock()
        self.robots: dict[str, dict[str, Any]] = {}
        self.events: list[str] = []

    def _robot(self, robot: str) -> dict[str, Any]:
        r = self.robots.get(robot)
        if r is None:
            r = self.robots[robot] = {
                "robot_alive": None, "pipelines": set(), "trial": "", "primitive": "", "estimates": {},
                "decision": None, "decisions": 0, "rejected": 0, "history": [], "metrics": {}, "trials": 0,
                "invalid_trials": 0,
                "rate_hz": 0.0, "messages": 0, "gaps": 0, "missing": 0, "malformed": 0, "worker": "",
                "_rate": None, "last_update": 0.0,
            }
        return r

    def on_output(self, key: str, payload: bytes) -> None:
        """One sample of ``<root>/<robot>/out/<topic>``."""
        parts = key.split("/")
        if len(parts) < 4 or parts[2] != "out":
            return
        robot, topic = parts[1], "/".join(parts[3:])
        with self._lock:
            r = self._robot(robot)
            r["last_update"] = time.time()
            try:
                doc = json.loads(payload)
            except ValueError:
                r["malformed"] += 1
                return
            if not isinstance(doc, dict):
                r["malformed"] += 1
                return
            if topic.startswith("estimate"):
                r["trial"] = doc.get("trial_id", r["trial"])
                r["primitive"] = doc.get("primitive", r["primitive"])
                est = doc.get("estimate")
                if isinstance(est, dict):
                    r["estimates"].update(est)
            elif topic == "decisions":
                r["decision"] = doc
                r["decisions"] += 1
                self._said(robot, r, decision_text(doc))
            elif topic == "recognition/rejected":
                r["decision"] = {**doc, "rejected": True}
                r["rejected"] += 1
                self._said(robot, r, decision_text(r["decision"]))
            elif topic.startswith("metrics"):
                r["metrics"].update({k: v for k, v in doc.items() if isinstance(v, (int, float, str))})
            elif topic == "trial/end":
                r["trials"] += 1
                r["trial"] = doc.get("trial_id", r["trial"])
                r["primitive"] = doc.get("primitive", r["primitive"])
                if doc.get("valid") is False:
                    r["invalid_trials"] += 1
            elif topic == "worker":
                src = doc.get("source") or {}
                r["worker"] = doc.get("worker", "")
                n = src.get("messages") or 0
                t = doc.get("t_ns") or time.time_ns()
                prev = r["_rate"]
                if prev is not None and t > prev[1] and n >= prev[0]:
                    r["rate_hz"] = (n - prev[0]) / ((t - prev[1]) / 1e9)
                r["_rate"] = (n, t)
                r["messages"] = n
                r["gaps"] = src.get("gaps") or 0
                r["missing"] = src.get("missing") or 0
            elif topic.startswith("streamosr/gap"):
                r["gaps_seen"] = r.get("gaps_seen", 0) + 1

    def _said(self, robot: str, r: dict[str, Any], text: str) -> None:
        r["history"] = (r["history"] + [text])[-HISTORY:]
        self.events.append(f"{robot}: exploration {r['decisions'] + r['rejected']} {text}")

    def take_events(self) -> list[str]:
        """The decisions and rejections seen since the last call, one line each (for a log)."""
        with self._lock:
            out, self.events = self.events, []
        return out

    def on_token(self, key: str, alive: bool) -> None:
        """A liveliness change of ``<root>/<robot>/robot`` or ``<root>/<robot>/pipeline/<id>``."""
        parts = key.split("/")
        if len(parts) < 3 or parts[1] == "_workers":
            return
        with self._lock:
            r = self._robot(parts[1])
            if parts[2] == "robot":
                r["robot_alive"] = alive
            elif parts[2] == "pipeline" and len(parts) >= 4:
                (r["pipelines"].add if alive else r["pipelines"].discard)(parts[3])

    def to_json(self) -> dict[str, dict[str, Any]]:
        with self._lock:
            out = {}
            for robot, r in sorted(self.robots.items()):
                d = {k: v for k, v in r.items() if not k.startswith("_")}
                d["pipelines"] = sorted(r["pipelines"])
                d["history"] = list(r["history"])
                d["estimates"] = dict(r["estimates"])
                d["metrics"] = dict(r["metrics"])
                out[robot] = d
            return out

    def table(self) -> Any:
        """The dashboard as a rich table."""
        from rich.table import Table

        t = Table(title=f"streamosr live — {time.strftime('%H:%M:%S')}", expand=True)
        for col in ("robot", "alive", "trial / primitive", "estimates", "last decisions", "ARI / accuracy",
                    "msg/s", "gaps (missing)", "trials (invalid)", "explorations (rejected)"):
            t.add_column(col, overflow="fold")
        for robot, r in self.to_json().items():
            alive = {True: "[green]robot[/]", False: "[red]gone[/]", None: "?"}[r["robot_alive"]]
            alive += " " + ("[green]pipeline[/]" if r["pipelines"] else "[yellow]no pipeline[/]")
            est = ", ".join(f"{k}={_fmt(v)}" for k, v in r["estimates"].items())
            decision = "\n".join(rich_escape(h) for h in r["history"][-SHOWN:])
            dec = r["decision"] or {}
            if dec.get("true_label") and not dec.get("rejected"):
                decision += " [green]✓[/]" if dec.get("label") == dec.get("true_label") else \
                    f" [red]✗ ({rich_escape(str(dec['true_label']))})[/]"
            met = r["metrics"]
            keys = [k for k in met if any(s in k.lower() for s in ("ari", "acc"))]
            metrics = ", ".join(f"{k}={_fmt(met[k])}" for k in keys[:4])
            gaps = f"{r['gaps']} ({r['missing']})"
            if r["gaps"]:
                gaps = f"[red]{gaps}[/]"
            rejected = f"[yellow]{r['rejected']}[/]" if r["rejected"] else "0"
            t.add_row(robot, alive, f"{r['trial']}\n{r['primitive']}", est, decision, metrics,
                      f"{r['rate_hz']:.0f}", gaps, f"{r['trials']} ({r['invalid_trials']})",
                      f"{r['decisions'] + r['rejected']} ({rejected})")
        return t


#: decisions and rejections a robot's row keeps, and how many the table shows
HISTORY, SHOWN = 50, 3


def rich_escape(text: str) -> str:
    from rich.markup import escape

    return escape(text)


def decision_text(doc: dict[str, Any]) -> str:
    """A decision or a rejection in words.

    >>> decision_text({"known": False, "label": "novel-0", "cluster": 0, "score": -6.2})
    'novel: novel-0 (cluster 0, score -6.20)'
    """
    if doc.get("rejected"):
        named = f" ({doc['object']})" if doc.get("object") else ""
        return f"rejected: {doc.get('reason') or 'a feature is missing'}{named}"
    score = doc.get("score")
    sc = f"score {score:.2f}" if isinstance(score, (int, float)) else "score ?"
    if doc.get("known"):
        return f"known: {doc.get('label', '?')} ({sc})"
    return f"novel: {doc.get('label', '?')} (cluster {doc.get('cluster', '?')}, {sc})"


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def watch(session: Any, state: MonitorState, robots: list[str], root: str = KEY_ROOT) -> list[Any]:
    """Declare the monitor's subscribers on ``session``; returns them (undeclare when done)."""
    import zenoh

    subs = []
    for expr in robots:
        subs.append(session.declare_subscriber(
            f"{root}/{expr}/out/**", lambda s: state.on_output(str(s.key_expr), s.payload.to_bytes())))
        for tail in ("robot", "pipeline/*"):
            subs.append(session.liveliness().declare_subscriber(
                f"{root}/{expr}/{tail}",
                lambda s: state.on_token(str(s.key_expr), s.kind == zenoh.SampleKind.PUT), history=True))
    return subs


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "monitor",
                    "terminal dashboard of live robots: trials, estimates, decisions, ARI, rates, gaps", __doc__)
    p.add_argument("--robots", action="append", default=None, metavar="KEYEXPR",
                   help="robots to show, as key expressions (default '*')")
    p.add_argument("--duration-s", type=float, default=0.0, help="exit after this long (0: until Ctrl-C)")
    p.add_argument("--refresh-hz", type=float, default=4.0, help="screen refreshes per second")
    add_zenoh_options(p, listen=[AUTO])
    add_common(p)
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    # deferred: the CLI imports every command module to build its parser
    from streamosr.io.zenoh.config import open_session

    robots = [check_robot_expr(r) for r in (args.robots or ["*"])]
    kw = session_kwargs(args)
    session = open_session(kw.pop("config_file"), **kw)
    state = MonitorState()
    subs = watch(session, state, robots)
    end = time.monotonic() + args.duration_s if args.duration_s else None
    stopped = 0
    log = not args.json and not sys.stdout.isatty()
    try:
        if args.json:
            while end is None or time.monotonic() < end:
                time.sleep(0.05)
        elif log:  # not a terminal: one line per decision or rejection, as they come
            print(f"streamosr monitor: watching robots {', '.join(map(repr, robots))} "
                  f"({describe_endpoints(kw, args.zenoh_auto)})", flush=True)
            while end is None or time.monotonic() < end:
                time.sleep(0.1)
                for line in state.take_events():
                    print(line, flush=True)
        else:
            from rich.live import Live

            with Live(state.table(), refresh_per_second=args.refresh_hz, screen=False) as live:
                while end is None or time.monotonic() < end:
                    time.sleep(1 / max(args.refresh_hz, 0.1))
                    live.update(state.table())
    except (KeyboardInterrupt, Interrupted) as exc:
        stopped = exc.signum if isinstance(exc, Interrupted) else 2
    finally:
        for s in subs:
            try:
                s.undeclare()
            except Exception:
                pass
        session.close()
        if log:
            for line in state.take_events():
                print(line, flush=True)
    if args.json:
        emit_json(state.to_json())
    if stopped:
        raise Interrupted(stopped, "; the monitor stopped (it writes nothing)", json_emitted=args.json)
    return 0
