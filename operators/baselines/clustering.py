"""Clusterers of novel samples compared with the online clusterer (paper Table III).

One interface for all: ``fit_predict(X) -> labels`` over the samples in their
arrival order, and for the streaming ones ``learn_predict_one(x) -> label``
(learn the sample, then label it with the model as it is *now*).

* :class:`KMeansClusterer` -- scikit-learn ``KMeans`` (batch, K given).
* :class:`IOKMClusterer` -- :class:`~streamosr_haptics.operators.baselines.iokm.IncrementalOnlineKMeans` (K given).
* :class:`DBSCANClusterer` -- scikit-learn ``DBSCAN`` (batch).
* :class:`DenStreamClusterer` -- :class:`~streamosr_haptics.operators.baselines.denstream.FixedDenStream`.
* :class:`DBSTREAMClusterer` -- river's ``DBSTREAM``.

Noise (DBSCAN's -1, DenStream's and DBSTREAM's "no cluster yet") is reported as label -1 by
``fit_predict``; :func:`noise_as_singletons` turns each noise sample into its
own cluster, which is how the experiment scores them with the ARI (a sample
left unlabelled has been put with nobody).

For the stream clusterers, ``fit_predict`` labels every sample with the
*final* model (river's clusterers re-derive their macro-clusters on each
request, so labels given at different times are not comparable: cluster ``0``
early in the stream and cluster ``0`` at its end need not be the same).

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> X = np.vstack([rng.normal(c, 0.1, (15, 2)) for c in (0, 3)])
>>> labels = DBSCANClusterer(eps=0.5, min_samples=3).fit_predict(X)
>>> len(set(labels[:15])), len(set(labels[15:])), bool(labels[0] != labels[-1])
(1, 1, True)
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from river.cluster import DBSTREAM
from sklearn.cluster import DBSCAN, KMeans

from streamosr.errors import DataError
from streamosr.params import REQUIRED, Configurable, Param
from streamosr_haptics.operators.baselines.denstream import (
    DENSTREAM_PARAMS,
    FixedDenStream,
    check_mu_beta,
)
from streamosr_haptics.operators.baselines.iokm import IncrementalOnlineKMeans
from streamosr_haptics.operators.recogniser.checks import check_matrix

__all__ = [
    "DBSCANClusterer",
    "DBSTREAMClusterer",
    "DenStreamClusterer",
    "IOKMClusterer",
    "KMeansClusterer",
    "noise_as_singletons",
]


def noise_as_singletons(labels: Any) -> np.ndarray:
    """Give every ``-1`` (noise) label its own fresh cluster id.

    >>> noise_as_singletons([0, -1, 0, -1, 2]).tolist()
    [0, 3, 0, 4, 2]
    """
    lab = np.asarray(labels, dtype=np.int64).copy()
    noise = np.flatnonzero(lab < 0)
    start = int(lab.max()) + 1 if lab.size and lab.max() >= 0 else 0
    lab[noise] = start + np.arange(noise.size)
    return lab


class KMeansClusterer(Configurable):
    """Batch k-means with K = the true number of novel classes (as in the paper).

    Parameters
    ----------
    n_clusters : int
        K.
    n_init : int
        Restarts; the lowest inertia wins.
    init : {"k-means++", "random"}
        How each restart picks its first centres.
    random_state : int
        Seed.
    """

    params = {
        "n_clusters": Param(int, REQUIRED, interval=(1, None), doc="K"),
        "n_init": Param(int, 10, interval=(1, None), doc="restarts; the lowest inertia wins"),
        "init": Param(str, "k-means++", choices=("k-means++", "random"),
                      doc="how each restart picks its first centres"),
        "random_state": Param(int, 0, doc="seed"),
    }

    def fit_predict(self, X: Any) -> np.ndarray:
        """Labels of the samples."""
        X = check_matrix(X)
        k = min(self.n_clusters, len(np.unique(X, axis=0)))
        return KMeans(n_clusters=k, n_init=self.n_init, init=self.init,
                      random_state=self.random_state).fit_predict(X)


class IOKMClusterer(Configurable):
    """Incremental Online K-Means (K = the true number of novel classes).

    Parameters are those of :class:`~streamosr_haptics.operators.baselines.iokm.IncrementalOnlineKMeans`.
    """

    params = IncrementalOnlineKMeans.params

    def setup(self) -> None:
        self.model = IncrementalOnlineKMeans(**self.get_params())

    def fit_predict(self, X: Any) -> np.ndarray:
        """Labels of the samples (the samples are used in the given order)."""
        return self.model.fit_predict(X)


class DBSCANClusterer(Configurable):
    """DBSCAN (Ester et al. 1996); noise is -1.

    Parameters
    ----------
    eps : float
        Neighbourhood radius.
    min_samples : int
        Core-point neighbourhood size (the point included).
    """

    params = {
        "eps": Param(float, 0.5, interval=(0.0, None), open_low=True, doc="neighbourhood radius"),
        "min_samples": Param(int, 5, interval=(1, None),
                             doc="core-point neighbourhood size (the point included)"),
    }

    def fit_predict(self, X: Any) -> np.ndarray:
        """Labels of the samples (-1 = noise)."""
        return DBSCAN(eps=self.eps, min_samples=self.min_samples).fit_predict(check_matrix(X))


class _RiverStream(Configurable):
    model: Any

    def learn_predict_one(self, x: Any) -> int:
        """Learn one sample, then label it with the current model."""
        d = self._as_dict(x)
        self.model.learn_one(d)
        return self._label(d)

    def _label(self, d: dict[int, float]) -> int:
        return int(self.model.predict_one(d))

    @staticmethod
    def _as_dict(x: Any) -> dict[int, float]:
        arr = np.asarray(x, dtype=float).ravel()
        if not np.all(np.isfinite(arr)):
            raise DataError(f"sample has NaN or infinite values: {arr.tolist()}")
        return {i: float(v) for i, v in enumerate(arr)}

    def _finish(self) -> None:
        """Hook run after the last sample is learned, before labelling."""

    def fit_predict(self, X: Any) -> np.ndarray:
        """Learn every sample in order, then label them all with the final model."""
        X = check_matrix(X)
        rows = [self._as_dict(x) for x in X]
        for d in rows:
            self.model.learn_one(d)
        self._finish()
        return np.array([self._label(d) for d in rows], dtype=np.int64)


class DenStreamClusterer(_RiverStream):
    """DenStream (Cao et al. 2006) via :class:`FixedDenStream`; -1 = no cluster.

    If the stream ends before ``n_samples_init`` samples arrived, the initial
    DBSCAN runs on what there is (river would leave the model uninitialised
    and label everything 0).

    Settings as :data:`~streamosr_haptics.operators.baselines.denstream.DENSTREAM_PARAMS`,
    with defaults for a few hundred standardised samples.
    """

    params = {**DENSTREAM_PARAMS,
              **{k: replace(DENSTREAM_PARAMS[k], default=v) for k, v in (
                  ("decaying_factor", 0.01), ("beta", 0.5), ("mu", 2.5), ("epsilon", 0.5),
                  ("n_samples_init", 20))}}

    def validate(self) -> None:
        check_mu_beta(self)

    def setup(self) -> None:
        self.model = FixedDenStream(**self.get_params())

    def _finish(self) -> None:
        self.model.end_initialisation()


class DBSTREAMClusterer(_RiverStream):
    """DBSTREAM (Hahsler & Bolanos 2016), river's implementation through its public
    ``learn_one`` / ``predict_one`` / ``n_clusters`` only (0.26.1 and 0.27.0 have the same
    code and no known defect in the parts used here: keys use ``max + 1``, macro-clusters
    are fresh objects); -1 = no macro-cluster yet (river: 0).

    Parameters are those of :class:`river.cluster.DBSTREAM`.
    """

    params = {key: Param(float, default, interval=(0.0, None), open_low=True, doc=doc)
              for key, default, doc in (
                  ("clustering_threshold", 1.0, "micro-cluster radius"),
                  ("fading_factor", 0.01, "lambda of the fading 2^(-lambda t)"),
                  ("cleanup_interval", 2.0, "time between clean-ups of weak micro-clusters"),
                  ("intersection_factor", 0.3, "shared-density share that connects two micro-clusters"),
                  ("minimum_weight", 1.0, "weight below which a micro-cluster is noise"))}

    def setup(self) -> None:
        self.model = DBSTREAM(**self.get_params())

    def _label(self, d: dict[int, float]) -> int:
        return int(self.model.predict_one(d)) if self.model.n_clusters else -1
