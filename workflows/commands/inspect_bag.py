"""``streamosr inspect BAG``: what a bag (ROS 2 or ROS 1) holds and how the robot profile reads it.

The bag's storage, files and topics (type, messages, what each is used for: a robot's
force, position or trials, not used, or not decodable and why), the topics the profile chose for
each robot (force, position, trials or auto trials), then the trials as the
decoder finds them (per object and primitive, invalid ones with the reasons),
through the same pipeline ``estimate`` runs (``streamosr_haptics.workflows.ros2_input.wire_bag``).
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

from streamosr.cli import make_progress
from streamosr.io.rosbag.unfinished import reindex_hint
from streamosr.message import Message
from streamosr.operator import Emit, Sink
from streamosr.pipeline import Pipeline
from streamosr.runner import Runner
from streamosr_haptics.operators.messages import SampleBatch, TrialEnd
from streamosr_haptics.workflows.ros2_input import wire_input

__all__ = ["CollectSink", "format_bag_report", "inspect_bag"]


class CollectSink(Sink):
    """Keep every TrialEnd and count samples per trial (both inspects: recordings and bags)."""

    name = "inspect-collect"

    def setup(self) -> None:
        self.ends: list[TrialEnd] = []
        self.batches = 0

    def process(self, msg: Message, emit: Emit) -> None:
        p = msg.payload
        if isinstance(p, TrialEnd):
            self.ends.append(p)
        elif isinstance(p, SampleBatch):
            self.batches += 1

_STORAGE = {"mcap": "ROS 2, MCAP storage", "sqlite3": "ROS 2, sqlite3 storage", "ros1": "ROS 1 bag"}


def inspect_bag(bags: list[str], *, profile: str | None = None, trials: str | None = None,
                labels: str | None = None, max_gap_ms: float = 1.5, progress: bool = False) -> dict[str, Any]:
    """Replay ``bags`` through source, adapters and decoders; describe what they hold."""
    # deferred: the CLI's parser imports this module; the bag reader (~5 ms) is for the run
    from streamosr.io.rosbag.source import resolve

    # deferred: simulator.session loads numba (~0.14 s); the CLI's parser imports this module
    from streamosr_haptics.simulator.session import PRIMITIVES

    infos = [resolve(b) for b in bags]
    p = Pipeline("inspect-bag")
    p.add("source", "mcap-source", paths=["-"])
    p.add("decode", "sensor-decoder", inputs=["source"], max_gap_ms=max_gap_ms)
    p.add("collect", CollectSink, inputs=["decode"])
    chosen = wire_input(p, list(bags), profile=profile, trials=trials, labels=labels)
    built = p.build()
    built.operators["source"].on_damage = "warn"  # the account is printed whole, the damage with it
    with make_progress("inspect", unit="MB", quiet=not progress) as bar:
        bar.follow(built)
        result = Runner(built, handle_signals=True).run()
    src = built.operators["source"].stats()
    col = built.operators["collect"]
    ends: list[TrialEnd] = list(col.ends)  # type: ignore[attr-defined]
    per: dict[str, dict[str, list[int]]] = defaultdict(lambda: {q: [0, 0] for q in PRIMITIVES})
    invalid = []
    for e in ends:
        cell = per[e.trial.object or "<unlabelled>"][e.trial.primitive]
        cell[0] += 1
        cell[1] += int(e.valid)
        if not e.valid:
            invalid.append({"trial_id": e.trial.trial_id, "reasons": list(e.reasons)})
    decoders = {s: built.operators[s].stats() for s in built.order if s.startswith("decode")}
    adapters = {s: built.operators[s].stats() for s in built.order if s.startswith("adapt")}
    uses: dict[str, list[str]] = defaultdict(list)
    robots = chosen["robots"] if chosen else []
    for rb in robots:
        who = f"{rb['robot']} " if rb["robot"] and len(robots) > 1 else ""
        for role in ("force", "position", "trials"):
            if rb[role] and rb[role] != "auto":
                uses[rb[role]].append(who + role)
    topics = {}
    for info in infos:
        for t, ty in info.topics.items():
            bad = info.undecodable.get(t, "")
            use = ", ".join(uses[t]) if t in uses else (f"not decodable: {bad}" if bad else "not used")
            topics[t] = {"type": ty, "messages": src["per_topic"].get(t, info.counts.get(t, 0)), "use": use}
    report = {
        "kind": "ros1-bag" if infos and infos[0].storage == "ros1" else "ros2-bag",
        "storage": infos[0].storage if infos else "",
        "paths": list(bags),
        "files": [f for i in infos for f in i.files],
        "messages": src["messages"],
        "topics": topics,
        "robots": chosen["robots"] if chosen else [],
        "profile": chosen["profile"] if chosen else "",
        "trials": len(ends),
        "valid_trials": sum(int(e.valid) for e in ends),
        "invalid_trials": sum(1 for e in ends if not e.valid),
        "trials_per_object": {o: {q: {"trials": v[0], "valid": v[1]} for q, v in row.items()}
                              for o, row in sorted(per.items())},
        "invalid": invalid,
        "skipped": {k: v for a in adapters.values() for k, v in a.get("skipped", {}).items()},
        "decoders": decoders,
        "adapters": adapters,
        "source": src,
        "run_error": result.error,
        "damage_report": built.operators["source"].damage_report(),  # type: ignore[attr-defined]
        "unfinished": {f: line for i in infos for f, line in i.unfinished.items()},
    }
    report["ok"] = not src.get("damage") and not result.error
    report.update(stopped=result.stopped, signal=result.signal, messages_read=result.messages_read,
                  last_log_time=result.last_log_time)
    return report


def format_bag_report(r: dict[str, Any]) -> str:
    kind = _STORAGE.get(r.get("storage", ""), "bag")
    lines = [f"bag:        {', '.join(r['paths'])} ({kind}, {len(r['files'])} file{'s' if len(r['files']) != 1 else ''})",
             f"messages:   {r['messages']:,}", "topics:"]
    for t, d in sorted(r["topics"].items()):
        lines.append(f"  {t:<28} {d['messages']:>9,} msgs  {d['type']:<34} {d.get('use', '')}")
    lines.append(f"profile:    {r['profile']}")
    for rb in r["robots"]:
        name = f"robot {rb['robot']!r}: " if rb["robot"] else ""
        lines.append(f"  {name}force {rb['force']}, position {rb['position']}, trials "
                     + ("found from the signals" if rb["trials"] == "auto" else rb["trials"]))
    if r["skipped"]:
        lines.append("not used:   " + ", ".join(f"{k} ({v:,})" for k, v in sorted(r["skipped"].items())))
    lines.append(f"trials:     {r['trials']} ({r['valid_trials']} valid, {r['invalid_trials']} invalid)")
    if r["trials_per_object"]:
        lines.append(f"  {'object':<18} {'tap':>5} {'indent':>9} {'slide':>9}   (valid/trials)")
        for obj, row in r["trials_per_object"].items():
            lines.append(f"  {obj:<18} " + " ".join(
                f"{row[q]['valid']}/{row[q]['trials']}".rjust(w) for q, w in (("tap", 5), ("indent", 9), ("slide", 9))))
    for inv in r["invalid"][:20]:
        lines.append(f"  invalid {inv['trial_id']}: {'; '.join(inv['reasons'])}")
    for u in r.get("source", {}).get("unfinished", []):
        missing = _missing(u.get("storage", r.get("storage", "")), any(_has_metadata(i) for i in r["paths"]))
        lines.append(f"unfinished: {u['path']}: " + _where(u) + ": the recorder did not close it"
                     + (f" ({missing})" if missing else ""))
    if r.get("source", {}).get("unfinished"):
        lines.append("  " + reindex_hint(r["paths"][0], r.get("storage", "mcap")))
    for d in r.get("source", {}).get("damage", []):
        if not any(d.startswith(u["path"] + ": unfinished") for u in r["source"].get("unfinished", [])):
            lines.append(f"damaged:    {d}")
    if r["run_error"]:
        lines.append(f"error:      {r['run_error']}")
    return "\n".join(lines)


def _where(u: dict[str, Any]) -> str:
    """Where an unfinished file ends: its last complete record (MCAP, ROS 1) or row (sqlite3)."""
    last = f" (the last at log time {u['log_time']} ns)" if u["messages"] else ""
    if u.get("storage") == "sqlite3":
        return (f"{u['messages']:,} complete messages read, rows up to id {u.get('row_id', 0):,}{last}; "
                f"{u.get('detail', '')}")
    return f"ends at byte {u['offset']:,} of {u['size']:,} after {u['messages']:,} complete messages{last}"


def _missing(storage: str, metadata: bool) -> str:
    """What a recorder that did not close the file left out (a .db3's account says why already)."""
    what = {"sqlite3": [], "ros1": ["no index records"]}.get(storage, ["no summary or index"])
    return ", ".join(what + ([] if metadata or storage == "ros1" else ["no metadata.yaml"]))


def _has_metadata(path: str) -> bool:
    from pathlib import Path

    p = Path(path)
    return (p / "metadata.yaml").is_file() if p.is_dir() else p.name == "metadata.yaml"

