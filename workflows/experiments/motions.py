"""Which motions the estimators need: one motion setting varied at a time, on the simulator.

A robot's taps, indentations and slides must last long enough, press deep enough and move fast
enough for the estimators to converge. For each setting of :data:`GRID` (the others at the
simulated HMan robot's values, ``simulator/robot.py``) a session of every catalogue object is
simulated with that robot, written as a recording, and read by ``streamosr estimate`` (the
pipeline a user runs). Per setting: the share of explorations whose primitive gave a valid
estimate (no reason naming the primitive), the median error of its properties against the
world's truth, and the median impact speed of the taps (measured in the noise-free motion).

``python -m streamosr_haptics.workflows.experiments.motions [--objects N] [--trials N] [--out FILE.md]``
writes the tables (``docs/results/motions.md``; ``docs/TUTORIAL.md`` draws the recommended
ranges from it). ``--only indent_s`` measures one setting.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from streamosr_haptics.simulator.robot import HMAN, Robot
from streamosr_haptics.simulator.session import session_id, session_plan, simulate_trial
from streamosr_haptics.simulator.writer import RecordingWriter, trial_messages
from streamosr_haptics.workflows.commands.estimate import estimate
from streamosr_haptics.workflows.outcome import write_text

__all__ = ["GRID", "Setting", "measure", "to_markdown"]


@dataclasses.dataclass(frozen=True)
class Setting:
    """One motion setting: the robot field, what it is, its unit, the values tried (in that unit)."""

    field: str
    primitive: str
    title: str
    unit: str
    scale: float  # robot field = value * scale
    values: tuple[float, ...]

    def robot(self, value: float) -> Robot:
        change = {self.field: value * self.scale}
        if self.field == "indent_amp":  # r = amp sin(wt) + amp: the depth swings from 0 to 2 amp
            change["indent_offset"] = value * self.scale
        return dataclasses.replace(HMAN, **change)

    def nominal(self) -> float:
        return float(getattr(HMAN, self.field)) / self.scale


#: the settings measured, each around the simulated robot's own value
GRID: tuple[Setting, ...] = (
    Setting("tap_push_s", "tap", "tap: push before coasting into the object", "s", 1.0, (0.1, 0.25, 0.5, 1.0)),
    Setting("indent_s", "indent", "indentation: duration", "s", 1.0, (4, 6, 8, 12, 16, 20)),
    Setting("indent_amp", "indent", "indentation: amplitude a of the set point r = a sin(wt) + a of the "
            "impedance controller", "mm", 1e-3, (2.5, 5, 10, 15)),
    Setting("indent_omega", "indent", "indentation: pressing frequency", "rad/s", 1.0, (2, 4, 8, 16)),
    Setting("slide_move_s", "slide", "slide: duration", "s", 1.0, (1, 2, 3, 5)),
    Setting("slide_speed", "slide", "slide: speed", "mm/s", 1e-3, (10, 20, 40, 80)),
    Setting("slide_force_n", "slide", "slide: normal force", "N", 1.0, (1, 2, 4, 8)),
)

_PROPS = {"tap": ("restitution",), "indent": ("stiffness", "viscosity"), "slide": ("friction",)}
_RELATIVE = {"stiffness", "viscosity"}


def _record(path: str, robot: Robot, objects: int, trials: int, seed: int) -> list[float]:
    """Simulate the session with ``robot`` into ``path``; returns the taps' impact speeds (m/s)."""
    speeds = []
    with open(path, "wb") as f, RecordingWriter(f, session=session_id(seed)) as w:
        for p in session_plan(objects, trials, seed, robot=robot):
            tr = simulate_trial(p.obj_index, p.primitive, p.repetition, seed=seed, t0_ns=p.start_ns, robot=robot)
            if p.primitive == "tap":
                speeds.append(float(tr.get("v_in", np.nan)))
            w.write_messages(trial_messages(p, tr), p.n_samples)
    return speeds


def _score(rows: list[dict[str, str]], primitive: str) -> dict[str, Any]:
    ok = [r for r in rows if not any(part.startswith(f"{primitive}:") for part in (r["reason"] or "").split("; "))]
    out: dict[str, Any] = {"explorations": len(rows), "valid": len(ok) / len(rows) if rows else float("nan")}
    for prop in _PROPS[primitive]:
        err = []
        for r in ok:
            est, true = float(r[prop]), float(r[f"true_{prop}"])
            err.append(abs(est / true - 1) if prop in _RELATIVE else abs(est - true))
        out[prop] = float(np.median(err)) if err else float("nan")
    return out


def measure(setting: Setting, value: float, *, objects: int = 20, trials: int = 2, seed: int = 0) -> dict[str, Any]:
    """The share of valid estimates and the median errors of ``setting`` at ``value``."""
    with tempfile.TemporaryDirectory(prefix="streamosr-motions-") as tmp:
        rec, out = os.path.join(tmp, "rec.mcap"), os.path.join(tmp, "f.csv")
        speeds = _record(rec, setting.robot(value), objects, trials, seed)
        estimate([rec], out, quiet=True)
        with open(out, newline="") as f:
            rows = list(csv.DictReader(f))
    res = {"setting": setting.field, "value": value, **_score(rows, setting.primitive)}
    if setting.primitive == "tap":
        hit = [v for v in speeds if v == v]  # a tap that never reaches the object has no impact speed
        res["impact_speed"] = float(np.median(hit)) if hit else float("nan")
    return res


def _fmt(prop: str, v: float) -> str:
    if v != v:  # nan
        return "–"
    return f"{100 * v:.1f} %" if prop in _RELATIVE else f"{v:.3f}"


def to_markdown(results: list[dict[str, Any]], *, objects: int, trials: int, seed: int, seconds: float) -> str:
    """The measured tables, one per setting."""
    lines = ["## Motions the estimators need (measured on the simulator)", "",
             f"Generated by `python -m streamosr_haptics.workflows.experiments.motions --objects {objects} --trials {trials} "
             f"--seed {seed}` ({seconds:.0f} s): every catalogue object of the first {objects}, {trials} "
             "explorations each, per setting; one setting varied at a time, the others at the simulated "
             "robot's values; `streamosr estimate` on the recording. *valid*: the share of explorations whose "
             "primitive gave a valid estimate; errors: median over the valid ones against the world's truth "
             "(relative for stiffness and viscosity, absolute for restitution and friction). The robot's own "
             "value is marked *.", ""]
    for s in GRID:
        mine = [r for r in results if r["setting"] == s.field]
        if not mine:
            continue
        props = _PROPS[s.primitive]
        head = ["value", "valid", *[f"{p} error" for p in props]] + (["impact speed"] if s.primitive == "tap" else [])
        lines += [f"### {s.title} ({s.unit})", "", "| " + " | ".join(head) + " |",
                  "|" + "---|" * len(head)]
        for r in mine:
            mark = " *" if abs(r["value"] - s.nominal()) < 1e-9 else ""
            cells = [f"{r['value']:g}{mark}", f"{100 * r['valid']:.0f} %", *[_fmt(p, r[p]) for p in props]]
            if s.primitive == "tap":
                v = r["impact_speed"]
                cells.append("no impact" if v != v else f"{v * 1000:.0f} mm/s")
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m streamosr_haptics.workflows.experiments.motions", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", type=int, default=20, help="catalogue objects (default 20)")
    ap.add_argument("--trials", type=int, default=2, help="explorations per object and setting (default 2)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", action="append", metavar="FIELD", help="measure only this setting (repeatable)")
    ap.add_argument("--out", metavar="FILE.md", help="write the tables here (default: print them)")
    args = ap.parse_args(argv)
    chosen = [s for s in GRID if not args.only or s.field in args.only]
    if not chosen:
        ap.error(f"--only: expected one of {', '.join(s.field for s in GRID)}")
    t0 = time.perf_counter()
    results = []
    for s in chosen:
        for v in s.values:
            r = measure(s, v, objects=args.objects, trials=args.trials, seed=args.seed)
            print(f"{s.field} = {v:g} {s.unit}: {100 * r['valid']:.0f} % valid", file=sys.stderr, flush=True)
            results.append(r)
    md = to_markdown(results, objects=args.objects, trials=args.trials, seed=args.seed,
                     seconds=time.perf_counter() - t0)
    if args.out:
        write_text(args.out, md + "\n")
    else:
        print(md)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
