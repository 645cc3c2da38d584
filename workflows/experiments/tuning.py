"""The one tuning rule every method gets (ours included).

Within a repetition only the *training* split is used. It is split again by
the same protocol (:func:`streamosr_haptics.operators.recogniser.protocol.splits`) into
``folds`` inner splits: a share of the training classes equal to the test's
novel share (at least one, leaving at least two) becomes *pseudo-novel*; 3/4 of
each remaining class's rows fit, the rest plus every pseudo-novel row form the
validation stream. Each method evaluates ``budget`` (default
:data:`~streamosr_haptics.workflows.experiments.methods.BUDGET`) configurations of its search
space (:data:`~streamosr_haptics.workflows.experiments.methods.SPACES`), chosen by the tuner
(:func:`~streamosr_haptics.workflows.experiments.search.search`: a grid, or optuna's TPE), on
every inner split, and keeps the one with the best mean validation score
(ties: the first evaluated). The scores are the task's own metric:

* novelty: overall known/novel accuracy on the validation stream;
* classification: accuracy on the pseudo-known validation rows;
* clustering: ARI (noise and removed outliers each their own cluster) on the
  validation rows our default gate routes to clustering, K = the number of
  pseudo-novel classes for the K-means family.

No test row and no test label is ever used.

>>> import numpy as np
>>> y = np.repeat([f"c{i}" for i in range(6)], 8)
>>> [len(s.known) for s in inner_splits(y, seed=1, folds=2, novel_share=0.4)]
[4, 4]
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from streamosr_haptics.operators.baselines.clustering import noise_as_singletons
from streamosr_haptics.operators.baselines.vae import TinyVAE
from streamosr_haptics.operators.recogniser.ari import adjusted_rand
from streamosr_haptics.operators.recogniser.hierarchical import BayesOpenSet
from streamosr_haptics.operators.recogniser.protocol import Split, splits
from streamosr_haptics.operators.recogniser.scaling import FeatureScaler
from streamosr_haptics.workflows.experiments.methods import (
    BAYES_NOVELTY_SPACE,
    BUDGET,
    CLUSTERERS,
    NOVELTY,
    OURS_FAMILY,
    SPACES,
    make_classifier,
    make_clusterer,
    make_detector,
    ours_gate,
    set_gate_rate,
)
from streamosr_haptics.workflows.experiments.search import search

#: config -> mean validation score
Objective = Callable[[dict[str, Any]], float]

__all__ = [
    "Objective",
    "ari_all",
    "classifier_objectives",
    "clusterer_objectives",
    "novelty_objectives",
    "ari_kept",
    "cluster_routed",
    "inner_splits",
    "scale",
    "bayes_novelty_objective",
    "tune_bayes_novelty",
    "tune_classifiers",
    "tune_clusterers",
    "tune_novelty",
]


def inner_splits(y: np.ndarray, *, seed: int, folds: int, novel_share: float) -> list[Split]:
    """The inner (pseudo-open-set) splits of a training split's labels ``y``."""
    n = len(np.unique(y))
    if n < 3:
        raise ValueError(f"tuning needs at least 3 training classes; got {n}")
    n_novel = int(np.clip(round(novel_share * n), 1, n - 2))
    return list(splits(y, repetitions=folds, known_classes=n - n_novel, seed=seed))


def scale(X_fit: np.ndarray, *Xs: np.ndarray) -> list[np.ndarray]:
    """Fit the recogniser's scaler on ``X_fit``; return it and the others transformed."""
    sc = FeatureScaler().fit(X_fit)
    return [sc.transform(X_fit), *(sc.transform(X) for X in Xs)]


def ari_all(truth: Sequence[Any], labels: Sequence[int]) -> float:
    """ARI over every sample; -1 (noise / removed outlier) samples each form their own cluster."""
    if len(truth) == 0:
        return float("nan")
    return adjusted_rand(np.asarray(truth).astype(str), noise_as_singletons(labels))


def ari_kept(truth: Sequence[Any], labels: Sequence[int]) -> float:
    """ARI over the samples with a cluster (-1 excluded)."""
    lab = np.asarray(labels)
    keep = lab >= 0
    if not keep.any():
        return float("nan")
    return adjusted_rand(np.asarray(truth).astype(str)[keep], lab[keep])


def cluster_routed(name: str, config: dict[str, Any], Z_fit: np.ndarray, y_fit: np.ndarray,
                   Z_routed: np.ndarray, *, n_clusters: int, seed: int,
                   vae: TinyVAE | None = None) -> np.ndarray:
    """Labels of the routed samples (in stream order) by clusterer ``name``; -1 = none."""
    if len(Z_routed) == 0:
        return np.zeros(0, dtype=np.int64)
    cl = make_clusterer(name, config, n_clusters=max(1, n_clusters), seed=seed, fitted_vae=vae)
    if name in OURS_FAMILY:
        cl.fit(Z_fit, y_fit)
        labels = np.array([cl.learn_one(z) for z in Z_routed], dtype=np.int64)
        removed = cl.remove_outliers()
        labels[list(removed)] = -1
        return labels
    return np.asarray(cl.fit_predict(Z_routed), dtype=np.int64)


def config_key(cfg: dict[str, Any]) -> tuple:
    return tuple(sorted((k, str(v)) for k, v in cfg.items()))


def memoised(fn: Callable[[dict[str, Any]], float],
             known: Sequence[tuple[dict[str, Any], float]] = ()) -> Callable[[dict[str, Any]], float]:
    """``fn`` evaluated once per distinct configuration (a tuner may propose one twice).

    ``known``: ``(config, score)`` pairs already evaluated by the same ``fn``
    (another search on the same inner splits), returned without evaluating again.

    >>> calls = []
    >>> f = memoised(lambda c: calls.append(c) or c["a"] * 2.0, known=[({"a": 1}, 2.0)])
    >>> f({"a": 1}), f({"a": 3}), f({"a": 3}), len(calls)
    (2.0, 6.0, 6.0, 1)
    """
    seen: dict[tuple, float] = {config_key(c): float(v) for c, v in known}

    def wrapped(cfg: dict[str, Any]) -> float:
        k = config_key(cfg)
        if k not in seen:
            seen[k] = fn(cfg)
        return seen[k]

    return wrapped


def _mean(scores: list[float]) -> float:
    v = np.asarray(scores, float)
    return float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")


def novelty_objectives(X: np.ndarray, y: np.ndarray, inner: list[Split], seed: int,
                       methods: Sequence[str] = NOVELTY) -> dict[str, Objective]:
    """config -> mean validation overall accuracy, per novelty method (fits cached)."""
    folds = []
    for s in inner:
        Zf, Zv = scale(X[s.train], X[s.test])
        folds.append((Zf, y[s.train], Zv, np.isin(y[s.test], s.known)))

    def objective(name: str) -> Objective:
        gates: dict[tuple, list[Any]] = {}

        def evaluate(cfg: dict[str, Any]) -> float:
            struct = {k: v for k, v in cfg.items() if k != "rate"}
            key = config_key(struct)
            if key not in gates:
                gates[key] = [make_detector(name, struct, seed).fit(Zf, yf)
                              for Zf, yf, _, _ in folds]
            scores = []
            for gate, (_, _, Zv, truth) in zip(gates[key], folds):
                set_gate_rate(gate, cfg["rate"])
                scores.append(float(np.mean(gate.is_known(Zv) == truth)))
            return _mean(scores)

        return memoised(evaluate)

    return {name: objective(name) for name in methods}


def classifier_objectives(X: np.ndarray, y: np.ndarray, inner: list[Split], seed: int,
                          methods: Sequence[str] = ("ours, but MLP", "ours, but SVM", "ours")
                          ) -> dict[str, Objective]:
    """config -> mean accuracy on the pseudo-known validation rows, per classifier."""
    folds = []
    for s in inner:
        known_val = s.test[np.isin(y[s.test], s.known)]
        Zf, Zv = scale(X[s.train], X[known_val])
        folds.append((Zf, y[s.train], Zv, y[known_val]))

    def objective(name: str) -> Objective:
        def evaluate(cfg: dict[str, Any]) -> float:
            return _mean([float(np.mean(make_classifier(name, cfg, seed).fit(Zf, yf).predict(Zv)
                                        == yv)) for Zf, yf, Zv, yv in folds])

        return memoised(evaluate)

    return {name: objective(name) for name in methods}


def clusterer_objectives(X: np.ndarray, y: np.ndarray, inner: list[Split], seed: int,
                         methods: Sequence[str] = CLUSTERERS, *, vae_epochs: int = 150
                         ) -> dict[str, Objective]:
    """config -> mean validation ARI (all routed) on what our default gate routes, per clusterer."""
    folds = []
    for s in inner:
        Zf, Zv = scale(X[s.train], X[s.test])
        gate = ours_gate(seed).fit(Zf, y[s.train])
        routed = ~gate.is_known(Zv)
        k = len(set(y[s.test].tolist()) - set(s.known))
        vae = (TinyVAE(epochs=vae_epochs, random_state=seed % 2**31).fit(Zf)
               if "ours, but VAE" in methods else None)
        folds.append((Zf, y[s.train], Zv[routed], y[s.test][routed], k, vae))

    def objective(name: str) -> Objective:
        def evaluate(cfg: dict[str, Any]) -> float:
            return _mean([ari_all(yr, cluster_routed(name, cfg, Zf, yf, Zr, n_clusters=k,
                                                     seed=seed, vae=vae))
                          for Zf, yf, Zr, yr, k, vae in folds])

        return memoised(evaluate)

    return {name: objective(name) for name in methods}


def bayes_novelty_objective(X: np.ndarray, y: np.ndarray, inner: list[Split], seed: int
                            ) -> Objective:
    """config -> mean validation overall accuracy of the hierarchical Bayes method run end to
    end on each inner split (fitted once per split; the configs are decision-time settings,
    :meth:`~streamosr_haptics.operators.recogniser.hierarchical.BayesOpenSet.with_settings`)."""
    fits = [(BayesOpenSet(seed=seed).fit(X[s.train], y[s.train]), s) for s in inner]

    def evaluate(cfg: dict[str, Any]) -> float:
        scores = []
        for model, s in fits:
            m = model.with_settings(**cfg)
            known = np.array([m.learn_one(x).known for x in X[s.test]], dtype=bool)
            scores.append(float(np.mean(known == np.isin(y[s.test], s.known))))
        return _mean(scores)

    return memoised(evaluate)


def tune_bayes_novelty(X: np.ndarray, y: np.ndarray, inner: list[Split], seed: int, *,
                       tuner: str = "grid", budget: int = BUDGET) -> dict[str, Any]:
    """The hierarchical Bayes method's novelty settings (:data:`BAYES_NOVELTY_SPACE`) by the
    novelty rule: best mean validation overall accuracy."""
    cfg, val, hist = search(BAYES_NOVELTY_SPACE, budget, bayes_novelty_objective(X, y, inner, seed),
                            tuner=tuner, seed=seed)
    return {"config": cfg, "validation": val, "history": [[c, v] for c, v in hist]}


def _tune(task: str, objectives: dict[str, Objective], seed: int, tuner: str,
          budget: int) -> dict[str, dict[str, Any]]:
    out = {}
    for name, evaluate in objectives.items():
        cfg, val, hist = search(SPACES[task][name], budget, evaluate, tuner=tuner, seed=seed)
        out[name] = {"config": cfg, "validation": val, "history": [[c, v] for c, v in hist]}
    return out


def tune_novelty(X: np.ndarray, y: np.ndarray, inner: list[Split], seed: int,
                 methods: Sequence[str] = NOVELTY, *, tuner: str = "grid",
                 budget: int = BUDGET) -> dict[str, dict[str, Any]]:
    """Best configuration (and its validation score) of each novelty method."""
    return _tune("novelty", novelty_objectives(X, y, inner, seed, methods), seed, tuner, budget)


def tune_classifiers(X: np.ndarray, y: np.ndarray, inner: list[Split], seed: int,
                     methods: Sequence[str] = ("ours, but MLP", "ours, but SVM", "ours"), *,
                     tuner: str = "grid", budget: int = BUDGET) -> dict[str, dict[str, Any]]:
    """Best configuration of each classifier by accuracy on pseudo-known validation rows."""
    return _tune("classification", classifier_objectives(X, y, inner, seed, methods), seed,
                 tuner, budget)


def tune_clusterers(X: np.ndarray, y: np.ndarray, inner: list[Split], seed: int,
                    methods: Sequence[str] = CLUSTERERS, *, vae_epochs: int = 150,
                    tuner: str = "grid", budget: int = BUDGET) -> dict[str, dict[str, Any]]:
    """Best configuration of each clusterer by ARI on the rows our default gate routes."""
    return _tune("clustering", clusterer_objectives(X, y, inner, seed, methods,
                                                    vae_epochs=vae_epochs), seed, tuner, budget)
