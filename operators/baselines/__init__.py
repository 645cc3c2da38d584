"""Baselines the paper compares its recogniser with (Tables I-III).

Plain classes with sklearn / river-like interfaces, usable on their own:

* novelty detectors (:mod:`streamosr_haptics.operators.baselines.novelty`): ``fit(X, y)``,
  ``score_samples(X)`` (higher = more known), ``predict_known(X) -> bool``;
* known-object classifiers (:mod:`streamosr_haptics.operators.baselines.classifiers`):
  ``fit(X, y)`` / ``predict(X)``;
* clusterers of novel samples (:mod:`streamosr_haptics.operators.baselines.clustering`):
  batch ``fit_predict(X)`` and, for the streaming ones, ``learn_predict_one(x)``.

The experiment harness (:mod:`streamosr_haptics.workflows.commands.experiment`) tunes every method with
the same budget and validation rule; see ``docs/BASELINES.md``.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

#: where each public name lives. Imported on first use (PEP 562): a program that imports one
#: baseline should not pay for river, the SVM, the MLP and the VAE it never uses.
_WHERE = {
    "MLPKnownClassifier": "classifiers", "NCMClassifier": "classifiers",
    "PolySVMClassifier": "classifiers",
    "DBSCANClusterer": "clustering", "DBSTREAMClusterer": "clustering",
    "DenStreamClusterer": "clustering", "IOKMClusterer": "clustering",
    "KMeansClusterer": "clustering",
    "FixedDenStream": "denstream", "IncrementalOnlineKMeans": "iokm",
    "GMMNovelty": "novelty", "IsolationForestNovelty": "novelty", "NearestNonOutlier": "novelty",
    "TinyVAE": "vae",
}


def __getattr__(name: str) -> Any:
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f"{__name__}.{where}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_WHERE])


__all__ = [
    "DBSCANClusterer",
    "DBSTREAMClusterer",
    "DenStreamClusterer",
    "FixedDenStream",
    "GMMNovelty",
    "IOKMClusterer",
    "IncrementalOnlineKMeans",
    "IsolationForestNovelty",
    "KMeansClusterer",
    "MLPKnownClassifier",
    "NCMClassifier",
    "NearestNonOutlier",
    "PolySVMClassifier",
    "TinyVAE",
]
