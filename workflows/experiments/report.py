"""Aggregate per-repetition results into tables (markdown), figures (PNG) and comments.

Every number is mean ± std (population std, as ``streamosr evaluate``) over
the repetitions; the paper's figure, where it states one, is shown beside.

(Why this module is over 400 lines: one aggregate, table, comment list and figure per
experiment, written side by side so that a table and the comments on it stay together.)
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from streamosr_haptics.workflows.experiments.methods import BATCH, BAYES
from streamosr_haptics.workflows.experiments.report_study import (
    aggregate_study,
    comments_study,
    figure_study,
    markdown_study,
    mean_std,
    paired,
)

__all__ = ["PAPER", "aggregate", "figure", "markdown", "comments"]

#: the paper's numbers (Tables I-III; values stated in the text of section VI-VII for Figs. 3-5)
PAPER: dict[str, Any] = {
    "novelty": {
        "Isolation Forest": {"known_accuracy": (88.19, 5.91), "novel_accuracy": (80.76, 9.93),
                             "overall_accuracy": (82.79, 7.00)},
        "GMM": {"known_accuracy": (88.28, 6.21), "novel_accuracy": (84.69, 5.38),
                "overall_accuracy": (86.64, 3.55)},
        "NNO": {"known_accuracy": (72.29, 9.26), "novel_accuracy": (96.28, 2.50),
                "overall_accuracy": (90.36, 3.27)},
        "ours": {"known_accuracy": (95.76, 1.87), "novel_accuracy": (89.21, 4.76),
                 "overall_accuracy": (91.06, 2.98)},
    },
    "classification": {
        "Isolation Forest + NB": (85.73, 6.41), "GMM + NB": (88.13, 4.38),
        "NNO (its NCM)": (91.36, 3.41), "ours, but MLP": (94.16, 1.85),
        "ours, but SVM": (93.78, 1.96), "ours": (95.58, 1.61),
    },
    "clustering": {
        "K-means": (0.642, 0.123), "IOKM": (0.604, 0.078), "DBSCAN": (0.667, 0.135),
        "DenStream": (0.646, 0.082), "ours, but random": (0.120, 0.025),
        "ours, but VAE": (0.001, 0.002), "ours": (0.701, 0.096),
    },
    # Fig. 3, values stated in the text (section VI.D)
    "novel-fraction": {"ours": {0.1: 0.72, 0.3: 0.70, 0.9: 0.45},
                       "DenStream": {0.1: 0.81, 0.3: 0.70, 0.9: 0.37}},
    # Fig. 4, values stated in the text (section VII.A)
    "hyperparameters": {"alpha": {0.0: 0.62, 0.4: 0.70}, "beta": {1.0: 0.64, 1.5: 0.70},
                        "n_gen": {1: 0.20, 40: 0.70}},
    # Fig. 5 (section VII.B): final ARI 0.68-0.69 for tau_update 1-10, 0.71 from 15 on
    "update-threshold": {1: 0.685, 5: 0.685, 10: 0.685, 15: 0.71, 20: 0.71, 30: 0.71},
}


def _paired(rows: dict[str, Any], ours: str, other: str, key: str) -> str:
    """``ours`` against ``other`` repetition by repetition: wins / ties / losses."""
    p = paired(rows[ours][key]["values"], rows[other][key]["values"])
    return f"{p['wins']} wins / {p['ties']} ties / {p['losses']} losses"


def mode_config(configs: list[dict[str, Any]]) -> tuple[dict[str, Any], int]:
    c = Counter(tuple(sorted((k, str(v)) for k, v in cfg.items())) for cfg in configs)
    key, n = c.most_common(1)[0]
    return dict(key), n


def aggregate(name: str, reps: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean ± std of every metric of experiment ``name`` over its repetitions."""
    if name in ("oracle", "tuning"):
        return aggregate_study(name, reps)
    if name in ("novelty", "classification", "clustering"):
        rows: dict[str, Any] = {}
        for method in reps[0][name]:
            rows[method] = {k: mean_std([r[name][method][k] for r in reps])
                            for k in reps[0][name][method]}
        task = name
        chosen = {}
        for method in reps[0]["chosen"].get(task, {}):
            cfgs = [r["chosen"][task][method]["config"] for r in reps]
            cfg, n = mode_config(cfgs)
            chosen[method] = {"most_often": cfg, "times": n, "of": len(reps),
                              "median": _median_config(cfgs)}
        return {"rows": rows, "chosen": chosen}
    if name == "novel-fraction":
        rows = {}
        for frac in sorted({r["fraction"] for r in reps}):
            sel = [r for r in reps if r["fraction"] == frac]
            rows[str(frac)] = {
                "known_classes": sel[0]["known_classes"],
                **{f"{m}_{k}": mean_std([r[m].get(k, np.nan) for r in sel]) for m in ("ours", "DenStream")
                   for k in ("ari_all", "ari_kept", "ari_hindsight")}}
        return {"rows": rows}
    if name == "hyperparameters":
        rows = {}
        for param in reps[0]:
            rows[param] = {v: {k: mean_std([r[param][v][k] for r in reps])
                               for k in ("ari_all", "ari_kept", "n_clusters")}
                           for v in reps[0][param]}
        return {"rows": rows}
    if name == "update-threshold":
        rows, curves = {}, {}
        for tau in reps[0]:
            n = min(len(r[tau]["curve"]) for r in reps)
            c = np.array([r[tau]["curve"][:n] for r in reps], float)
            curves[tau] = {"mean": c.mean(axis=0).tolist(), "std": c.std(axis=0).tolist()}
            # a repetition whose clusterer got no sample has an empty curve: no final ARI (NaN)
            rows[tau] = {"online_final": mean_std([r[tau]["curve"][-1] if len(r[tau]["curve"]) else np.nan
                                                   for r in reps]),
                         "ari_all": mean_std([r[tau]["ari_all"] for r in reps]),
                         "ari_kept": mean_std([r[tau]["ari_kept"] for r in reps])}
        return {"rows": rows, "curves": curves}
    raise KeyError(name)


def _pm(m: dict[str, Any], scale: float = 1.0, digits: int = 2) -> str:
    if not np.isfinite(m["mean"]):
        return "n/a"
    return f"{scale * m['mean']:.{digits}f} ± {scale * m['std']:.{digits}f}"


def _paper(p: tuple[float, float] | None, digits: int = 2) -> str:
    return "–" if p is None else f"{p[0]:.{digits}f} ± {p[1]:.{digits}f}"


def _median_config(configs: list[dict[str, Any]]) -> dict[str, Any]:
    """Per parameter: the median of numeric values (3 significant digits), else the most common.

    >>> _median_config([{"a": 1.0, "k": "x"}, {"a": 3.0, "k": "y"}, {"a": 2.0, "k": "y"}])
    {'a': 2.0, 'k': 'y'}
    """
    out: dict[str, Any] = {}
    for k in configs[0]:
        vals = [c[k] for c in configs]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            out[k] = float(f"{float(np.median(vals)):.3g}")
        else:
            out[k] = Counter(str(v) for v in vals).most_common(1)[0][0]
    return out


def _cfg(c: dict[str, Any] | None) -> str:
    """The chosen configuration: the most common one, or (if it was chosen only once) medians."""
    if not c:
        return "–"
    if c["times"] == 1 and c["of"] > 1 and "median" in c:
        return "median " + ", ".join(f"{k}={v}" for k, v in c["median"].items())
    return f"{', '.join(f'{k}={v}' for k, v in c['most_often'].items())} ({c['times']}/{c['of']})"


def _kind(method: str) -> str:
    """"batch" (needs all routed samples first) or "online", for the clustering tables."""
    if method == "IOKM":
        return "batch (passes x (K-1) sweeps)"
    return "batch" if method in BATCH else "online"


def markdown(name: str, agg: dict[str, Any]) -> str:
    """The experiment's table as markdown."""
    if name in ("oracle", "tuning"):
        return markdown_study(name, agg)
    rows = agg["rows"]
    chosen = agg.get("chosen", {})
    out: list[str] = []
    if name == "novelty":
        out += ["| method | known (%) | novel (%) | overall (%) | paper known | paper novel | "
                "paper overall | tuned to (most often, or medians) |", "|---|---|---|---|---|---|---|---|"]
        for m, r in rows.items():
            p = PAPER["novelty"].get(m, {})
            out.append(f"| {m} | {_pm(r['known_accuracy'], 100)} | {_pm(r['novel_accuracy'], 100)} "
                       f"| {_pm(r['overall_accuracy'], 100)} | {_paper(p.get('known_accuracy'))} | "
                       f"{_paper(p.get('novel_accuracy'))} | {_paper(p.get('overall_accuracy'))} | "
                       f"{_cfg(chosen.get(m))} |")
    elif name == "classification":
        out += ["| method | recognition rate (%) | paper (%) | tuned to (most often, or medians) |",
                "|---|---|---|---|"]
        for m, r in rows.items():
            out.append(f"| {m} | {_pm(r['recognition_rate'], 100)} | "
                       f"{_paper(PAPER['classification'].get(m))} | {_cfg(chosen.get(m))} |")
    elif name == "clustering":
        out += ["| method | kind | ARI online (at arrival) | ARI hindsight (final model) | "
                "ARI online, assigned only | clusters (distinct online labels) | unassigned (%) | "
                "paper ARI | "
                "tuned to (most often, or medians) |", "|---|---|---|---|---|---|---|---|---|"]
        for m, r in rows.items():
            hind = _pm(r["ari_hindsight"], 1, 3) if "ari_hindsight" in r else "–"
            out.append(f"| {m} | {_kind(m)} | {_pm(r['ari_all'], 1, 3)} | {hind} | "
                       f"{_pm(r['ari_kept'], 1, 3)} | "
                       f"{_pm(r['n_clusters'], 1, 1)} | {_pm(r['unassigned'], 100, 1)} | "
                       f"{_paper(PAPER['clustering'].get(m.replace(' (paper values)', '')), 3)} | "
                       f"{_cfg(chosen.get(m))} |")
    elif name == "novel-fraction":
        out += ["| novel classes | known classes | ours ARI (online) | DenStream ARI (online) | "
                "ours ARI (hindsight) | DenStream ARI (hindsight) | paper ours | paper DenStream |",
                "|---|---|---|---|---|---|---|---|"]
        for f, r in rows.items():
            fv = float(f)
            po = PAPER["novel-fraction"]["ours"].get(round(fv, 1))
            pd = PAPER["novel-fraction"]["DenStream"].get(round(fv, 1))
            out.append(f"| {100 * fv:.0f} % | {r['known_classes']} | {_pm(r['ours_ari_all'], 1, 3)} | "
                       f"{_pm(r['DenStream_ari_all'], 1, 3)} | {_pm(r['ours_ari_hindsight'], 1, 3)} | "
                       f"{_pm(r['DenStream_ari_hindsight'], 1, 3)} | {po if po is not None else '–'} | "
                       f"{pd if pd is not None else '–'} |")
    elif name == "hyperparameters":
        for param, vals in rows.items():
            out += [f"**{param}** (others at the paper's values)", "",
                    f"| {param} | ARI (all routed) | ARI (assigned only) | clusters | paper |",
                    "|---|---|---|---|---|"]
            for v, r in vals.items():
                p = PAPER["hyperparameters"].get(param, {}).get(float(v))
                out.append(f"| {v} | {_pm(r['ari_all'], 1, 3)} | {_pm(r['ari_kept'], 1, 3)} | "
                           f"{_pm(r['n_clusters'], 1, 1)} | {p if p is not None else '–'} |")
            out.append("")
    elif name == "update-threshold":
        out += ["| tau_update | online ARI after the last sample | ARI after outlier removal (all) "
                "| ARI (assigned only) | paper (final) |", "|---|---|---|---|---|"]
        for tau, r in rows.items():
            p = PAPER["update-threshold"].get(int(tau))
            out.append(f"| {tau} | {_pm(r['online_final'], 1, 3)} | {_pm(r['ari_all'], 1, 3)} | "
                       f"{_pm(r['ari_kept'], 1, 3)} | {p if p is not None else '–'} |")
    return "\n".join(out)


def comments(name: str, agg: dict[str, Any]) -> list[str]:
    """Plain statements comparing our run with the paper (computed, not hand-written)."""
    if name in ("oracle", "tuning"):
        return comments_study(name, agg)
    rows = agg["rows"]
    lines: list[str] = []
    if name == "novelty":
        best = max((m for m in rows if m in PAPER["novelty"]),
                   key=lambda m: rows[m]["overall_accuracy"]["mean"])
        lines.append(f"Best overall accuracy here: {best} "
                     f"({100 * rows[best]['overall_accuracy']['mean']:.1f} %); paper: ours (91.1 %).")
        for m, p in PAPER["novelty"].items():
            if m in rows:
                d = 100 * rows[m]["overall_accuracy"]["mean"] - p["overall_accuracy"][0]
                vs = "" if m == "ours" else \
                    f"; ours against it, per repetition: {_paired(rows, 'ours', m, 'overall_accuracy')}"
                lines.append(f"{m}: overall {d:+.1f} points against the paper{vs}.")
        if "ours (defaults)" in rows:
            t, d0 = rows["ours"]["overall_accuracy"]["mean"], rows["ours (defaults)"]["overall_accuracy"]["mean"]
            if d0 > t:
                lines.append(
                    f"The tuning rule chose a worse threshold for ours ({100 * t:.1f} %) than its "
                    f"default calibration ({100 * d0:.1f} %): the pseudo-novel validation split of "
                    "the training classes is small and noisy. The same rule tunes every baseline.")
    elif name == "classification":
        best = max((m for m in rows if m in PAPER["classification"]),
                   key=lambda m: rows[m]["recognition_rate"]["mean"])
        lines.append(f"Best recognition rate here: {best} "
                     f"({100 * rows[best]['recognition_rate']['mean']:.1f} %); paper: ours (95.6 %).")
        for m, p in PAPER["classification"].items():
            if m in rows:
                d = 100 * rows[m]["recognition_rate"]["mean"] - p[0]
                vs = "" if m == "ours" else \
                    f"; ours against it, per repetition: {_paired(rows, 'ours', m, 'recognition_rate')}"
                lines.append(f"{m}: {d:+.1f} points against the paper{vs}.")
        lines += _tuned_recognition(rows)
    elif name == "clustering":
        ranked = sorted((m for m in rows if m in PAPER["clustering"]),
                        key=lambda m: -rows[m]["ari_all"]["mean"])
        lines.append("The paper's setting is online (a decision per exploration when it happens), "
                     "so the headline is the ARI of the labels given at arrival; the hindsight "
                     "column relabels every sample with the final model, which an online system "
                     "cannot do. Ranking by online ARI here: " + " > ".join(ranked) +
                     "; paper: ours > DBSCAN > DenStream > K-means > IOKM > random > VAE.")
        for m, p in PAPER["clustering"].items():
            if m in rows:
                vs = "" if m == "ours" else \
                    f"; ours against it, per repetition: {_paired(rows, 'ours', m, 'ari_all')}"
                lines.append(f"{m}: {rows[m]['ari_all']['mean'] - p[0]:+.3f} against the paper{vs}.")
        gains = {m: rows[m]["ari_hindsight"]["mean"] - rows[m]["ari_all"]["mean"]
                 for m in rows if "ari_hindsight" in rows[m]}
        if gains:
            lines.append("Hindsight minus online ARI: " + ", ".join(
                f"{m} {g:+.3f}" for m, g in gains.items()) + ".")
        lines.append("Batch methods (K-means, IOKM, DBSCAN) need every routed sample before they "
                     "label any; their online labels come from re-running them on the samples so "
                     "far. IOKM makes passes x (K - 1) full sweeps over the routed samples. K-means "
                     "and IOKM are given the true number of novel classes (as in the paper); ours, "
                     "DenStream and DBSTREAM know neither.")
        if "ours, improved" in rows:
            lines.append(f"ours, improved (founding-sample centre, Bayesian spread; an extra row): "
                         f"{rows['ours, improved']['ari_all']['mean']:.3f} against ours "
                         f"{rows['ours']['ari_all']['mean']:.3f}, per repetition "
                         f"{_paired(rows, 'ours, improved', 'ours', 'ari_all')}.")
        for m in ("ours, but random", "ours, but VAE", "ours"):
            if f"{m} (paper values)" in rows:
                lines.append(f"{m}: tuned {rows[m]['ari_all']['mean']:.3f}; at the paper's values "
                             f"(alpha 0.4, beta 1.5, lambda 1) "
                             f"{rows[m + ' (paper values)']['ari_all']['mean']:.3f}.")
    elif name == "novel-fraction":
        fr = sorted(rows, key=float)
        lo, hi = rows[fr[0]], rows[fr[-1]]
        lines.append(f"ours: ARI {lo['ours_ari_all']['mean']:.2f} at {100 * float(fr[0]):.0f} % novel "
                     f"to {hi['ours_ari_all']['mean']:.2f} at {100 * float(fr[-1]):.0f} %; DenStream "
                     f"{lo['DenStream_ari_all']['mean']:.2f} to {hi['DenStream_ari_all']['mean']:.2f} "
                     "(paper: ours 0.72 to 0.45, DenStream 0.81 to 0.37).")
        wins = [f for f in fr if rows[f]["ours_ari_all"]["mean"] > rows[f]["DenStream_ari_all"]["mean"]]
        lines.append("ours above DenStream (online ARI) at: "
                     + (", ".join(f"{100 * float(f):.0f} %" for f in wins) or "no fraction")
                     + " (paper: 40-90 %).")
        hw = [f for f in fr
              if rows[f]["ours_ari_all"]["mean"] > rows[f]["DenStream_ari_hindsight"]["mean"]]
        lines.append("ours (online) above DenStream relabelled in hindsight at: "
                     + (", ".join(f"{100 * float(f):.0f} %" for f in hw) or "no fraction") + ".")
    elif name == "hyperparameters":
        for param, vals in rows.items():
            best = max(vals, key=lambda v: vals[v]["ari_all"]["mean"])
            lines.append(f"{param}: best ARI {vals[best]['ari_all']['mean']:.3f} at {best} "
                         f"(paper: best at {dict(alpha='0.4 and above', beta='1.5', n_gen='40 and above')[param]}).")
    elif name == "update-threshold":
        best = max(rows, key=lambda t: rows[t]["ari_all"]["mean"])
        lines.append(f"Best final ARI at tau_update = {best} ({rows[best]['ari_all']['mean']:.3f}); "
                     "paper: saturates at 0.71 from tau_update = 15.")
    lines += _bayes_comments(name, rows)
    return lines


def _tuned_recognition(rows: dict[str, Any]) -> list[str]:
    """Why ours tuned can recognise fewer known samples than ours at its defaults (Table II)."""
    t, d = rows.get("ours", {}), rows.get("ours (defaults)", {})
    keys = ("recognition_rate", "known_accuracy", "classifier_accuracy")
    if not all(k in t and k in d for k in keys):
        return []
    if t["recognition_rate"]["mean"] >= d["recognition_rate"]["mean"]:
        return []
    pc = lambda r, k: f"{100 * r[k]['mean']:.1f} %"  # noqa: E731
    return [f"Why ours tuned ({pc(t, 'recognition_rate')}) recognises fewer known samples than ours "
            f"at its defaults ({pc(d, 'recognition_rate')}): its gate, tuned by Table I's rule "
            "(validation overall accuracy, where novel samples are most of the stream), calls "
            f"{pc(t, 'known_accuracy')} of the known samples known against {pc(d, 'known_accuracy')} "
            "at the default calibration, while the classifier is as accurate on the samples it gets "
            f"({pc(t, 'classifier_accuracy')} against {pc(d, 'classifier_accuracy')}). The tuned "
            "gate trades known samples for novel ones, which raises overall accuracy (Table I); "
            "the recognition rate itself cannot be the gate's objective (calling every sample known "
            "maximises it), so Table II keeps Table I's gate."]


#: the baselines each table's hierarchical Bayes rows are compared with (the paper's and ours)
_BASELINES = {
    "novelty": ("Isolation Forest", "GMM", "NNO", "ours", "ours (defaults)"),
    "classification": ("Isolation Forest + NB", "GMM + NB", "NNO (its NCM)", "ours, but MLP",
                       "ours, but SVM", "ours", "ours (defaults)"),
    "clustering": ("K-means", "IOKM", "DBSCAN", "DenStream", "DBSTREAM", "ours, but random",
                   "ours, but VAE", "ours, improved", "ours"),
}


def _bayes_comments(name: str, rows: dict[str, Any]) -> list[str]:
    """The hierarchical Bayes rows against the best other row (mean), with paired counts."""
    if name not in _BASELINES or not any(m.startswith(BAYES) for m in rows):
        return []
    key = {"novelty": "overall_accuracy", "classification": "recognition_rate",
           "clustering": "ari_all"}[name]
    what = {"novelty": "overall accuracy", "classification": "recognition rate",
            "clustering": "online ARI"}[name]
    others = [m for m in _BASELINES[name] if m in rows]
    if not others:
        return []
    best = max(others, key=lambda m: rows[m][key]["mean"])
    fmt = (lambda v: f"{100 * v:.1f} %") if name != "clustering" else (lambda v: f"{v:.3f}")
    out = []
    for m in (r for r in rows if r.startswith(BAYES)):
        text = (f"{m} (an extra row): {what} {fmt(rows[m][key]['mean'])} against the best other "
                f"row, {best} {fmt(rows[best][key]['mean'])}; per repetition "
                f"{_paired(rows, m, best, key)}")
        if name == "clustering" and "ari_hindsight" in rows[m]:
            top_h = max(others, key=lambda o: rows[o].get("ari_hindsight", {"mean": -1})["mean"])
            text += (f"; hindsight {rows[m]['ari_hindsight']['mean']:.3f} (best other: {top_h} "
                     f"{rows[top_h]['ari_hindsight']['mean']:.3f})")
        out.append(text + ".")
    if name == "clustering":
        out.append(f"{BAYES} runs on the samples ours (tuned) routed, as every clusterer here; "
                   "the rows 'own gate' are its whole recogniser: the samples its own gate routed "
                   "(fewer known samples among them), scored the same way.")
    return out


def figure(name: str, agg: dict[str, Any], path: str, title: str) -> None:
    """Draw the experiment's figure into ``path`` (PNG, matplotlib Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = agg["rows"]
    if name in ("oracle", "tuning"):
        def panels(n: int) -> Any:
            f, ax = plt.subplots(1, n, figsize=(7.5 if name == "oracle" else 4.5 * n, 4))
            return f, np.atleast_1d(ax)

        fig = figure_study(name, agg, panels)
    elif name in ("novelty", "classification", "clustering"):
        keys = {"novelty": ("known_accuracy", "novel_accuracy", "overall_accuracy"),
                "classification": ("recognition_rate",),
                "clustering": ("ari_all", "ari_hindsight")}[name]
        label = {"ari_all": "online (at arrival)", "ari_hindsight": "hindsight (final model)"}
        scale = 1.0 if name == "clustering" else 100.0
        methods = list(rows)
        fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(methods) + 2), 4))
        w = 0.8 / len(keys)
        x = np.arange(len(methods))
        for j, k in enumerate(keys):
            m = [scale * rows[mt][k]["mean"] for mt in methods]
            s = [scale * rows[mt][k]["std"] for mt in methods]
            ax.bar(x + (j - (len(keys) - 1) / 2) * w, m, w, yerr=s, capsize=3,
                   label=label.get(k, k.replace("_", " ")))
            for i, mt in enumerate(methods):
                p = PAPER[name].get(mt)
                if p is None:
                    continue
                pv = p[k][0] if name == "novelty" else p[0]
                ax.plot(x[i] + (j - (len(keys) - 1) / 2) * w, pv, "k_", markersize=14,
                        markeredgewidth=2, label="paper" if (i == 0 and j == 0) else None)
        ax.set_xticks(x, methods, rotation=25, ha="right")
        ax.set_ylabel("ARI" if name == "clustering" else "%")
        ax.legend(fontsize=8)
    elif name == "novel-fraction":
        fig, ax = plt.subplots(figsize=(6, 4))
        fr = sorted(rows, key=float)
        xs = [100 * float(f) for f in fr]
        for m in ("ours", "DenStream"):
            mean = np.array([rows[f][f"{m}_ari_all"]["mean"] for f in fr])
            sd = np.array([rows[f][f"{m}_ari_all"]["std"] for f in fr])
            line = ax.errorbar(xs, mean, yerr=sd, marker="o", capsize=3, label=f"{m} (online)")
            ax.plot(xs, [rows[f][f"{m}_ari_hindsight"]["mean"] for f in fr], ":",
                    color=line[0].get_color(), label=f"{m} (hindsight)")
            pp = PAPER["novel-fraction"][m]
            ax.plot([100 * k for k in pp], list(pp.values()), "x", markersize=10, mew=2,
                    color=line[0].get_color(), label=f"paper ({m})")
        ax.set_xlabel("novel classes (%)")
        ax.set_ylabel("ARI")
        ax.legend(fontsize=8)
    elif name == "hyperparameters":
        fig, axes = plt.subplots(1, len(rows), figsize=(4 * len(rows), 3.6))
        for ax, (param, vals) in zip(np.atleast_1d(axes), rows.items()):
            xs = [float(v) for v in vals]
            mean = [vals[v]["ari_all"]["mean"] for v in vals]
            sd = [vals[v]["ari_all"]["std"] for v in vals]
            ax.errorbar(xs, mean, yerr=sd, marker="o", capsize=3, label="ours")
            pp = PAPER["hyperparameters"].get(param, {})
            ax.plot(list(pp), list(pp.values()), "kx", markersize=9, label="paper")
            ax.set_xlabel(param)
            ax.set_ylabel("ARI")
            ax.legend(fontsize=8)
    elif name == "update-threshold":
        fig, ax = plt.subplots(figsize=(6.5, 4))
        for tau, c in agg["curves"].items():
            ax.plot(np.arange(1, len(c["mean"]) + 1), c["mean"], label=f"tau_update = {tau}")
        ax.set_xlabel("novel-routed samples fed")
        ax.set_ylabel("online ARI (mean over repetitions)")
        ax.legend(fontsize=8)
    else:  # pragma: no cover
        raise KeyError(name)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
