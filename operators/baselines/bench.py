"""``streamosr bench baselines``: the experiments' costliest baseline calls, each against scikit-learn.

Figures (measured in the same run, best of ``--repeats``), on the size of one
inner tuning split of the experiments (160 rows of 4 standardised features
from 9 classes, scored on 300 rows):

- ``iforest_fit_ms`` / ``sklearn_iforest_fit_ms`` and ``iforest_fit_speedup``:
  fitting :class:`~streamosr_haptics.operators.baselines.novelty.IsolationForestNovelty`'s
  forest of 100 trees (``max_samples`` 0.6) with the numpy backend
  (:mod:`~streamosr_haptics.operators.baselines.iforest`) and with scikit-learn's
  ``IsolationForest``;
- ``iforest_score_ms`` / ``sklearn_iforest_score_ms`` and ``iforest_score_speedup``:
  scoring the 300 rows;
- ``iforest_score_correlation``: Pearson correlation of the two backends'
  scores (1000 trees each: they agree in distribution, not bit for bit);
- ``ari_us`` / ``sklearn_ari_us`` and ``ari_speedup``:
  :func:`~streamosr_haptics.operators.recogniser.ari.adjusted_rand` against
  :func:`sklearn.metrics.adjusted_rand_score` on 200 labels (equal to the bit).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from streamosr_haptics.operators.baselines.iforest import IsolationTrees
from streamosr_haptics.operators.recogniser.ari import adjusted_rand

__all__ = ["bench"]


def _best_ms(fn: Callable[[], Any], calls: int, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls * 1e3)
    return float(best)


def _data(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    centres = rng.normal(0.0, 2.0, (9, 4))
    X = np.vstack([c + rng.normal(0.0, 0.4, (18, 4)) for c in centres])[:160]
    Q = np.vstack([X, rng.normal(0.0, 3.0, (140, 4))])
    return X, Q


def bench(args: argparse.Namespace) -> dict[str, Any]:
    from sklearn.ensemble import IsolationForest
    from sklearn.metrics import adjusted_rand_score

    quick = bool(getattr(args, "quick", False))
    repeats = max(1, int(getattr(args, "repeats", 3) or 3))
    rng = np.random.default_rng(0)
    X, Q = _data(rng)
    rows = int(0.6 * len(X))
    calls = 3 if quick else 10
    ours = IsolationTrees(100, rows, seed=0).fit(X)
    theirs = IsolationForest(n_estimators=100, max_samples=0.6, random_state=0).fit(X)
    fit_ms = _best_ms(lambda: IsolationTrees(100, rows, seed=0).fit(X), calls, repeats)
    sk_fit_ms = _best_ms(lambda: IsolationForest(n_estimators=100, max_samples=0.6,
                                                 random_state=0).fit(X), calls, repeats)
    score_ms = _best_ms(lambda: ours.score_samples(Q), calls * 3, repeats)
    sk_score_ms = _best_ms(lambda: theirs.score_samples(Q), calls * 3, repeats)
    big = 200 if quick else 1000
    corr = float(np.corrcoef(
        IsolationTrees(big, rows, seed=1).fit(X).score_samples(Q),
        IsolationForest(n_estimators=big, max_samples=0.6, random_state=1).fit(X).score_samples(Q),
    )[0, 1])
    t = rng.integers(0, 9, 200).astype(str)
    p = rng.integers(-1, 9, 200)
    n_ari = 50 if quick else 300
    ari_us = _best_ms(lambda: adjusted_rand(t, p), n_ari, repeats) * 1e3
    sk_ari_us = _best_ms(lambda: adjusted_rand_score(t, p), n_ari, repeats) * 1e3
    return {
        "iforest_fit_ms": round(fit_ms, 2), "sklearn_iforest_fit_ms": round(sk_fit_ms, 2),
        "iforest_fit_speedup": round(sk_fit_ms / fit_ms, 1),
        "iforest_score_ms": round(score_ms, 2), "sklearn_iforest_score_ms": round(sk_score_ms, 2),
        "iforest_score_speedup": round(sk_score_ms / score_ms, 1),
        "iforest_score_correlation": round(corr, 4),
        "ari_us": round(ari_us, 1), "sklearn_ari_us": round(sk_ari_us, 1),
        "ari_speedup": round(sk_ari_us / ari_us, 1),
        "rows": len(X), "score_rows": len(Q), "trees": 100, "repeats": repeats, "quick": quick,
    }
