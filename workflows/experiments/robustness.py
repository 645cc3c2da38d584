"""``streamosr experiment robustness``: every recognition method at its defaults, on other worlds
and other features.

A method's defaults are chosen on one world (seed 0's training splits). Whether they are a fit to
that world or a method that works shows on data it was not chosen on: the same protocol (60 % of
the objects known, 12 of 20; 25 repetitions, the splits of ``--seed``) on

- the experiment's own features (``--features``, by default world 0's estimated session);
- the features estimated from the full simulated session of world seeds 1 and 2
  (``streamosr simulate --seed K``: other objects' spots, other noise);
- world 0's session estimated with the cascade indentation estimator instead of the dual filter
  (noisier stiffness and viscosity: another difficulty);
- world 0's session estimated with the projection indentation estimator (the least-squares
  Kelvin-Voigt fit of a contact that is not Kelvin-Voigt: stiffness and viscosity closer to the
  truth, ``docs/ESTIMATOR_ACCURACY.md``);
- the simulator's true properties (no estimation error: the easiest features).

Each method of :mod:`~streamosr_haptics.operators.recogniser.methods` runs at its defaults (the
paper's method: tau_nov calibrated for 5 % false novel, alpha 0.4, beta 1.5, N_gen 40,
tau_update 15). The three headline metrics: overall novelty accuracy, recognition rate of known
objects and the headline ARI (every routed sample, a removed outlier as its own cluster, labels
as given at arrival); per feature set, the paired wins / ties / losses of each method against
the paper's, per repetition.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr_haptics.operators.recogniser import methods
from streamosr_haptics.operators.recogniser.features_io import FeatureTable, read_features
from streamosr_haptics.operators.recogniser.protocol import evaluate
from streamosr_haptics.operators.recogniser.splits import prepare_table
from streamosr_haptics.workflows.experiments.data import (
    CACHE_DIR,
    estimated_session_features,
    true_session_features,
)
from streamosr_haptics.workflows.experiments.report_study import mean_std
from streamosr_haptics.workflows.experiments.sections import (
    map_splits,
    pyplot,
    save_figure,
    with_notes,
)

__all__ = ["FEATURE_SETS", "METRICS", "TITLE", "figure", "markdown", "run"]

TITLE = "Robustness: every method at its defaults on other worlds and other features"
#: the headline metrics (run_stream's names) and their titles
METRICS = {"overall_accuracy": "overall accuracy (%)", "recognition_rate": "recognition rate (%)",
           "ari_outliers_as_singletons": "ARI (headline)"}
#: feature set -> how :func:`_features` makes it
FEATURE_SETS: dict[str, dict[str, Any]] = {
    "world 1, estimated": {"seed": 1},
    "world 2, estimated": {"seed": 2},
    "world 0, cascade indentation": {"seed": 0, "indent_method": "cascade"},
    "world 0, projection indentation": {"seed": 0, "indent_method": "projection"},
    "world 0, true properties": {"true": True},
}


def _features(spec: dict[str, Any]) -> str:
    if spec.get("true"):
        return str(true_session_features(CACHE_DIR))
    return str(estimated_session_features(CACHE_DIR, quiet=True, seed=spec["seed"],
                                          indent_method=spec.get("indent_method", "dual")))


def _one(job: tuple[str, np.ndarray, np.ndarray, str, int, int]) -> dict[str, Any]:
    """One feature set x one method: the protocol's per-repetition headline metrics."""
    name, X, labels, method, repetitions, seed = job
    n = len(X)
    known = int(round(0.6 * len(np.unique(labels))))  # the paper's 12 of 20
    table = FeatureTable(X, labels, np.zeros(n, int), np.full(n, name), np.ones(n, bool),
                         np.full(n, ""), name)
    res = evaluate(table, repetitions=repetitions, seed=seed, known_classes=known,
                   make_recogniser=lambda split: methods.make(method, seed=split.seed))
    return {"features": name, "method": method, "rows": res["rows"], "known_classes": known,
            "values": {k: res["summary"][k]["values"] for k in METRICS}}


def run(X: np.ndarray, labels: np.ndarray, *, repetitions: int = 25, seed: int = 0,
        quick: bool = False, jobs: int = 1) -> dict[str, Any]:
    """``X``/``labels``: the experiment's features; the other feature sets are read from the
    cache (simulated and estimated on first use; ``quick``: the experiment's features only)."""
    data = {"the experiment's features": (np.asarray(X, float), np.asarray(labels).astype(str))}
    paths = {"the experiment's features": "--features"}
    for name, spec in ({} if quick else FEATURE_SETS).items():
        paths[name] = _features(spec)
        t = prepare_table(read_features(paths[name])).valid_rows()
        data[name] = (t.X, t.labels.astype(str))
    jobs_list = [(name, Xs, ys, m, repetitions, seed) for name, (Xs, ys) in data.items()
                 for m in sorted(methods.METHODS)]
    cells = map_splits(_one, jobs_list, jobs)
    agg: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    for c in cells:
        # the finite values' mean and std (NaN, without numpy's warning, when there are none: a
        # metric no repetition could measure, e.g. an ARI with no sample clustered)
        agg.setdefault(c["features"], {})[c["method"]] = {
            k: {"mean": (ms := mean_std(v))["mean"], "std": ms["std"]} for k, v in c["values"].items()}
    return {"aggregate": agg, "per_repetition": cells,
            "setup": {"feature_sets": paths, "repetitions": repetitions,
                      "seed": seed, "methods": sorted(methods.METHODS), "quick": quick}}


def _paired(cells: list[dict[str, Any]], features: str, method: str, metric: str) -> tuple[int, int, int]:
    by = {c["method"]: np.asarray(c["values"][metric], float) for c in cells
          if c["features"] == features}
    a, b = by[method], by["paper"]
    return int((a > b).sum()), int((a == b).sum()), int((a < b).sum())


def markdown(res: dict[str, Any]) -> str:
    agg, cells = res["aggregate"], res["per_repetition"]
    methods = res["setup"]["methods"]
    head = "| features | method | " + " | ".join(METRICS.values()) + " |"
    lines = [head, "|" + "---|" * (2 + len(METRICS))]
    for features, per in agg.items():
        for m in methods:
            vals = []
            for k in METRICS:
                v = per[m][k]
                scale = 100.0 if k != "ari_outliers_as_singletons" else 1.0
                fmt = "{:.2f} ± {:.2f}" if scale == 100.0 else "{:.3f} ± {:.3f}"
                vals.append(fmt.format(scale * v["mean"], scale * v["std"]))
            lines.append(f"| {features} | {m} | " + " | ".join(vals) + " |")
    notes = [f"{res['setup']['repetitions']} repetitions of the protocol (60 % of the objects known) "
             "on each feature set; every method at its defaults."]
    for m in methods:
        if m == "paper":
            continue
        for features in agg:
            wins = [f"{METRICS[k].split(' (')[0]} {'/'.join(map(str, _paired(cells, features, m, k)))}"
                    for k in METRICS]
            above = all(agg[features][m][k]["mean"] > agg[features]["paper"][k]["mean"] for k in METRICS)
            notes.append(f"{m} against the paper's method on {features} (wins/ties/losses per "
                         f"repetition): {', '.join(wins)}; above it on all three means: "
                         f"{'yes' if above else 'no'}.")
    return with_notes(lines, notes)


def figure(res: dict[str, Any], path: str) -> None:
    plt = pyplot()
    agg = res["aggregate"]
    methods = res["setup"]["methods"]
    fig, axes = plt.subplots(1, len(METRICS), figsize=(4.2 * len(METRICS), 3.6))
    xs = np.arange(len(agg))
    width = 0.8 / max(1, len(methods))
    for ax, (k, title) in zip(np.atleast_1d(axes), METRICS.items()):
        scale = 100.0 if k != "ari_outliers_as_singletons" else 1.0
        for j, m in enumerate(methods):
            means = [scale * agg[f][m][k]["mean"] for f in agg]
            stds = [scale * agg[f][m][k]["std"] for f in agg]
            ax.bar(xs + j * width, means, width, yerr=stds, label=m, capsize=2)
        ax.set_xticks(xs + width * (len(methods) - 1) / 2)
        ax.set_xticklabels([f.replace(", ", "\n") for f in agg], fontsize=7)
        ax.set_title(title, fontsize=9)
    np.atleast_1d(axes)[0].legend(fontsize=7)
    save_figure(fig, path, TITLE)
