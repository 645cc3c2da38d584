"""``streamosr experiment tuning``: grid against optuna's TPE at equal budgets.

Per repetition, for ours and the two best baselines of each table (by the
tables' headline score in the same run), both tuners search the method's space
(:data:`~streamosr_haptics.workflows.experiments.methods.SPACES`) with the same validation rule
as the tables (:mod:`streamosr_haptics.workflows.experiments.tuning`), at each budget of
:data:`BUDGETS`. The grid of budget ``b`` is :func:`~streamosr_haptics.workflows.experiments.search.grid`;
TPE runs once with the largest budget and the best of its first ``b`` trials is
its choice at ``b`` (TPE's trials do not depend on the budget).

The *test score* of a chosen configuration is the validation metric applied to
the repetition's test split (fitted on its whole training split): gate
accuracy on the test stream (novelty), accuracy on the known test rows
(classification; the classifier alone), ARI (all routed) of the test rows our
default gate routes (clustering).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from streamosr_haptics.operators.recogniser.protocol import Split
from streamosr_haptics.workflows.experiments.methods import (
    SPACES,
    make_classifier,
    make_detector,
    ours_gate,
    set_gate_rate,
)
from streamosr_haptics.workflows.experiments.search import (
    BUDGETS,
    QUICK_BUDGETS,
    best_of_first,
    search,
)
from streamosr_haptics.workflows.experiments.tuning import (
    ari_all,
    classifier_objectives,
    cluster_routed,
    clusterer_objectives,
    config_key,
    inner_splits,
    memoised,
    novelty_objectives,
    scale,
)

__all__ = ["BUDGETS", "QUICK_BUDGETS", "pick_methods", "tuning_task"]

#: the score each table's methods are ranked by to pick the two best baselines
_HEADLINE = {"novelty": "overall_accuracy", "classification": "recognition_rate",
             "clustering": "ari_all"}
#: the baselines of each table that have hyperparameters of their own
_CANDIDATES = {"novelty": ("Isolation Forest", "GMM", "NNO"),
               "classification": ("ours, but MLP", "ours, but SVM"),
               "clustering": ("K-means", "IOKM", "DBSCAN", "DenStream", "DBSTREAM")}


def pick_methods(tables: dict[str, dict[str, Any]]) -> dict[str, list[str]]:
    """``{table: ["ours", best baseline, second best]}`` from the tables' aggregate rows.

    >>> rows = {"novelty": {"GMM": {"overall_accuracy": {"mean": .9}},
    ...                     "NNO": {"overall_accuracy": {"mean": .8}},
    ...                     "Isolation Forest": {"overall_accuracy": {"mean": .7}}}}
    >>> pick_methods(rows)["novelty"]
    ['ours', 'GMM', 'NNO']
    """
    out = {}
    for table, rows in tables.items():
        key = _HEADLINE[table]
        ranked = sorted((m for m in _CANDIDATES[table] if m in rows),
                        key=lambda m: -rows[m][key]["mean"])
        out[table] = ["ours", *ranked[:2]]
    return out


def _test_scorer(table: str, name: str, X: np.ndarray, labels: np.ndarray, split: Split,
                 seed: int):
    Xtr, ytr = X[split.train], labels[split.train]
    if table == "novelty":
        Zf, Zt = scale(Xtr, X[split.test])
        truth = np.isin(labels[split.test], split.known)
        gates: dict[tuple, Any] = {}

        def novelty(cfg: dict[str, Any]) -> float:
            struct = {k: v for k, v in cfg.items() if k != "rate"}
            if config_key(struct) not in gates:
                gates[config_key(struct)] = make_detector(name, struct, seed).fit(Zf, ytr)
            gate = gates[config_key(struct)]
            set_gate_rate(gate, cfg["rate"])
            return float(np.mean(gate.is_known(Zt) == truth))

        return novelty
    if table == "classification":
        known = split.test[np.isin(labels[split.test], split.known)]
        Zf, Zt = scale(Xtr, X[known])

        def classification(cfg: dict[str, Any]) -> float:
            clf = make_classifier(name, cfg, seed).fit(Zf, ytr)
            return float(np.mean(clf.predict(Zt) == labels[known]))

        return classification
    Zf, Zt = scale(Xtr, X[split.test])
    routed = ~ours_gate(seed).fit(Zf, ytr).is_known(Zt)
    Zr, yr = Zt[routed], labels[split.test][routed]
    k = len(set(yr.tolist()) - set(split.known))

    def clustering(cfg: dict[str, Any]) -> float:
        return ari_all(yr, cluster_routed(name, cfg, Zf, ytr, Zr, n_clusters=k, seed=seed))

    return clustering


def tuning_task(X: np.ndarray, labels: np.ndarray, split: Split, *,
                methods: dict[str, Sequence[str]], budgets: Sequence[int] = BUDGETS,
                folds: int = 3, known: dict[str, dict[str, Any]] | None = None
                ) -> dict[str, Any]:
    """Grid and TPE at every budget, for each table's methods, on one repetition.

    ``known``: the tables' tuning of the same repetition (``tables_task``'s
    ``chosen``, with ``folds`` the same): the validation scores of the
    configurations it evaluated are reused, not recomputed (the objectives are
    deterministic, so the results are the same).
    """
    seed = split.seed
    Xtr, ytr = X[split.train], labels[split.train]
    share = 1.0 - len(split.known) / len(np.unique(labels))
    inner = inner_splits(ytr, seed=seed, folds=folds, novel_share=share)
    makers = {"novelty": novelty_objectives, "classification": classifier_objectives,
              "clustering": clusterer_objectives}

    out: dict[str, Any] = {"repetition": split.repetition}
    for table, names in methods.items():
        objectives = makers[table](Xtr, ytr, inner, seed, list(names))
        out[table] = {}
        for name in names:
            space = SPACES[table][name]
            prior = ((known or {}).get(table, {}).get(name) or {}).get("history", [])
            objectives[name] = memoised(objectives[name], known=[(c, v) for c, v in prior])
            score = memoised(_test_scorer(table, name, X, labels, split, seed))
            res: dict[str, Any] = {"grid": {}, "tpe": {}}
            for b in budgets:
                cfg, val, _ = search(space, b, objectives[name], tuner="grid", seed=seed)
                res["grid"][str(b)] = {"config": cfg, "validation": val, "test": score(cfg)}
            _, _, hist = search(space, max(budgets), objectives[name], tuner="tpe", seed=seed)
            for b in budgets:
                cfg, val = best_of_first(hist, b)
                res["tpe"][str(b)] = {"config": cfg, "validation": val, "test": score(cfg)}
            out[table][name] = res
    return out
