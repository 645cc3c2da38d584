"""How hard the simulated objects are to tell apart, as the paper's simple baselines see it.

The difficulty is measured on features *estimated* from a simulated session
and scaled as every method scales them
(:class:`~streamosr_haptics.operators.recogniser.scaling.FeatureScaler`: log stiffness and
viscosity, standardised with the training split's statistics), under the
experiments' protocol (``workflows/experiments/``): per repetition of
:func:`streamosr_haptics.operators.recogniser.protocol.splits` (12 known objects, 3/4 of their
explorations train, 25 repetitions, seed 0):

* **GaussianNB recognition**: scikit-learn's ``GaussianNB`` (defaults) fitted
  on the scaled training rows, accuracy on the known objects' test rows
  (closed set; paper Table II: 95.58 %);
* **K-means (true K)** and **DBSCAN**: on the test rows the paper's default
  novelty gate (``ours_gate``: GaussianNB likelihood, 5 % of known samples
  called novel) routes to clustering, in stream order, K = the number of novel
  objects; K-means' ``n_init`` and DBSCAN's ``eps``/``min_samples`` tuned on the
  training split by the experiments' own rule and grids
  (:func:`streamosr_haptics.workflows.experiments.tuning.tune_clusterers`);
  ARI with noise samples as singletons (paper Table III: 0.642 and 0.667).

None of these is the paper's own clusterer: the world is never calibrated on
our method's score.

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> labels = np.repeat([f"o{i:02d}" for i in range(14)], 12)
>>> centres = rng.normal(0, 3, (14, 4)); centres[:, :2] = np.exp(centres[:, :2] / 3)
>>> X = np.abs(centres[np.searchsorted(np.unique(labels), labels)] + rng.normal(0, 0.05, (168, 4)))
>>> d = baseline_difficulty(X, labels, repetitions=2)
>>> sorted(d), d["gnb_recognition"]["mean"] > 0.9
(['dbscan_ari', 'gnb_recognition', 'kmeans_ari', 'protocol'], True)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from sklearn.naive_bayes import GaussianNB

from streamosr_haptics.operators.baselines.clustering import DBSCANClusterer, KMeansClusterer
from streamosr_haptics.operators.recogniser.protocol import splits
from streamosr_haptics.operators.recogniser.scaling import FeatureScaler
from streamosr_haptics.workflows.experiments.methods import ours_gate
from streamosr_haptics.workflows.experiments.tuning import ari_all, inner_splits, tune_clusterers

__all__ = ["FEATURES", "PAPER", "baseline_difficulty", "features_from_rows", "within_bands"]

FEATURES: tuple[str, ...] = ("stiffness", "viscosity", "restitution", "friction")
#: the paper's figures (Tables II and III) and the bands issue 12 asks for: (value, half-width)
PAPER: dict[str, tuple[float, float]] = {
    "gnb_recognition": (0.956, 0.02),
    "kmeans_ari": (0.64, 0.06),
    "dbscan_ari": (0.67, 0.08),
}


def features_from_rows(rows: Sequence[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """``(X, labels)`` from rows with ``object`` and the :data:`FEATURES` keys (valid rows only)."""
    keep = [r for r in rows if str(r.get("valid", "True")) == "True"]
    X = np.array([[float(r[f]) for f in FEATURES] for r in keep], dtype=float).reshape(-1, 4)
    labels = np.array([str(r["object"]) for r in keep])
    ok = np.isfinite(X).all(axis=1) & (X[:, :2] > 0).all(axis=1)
    return X[ok], labels[ok]


def _ms(values: list[float]) -> dict[str, Any]:
    a = np.asarray(values, float)
    return {"mean": float(np.nanmean(a)), "std": float(np.nanstd(a)), "per_repetition": a.tolist()}


def baseline_difficulty(X: np.ndarray, labels: np.ndarray, *, repetitions: int = 25, known: int = 12,
                        seed: int = 0, folds: int = 3) -> dict[str, Any]:
    """GaussianNB recognition, K-means (true K) ARI and DBSCAN ARI under the paper's protocol.

    ``X`` holds raw properties (stiffness N/m, viscosity N s/m, restitution,
    friction), one row per exploration; see the module docstring for the protocol.
    """
    X = np.asarray(X, float)
    labels = np.asarray(labels).astype(str)
    n_classes = len(np.unique(labels))
    if n_classes < known + 2:
        raise ValueError(f"the protocol needs at least {known + 2} objects ({known} known, 2 novel); "
                         f"got {n_classes}")
    gnb, km, db, eps = [], [], [], []
    for split in splits(labels, repetitions=repetitions, known_classes=known, seed=seed):
        sc = FeatureScaler().fit(X[split.train])
        Zf, Zt = sc.transform(X[split.train]), sc.transform(X[split.test])
        yf, yt = labels[split.train], labels[split.test]
        is_known = np.isin(yt, split.known)
        model = GaussianNB().fit(Zf, yf)
        gnb.append(float(np.mean(model.predict(Zt[is_known]) == yt[is_known])))
        gate = ours_gate(split.seed).fit(Zf, yf)
        routed = ~gate.is_known(Zt)
        Zr, yr = Zt[routed], yt[routed]
        k = len(set(yt[~is_known].tolist()))
        inner = inner_splits(yf, seed=split.seed, folds=folds, novel_share=1.0 - known / n_classes)
        tuned = tune_clusterers(X[split.train], yf, inner, split.seed, methods=("K-means", "DBSCAN"))
        labs = KMeansClusterer(n_clusters=k, n_init=tuned["K-means"]["config"]["n_init"],
                               random_state=split.seed % 2**31).fit_predict(Zr)
        km.append(ari_all(yr, labs))
        cfg = tuned["DBSCAN"]["config"]
        eps.append((cfg["eps"], cfg["min_samples"]))
        labs = DBSCANClusterer(eps=cfg["eps"], min_samples=cfg["min_samples"]).fit_predict(Zr)
        db.append(ari_all(yr, labs))
    return {
        "gnb_recognition": _ms(gnb),
        "kmeans_ari": _ms(km),
        "dbscan_ari": _ms(db),
        "protocol": {"repetitions": repetitions, "known": known, "seed": seed, "rows": int(len(X)),
                     "objects": n_classes, "dbscan_configs": [list(c) for c in eps]},
    }


def within_bands(d: dict[str, Any]) -> dict[str, bool]:
    """Whether each figure of :func:`baseline_difficulty` lies in the band of :data:`PAPER`."""
    return {k: bool(abs(d[k]["mean"] - v) <= w) for k, (v, w) in PAPER.items()}
