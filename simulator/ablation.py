"""Which real-world effect costs the indentation estimator what: switch one effect off at a time.

For a few explorations of chosen objects, the indentation is simulated with
the full world and with one effect removed (the Maxwell relaxation, the
Hunt-Crossley exponent (set to 1, with its force-dependent damping kept),
the fingertip pad (made 10 times stiffer), the motors' gain error and ripple, the force
sensor's gain error), estimated with the paper's estimator as the pipeline
runs it (:class:`~streamosr_haptics.operators.estimators.IndentEstimator`, steady state = mean
of the last 2 s), and scored against the truth of that same world
(:func:`streamosr_haptics.simulator.primitives.indent_truth`). The estimators are not changed.

``python -m streamosr_haptics.simulator.ablation [--objects plush_toy,sponge] [--explorations 4] [--json]``
prints the median relative errors of stiffness and viscosity per object and
world (``docs/ESTIMATOR_ACCURACY.md`` quotes it).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from typing import Any

import numpy as np

from streamosr_haptics.operators.estimators import IndentEstimator
from streamosr_haptics.simulator import primitives
from streamosr_haptics.simulator.objects import Spot, sample_spot, spot_rng
from streamosr_haptics.simulator.robot import ATI, HMAN, ForceSensor, Robot

__all__ = ["WORLDS", "indent_errors"]


def _full(spot: Spot, robot: Robot, sensor: ForceSensor) -> tuple[Spot, Robot, ForceSensor]:
    return spot, robot, sensor


#: each world: (spot, robot, sensor) -> the same with one effect removed
WORLDS = {
    "full": _full,
    "no relaxation": lambda s, r, f: (dataclasses.replace(s, relax_stiffness=0.0), r, f),
    "linear elastic (n = 1)": lambda s, r, f: (dataclasses.replace(s, exponent=1.0), r, f),
    "10x stiffer pad": lambda s, r, f: (s, dataclasses.replace(r, pad_stiffness=4e5, pad_damping=40.0), f),
    "ideal motors": lambda s, r, f: (dataclasses.replace(s, motor_gain=(1.0, 1.0, 1.0)),
                                     dataclasses.replace(r, motor_ripple=0.0), f),
    "ideal sensor gain": lambda s, r, f: (s, r, dataclasses.replace(f, gain_error=0.0, gain_temp=0.0)),
}


def _estimate(tr: dict[str, Any]) -> tuple[float, float]:
    n = tr["force_n"].size
    t_ns = np.arange(1, n + 1, dtype=np.int64) * 1_000_000
    out = IndentEstimator().update(t_ns, tr["force_n"], tr["force_t"], tr["pos_n"], tr["pos_t"])
    last = slice(n - 2000, n)
    return float(np.nanmean(out.values["stiffness"][last])), float(np.nanmean(out.values["viscosity"][last]))


def indent_errors(obj: str, explorations: int = 4, seed: int = 0) -> dict[str, dict[str, float]]:
    """Median relative errors ``{world: {"stiffness": .., "viscosity": ..}}`` of ``obj``."""
    res: dict[str, dict[str, list[float]]] = {w: {"stiffness": [], "viscosity": []} for w in WORLDS}
    for rep in range(explorations):
        base = sample_spot(obj, rep, seed=seed)
        for name, change in WORLDS.items():
            spot, robot, sensor = change(base, HMAN, ATI)
            rng = spot_rng(seed, spot.obj_index, rep, 2)
            tr = primitives.indent(spot, rng, robot=robot, sensor=sensor)
            k_true, b_true = primitives.indent_truth(tr, robot)
            k, b = _estimate(tr)
            res[name]["stiffness"].append(abs(k / k_true - 1.0))
            res[name]["viscosity"].append(abs(b / b_true - 1.0))
    return {w: {k: float(np.median(v)) for k, v in d.items()} for w, d in res.items()}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m streamosr_haptics.simulator.ablation", description=__doc__)
    p.add_argument("--objects", default="plush_toy,scouring_pad,sponge,stress_ball,rolled_towel,glass_jar")
    p.add_argument("--explorations", type=int, default=4)
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    out = {o: indent_errors(o, a.explorations) for o in a.objects.split(",")}
    if a.json:
        print(json.dumps(out, indent=1))
        return 0
    print("| object | " + " | ".join(WORLDS) + " |")
    print("|---|" + "---|" * len(WORLDS))
    for o, d in out.items():
        print(f"| {o} | " + " | ".join(f"{100 * d[w]['stiffness']:.1f} / {100 * d[w]['viscosity']:.1f}"
                                         for w in WORLDS) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
