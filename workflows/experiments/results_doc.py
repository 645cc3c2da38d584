"""``docs/RESULTS.md``: every table beside the paper's numbers, with computed comments."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from streamosr_haptics.workflows.experiments.methods import BAYES
from streamosr_haptics.workflows.experiments.report_study import paired
from streamosr_haptics.workflows.experiments.search import DEFAULT_TUNER

__all__ = ["write_results_doc"]

_CAVEATS = """\
## What differs from the paper, whatever the numbers

- **Data.** The paper used 20 real objects explored by the HMan robot (not public). These runs use
  {data}. Absolute values are therefore not expected to match; the comparison that carries over is
  the *ranking* of methods and the *shape* of the curves.
- **Tuning.** Every method, ours included, is tuned per repetition on the training split only, with
  the same budget ({budget} configurations of its search space, chosen by the {tuner} tuner) and the
  same pseudo-novel validation rule (`docs/BASELINES.md`); ours' space covers alpha in [0, 1], beta
  in [1, 4] and the ridge lambda of its regression. The paper says only that its hyperparameters
  were grid-searched. The rows "ours (defaults)" / "... (paper values)" are untuned: tau_nov
  calibrated for 5 % of known samples called novel, alpha = 0.4, beta = 1.5, N_gen = 40,
  tau_update = 15, lambda = 1.
- **ARI.** One convention is the headline everywhere (README, `docs/RECOGNISER.md`, here): every
  sample the gate routed to clustering counts, a noise / removed-outlier sample as its own
  cluster (the same rule for every method). "assigned only" drops those samples (this favours
  methods that discard many) and is a labelled column. The paper does not say which it used.
- **Online and hindsight.** The paper's setting is online: Table III's headline is the labels each
  method gave at arrival; "hindsight" relabels every sample with the final model (a river
  clusterer's `predict_one` after the stream, a batch method's output, our final clusters). Batch
  methods (K-means, IOKM, DBSCAN) are marked: their online labels are a re-run on the samples so
  far, and IOKM makes passes x (K - 1) full sweeps.
- **Figures 3-5.** The paper's figures are not in its source; the "paper" values shown are the ones
  its text states.
- **DenStream** is river's own (0.27.0: its three bugs of 0.26.x fixed upstream), with the one
  fix river still needs, `predict_one` not mutating the micro-clusters
  (`operators/baselines/denstream.py`, per river version); **IOKM** is reconstructed from the same group's
  published description (`docs/BASELINES.md`); the **VAE** is a small numpy VAE.
"""


def _bayes_summary(rows: Any) -> list[str]:
    """One bullet on the hierarchical Bayes method's rows (an extra method; absent: nothing)."""
    nov, cla, clu = rows("novelty"), rows("classification"), rows("clustering")
    if not nov or BAYES not in nov:
        return []
    d = f"{BAYES} (defaults)"
    parts = [f"overall accuracy {100 * nov[BAYES]['overall_accuracy']['mean']:.1f} % tuned, "
             f"{100 * nov[d]['overall_accuracy']['mean']:.1f} % at its defaults"]
    if cla and BAYES in cla:
        parts.append(f"recognition rate {100 * cla[BAYES]['recognition_rate']['mean']:.1f} % / "
                     f"{100 * cla[d]['recognition_rate']['mean']:.1f} %")
    if clu and BAYES in clu:
        parts.append(f"online ARI {clu[BAYES]['ari_all']['mean']:.3f} tuned and "
                     f"{clu[d]['ari_all']['mean']:.3f} at its defaults on the samples ours routed, "
                     f"{clu[d + ', own gate']['ari_all']['mean']:.3f} on the samples its own gate "
                     f"routed (hindsight {clu[d + ', own gate']['ari_hindsight']['mean']:.3f})")
    return [f"- **{BAYES} (extra rows; `operators/recogniser/hierarchical.py`).** "
            + "; ".join(parts) + ". The paper's method stays as published beside it."]


def _summary(results: dict[str, Any]) -> list[str]:
    """The headline comparisons, computed from the aggregates (only for experiments that ran)."""
    out = []

    def rows(name: str) -> dict[str, Any] | None:
        return results[name]["aggregate"]["rows"] if name in results else None

    nov = rows("novelty")
    if nov:
        best = max((m for m in nov if m != "ours (defaults)"),
                   key=lambda m: nov[m]["overall_accuracy"]["mean"])
        nno_known = 100 * nov["NNO"]["known_accuracy"]["mean"]
        out.append(f"- **Novelty (Table I).** Best overall accuracy: {best} "
                   f"({100 * nov[best]['overall_accuracy']['mean']:.1f} %); ours tuned "
                   f"{100 * nov['ours']['overall_accuracy']['mean']:.1f} %, ours with its default "
                   f"calibration {100 * nov['ours (defaults)']['overall_accuracy']['mean']:.1f} % "
                   "(paper: ours best, 91.1 %). NNO's known accuracy is "
                   f"{nno_known:.1f} % (paper: 72.3 %, its weak point)"
                   + (", so its weakness does not reproduce here." if nno_known > 85 else "."))
    cla = rows("classification")
    if cla:
        best = max(cla, key=lambda m: cla[m]["recognition_rate"]["mean"])
        rr = {m: 100 * cla[m]["recognition_rate"]["mean"] for m in cla}
        same_gate = [rr[m] for m in ("ours", "ours, but MLP", "ours, but SVM") if m in rr]
        spread = max(same_gate) - min(same_gate)
        gap = min(same_gate) - rr.get("Isolation Forest + NB", min(same_gate))
        text = (f"- **Recognition (Table II).** Best: {best} ({rr[best]:.1f} %); ours "
                f"{rr['ours']:.1f} % (paper 95.6 %). NB, MLP and SVM behind our gate are within "
                f"{spread:.1f} points of each other")
        text += (f", while Isolation Forest + NB is {gap:.1f} points below: as in the paper, the "
                 "gate matters more than the classifier." if gap > spread else ".")
        out.append(text)
    clu = rows("clustering")
    if clu:
        base = {m: clu[m]["ari_all"]["mean"] for m in
                ("K-means", "IOKM", "DBSCAN", "DenStream", "DBSTREAM") if m in clu}
        top = max(base, key=base.get)
        online = {m: base[m] for m in ("DenStream", "DBSTREAM") if m in base}
        ours = clu["ours"]["ari_all"]["mean"]
        text = (f"- **Clustering (Table III, online ARI).** ours {ours:.3f} (tuned; "
                f"{clu['ours (paper values)']['ari_all']['mean']:.3f} at the paper's values) is "
                f"{'above' if ours > base[top] else 'below'} the best baseline, {top} "
                f"{base[top]:.3f}{' (batch, given the true K)' if top in ('K-means', 'IOKM') else ' (batch)' if top == 'DBSCAN' else ''}")
        if online:
            otop = max(online, key=online.get)
            text += (f", and {'above' if ours > online[otop] else 'below'} the best online "
                     f"baseline, {otop} {online[otop]:.3f} (hindsight "
                     f"{clu[otop]['ari_hindsight']['mean']:.3f})")
        text += " (paper: ours best, 0.701, baselines 0.60-0.67)."
        if "ours, improved" in clu:
            text += (f" ours, improved (an extra row): "
                     f"{clu['ours, improved']['ari_all']['mean']:.3f}.")
        rnd, vae = clu["ours, but random"]["ari_all"]["mean"], clu["ours, but VAE"]["ari_all"]["mean"]
        rp = clu.get("ours, but random (paper values)", {}).get("ari_all", {}).get("mean", np.nan)
        vp = clu.get("ours, but VAE (paper values)", {}).get("ari_all", {}).get("mean", np.nan)
        text += (f" Random parameters: {rnd:.3f} tuned, {rp:.3f} at the paper's values (paper "
                 f"0.120); the VAE estimator: {vae:.3f} tuned, {vp:.3f} at the paper's values "
                 "(paper 0.001).")
        out.append(text)
    out += _bayes_summary(rows)
    tun = rows("tuning")
    if tun:
        v = results["tuning"]["aggregate"]["verdict"]
        out.append(f"- **Tuning.** At the default budget ({v['budget']}), TPE against grid over ours "
                   f"and the two best baselines of each table: {v['wins']} wins / {v['ties']} ties /"
                   f" {v['losses']} losses per repetition, mean difference "
                   f"{v['mean_difference']:+.4f}; the better tuner here: {v['better']}.")
    nf = rows("novel-fraction")
    if nf:
        wins = [f for f in nf if nf[f]["ours_ari_all"]["mean"] > nf[f]["DenStream_ari_all"]["mean"]]
        fr = sorted(nf, key=float)
        falls = all(nf[fr[0]][f"{m}_ari_all"]["mean"] > nf[fr[-1]][f"{m}_ari_all"]["mean"]
                    for m in ("ours", "DenStream"))
        hw = [f for f in nf
              if nf[f]["ours_ari_all"]["mean"] > nf[f]["DenStream_ari_hindsight"]["mean"]]
        out.append("- **Novel share (Fig. 3).** "
                   + ("Both decline as novel classes grow, as in the paper; " if falls else "")
                   + f"ours is above (fixed-configuration) DenStream at {len(wins)} of {len(nf)} "
                   f"shares by online ARI, and at {len(hw)} of {len(nf)} against DenStream "
                   "relabelled in hindsight (paper: from 40 % on).")
    hp = rows("hyperparameters")
    if hp:
        parts = []
        for param in hp:
            vals = hp[param]
            xs = [float(v) for v in vals]
            ys = [vals[v]["ari_all"]["mean"] for v in vals]
            arg = xs[int(np.argmax(ys))]
            parts.append(f"{param}: ARI {ys[0]:.2f} at {xs[0]:g}, best {max(ys):.2f} at {arg:g}, "
                         f"{ys[-1]:.2f} at {xs[-1]:g}")
        out.append("- **Hyperparameters (Fig. 4).** " + "; ".join(parts) + " (paper: alpha rises "
                   "from 0.62 to 0.70 at 0.4 then flat; beta peaks at 1.5; N_gen rises from 0.20 "
                   "and saturates at 40).")
    ut = rows("update-threshold")
    if ut:
        best = max(ut, key=lambda t: ut[t]["ari_all"]["mean"])
        finals = [r["ari_all"]["mean"] for r in ut.values()]
        curves = results["update-threshold"]["aggregate"]["curves"]
        c = np.asarray(curves[best]["mean"])
        head = c[: max(2, len(c) // 2)]
        span = max(finals) - min(finals)
        text = (f"- **tau_update (Fig. 5).** Final ARI spans {f'{span:.3f}' if np.isfinite(span) else 'n/a'} "
                f"across tau_update (best {best}; the paper: 15, by about 0.02).")
        if len(head):
            at = int(np.argmin(head)) + 1
            text += (f" The mean online curve (tau_update {best}) is lowest, {float(head.min()):.2f}, "
                     f"after {at} samples and ends at {c[-1]:.2f} (paper: from 0.96 down to 0.6 within "
                     "the first 5 samples, then recovering to about 0.7).")
        else:  # a repetition whose clusterer got no sample cuts the mean curve to nothing
            text += " No mean online curve: in some repetition no sample reached the clusterer."
        out.append(text)
    return out


def write_results_doc(results: dict[str, Any], texts: dict[str, str], out: Path,
                      report: Path) -> None:
    """Write the report to ``report``, linking the figures in ``out``."""
    setup = results["setup"]
    report.parent.mkdir(parents=True, exist_ok=True)
    rel = os.path.relpath(out, report.parent)
    data = {"true": "the simulator's true mechanical properties (no estimation noise) of the full "
                    "simulated session, 20 objects x 25 explorations",
            "estimated": "the features estimated from the full simulated session (20 objects x 25 "
                         "explorations) by our estimators",
            "user": f"the features in {setup['features']}"}[setup["features_kind"]]
    caveats = _CAVEATS.format(data=data, budget=setup.get("budget", 12),
                              tuner=setup.get("tuner", "grid"))
    lines = [
        "# Results: the paper's evaluation with our recogniser and the baselines",
        "",
        "Generated by `streamosr experiment all"
        + (f" --repetitions {setup['repetitions']}" if setup["repetitions"] != 25 else "")
        + (" --quick" if setup["quick"] else "")
        + (f" --seed {setup['seed']}" if setup["seed"] else "")
        + (f" --tuner {setup['tuner']}" if setup.get("tuner", DEFAULT_TUNER) != DEFAULT_TUNER
           else "")
        + f"` on {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} "
        f"({setup['wall_s']:.0f} s with --jobs {setup['jobs']}). Do not edit by hand.",
        "",
        f"Features: {setup['features']} ({setup['rows_used']} rows used of {setup['rows_total']}, "
        f"{setup['classes']} classes). Protocol: {setup['known_classes']} known classes drawn per "
        "repetition, 3/4 of their rows train, the rest plus every novel row are streamed in random "
        "order (`operators/recogniser/protocol.py`); mean ± std over "
        f"{setup['repetitions']} repetitions.",
        "",
        "## Summary", "",
        *_summary(results),
        "",
        caveats,
        *_analysis(results),
    ]
    for name, md in texts.items():
        md = md.replace(f"]({name}.png)", f"]({rel}/{name}.png)")
        # the setup is stated once above
        md = "\n".join(line for line in md.splitlines() if not line.startswith("Features: "))
        lines += [md.replace("\n\n\n", "\n\n"), ""]
    lines += ["## Run", "",
              f"{setup['repetitions']} repetitions, {setup['folds']} tuning folds, "
              f"--jobs {setup['jobs']}: {setup['wall_s']:.0f} s wall time, "
              f"{setup.get('cpu_s', float('nan')):.0f} s CPU time on this machine "
              f"({os.cpu_count()} CPUs, shared).", ""]
    report.write_text("\n".join(lines))


def _analysis(results: dict[str, Any]) -> list[str]:
    """"Where ours wins and loses": statements computed from Table III and the oracle experiment."""
    if "clustering" not in results:
        return []
    clu = results["clustering"]["aggregate"]["rows"]
    out = ["## Where ours wins and loses", ""]

    def m(row: str, key: str = "ari_all") -> float:
        return clu[row][key]["mean"]

    baselines = [b for b in ("K-means", "IOKM", "DBSCAN", "DenStream", "DBSTREAM") if b in clu]
    beaten = [b for b in baselines if m("ours") > m(b)]
    lost = [b for b in baselines if m("ours") <= m(b)]

    def wtl(a: str, b: str) -> str:
        p = paired(clu[a]["ari_all"]["values"], clu[b]["ari_all"]["values"])
        return f"{p['wins']}/{p['ties']}/{p['losses']}"

    out.append("- **Against the baselines (online ARI, ours tuned; wins/ties/losses per "
               "repetition).** Ours is above " + (", ".join(f"{b} ({m(b):.3f}, {wtl('ours', b)})"
                                                          for b in beaten) or "none")
               + "; at or below " + (", ".join(f"{b} ({m(b):.3f}, {wtl('ours', b)})" for b in lost)
                                     or "none") + f" (ours {m('ours'):.3f}).")
    drop = {b: m(b, "ari_hindsight") - m(b) for b in baselines}
    ours_drop = m("ours", "ari_hindsight") - m("ours")
    out.append("- **Online against hindsight.** Relabelled by its final model a method gains: "
               + ", ".join(f"{b} {d:+.3f}" for b, d in drop.items())
               + f"; ours {ours_drop:+.3f}. The stream baselines' models settle late (their "
               "early labels come from a model of a few samples), and the batch methods see every "
               "routed sample before answering; ours fixes each label when the sample arrives. "
               "K-means and IOKM are also handed the true number of novel classes.")
    if "oracle" in results:
        o = results["oracle"]["aggregate"]
        rows, d = o["rows"], o["diagnostics"]
        names = list(rows)
        base = rows[names[0]]["ari_all"]["mean"]
        tm, tv, tb = (rows[n]["ari_all"]["mean"] for n in names[1:4])
        direct = rows[names[4]]["ari_all"]["mean"]
        weak = "centre" if (tm - base) > (tv - base) else "spread"
        text = (f"- **The estimate (oracle table below).** With the regression's estimate ours "
                f"scores {base:.3f} (paper values). Replacing the predicted centre by the true "
                f"class mean gives {tm:.3f} ({tm - base:+.3f}), the predicted variance by the true "
                f"one {tv:.3f} ({tv - base:+.3f}), both {tb:.3f} ({tb - base:+.3f}); the true "
                f"parameters used directly {direct:.3f}.")
        if d:
            text += (f" The regression's centre lies a median {d['centre_regression']['mean']:.2f} "
                     f"class standard deviations from the true mean (the paper's mixed centre "
                     f"{d['centre_paper']['mean']:.2f}), where the founding sample itself is "
                     f"{d['centre_sample']['mean']:.2f} away; its variance is "
                     f"{'about right' if 0.7 < d['var_ratio']['mean'] < 1.4 else 'off'} (median "
                     f"ratio to the true variance {d['var_ratio']['mean']:.2f}).")
        text += f" The measured weakness is the predicted {weak}, not the " \
                f"{'spread' if weak == 'centre' else 'centre'}."
        out.append(text)
        lam = o["lambda"]
        best = max(lam, key=lambda v: lam[v]["validation"]["mean"])
        out.append("- **Ridge lambda.** On the training split's inner folds the validation ARI is "
                   "highest at lambda = " + best + f" ({lam[best]['validation']['mean']:.3f}; "
                   f"lambda = 1: {lam['1.0']['validation']['mean']:.3f}, lambda = 100: "
                   f"{lam['100.0']['validation']['mean']:.3f}), so lambda is tuned with alpha and "
                   "beta in Table III rather than fixed (a grid of 12 has room for one lambda, "
                   "0.1, the middle of its log range 0.001-10; TPE searches it). Choosing it by the regression's own "
                   "leave-one-class-out error instead gives test ARI "
                   f"{o['loco']['test']['mean']:.3f}.")
    if "ours, but random" in clu:
        chosen = results["clustering"]["aggregate"].get("chosen", {})

        def alpha(row: str) -> str:
            c = chosen.get(row, {})
            a = c.get("median", {}).get("alpha")
            return "–" if a is None else f"{a}"

        out.append(f"- **The regression against random parameters, tuned.** Median chosen "
                   f"alpha: random {alpha('ours, but random')}, ours {alpha('ours')} (alpha 1 = "
                   f"the founding sample as centre, only the spread estimated): random "
                   f"{m('ours, but random'):.3f} against ours {m('ours'):.3f} "
                   f"({wtl('ours', 'ours, but random')} for ours per repetition). At the paper's "
                   f"values (alpha 0.4) the regression's centre carries weight and random drops to "
                   f"{m('ours, but random (paper values)'):.3f} (ours "
                   f"{m('ours (paper values)'):.3f}).")
    if "ours, improved" in clu:
        out.append(f"- **Ours, improved** (`operators/recogniser/cluster_estimators.py`: the "
                   "founding sample as centre, the mean of the real points after every point, "
                   "the regression only as the prior of a Bayesian spread): Table III "
                   f"{m('ours, improved'):.3f} against ours {m('ours'):.3f} "
                   f"({wtl('ours, improved', 'ours')} per repetition) and ours at the paper's values "
                   f"{m('ours (paper values)'):.3f} ({wtl('ours, improved', 'ours (paper values)')})."
                   " It is an extra row; the paper's method stays as published.")
    return [*out, ""]
