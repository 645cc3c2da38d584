"""``streamosr label FILE``: name a novel cluster, so that the recogniser knows the object.

FILE is one of

- a **state file** (``.npz``: a ``streamosr run --checkpoint`` file, or a live worker's
  ``--state-dir/<robot>.npz``). Without ``--cluster`` the live clusters are listed
  (id, samples, their stream indices) with the known classes, past promotions and
  the recogniser's method (the state's; ``--method`` another is refused).
  ``--cluster C --name NAME`` promotes cluster C to known class NAME
  (``docs/RECOGNISER.md``, "Promotion"; the paper's method: the gate's and
  classifier's class statistics gain the class, tau_nov is re-derived, the
  clusterer's regression is refitted and cluster C leaves the clusterer; the
  Bayesian one: the cluster's posterior becomes the class). ``--auto N`` instead promotes
  every cluster that the automatic rule accepts (>= N samples, no wider than the
  widest known class times ``--max-spread``), as ``auto-<id>``. The new state is
  written to ``--out`` (default: FILE itself, replaced atomically); resuming from
  it (``streamosr run --resume``, the live worker) continues with the class known.
  Nothing else in the state changes: the same state and the same command always
  give the same new state.
- a **results MCAP** (``streamosr replay --out``, ``streamosr live --out``): read
  only. The novel clusters are listed from its ``/decisions`` (id, samples, their
  majority true label when the rows had one, first and last stream index) with the
  ``/recognition/promoted`` events; promoting needs the recogniser's state, so
  ``--cluster`` on a results file is refused.

A live worker takes the same command on zenoh: a JSON ``{"cluster": C, "name": NAME}``
put on ``streamosr/<robot>/cmd/label`` is applied to that robot's pipeline before
its next batch; the outcome comes back on ``streamosr/<robot>/out/recognition/promoted``
(or ``.../out/recognition/label-rejected`` with the reason).
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import sys
from collections import Counter
from pathlib import Path
from typing import Any

from streamosr.cli import add_command, add_common, emit_json
from streamosr.errors import DataError, UserError
from streamosr.io.file_kind import sniff
from streamosr_haptics.workflows.live.spec import add_method_option

__all__ = ["LiveLabels", "add_parser", "clusters_in_results", "label_state"]

REJECTED_TOPIC = "/recognition/label-rejected"


def _steps(state: dict[str, Any], path: str, method: str | None = None) -> dict[str, Any]:
    """Operators of the recogniser in ``state`` (by the shape of their state), restored: its one
    ``open-set-recogniser`` step (its method from the state; ``method``, if given, must be it),
    else the paper's three steps."""
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.operators.recognition.operators import (
        NBClassifierOperator,
        NoveltyGateOperator,
        OnlineClustererOperator,
    )
    from streamosr_haptics.operators.recognition.recogniser_op import (
        OpenSetRecogniserOperator,
        state_method,
    )

    steps = state.get("steps") if isinstance(state, dict) else None
    if not isinstance(steps, dict):
        raise DataError(f"{path}: not a pipeline state file (no 'steps'; expected what "
                        "`streamosr run --checkpoint` or a live worker's --state-dir writes)")
    one = [n for n, s in steps.items() if isinstance(s, dict) and "classes" in s and "rows" in s]
    if len(one) > 1 or (one and not steps[one[0]].get("fitted")):
        raise DataError(f"{path}: expected one fitted recogniser step; found {len(one)} "
                        f"({', '.join(one)}{'' if len(one) > 1 else ', not fitted'}); a recogniser is "
                        "fitted at its first decided row")
    if one:
        saved = state_method(steps[one[0]])
        if method is not None and method != saved:
            raise UserError(f"--method {method}: {path} holds a recogniser of method {saved!r} "
                            f"(step {one[0]!r}); promote it with --method {saved} or without --method")
        op = OpenSetRecogniserOperator.build(one[0], {"method": saved})
        op.restore(steps[one[0]])
        return {one[0]: op}
    if method not in (None, "paper"):
        raise UserError(f"--method {method}: {path} holds the paper's three recogniser steps (method 'paper')")
    kinds = {"gate": (NoveltyGateOperator, "gate"), "clf": (NBClassifierOperator, "classifier"),
             "clusterer": (OnlineClustererOperator, "clusterer")}
    found: dict[str, Any] = {}
    for key, (cls, what) in kinds.items():
        names = [n for n, s in steps.items() if isinstance(s, dict) and key in s]
        if len(names) != 1:
            raise DataError(f"{path}: expected one fitted recogniser step (open-set-recogniser) or one "
                            f"fitted {what} step ({cls.name}); found {len(names)} (steps: "
                            f"{', '.join(steps) or 'none'}); a recogniser is fitted at its first decided row")
        op = cls()
        op.restore(steps[names[0]])
        found[names[0]] = op
    return found


def label_state(state: dict[str, Any], *, cluster: int | None = None, name: str | None = None,
                auto: int = 0, max_spread: float = 1.0, path: str = "<state>", method: str | None = None
                ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Promote in a pipeline state tree; returns the new tree and the promotion events.

    ``method`` (``--method``), if given, must be the method of the state's recogniser."""
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.operators.recogniser.promotion import (
        PROMOTED_TOPIC,
        AutoPromotion,
        LabelCommand,
    )
    from streamosr_haptics.operators.recognition.labels import apply_label

    ops = _steps(state, path, method)
    if auto:
        rule = AutoPromotion(min_samples=auto, max_spread=max_spread)
        one = next((op for op in ops.values() if hasattr(op, "promotion_candidates")), None)
        if one is not None:
            ids = one.promotion_candidates(auto, max_spread)
        else:
            ids = rule.candidates(next(op for op in ops.values() if hasattr(op, "cluster_members"))._cl)
        cmds = [LabelCommand(c, f"{rule.prefix}{c}") for c in ids]
    else:
        try:
            cmds = [LabelCommand.from_json({"cluster": cluster, "name": name})]
        except ValueError as exc:
            raise UserError(f"--cluster/--name: {exc}") from None
    events = []
    for cmd in cmds:
        try:
            out = apply_label(ops, cmd)
        except (ValueError, DataError) as exc:
            raise UserError(f"{path}: {exc}") from None
        events += [m.payload for m in out if m.topic == PROMOTED_TOPIC]
    new = dict(state)
    new["steps"] = {**state["steps"], **{n: op.snapshot() for n, op in ops.items()}}
    return new, events


def _list_state(state: dict[str, Any], path: str, method: str | None = None) -> dict[str, Any]:
    ops = _steps(state, path, method)
    one = next((op for op in ops.values() if hasattr(op, "known_classes")), None)
    if one is not None:
        st = one.stats()
        return {"file": path, "kind": "state", "method": st["method"], "known_classes": one.known_classes(),
                "tau_nov": st["tau_nov"], "promoted": [{"cluster": c, "name": n} for c, n in one.promoted()],
                "clusters": one.clusters()}
    gate = next(op for op in ops.values() if hasattr(op, "_gate"))
    clu = next(op for op in ops.values() if hasattr(op, "cluster_members"))
    return {"file": path, "kind": "state", "method": "paper", "known_classes": gate._gate.classes_.tolist(),
            "tau_nov": gate._gate.tau_nov_,
            "promoted": [{"cluster": c, "name": n} for c, n in clu._cl.promoted_],
            "clusters": clu.clusters()}


def clusters_in_results(path: str) -> dict[str, Any]:
    """The novel clusters of a results MCAP's ``/decisions`` and its promotion events."""
    from mcap.reader import make_reader

    members: dict[int, list[tuple[int, str]]] = {}
    promoted = []
    try:
        with open(path, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages(
                    topics=["/decisions", "/recognition/promoted"]):
                d = json.loads(message.data)
                if channel.topic == "/recognition/promoted":
                    promoted.append(d)
                elif not d.get("known") and int(d.get("cluster", -1)) >= 0:
                    members.setdefault(int(d["cluster"]), []).append(
                        (int(d["index"]), str(d.get("true_label") or "")))
    except OSError as exc:
        raise UserError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except Exception as exc:
        raise DataError(f"{path}: not a readable results MCAP ({type(exc).__name__}: {exc})") from None
    clusters = []
    for c, rows in sorted(members.items()):
        truth = Counter(t for _, t in rows if t)
        top = truth.most_common(1)[0] if truth else ("", 0)
        clusters.append({"cluster": c, "n": len(rows), "first_index": rows[0][0],
                         "last_index": rows[-1][0], "majority_true_label": top[0],
                         "majority_share": top[1] / len(rows) if truth else None})
    return {"file": path, "kind": "results", "clusters": clusters, "promoted": promoted}


def _format(listing: dict[str, Any]) -> str:
    n = len(listing["clusters"])
    what = f"{listing['kind']}, method {listing['method']}" if listing.get("method") else listing["kind"]
    lines = [f"{listing['file']} ({what}): {n} live cluster{'' if n == 1 else 's'}"]
    if listing["kind"] == "state":
        lines.append(f"known classes ({len(listing['known_classes'])}): "
                     + ", ".join(listing["known_classes"]) + f"; tau_nov {listing['tau_nov']:.3f}")
    for c in listing["clusters"]:
        extra = (f", mostly {c['majority_true_label']} ({100 * c['majority_share']:.0f} %)"
                 if c.get("majority_true_label") else "")
        where = (f"indices {c['indices'][:8]}{' ...' if len(c['indices']) > 8 else ''}"
                 if "indices" in c else f"indices {c['first_index']}..{c['last_index']}")
        lines.append(f"  cluster {c['cluster']}: {c['n']} sample{'' if c['n'] == 1 else 's'}, {where}{extra}")
    for p in listing["promoted"]:
        lines.append(f"  promoted: cluster {p['cluster']} -> {p['name']}")
    return "\n".join(lines)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "label", "list novel clusters; promote one to a known class", __doc__)
    p.add_argument("file", metavar="FILE", help="state file (.npz) or results MCAP (.mcap)")
    p.add_argument("--cluster", type=int, help="the cluster to promote (an id from the listing)")
    p.add_argument("--name", help="its class name (a known name merges into that class)")
    p.add_argument("--auto", type=int, default=0, metavar="N",
                   help="promote every cluster the automatic rule accepts (>= N samples)")
    p.add_argument("--max-spread", type=float, default=1.0,
                   help="automatic rule: spread limit relative to the widest known class (1.0)")
    p.add_argument("--out", metavar="STATE.npz", help="write the new state here (default: FILE)")

    add_method_option(p, "the method of the state's recogniser (default: the state's; another is refused)")
    add_common(p)
    p.set_defaults(func=_cmd)


def _cmd(args: argparse.Namespace) -> int:
    # deferred: the CLI imports every command module to build its parser
    from streamosr.state import load_state, save_state
    from streamosr_haptics.workflows.live.spec import check_method

    method = check_method(args.method)
    path = args.file
    if not Path(path).is_file():
        raise UserError(f"{path}: no such file")
    act = args.cluster is not None or args.name is not None or args.auto
    if args.cluster is not None and args.auto:
        raise UserError("give either --cluster/--name or --auto, not both")
    if (args.cluster is None) != (args.name is None) and not args.auto:
        raise UserError("--cluster and --name go together (the cluster and its class name)")
    if path.endswith(".mcap") or sniff(path) == "mcap":  # a results file, whatever its name (.partial)
        if act:
            raise UserError(f"{path} is a results MCAP: it holds the decisions, not the "
                            "recogniser's state; promote in a state file (a live worker's "
                            "--state-dir/<robot>.npz or `streamosr run --checkpoint`)")
        listing = clusters_in_results(path)
        emit_json(listing) if args.json else print(_format(listing))
        return 0
    state = load_state(path)
    if not act:
        listing = _list_state(state, path, method)
        emit_json(listing) if args.json else print(_format(listing))
        return 0
    new, events = label_state(state, cluster=args.cluster, name=args.name, auto=args.auto,
                              max_spread=args.max_spread, path=path, method=method)
    out = Path(args.out or path)
    tmp = out.with_name(out.name + ".tmp.npz")
    save_state(tmp, new)
    os.replace(tmp, out)
    if args.json:
        emit_json({"state": str(out), "promotions": events})
    else:
        for e in events:
            print(f"cluster {e['cluster']} -> {e['name']} ({e['n']} samples, "
                  f"{'new class' if e['new_class'] else 'merged into a known class'}); tau_nov "
                  f"{e['tau_nov_before']:.3f} -> {e['tau_nov_after']:.3f}")
        if not events:
            print("no cluster met the automatic rule", file=sys.stderr)
        print(f"wrote {out}", file=sys.stderr)
    return 0


class LiveLabels:
    """The live worker's label command topic: ``<root>/<robots>/cmd/label`` (JSON commands).

    Commands are queued by the zenoh callback and applied by :meth:`apply` from the
    thread that drives the robot's pipeline, between two batches (so a command takes
    effect at one well-defined stream position). The outcome is passed on as the
    recogniser step's output (the gate's, with the paper's three steps), so the pipeline's sinks
    publish or record it.
    """

    def __init__(self, session: Any, robots: list[str], root: str) -> None:
        # deferred: the CLI imports every command module to build its parser
        from streamosr.io.zenoh.keys import command_key

        self._pending: dict[str, queue.SimpleQueue] = {}
        self.received = 0
        self.rejected: list[str] = []
        self._subs = [session.declare_subscriber(command_key(r, "label", root), self._on_sample)
                      for r in robots]
        self._root = root

    def _on_sample(self, sample: Any) -> None:  # zenoh thread
        robot = str(sample.key_expr)[len(self._root) + 1:].partition("/")[0]
        self._pending.setdefault(robot, queue.SimpleQueue()).put(sample.payload.to_bytes())
        self.received += 1

    def apply(self, robot: str, runner: Any) -> int:
        """Apply ``robot``'s pending commands to its pipeline; returns how many were taken."""
        q = self._pending.get(robot)
        if q is None or q.empty():
            return 0
        # deferred: the CLI imports every command module to build its parser
        from streamosr.message import Message
        from streamosr_haptics.operators.recogniser.promotion import LabelCommand
        from streamosr_haptics.operators.recognition.labels import apply_label, label_step

        n = 0
        while not q.empty():
            raw = q.get_nowait()
            n += 1
            ops = runner.p.operators
            try:
                step = label_step(ops)
            except ValueError as exc:  # a worker running the estimators only
                self.rejected.append(f"{robot}: {exc}")
                continue
            try:
                cmd = LabelCommand.from_json(json.loads(raw))
                out = [m for m in apply_label(ops, cmd) if m.topic != "/recognition/label"]
            except Exception as exc:  # a bad command is answered, never fatal
                reason = f"{type(exc).__name__}: {exc}"
                self.rejected.append(f"{robot}: {reason}")
                out = [Message(REJECTED_TOPIC, 0, {"command": raw.decode("utf-8", "replace"),
                                                   "reason": reason})]
            runner.emit_from(step, out)  # the recogniser's consumers ignore these topics; sinks keep them
        return n

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:
                pass
        self._subs = []
