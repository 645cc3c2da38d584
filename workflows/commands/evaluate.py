"""``streamosr evaluate FEATURES.csv``: the paper's protocol on a features CSV.

Known classes are drawn at random per repetition; 3/4 of their rows train the
gate, the classifier and the regression; the other 1/4 and every novel row are
streamed in random order. Prints known / novel / overall accuracy, recognition
rate and ARI as mean ± std over the repetitions (``--json``: machine-readable).
Rows with ``valid=False`` (or unusable values) are excluded and counted.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from streamosr.cli import add_command, add_common, emit_json, make_progress
from streamosr.errors import UserError
from streamosr_haptics.operators.messages import PROPERTIES
from streamosr_haptics.workflows.live.spec import check_method

__all__ = ["add_parser", "format_report", "recogniser_settings", "run"]

#: the paper's figures (Tables I-III) for comparison
PAPER = {"known_accuracy": (0.9576, 0.0187), "novel_accuracy": (0.8921, 0.0476),
         "overall_accuracy": (0.9106, 0.0298), "recognition_rate": (0.9558, 0.0161),
         "ari_outliers_as_singletons": (0.701, 0.096)}  # the paper's ARI, beside our headline convention

_ROWS = (
    ("known_accuracy", "known accuracy (gate)", True),
    ("novel_accuracy", "novel accuracy (gate)", True),
    ("overall_accuracy", "overall accuracy (gate)", True),
    ("recognition_rate", "recognition rate (known)", True),
    ("classifier_accuracy", "classifier accuracy (accepted)", True),
    ("ari_outliers_as_singletons", "ARI (outliers as singletons)", False),
    ("ari", "ARI (assigned only)", False),
    ("ari_before_removal", "ARI (online, before removal)", False),
    ("ari_truly_novel", "ARI (truly novel only)", False),
    ("n_clusters", "clusters kept", False),
    ("outliers_removed", "samples removed as outliers", False),
    ("tau_nov", "tau_nov (calibrated)", False),
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "evaluate",
                    "the paper's evaluation protocol on a features CSV", __doc__, raw=False)
    p.add_argument("features", metavar="FEATURES.csv", help="features CSV (as `streamosr estimate` writes)")
    p.add_argument("--repetitions", type=int, default=25, help="random splits (default 25)")
    p.add_argument("--known-classes", type=int, default=None,
                   help="known classes per split (default: 60 %% of the objects, rounded: the paper's 12 of 20)")
    p.add_argument("--seed", type=int, default=0, help="seed of the splits and the recogniser")
    p.add_argument("--method", default="bayes", metavar="{" + ",".join(_method_names()) + "}",
                   help="the recognition method (default bayes: the hierarchical Bayesian recogniser, "
                        "docs/BAYES.md; paper: the paper's gate, classifier and clusterer, which the "
                        "recogniser options below set)")
    add_recogniser_options(p)
    add_common(p)
    p.set_defaults(func=_cmd)


def _method_names() -> list[str]:
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.operators.recogniser.methods import METHODS

    return sorted(METHODS, key="paper".__ne__)  # the paper's first


def add_recogniser_options(p: argparse.ArgumentParser) -> None:
    """Options that set the recogniser (shared with ``replay``)."""
    g = p.add_argument_group("recogniser")
    g.add_argument("--tau-nov", type=float, default=None,
                   help="novelty threshold on ln p(x|Y) (default: calibrated on training data)")
    g.add_argument("--target-novel-rate", type=float, default=0.05,
                   help="calibration target: fraction of known samples called novel (default 0.05)")
    g.add_argument("--alpha", type=float, default=0.4, help="new-cluster centre weight (eq. 10)")
    g.add_argument("--beta", type=float, default=1.5, help="new-cluster variance factor (eq. 11)")
    g.add_argument("--n-gen", type=int, default=40, help="generated points per new cluster")
    g.add_argument("--tau-update", type=int, default=15, help="real points between cluster refits")
    g.add_argument("--tau-out", type=int, default=3, help="clusters with fewer points are outliers")
    g.add_argument("--no-log", action="store_true",
                   help="do not log-transform stiffness and viscosity before standardising")


def recogniser_settings(args: argparse.Namespace) -> dict[str, Any]:
    """``OpenSetRecogniser`` keyword arguments from the options, validated."""
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.operators.recogniser.clusterer import OnlineClusterer
    from streamosr_haptics.operators.recogniser.gate import NoveltyGate

    gate = {"tau_nov": args.tau_nov, "target_novel_rate": args.target_novel_rate}
    clus = {"alpha": args.alpha, "beta": args.beta, "n_gen": args.n_gen,
            "tau_update": args.tau_update, "tau_out": args.tau_out}
    try:
        NoveltyGate(**gate)
        OnlineClusterer(**clus)
    except ValueError as exc:
        raise UserError(f"invalid recogniser option: {exc}") from None
    return {"gate_settings": gate, "clusterer_settings": clus,
            "log_columns": () if args.no_log else ("stiffness", "viscosity")}


def method_settings(args: argparse.Namespace) -> dict[str, Any]:
    """A method other than the paper's runs at its defaults: the paper's options are refused."""
    add_recogniser_options(parser := argparse.ArgumentParser(add_help=False))
    defaults = vars(parser.parse_args([]))
    changed = sorted(k for k, v in defaults.items() if getattr(args, k, v) != v)
    if changed:
        raise UserError(f"--{changed[0].replace('_', '-')} sets the paper's recogniser; --method "
                        f"{args.method} runs at its own defaults")
    return {}


def run(path: str, *, repetitions: int, known_classes: int | None, seed: int,
        settings: dict[str, Any] | None = None, quiet: bool = False,
        method: str = "bayes") -> dict[str, Any]:
    """Read ``path`` and run the protocol with ``method``'s model (``settings`` are its keyword
    arguments); the result of :func:`protocol.evaluate` plus the setup.

    ``known_classes=None``: 60 % of the table's objects with valid rows, rounded (the paper's 12 of 20).
    """
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.operators.recogniser import methods
    from streamosr_haptics.operators.recogniser.features_io import read_features
    from streamosr_haptics.operators.recogniser.protocol import evaluate
    from streamosr_haptics.operators.recognition.split_op import auto_known_classes

    if repetitions < 1:
        raise UserError(f"--repetitions must be >= 1; got {repetitions}")
    table = read_features(path)
    n_classes = len(set(table.labels[table.valid].tolist()))
    if n_classes < 2:
        raise UserError(f"{path}: {n_classes} object(s) with valid rows; the protocol needs at least 2 "
                        "(one known, one novel)")
    if known_classes is None:
        known_classes = auto_known_classes(n_classes)
    if not 1 <= known_classes < max(n_classes, 2):
        raise UserError(f"--known-classes must be in [1, {n_classes - 1}] ({path} has {n_classes} "
                        f"object classes with valid rows); got {known_classes}")
    if table.features != PROPERTIES:  # only some primitives: recognise on their properties
        settings = {**(settings or {}), "features": list(table.features)}
    with make_progress("evaluate", repetitions, unit="repetitions", quiet=quiet) as bar:
        res = evaluate(table, repetitions=repetitions, known_classes=known_classes, seed=seed,
                       settings=settings, progress=bar.update,
                       make_recogniser=lambda split: methods.make(method, seed=split.seed,
                                                                  settings=settings))
    res["setup"] = {"features": str(path), "repetitions": repetitions, "method": method,
                    "known_classes": known_classes, "seed": seed, "settings": settings or {}}
    return res


def format_report(res: dict[str, Any], *, paper: bool = True, excluded: bool = True) -> str:
    """The summary table as text: metric, mean ± std (and the paper's figure), then where the
    definitions are; ``excluded``: list the invalid rows left out, by kind."""
    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.workflows.outcome import reason_kinds

    s = res["summary"]
    rows = res["rows"]
    setup = res.get("setup", {})
    lines = [f"{setup.get('features', '')}: {rows['valid']} valid rows of {rows['total']} "
             f"({rows['invalid']} invalid excluded), {rows['classes']} classes; "
             f"{setup.get('repetitions', '?')} repetitions, {setup.get('known_classes', '?')} known "
             f"classes, seed {setup.get('seed', '?')}"]
    feats = rows.get("features", list(PROPERTIES))
    if list(feats) != list(PROPERTIES):
        lacking = [p for p in PROPERTIES if p not in feats]
        alone = " alone" if len(feats) == 1 else ""
        lines.append(f"  recognised on {', '.join(feats)}{alone}: no valid row has "
                     f"{', '.join(lacking)} (a session without those primitives); the models use "
                     "the Gaussians' marginals over the properties there are")
    if excluded:
        for reason, n in reason_kinds(rows["invalid_reasons"]).items():
            lines.append(f"  excluded: {n} x {reason}")
    lines.append(f"{'metric':<32} {'mean ± std':>18}   {'paper' if paper else ''}")
    for key, title, pct in _ROWS:
        if key not in s:
            continue
        m, sd = s[key]["mean"], s[key]["std"]
        val = f"{100 * m:6.2f} ± {100 * sd:5.2f} %" if pct else f"{m:8.3f} ± {sd:6.3f}  "
        ref = ""
        if paper and key in PAPER:
            pm, ps = PAPER[key]
            ref = f"{100 * pm:6.2f} ± {100 * ps:5.2f} %" if pct else f"{pm:.3f} ± {ps:.3f}"
        lines.append(f"{title:<32} {val:>18}   {ref}")
    lines.append("(each metric's definition: `streamosr evaluate --json`, \"definitions\"; docs/RECOGNISER.md)")
    return "\n".join(lines)


def training_warnings(path: str) -> list[str]:
    """Warnings when the features are too few per class to trust the protocol's numbers.

    Each repetition trains on 3/4 of a known class's valid rows: fewer than 10
    training rows per class make tau_nov (a quantile of training scores) and the
    class statistics unreliable.
    """
    from collections import Counter

    # deferred: the CLI imports every command module to build its parser
    from streamosr_haptics.operators.recogniser.features_io import read_features

    table = read_features(path)
    counts = Counter(str(o) for o, v in zip(table.labels, table.valid) if v)
    if not counts:
        return []
    least = min(counts.values())
    train = int(least * 0.75)
    if train >= 10:
        return []
    few = sorted(c for c, n in counts.items() if n == least)
    return [f"{train} training rows per class for {', '.join(few[:3])}{' ...' if len(few) > 3 else ''} "
            f"({least} valid rows, 3/4 train): tau_nov and the class statistics are unreliable "
            "(at least 14 valid rows per object give 10 training rows)"]


def _cmd(args: argparse.Namespace) -> int:
    check_method(args.method)  # an unknown one: one line naming --method and the choices
    settings = recogniser_settings(args) if args.method == "paper" else method_settings(args)
    res = run(args.features, repetitions=args.repetitions, known_classes=args.known_classes,
              seed=args.seed, settings=settings, quiet=args.json, method=args.method)
    warnings = training_warnings(args.features)
    res.setdefault("setup", {})["warnings"] = warnings
    for w in warnings:
        print(f"streamosr: warning: {w}", file=sys.stderr)
    if args.json:
        out = {k: {"mean": v["mean"], "std": v["std"]} for k, v in res["summary"].items()}
        out["per_repetition"] = res["repetitions"]
        out["rows"] = res["rows"]
        out["setup"] = res["setup"]
        out["paper"] = {k: {"mean": m, "std": s} for k, (m, s) in PAPER.items()}
        out["definitions"] = DEFINITIONS
        emit_json(out)
    else:
        print(format_report(res))
    return 0


DEFINITIONS = {
    "known_accuracy": "truly known test samples the gate called known / truly known test samples",
    "novel_accuracy": "truly novel samples the gate called novel / truly novel samples",
    "overall_accuracy": "correct gate decisions / all streamed samples",
    "recognition_rate": "truly known samples called known and given their class / truly known samples",
    "classifier_accuracy": "correct classes / truly known samples the gate accepted",
    "ari": "ARI over all samples routed to the clusterer (true label = object), after end-of-stream "
           "outlier removal, removed samples excluded",
    "ari_outliers_as_singletons": "same samples, each removed sample counted as its own cluster",
    "ari_before_removal": "online ARI after the last sample, before outlier removal",
    "ari_truly_novel": "ARI over truly novel routed samples only, removed samples excluded",
}


if __name__ == "__main__":  # pragma: no cover
    from streamosr.cli import main

    sys.exit(main(["evaluate", *sys.argv[1:]]))
