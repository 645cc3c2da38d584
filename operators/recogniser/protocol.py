"""The paper's evaluation protocol (section V.B) on a feature table.

Per repetition r = 0 .. repetitions-1: ``known_classes`` classes are drawn at
random; 3/4 of each known class's rows (rounded, at least one row kept for
testing) train the gate, the classifier and the regression; the other rows of
the known classes plus every row of the novel classes are streamed in a random
order. All randomness of repetition r comes from ``SeedSequence([seed, r])``,
so one repetition can be rerun alone and does not depend on the others.

Reusable pieces (the baselines of ``streamosr experiment`` use them):

- :func:`splits` yields :class:`Split` (train / test row indices, test in stream order);
- :func:`run_stream` fits any recogniser with the
  :class:`~streamosr_haptics.operators.recogniser.open_set.OpenSetRecogniser` interface on a split
  and streams the test rows through it, returning a :class:`StreamResult`
  (decisions, per-step metrics, final metrics);
- :func:`evaluate` runs all repetitions and summarises mean ± std.

ARI conventions (the paper leaves them open): ``ari`` covers every sample the gate
routed to the clusterer (a known object let through counts with its own label)
after outlier removal, removed samples excluded; ``ari_outliers_as_singletons``
keeps removed samples, each as its own cluster; ``ari_before_removal`` is the
online value after the last sample; ``ari_truly_novel`` covers truly novel
routed samples only (outliers excluded).

The splits are :mod:`~streamosr_haptics.operators.recogniser.splits`'s (re-exported here).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from streamosr_haptics.operators.messages import PROPERTIES
from streamosr_haptics.operators.recogniser.ari import RecognitionMonitor, adjusted_rand
from streamosr_haptics.operators.recogniser.features_io import FeatureTable
from streamosr_haptics.operators.recogniser.open_set import OpenSetRecogniser
from streamosr_haptics.operators.recogniser.promotion import AutoPromotion, promote
from streamosr_haptics.operators.recogniser.splits import (
    Split,
    prepare_table,
    split_at,
    split_seed,
    splits,
)

__all__ = [
    "METRICS",
    "Split",
    "StreamResult",
    "evaluate",
    "prepare_table",
    "run_stream",
    "split_at",
    "split_seed",
    "splits",
    "summarise",
]

#: the headline metrics, in report order
METRICS: tuple[str, ...] = (
    "known_accuracy", "novel_accuracy", "overall_accuracy", "recognition_rate",
    "classifier_accuracy", "ari", "ari_outliers_as_singletons", "ari_before_removal",
    "ari_truly_novel", "n_clusters", "n_novel_classes", "outliers_removed", "n_routed", "tau_nov",
)


@dataclass
class StreamResult:
    """Decisions and metrics of one split streamed through a recogniser.

    Arrays are aligned with ``split.test`` (stream order). ``curve[name]`` is the
    running metric after each decision (before end-of-stream outlier removal).
    """

    split: Split
    truth_known: np.ndarray
    known: np.ndarray
    score: np.ndarray
    label: np.ndarray
    cluster: np.ndarray
    outlier: np.ndarray
    metrics: dict[str, float]
    curve: dict[str, np.ndarray] = field(default_factory=dict)
    promotions: list[dict[str, Any]] = field(default_factory=list)


def run_stream(
    X: np.ndarray,
    labels: np.ndarray,
    split: Split,
    recogniser: Any = None,
    *,
    on_step: Callable[[int, Any, dict[str, Any]], None] | None = None,
    settings: dict[str, Any] | None = None,
    promote_after: int = 0,
    auto_promotion: AutoPromotion | None = None,
) -> StreamResult:
    """Fit ``recogniser`` on ``split.train`` and stream ``split.test`` through it.

    ``recogniser`` needs ``fit(X, y)``, ``learn_one(x) -> Step`` and ``finish() ->
    removed stream positions`` (:class:`OpenSetRecogniser` has them); ``None``
    builds ours seeded with ``split.seed`` and ``settings`` (keyword arguments of
    :class:`OpenSetRecogniser`). ``on_step(k, step, metrics)`` is called after each
    decision. ``X`` are raw features, ``labels`` the true object labels.

    Promotion mode (:mod:`~streamosr_haptics.operators.recogniser.promotion`; our recogniser, or
    a model with the generic promotion interface, see :func:`_promotions_now`):
    ``promote_after = n > 0`` promotes a cluster as soon as it holds n samples, named
    by the majority true label of its samples (what a user shown them would say);
    ``auto_promotion`` applies that rule instead (names ``auto-<id>``). Each
    promotion is listed in ``StreamResult.promotions`` with the stream position
    after which it happened.
    """
    X = np.asarray(X, float)
    labels = np.asarray(labels).astype(str)
    if recogniser is None:
        recogniser = OpenSetRecogniser(seed=split.seed, **(settings or {}))
    recogniser.fit(X[split.train], labels[split.train])
    known_set = set(split.known)
    n = len(split.test)
    truth_known = np.array([labels[i] in known_set for i in split.test], dtype=bool)
    known = np.zeros(n, bool)
    score = np.full(n, np.nan)
    label = np.empty(n, dtype=object)
    cluster = np.full(n, -1, dtype=int)
    monitor = RecognitionMonitor()
    curve_keys = ("ari", "known_accuracy", "novel_accuracy", "overall_accuracy", "recognition_rate")
    curve = {k: np.full(n, np.nan) for k in curve_keys}
    promotions: list[dict[str, Any]] = []
    for k, i in enumerate(split.test):
        step = recogniser.learn_one(X[i])
        known[k], score[k], label[k], cluster[k] = step.known, step.score, step.label, step.cluster
        if not step.known and (promote_after > 0 or auto_promotion is not None):
            promotions += _promotions_now(recogniser, step.cluster, k, split, labels,
                                          promote_after, auto_promotion)
        m = monitor.update(truth_known=bool(truth_known[k]), known=step.known,
                           true_label=str(labels[i]), label=step.label, index=k)
        for key in curve_keys:
            curve[key][k] = m[key]
        if on_step is not None:
            on_step(k, step, m)
    before = monitor.metrics()["ari"]
    removed = recogniser.finish()
    outlier = np.zeros(n, bool)
    outlier[removed] = True
    final = monitor.remove_outliers(list(removed))
    routed = ~known
    true_routed = labels[split.test][routed]
    pred = label[routed].astype(str).copy()
    out_r = outlier[routed]
    pred[out_r] = [f"outlier-{j}" for j in range(int(out_r.sum()))]
    metrics = {k: final[k] for k in ("known_accuracy", "novel_accuracy", "overall_accuracy",
                                     "recognition_rate", "classifier_accuracy", "ari",
                                     "ari_truly_novel", "n_routed")}
    metrics["ari_outliers_as_singletons"] = (adjusted_rand(true_routed, pred)
                                             if len(pred) else float("nan"))
    metrics["ari_before_removal"] = before
    kept = routed & ~outlier
    metrics["n_clusters"] = len(set(cluster[kept].tolist()))
    metrics["n_novel_classes"] = len(set(labels[split.test][~truth_known].tolist()))
    metrics["outliers_removed"] = int(outlier.sum())
    metrics["tau_nov"] = float(getattr(recogniser.gate, "tau_nov_", np.nan)
                               if hasattr(recogniser, "gate") else getattr(recogniser, "tau_nov_", np.nan))
    label[outlier] = "outlier"
    return StreamResult(split, truth_known, known, score, label.astype(str), cluster, outlier,
                        metrics, curve, promotions)


def _promotions_now(rec: Any, cluster: int, k: int, split: Split, labels: np.ndarray, n: int,
                    auto: AutoPromotion | None) -> list[dict[str, Any]]:
    """Promote what is due after stream position ``k`` (cluster ``cluster`` just grew).

    Our recogniser is reached through its clusterer step; a plain model with the generic
    interface (``cluster_members(c)`` -> stream positions, ``cluster_size(c)``,
    ``promote(c, name)`` -> :class:`Promotion`, ``promotion_candidates(min_samples,
    max_spread)``; :class:`~streamosr_haptics.operators.recogniser.hierarchical.BayesOpenSet`)
    through those methods.
    """
    if hasattr(rec, "promotion_candidates"):
        def truth(c: int) -> np.ndarray:
            return labels[split.test[np.asarray(rec.cluster_members(c), dtype=int)]]

        size = rec.cluster_size
        candidates = lambda: rec.promotion_candidates(auto.min_samples, auto.max_spread)  # noqa: E731
        do_promote = rec.promote
    else:
        cl = rec.clusterer

        def truth(c: int) -> np.ndarray:  # true labels of the cluster's samples
            return labels[split.test[np.asarray(rec.routed_)[cl.cluster(c).members]]]

        size = lambda c: cl.cluster(c).n_real  # noqa: E731
        candidates = lambda: auto.candidates(cl)  # noqa: E731
        do_promote = lambda c, name: promote(rec, c, name)  # noqa: E731

    if auto is not None:
        due = [(c, f"{auto.prefix}{c}") for c in candidates()]
    else:
        if hasattr(rec, "cluster_ids") and cluster not in rec.cluster_ids():
            return []  # the cluster the sample founded or joined is gone: merged or joined a class
        if size(cluster) < n:
            return []
        names, counts = np.unique(truth(cluster), return_counts=True)
        due = [(cluster, str(names[np.argmax(counts)]))]
    out = []
    for c, name in due:
        t = truth(c)
        names, counts = np.unique(t, return_counts=True)
        p = do_promote(c, name)
        out.append({"after": k, **p.to_json(), "majority": str(names[np.argmax(counts)]),
                    "purity": float(counts.max() / len(t))})
    return out


def summarise(per_rep: list[dict[str, float]]) -> dict[str, dict[str, Any]]:
    """mean, std (population, as numpy) and the values of every metric over repetitions."""
    out: dict[str, dict[str, Any]] = {}
    for k in per_rep[0] if per_rep else ():
        v = np.array([r[k] for r in per_rep], dtype=float)
        ok = v[np.isfinite(v)]
        out[k] = {"mean": float(ok.mean()) if len(ok) else float("nan"),
                  "std": float(ok.std()) if len(ok) else float("nan"),
                  "values": v.tolist()}
    return out


def evaluate(
    table: FeatureTable,
    *,
    repetitions: int = 25,
    known_classes: int = 12,
    seed: int = 0,
    settings: dict[str, Any] | None = None,
    make_recogniser: Callable[[Split], Any] | None = None,
    progress: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Run the protocol on ``table``'s valid rows; summary, per-repetition metrics, counts.

    ``make_recogniser(split)`` overrides the recogniser (default: ours with
    ``settings`` and the split's seed). Returns ``{"summary": {metric: {mean, std,
    values}}, "repetitions": [...], "rows": {...}}``.
    """
    log_cols = tuple((settings or {}).get("log_columns", ("stiffness", "viscosity")))
    prepared = prepare_table(table, log_cols)
    valid = prepared.valid_rows()
    if valid.features != PROPERTIES:  # a session with only some primitives: their properties
        settings = {**(settings or {}), "features": list(valid.features)}
    per_rep, reps = [], []
    for split in splits(valid.labels, repetitions=repetitions, known_classes=known_classes, seed=seed):
        rec = make_recogniser(split) if make_recogniser else None
        res = run_stream(valid.Xf, valid.labels, split, rec, settings=settings)
        per_rep.append(res.metrics)
        reps.append({"repetition": split.repetition, "seed": split.seed, "known": list(split.known),
                     **res.metrics})
        if progress is not None:
            progress(split.repetition + 1)
    return {
        "summary": summarise(per_rep),
        "repetitions": reps,
        "rows": {"total": len(table), "valid": len(valid), "invalid": len(table) - len(valid),
                 "invalid_reasons": prepared.invalid_reasons(),
                 "classes": len(np.unique(valid.labels)), "features": list(valid.features)},
    }
