"""``streamosr experiment conformal``: does the conformal tau_nov keep its promise?

On the paper's protocol splits, the gate alone is fitted on the training rows
and decides every test row. For each eps in {0.01, 0.05, 0.10, 0.20} and each
calibration:

- ``split conformal``: ``threshold="conformal", calibration="split"``: a quarter of
  each class held out, the model fitted on the rest (the exact split-conformal
  setting: E[false-novel rate] <= eps when (n + 1) eps >= 1);
- ``split conformal, per class``: the same with Mondrian thresholds tau_y;
- ``cv conformal``: the conformal rank on out-of-fold scores, the model fitted on
  all training rows (no exact guarantee: the final model is not the one scored),
  also per class (four times the calibration rows of the split per class);
- ``quantile (paper)``: today's rule, the eps quantile of out-of-fold scores.

The false-novel rate of a repetition is the share of the known classes' test
rows called novel (overall and per class); novel accuracy the share of novel
rows called novel. The promise is checked as mean <= eps + 2 standard errors
(std / sqrt(repetitions)).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr_haptics.operators.recogniser.gate import NoveltyGate
from streamosr_haptics.operators.recogniser.protocol import splits
from streamosr_haptics.operators.recogniser.scaling import FeatureScaler
from streamosr_haptics.workflows.experiments.sections import (
    map_splits,
    pyplot,
    save_figure,
    with_notes,
)

__all__ = ["TITLE", "figure", "markdown", "run"]

TITLE = "Beyond the paper: a conformal tau_nov (false-novel rate against epsilon)"
EPS = (0.01, 0.05, 0.10, 0.20)
VARIANTS: dict[str, dict[str, Any]] = {
    "split conformal": {"threshold": "conformal", "calibration": "split"},
    "split conformal, per class": {"threshold": "conformal", "calibration": "split",
                                   "per_class": True},
    "cv conformal": {"threshold": "conformal", "calibration": "cv"},
    "cv conformal, per class": {"threshold": "conformal", "calibration": "cv", "per_class": True},
    "quantile (paper)": {"threshold": "quantile", "calibration": "cv"},
}


def _rep(split: Any, X: np.ndarray, labels: np.ndarray) -> dict[str, Any]:
    sc = FeatureScaler().fit(X[split.train])
    Ztr, ytr = sc.transform(X[split.train]), labels[split.train]
    Zte, yte = sc.transform(X[split.test]), labels[split.test]
    known = np.isin(yte, split.known)
    out: dict[str, Any] = {"repetition": split.repetition, "seed": split.seed, "rows": {}}
    for name, settings in VARIANTS.items():
        for eps in EPS:
            rule = {"epsilon": eps} if settings["threshold"] == "conformal" else \
                {"target_novel_rate": eps}
            g = NoveltyGate(seed=split.seed, **settings, **rule).fit(Ztr, ytr)
            k = g.is_known(Zte)
            per = {c: float(1 - k[known & (yte == c)].mean()) for c in split.known}
            out["rows"][f"{name}|{eps}"] = {
                "false_novel": float(1 - k[known].mean()), "per_class": per,
                "novel_accuracy": float((~k[~known]).mean()), "feasible": bool(g.feasible_),
                "n_calibration": int(len(g.calibration_scores_)),
            }
    return out


def _ms(v: list[float]) -> dict[str, Any]:
    a = np.asarray(v, float)
    return {"mean": float(a.mean()), "std": float(a.std()),
            "se": float(a.std(ddof=1) / np.sqrt(len(a))) if len(a) > 1 else float("nan"),
            "n": int(len(a))}


def run(X: np.ndarray, labels: np.ndarray, *, repetitions: int = 25, seed: int = 0,
        quick: bool = False, jobs: int = 1) -> dict[str, Any]:
    """Every repetition, every variant and eps; aggregate with the promise check."""
    n_classes = len(np.unique(labels))
    known = int(round(0.6 * n_classes))
    reps = map_splits(_rep, splits(labels, repetitions=repetitions, known_classes=known, seed=seed),
                      jobs, X=X, labels=labels)
    rows: dict[str, Any] = {}
    for key in reps[0]["rows"]:
        name, eps = key.split("|")
        e = float(eps)
        vals = [r["rows"][key] for r in reps]
        fn = _ms([v["false_novel"] for v in vals])
        classes = sorted({c for v in vals for c in v["per_class"]})
        per = {c: _ms([v["per_class"][c] for v in vals if c in v["per_class"]]) for c in classes}
        bad = [c for c, m in per.items() if m["n"] > 1 and m["mean"] > e + 2 * m["se"]]
        rows[key] = {
            "variant": name, "epsilon": e, "false_novel": fn,
            "violated": bool(fn["mean"] > e + 2 * fn["se"]),
            "novel_accuracy": _ms([v["novel_accuracy"] for v in vals]),
            "feasible_share": float(np.mean([v["feasible"] for v in vals])),
            "n_calibration": _ms([v["n_calibration"] for v in vals]),
            "per_class": per, "classes_violated": bad,
            "per_class_worst": max((m["mean"] for m in per.values()), default=float("nan")),
        }
    return {"aggregate": {"rows": rows}, "per_repetition": reps,
            "setup": {"repetitions": repetitions, "seed": seed, "known_classes": known,
                      "epsilons": list(EPS), "variants": list(VARIANTS), "quick": quick}}


def markdown(result: dict[str, Any]) -> str:
    """The table (variant x eps) and where the promise breaks, computed."""
    rows, setup = result["aggregate"]["rows"], result["setup"]
    lines = [
        f"{setup['known_classes']} known classes, {setup['repetitions']} repetitions, seed "
        f"{setup['seed']}. False-novel rate = known test rows called novel; mean ± std over "
        "repetitions (SE = std / sqrt(reps)); ✗ marks mean > eps + 2 SE. Per class: the worst "
        "class's mean rate and how many classes break eps + 2 SE.",
        "",
        "| calibration | eps | false-novel rate (%) | promise | per class: worst (%) / classes "
        "over | novel accuracy (%) | calibration rows | threshold feasible |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows.values():
        fn = r["false_novel"]
        lines.append(
            f"| {r['variant']} | {r['epsilon']:.2f} | {100 * fn['mean']:.2f} ± {100 * fn['std']:.2f} "
            f"(SE {100 * fn['se']:.2f}) | {'✗' if r['violated'] else '✓'} | "
            f"{100 * r['per_class_worst']:.1f} / {len(r['classes_violated'])} of "
            f"{len(r['per_class'])} | {100 * r['novel_accuracy']['mean']:.1f} ± "
            f"{100 * r['novel_accuracy']['std']:.1f} | {r['n_calibration']['mean']:.0f} | "
            f"{100 * r['feasible_share']:.0f} % |")
    notes = []
    guaranteed = [r for r in rows.values() if r["variant"] == "split conformal"]
    broken = [r for r in guaranteed if r["violated"]]
    notes.append(
        "Split conformal (overall) keeps eps + 2 SE at "
        f"{len(guaranteed) - len(broken)} of {len(guaranteed)} eps"
        + (": broken at eps = " + ", ".join(f"{r['epsilon']:.2f}" for r in broken) if broken else "")
        + ".")
    for r in guaranteed:
        if r["feasible_share"] < 1:
            n = r["n_calibration"]["mean"]
            notes.append(
                f"At eps = {r['epsilon']:.2f} the {n:.0f} held-out rows are too few: "
                f"(n + 1) eps = {(n + 1) * r['epsilon']:.2f} < 1, so no threshold keeps the "
                f"promise; the gate uses the smallest held-out score (expected rate 1/(n + 1) = "
                f"{100 / (n + 1):.1f} %) and says so (``feasible_ = False``).")
    for variant in ("split conformal, per class", "cv conformal, per class"):
        pc = [r for r in rows.values() if r["variant"] == variant]
        if not pc:
            continue
        ny = pc[0]["n_calibration"]["mean"] / setup["known_classes"]
        short = [f"{r['epsilon']:.2f}" for r in pc if r["feasible_share"] < 1]
        over = {f"{r['epsilon']:.2f}": len(r["classes_violated"]) for r in pc}
        notes.append(
            f"{variant.capitalize()}: about {ny:.0f} calibration rows per class, so the per-class "
            f"promise needs eps >= 1/(n_y + 1) = {1 / (ny + 1):.2f}"
            + (f"; at eps = {', '.join(short)} the class thresholds fall back to their smallest "
               f"score (expected rate 1/(n_y + 1) = {100 / (ny + 1):.0f} % for every class, "
               "whatever eps)" if short else "")
            + ". Classes over eps + 2 SE: " + ", ".join(f"{k}: {v}" for k, v in over.items())
            + ".")
    notes.append("The quantile rule and cv conformal use out-of-fold scores of a model that is then "
                 "refitted on all training rows; their rates are compared, not guaranteed. The price "
                 "of a smaller eps is novel accuracy (novel rows called known).")
    return with_notes(lines, notes)


def figure(result: dict[str, Any], path: str) -> None:
    """Calibration plot: false-novel rate (mean ± 2 SE) against eps, per variant; per class dots."""
    plt = pyplot()
    rows = result["aggregate"]["rows"]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    top = max(EPS) * 1.6
    ax.plot([0, top], [0, top], "k--", lw=1, label="rate = eps")
    for j, name in enumerate(VARIANTS):
        rs = [r for r in rows.values() if r["variant"] == name]
        x = np.array([r["epsilon"] for r in rs]) * (1 + 0.03 * (j - 1.5))
        m = np.array([r["false_novel"]["mean"] for r in rs])
        se = np.array([r["false_novel"]["se"] for r in rs])
        line = ax.errorbar(x, m, yerr=2 * se, marker="o", capsize=3, label=name)
        if name == "split conformal, per class":
            for r, xx in zip(rs, x):
                pcs = [v["mean"] for v in r["per_class"].values()]
                ax.plot([xx] * len(pcs), pcs, ".", alpha=0.3, color=line[0].get_color())
        nov = [100 * r["novel_accuracy"]["mean"] for r in rs]
        ax2.plot([100 * r["false_novel"]["mean"] for r in rs], nov, marker="o", label=name)
    ax.set_xlabel("epsilon")
    ax.set_ylabel("false-novel rate (mean ± 2 SE; dots: classes)")
    ax.set_xlim(0, top)
    ax.set_ylim(0, top)
    ax.legend(fontsize=7)
    ax2.set_xlabel("false-novel rate (%)")
    ax2.set_ylabel("novel accuracy (%)")
    ax2.legend(fontsize=7)
    save_figure(fig, path, TITLE)
