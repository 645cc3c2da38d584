"""``streamosr bench recogniser``: per-decision cost of the recogniser and the online ARI.

Figures (all measured in the same run, best of ``--repeats``):

- ``ari_update_us_at_1k`` / ``ari_update_us_at_100k``: one :class:`OnlineARI` update
  after 1 000 and after 100 000 samples; their ratio ``ari_growth_ratio`` is ~1
  when the work per update does not grow with the samples seen;
- ``sklearn_ari_us_at_1k``: the baseline, recomputing
  :func:`sklearn.metrics.adjusted_rand_score` over 1 000 samples (what a monitor
  without the incremental table pays per decision), and ``ari_speedup_vs_sklearn``;
- ``decision_us_p50`` / ``decision_us_p99``: one :meth:`OpenSetRecogniser.learn_one`
  (scale, gate, classify or cluster) on a synthetic 20-object stream, and
  ``sklearn_nb_predict_us``, one scikit-learn ``GaussianNB.predict`` of one row, the
  floor a per-row sklearn call costs;
- for every other method of :mod:`~streamosr_haptics.operators.recogniser.methods`,
  ``decision_us_p50_<method>`` / ``decision_us_p99_<method>``, one ``learn_one`` of its model
  on the same stream, and ``decision_<method>_vs_paper``, its p50 over the paper's;
- ``decide_only_us_p50`` (and ``_<method>``): one ``predict_one`` of the same sample just before
  its ``learn_one``: the decision alone, without the update that follows it (what a caller
  waits for when it publishes the decision before updating), and its ratio to the paper's.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from streamosr_haptics.operators.recogniser import methods
from streamosr_haptics.operators.recogniser.ari import OnlineARI

__all__ = ["bench"]


def _ari_update_us(n_before: int, reps: int, rng: np.random.Generator) -> float:
    a = OnlineARI()
    t = rng.integers(0, 20, n_before + reps)
    p = rng.integers(0, 30, n_before + reps)
    for i in range(n_before):
        a.add(int(t[i]), int(p[i]))
    tt, pp = t[n_before:].tolist(), p[n_before:].tolist()
    t0 = time.perf_counter()
    for i in range(reps):
        a.add(tt[i], pp[i])
        _ = a.value
    return (time.perf_counter() - t0) / reps * 1e6


def bench(args: argparse.Namespace) -> dict[str, Any]:
    from sklearn.metrics import adjusted_rand_score
    from sklearn.naive_bayes import GaussianNB

    quick = bool(getattr(args, "quick", False))
    repeats = max(1, int(getattr(args, "repeats", 3) or 3))
    rng = np.random.default_rng(0)
    big = 20_000 if quick else 100_000
    reps = 2_000 if quick else 20_000
    small_us = min(_ari_update_us(1_000, reps, rng) for _ in range(repeats))
    big_us = min(_ari_update_us(big, reps, rng) for _ in range(repeats))
    t = rng.integers(0, 20, 1000)
    p = rng.integers(0, 30, 1000)
    n_sk = 50 if quick else 200
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n_sk):
            adjusted_rand_score(t, p)
        best = min(best, (time.perf_counter() - t0) / n_sk * 1e6)
    sk_us = best

    # a synthetic 20-object session, 12 known classes
    X, y = [], []
    for o in range(20):
        c = np.array([10 ** rng.uniform(2, 5), 10 ** rng.uniform(0, 2), rng.uniform(0.1, 0.8),
                      rng.uniform(0.1, 0.9)])
        for _ in range(25):
            X.append(c * np.exp(rng.normal(0, 0.05, 4)))
            y.append(f"o{o}")
    X, y = np.array(X), np.array(y)
    known = np.isin(y, [f"o{i}" for i in range(12)])
    train = known & (rng.random(len(y)) < 0.75)
    stream = np.flatnonzero(~train)
    order = rng.permutation(stream)

    def decision_us(method: str) -> tuple[np.ndarray, np.ndarray]:
        times, decide = [], []
        for _ in range(repeats):
            rec = methods.make(method, seed=0).fit(X[train], y[train])
            for i in order:
                t0 = time.perf_counter()
                rec.predict_one(X[i])
                t1 = time.perf_counter()
                rec.learn_one(X[i])
                times.append(time.perf_counter() - t1)
                decide.append(t1 - t0)
        return np.array(times) * 1e6, np.array(decide) * 1e6

    both = {m: decision_us(m) for m in sorted(methods.METHODS)}
    per_method = {m: t for m, (t, _) in both.items()}
    decide = {m: d for m, (_, d) in both.items()}
    times_us = per_method["paper"]
    nb = GaussianNB().fit(X[train], y[train])
    row = X[stream[:1]]
    t0 = time.perf_counter()
    for _ in range(500):
        nb.predict(row)
    nb_us = (time.perf_counter() - t0) / 500 * 1e6
    return {
        "ari_update_us_at_1k": small_us,
        f"ari_update_us_at_{big // 1000}k": big_us,
        "ari_growth_ratio": big_us / small_us,
        "sklearn_ari_us_at_1k": sk_us,
        "ari_speedup_vs_sklearn": sk_us / small_us,
        "decision_us_p50": float(np.percentile(times_us, 50)),
        "decision_us_p99": float(np.percentile(times_us, 99)),
        "decisions_per_s": float(1e6 / times_us.mean()),
        "sklearn_nb_predict_us": nb_us,
        "decision_vs_sklearn_nb_predict": float(np.percentile(times_us, 50)) / nb_us,
        "decide_only_us_p50": float(np.percentile(decide["paper"], 50)),
        **{k: v for m, t in per_method.items() if m != "paper" for k, v in (
            (f"decision_us_p50_{m}", float(np.percentile(t, 50))),
            (f"decision_us_p99_{m}", float(np.percentile(t, 99))),
            (f"decision_{m}_vs_paper", float(np.percentile(t, 50) / np.percentile(times_us, 50))),
            (f"decide_only_us_p50_{m}", float(np.percentile(decide[m], 50))),
            (f"decide_only_{m}_vs_paper",
             float(np.percentile(decide[m], 50) / np.percentile(decide["paper"], 50))))},
    }
