"""Per-object indentation accuracy of the three methods on the world, beside the ceiling.

The full simulated session of world ``--seed`` (20 objects x 25 explorations, the one
``make demo`` simulates and caches) is estimated once per indentation method (``streamosr
estimate --set indent.method=M``) and each method's per-object median relative error of
stiffness and viscosity against the recording's ground truth is tabulated (valid rows only,
the figures of ``streamosr estimate --accuracy``). The **ceiling** column is what no online
filter of the same samples can beat: the batch least-squares Kelvin-Voigt fit (the truth's own
definition, ``simulator.primitives.indent_truth``) on the *noisy* samples the estimators get
(the quantised position, smoothed by a 41-sample cubic Savitzky-Golay filter, and its derivative;
the measured force; from the same 2 s on), every exploration re-simulated with the session's
noise streams (``simulator.truth.simulate_exploration``). The **Hunt-Crossley fit** columns are
the batch least-squares fit of a Hunt-Crossley law with a Maxwell branch (``n`` and the surface
offset estimated) on the same samples, projected back to the Kelvin-Voigt pair the truth defines
(on the first ``--hc-trials`` explorations of each object): what modelling the contact law
would give. It goes to
``docs/results/indent-methods.json`` and ``.md`` (a generated record: do not edit by hand)::

    STREAMOSR_CACHE=cache .venv/bin/python scripts/indent_methods_accuracy.py
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
METHODS = ("dual", "cascade", "projection")
PROPS = ("stiffness", "viscosity")
HC = ("hc_stiffness", "hc_viscosity")
#: the issue's bar: per-object median relative error
TARGET = {"stiffness": 0.05, "viscosity": 0.15}


def _hunt_crossley_fit(x: np.ndarray, v: np.ndarray, f: np.ndarray, a: int, dt: float, k0: float) -> tuple[float, float]:
    """Batch least squares of ``F = k_h u^n (1 + l x') + k_m z + f0`` on the smoothed samples, with
    ``u = (x - x(0) + delta) / 1 mm`` (``delta`` the unknown surface offset) and ``z`` a Maxwell
    branch of ``tau = 2 s`` (``z' = x' - z / tau``), started from the Kelvin-Voigt fit's stiffness
    ``k0``; returns the Kelvin-Voigt projection ``(k, b)`` of the fitted law over the same samples."""
    from scipy.optimize import least_squares
    from scipy.signal import lfilter

    z = lfilter([dt], [1.0, -(1.0 - dt / 2.0)], v)
    d0 = 1e-3

    def law(th: np.ndarray) -> np.ndarray:
        kh, n, lam, f0, delta, km = th
        u = np.maximum(x - x[0] + delta, 1e-9) / d0
        return kh * u**n * (1.0 + lam * v) + f0 + km * z

    th0 = np.array([k0 * d0, 1.2, 0.0, 0.0, 0.5 / k0, 0.0])
    fit = least_squares(lambda th: (law(th) - f)[a:], th0, method="lm",
                        x_scale=np.array([k0 * d0, 0.1, 0.1, 0.1, 1e-4, 100.0]))
    k, b, _ = np.linalg.lstsq(np.c_[x[a:], v[a:], np.ones(len(x) - a)], law(fit.x)[a:], rcond=None)[0]
    return float(k), float(b)


def _ceiling(objects: int, trials: int, seed: int, hc_trials: int) -> dict[str, dict[str, float]]:
    """Per-object median relative error of the batch fits on the noisy samples (module docstring):
    ``stiffness``, ``viscosity`` of the Kelvin-Voigt fit, ``hc_*`` of the Hunt-Crossley law's
    projection (on the first ``hc_trials`` explorations of each object)."""
    from scipy.signal import savgol_filter

    from streamosr_haptics.simulator.objects import sample_spot, select_objects
    from streamosr_haptics.simulator.primitives import INDENT_FIT_FROM_S
    from streamosr_haptics.simulator.robot import HMAN
    from streamosr_haptics.simulator.truth import simulate_exploration

    errs: dict[str, dict[str, list[float]]] = {}
    a = int(round(INDENT_FIT_FROM_S * HMAN.sample_rate_hz))
    dt = 1.0 / HMAN.sample_rate_hz
    for idx in range(len(select_objects(objects))):
        for rep in range(trials):
            spot = sample_spot(idx, rep, seed=seed)
            trs, truth = simulate_exploration(spot, seed)
            tr = trs["indent"]
            x = savgol_filter(tr["pos_n"], 41, 3)
            v = savgol_filter(tr["pos_n"], 41, 3, deriv=1, delta=dt)
            k, b, _ = np.linalg.lstsq(np.c_[x[a:], v[a:], np.ones(len(x) - a)], tr["force_n"][a:], rcond=None)[0]
            e = errs.setdefault(spot.object, {p: [] for p in (*PROPS, *HC)})
            e["stiffness"].append(abs(k / truth["stiffness"] - 1.0))
            e["viscosity"].append(abs(b / truth["viscosity"] - 1.0))
            if rep < hc_trials:
                kh, bh = _hunt_crossley_fit(x, v, tr["force_n"], a, dt, float(k))
                e["hc_stiffness"].append(abs(kh / truth["stiffness"] - 1.0))
                e["hc_viscosity"].append(abs(bh / truth["viscosity"] - 1.0))
    return {o: {p: float(np.median(v[p])) if v[p] else math.nan for p in (*PROPS, *HC)} for o, v in errs.items()}


def _pct(v: float) -> str:
    return "n/a" if not math.isfinite(v) else f"{100 * v:.2f} %"


def markdown(rec: dict[str, Any]) -> str:
    methods = rec["methods"]
    cols = ([f"{m} {p}" for m in methods for p in PROPS] + [f"ceiling {p}" for p in PROPS]
            + [f"Hunt-Crossley fit {p}" for p in PROPS])
    lines = [
        "# Indentation methods on the world: per-object accuracy",
        "",
        "Generated by `scripts/indent_methods_accuracy.py` (do not edit by hand): the full simulated",
        f"session of world {rec['seed']} ({rec['objects']} objects x {rec['trials']} explorations) estimated "
        "with each indentation method",
        "(`streamosr estimate --set indent.method=M`); per object the median relative error against the",
        "recording's ground truth over the valid rows; the ceiling is the batch least-squares",
        "Kelvin-Voigt fit on the same noisy samples, the Hunt-Crossley fit that law's batch fit (with a",
        f"Maxwell branch) projected to Kelvin-Voigt, on {rec['hc_trials']} explorations per object (the "
        "script's docstring). Target: stiffness within",
        f"{_pct(TARGET['stiffness'])}, viscosity within {_pct(TARGET['viscosity'])}, for every object.",
        "",
        "| object | " + " | ".join(f"{m} valid" for m in methods) + " | " + " | ".join(cols) + " |",
        "|---|" + "---:|" * (len(methods) + len(cols)),
    ]
    for obj, row in rec["per_object"].items():
        cells = [str(row[m]["valid"]) for m in methods]
        cells += [_pct(row[m][p]) for m in methods for p in PROPS]
        cells += [_pct(row["ceiling"][p]) for p in PROPS]
        cells += [_pct(row["ceiling"][p]) for p in HC]
        lines.append(f"| {obj} | " + " | ".join(cells) + " |")
    worst = rec["worst"]
    lines.append("| **worst object** | " + " | ".join(str(rec["valid"][m]) for m in methods) + " | "
                 + " | ".join(f"**{_pct(worst[m][p])}**" for m in methods for p in PROPS) + " | "
                 + " | ".join(f"**{_pct(worst['ceiling'][p])}**" for p in (*PROPS, *HC)) + " |")
    lines.append("| target met | " + " | ".join("" for _ in methods) + " | "
                 + " | ".join("yes" if rec["met"][m][p] else "**no**" for m in methods for p in PROPS) + " | "
                 + " | ".join("yes" if rec["met"]["ceiling"][p] else "**no**" for p in PROPS) + " | "
                 + " | ".join("yes" if rec["met"]["hunt-crossley"][p] else "**no**" for p in PROPS) + " |")
    counts = ", ".join(f"{m} {rec['valid'][m]} of {rec['rows'][m]}" for m in methods)
    lines += ["", f"Valid rows: {counts}.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--methods", default=",".join(METHODS), help="comma-separated indentation methods")
    p.add_argument("--hc-trials", type=int, default=5,
                   help="explorations per object of the Hunt-Crossley batch fit (slow: ~0.2 s each)")
    p.add_argument("--out", default=str(ROOT / "docs" / "results" / "indent-methods"),
                   help="output path without suffix (.md and .json are written)")
    a = p.parse_args(argv)
    from streamosr_haptics.workflows.commands.demo import default_cache_dir, simulated_session
    from streamosr_haptics.workflows.commands.estimate import accuracy, estimate

    methods = [m.strip() for m in a.methods.split(",") if m.strip()]
    t0 = time.perf_counter()
    rec_path = simulated_session(default_cache_dir(), seed=a.seed)
    accs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for m in methods:
            out = str(Path(tmp) / f"features-{m}.csv")
            estimate([str(rec_path)], out, quiet=True, overrides=[f"indent.method={m}"])
            accs[m] = accuracy(out)
    objects = list(accs[methods[0]]["objects"])
    trials = max(t["rows"] for t in accs[methods[0]]["objects"].values())
    ceiling = _ceiling(len(objects), trials, a.seed, a.hc_trials)
    per_object = {o: {**{m: {"valid": accs[m]["objects"][o]["valid"], **{q: accs[m]["objects"][o][q] for q in PROPS}}
                         for m in methods}, "ceiling": ceiling[o]} for o in objects}
    worst = {m: {q: float(max(r[m][q] for r in per_object.values())) for q in PROPS} for m in methods}
    worst["ceiling"] = {q: float(max(r["ceiling"][q] for r in per_object.values())) for q in (*PROPS, *HC)}
    hc_worst = {q: worst["ceiling"][f"hc_{q}"] for q in PROPS}
    rec = {
        "seed": a.seed, "objects": len(objects), "trials": trials, "methods": methods,
        "recording": rec_path.name, "per_object": per_object, "worst": worst,
        "met": {**{m: {q: bool(worst[m][q] <= TARGET[q]) for q in PROPS} for m in worst},
                "hunt-crossley": {q: bool(hc_worst[q] <= TARGET[q]) for q in PROPS}},
        "hc_trials": a.hc_trials,
        "valid": {m: sum(t["valid"] for t in accs[m]["objects"].values()) for m in methods},
        "rows": {m: sum(t["rows"] for t in accs[m]["objects"].values()) for m in methods},
        "overall_median": {m: {q: accs[m]["overall_median"][q] for q in PROPS} for m in methods},
        "target": TARGET, "python": platform.python_version(), "wall_s": round(time.perf_counter() - t0, 1),
    }
    base = Path(a.out)
    base.parent.mkdir(parents=True, exist_ok=True)
    base.with_suffix(".json").write_text(json.dumps(rec, indent=1, sort_keys=True) + "\n")
    base.with_suffix(".md").write_text(markdown(rec))
    sys.stdout.write(markdown(rec))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
