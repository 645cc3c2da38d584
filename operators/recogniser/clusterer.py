"""The online clusterer of novel samples (paper eqs. 2-5 and 10-11).

For a sample x routed here by the novelty gate:

1. the squared Mahalanobis distance to every cluster u with its diagonal
   covariance, d_M(x, mu_u) = sum_d (x_d - mu_ud)^2 / sigma_ud^2     (eq. 3);
2. the softmax p(u | x) ∝ exp(-d_M / 2) and c = argmax_u p(u | x)     (eqs. 2, 4);
3. x joins c if d_M(x, mu_c) <= eta_c, else a new cluster is created  (eq. 5):
   centre (1 - alpha) W_mu a_x + alpha x                               (eq. 10),
   variance beta W_sigma2 a_x, kept >= the variance floor               (eq. 11),
   and eta = the largest d_M of N_gen points drawn from N(mu, diag sigma^2).
   The generated points and x are the cluster's first points.
4. Each time a cluster has gained ``tau_update`` real points since its last
   refit, all its parameters are refitted from all its points — generated ones
   included, as the paper says: mean, diagonal variance (ddof=0, floored) and
   eta = the largest d_M of its points to the new mean.
5. :meth:`OnlineClusterer.remove_outliers` (called at end of stream, or on
   request) removes every cluster with fewer than ``tau_out`` real points; their
   samples get the label -1 ("outlier, removed from the framework").

Between refits a cluster's parameters do not move. The variance floor is, per
feature, the smallest class variance among the known training classes (a new
object is not assumed tighter than the tightest known one); it only matters
when the regression predicts a non-positive or tiny variance, or a cluster's
points coincide. ``tau_out`` is not given in the paper; the default 3 removes
clusters of one or two samples, which on our data are stray mis-gated known
samples or estimator glitches, while no real object explored >= 3 times is lost.

Randomness (the generated points) comes from one ``numpy.random.Generator``
seeded by ``seed``; its state is part of :meth:`to_state`.

>>> import numpy as np
>>> rng = np.random.default_rng(1)
>>> X = np.vstack([rng.normal(m, 0.1, (20, 4)) for m in (-1.0, 0.0, 1.0)])
>>> y = np.repeat(["a", "b", "c"], 20)
>>> cl = OnlineClusterer(seed=0).fit(X, y)
>>> [cl.learn_one(x) for x in ([3.0, 3, 3, 3], [3.05, 3, 3, 3], [-3.0, -3, -3, -3])]
[0, 0, 1]
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from streamosr.params import Configurable, Param
from streamosr_haptics.operators.recogniser.checks import check_fitted
from streamosr_haptics.operators.recogniser.regression import REGRESSION_PARAMS, ClusterRegression

__all__ = ["CLUSTERER_PARAMS", "Cluster", "OnlineClusterer", "mahalanobis_sq"]

#: the online clusterer's settings (:class:`OnlineClusterer`)
CLUSTERER_PARAMS: dict[str, Param] = {
    "alpha": Param(float, 0.4, interval=(0.0, 1.0), doc="new-cluster centre weight (eq. 10)"),
    "beta": Param(float, 1.5, interval=(0.0, None), open_low=True,
                  doc="new-cluster variance factor (eq. 11)"),
    "n_gen": Param(int, 40, interval=(1, None), doc="generated points per new cluster"),
    "tau_update": Param(int, 15, interval=(1, None), doc="real points between refits"),
    "tau_out": Param(int, 3, interval=(0, None), doc="clusters with fewer points are outliers"),
    **REGRESSION_PARAMS,
    "seed": Param(int, 0, interval=(0, None), doc="seed of the generated points"),
}


def mahalanobis_sq(X: np.ndarray, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distance with a diagonal covariance (eq. 3).

    >>> float(mahalanobis_sq(np.array([[2.0, 0.0]]), np.zeros(2), np.array([4.0, 1.0]))[0])
    1.0
    """
    X = np.atleast_2d(X)
    return (((X - mean) ** 2) / var).sum(axis=1)


@dataclass
class Cluster:
    """One novel cluster: parameters, all its points (generated first) and members."""

    id: int
    mean: np.ndarray
    var: np.ndarray
    eta: float
    points: np.ndarray
    n_real: int = 1
    since_update: int = 1
    members: list[int] = field(default_factory=list)
    refits: int = 0

    def to_state(self) -> dict[str, Any]:
        return {"id": self.id, "mean": self.mean, "var": self.var, "eta": self.eta,
                "points": self.points, "n_real": self.n_real, "since_update": self.since_update,
                "members": list(self.members), "refits": self.refits}

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> Cluster:
        return cls(int(s["id"]), np.asarray(s["mean"], float), np.asarray(s["var"], float),
                   float(s["eta"]), np.asarray(s["points"], float), int(s["n_real"]),
                   int(s["since_update"]), [int(m) for m in s["members"]], int(s["refits"]))


class OnlineClusterer(Configurable):
    """Online clustering of novel samples with regression-predicted new clusters.

    Parameters
    ----------
    alpha : float in [0, 1]
        New centre weight of the sample (eq. 10); 0.4 is the paper's best.
    beta : float > 0
        New variance multiplier (eq. 11); 1.5.
    n_gen : int >= 1
        Generated points that set a new cluster's boundary; 40.
    tau_update : int >= 1
        Real points gained between refits; 15.
    tau_out : int >= 0
        Clusters with fewer real points are outliers at the end; 3 (0 disables).
    lambda_mu, lambda_sigma2 : float
        Tikhonov regularisation of the regression (eqs. 8-9).
    seed : int
        Seeds the generator of the N_gen points.
    """

    params = CLUSTERER_PARAMS

    def setup(self) -> None:
        self.regression_: ClusterRegression | None = None

    # -- training --------------------------------------------------------------
    def fit(self, X: np.ndarray, y: np.ndarray) -> OnlineClusterer:
        """Learn the regression (eqs. 8-9) from known classes and reset the clusters."""
        self.regression_ = ClusterRegression(lambda_mu=self.lambda_mu,
                                             lambda_sigma2=self.lambda_sigma2).fit(X, y)
        floor = self.regression_.class_var_.min(axis=0)
        self.var_floor_ = np.where(floor > 0, floor, 1e-12)
        self.widest_var_ = self.regression_.class_var_.max(axis=0)  # auto-promotion's yardstick
        self.reset()
        return self

    def reset(self) -> None:
        """Forget every cluster and sample (keeps the regression); reseed."""
        self.clusters_: list[Cluster] = []
        self.labels_: list[int] = []
        self.next_id_ = 0
        self.removed_: list[int] = []
        self.promoted_: list[tuple[int, str]] = []
        self.rng_ = np.random.default_rng(self.seed)

    # -- prediction --------------------------------------------------------------
    def _stacked(self) -> tuple[np.ndarray, np.ndarray]:
        """Means and variances of all clusters as (L, D) arrays (cached until they change)."""
        key = tuple((c.id, c.refits) for c in self.clusters_)
        cache = getattr(self, "_stack", None)
        if cache is None or cache[0] != key:
            means = np.array([c.mean for c in self.clusters_])
            var = np.array([c.var for c in self.clusters_])
            self._stack = cache = (key, means, var)
        return cache[1], cache[2]

    def _nearest(self, x: np.ndarray) -> tuple[int, np.ndarray]:
        """Index of the most probable cluster (or -1) and all distances (eq. 3)."""
        if not self.clusters_:
            return -1, np.zeros(0)
        means, var = self._stacked()
        d = (((x[None] - means) ** 2) / var).sum(axis=1)
        return int(np.argmin(d)), d

    def probabilities(self, x: np.ndarray) -> dict[int, float]:
        """p(u | x) for every cluster (eq. 2)."""
        check_fitted(self, "regression_")
        _, d = self._nearest(np.asarray(x, float))
        if not len(d):
            return {}
        p = np.exp(-0.5 * (d - d.min()))  # softmax(-d / 2) (scipy's costs 15 us per call here)
        p /= p.sum()
        return {c.id: float(pi) for c, pi in zip(self.clusters_, p)}

    def predict_one(self, x: np.ndarray) -> int:
        """The cluster x would join, or -1 if it would found a new one (no state change)."""
        check_fitted(self, "regression_")
        x = np.asarray(x, float)
        k, d = self._nearest(x)
        if k >= 0 and d[k] <= self.clusters_[k].eta:
            return self.clusters_[k].id
        return -1

    def new_cluster_parameters(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(centre, variance) of a cluster founded by x (eqs. 10-11, variance floored)."""
        check_fitted(self, "regression_")
        x = np.asarray(x, float)
        mean = (1.0 - self.alpha) * self.regression_.predict_mean(x[None])[0] + self.alpha * x
        var = np.maximum(self.beta * self.regression_.predict_var(x[None])[0], self.var_floor_)
        return mean, var

    # -- learning ----------------------------------------------------------------
    def learn_one(self, x: np.ndarray) -> int:
        """Assign x (creating a cluster if needed), update, and return its cluster id."""
        check_fitted(self, "regression_")
        x = np.asarray(x, float)
        pos = len(self.labels_)
        k, d = self._nearest(x)
        if k >= 0 and d[k] <= self.clusters_[k].eta:
            c = self.clusters_[k]
            c.points = np.vstack([c.points, x[None]])
            c.n_real += 1
            c.since_update += 1
            c.members.append(pos)
            if c.since_update >= self.tau_update:
                self._refit(c)
        else:
            mean, var = self.new_cluster_parameters(x)
            gen = self.rng_.normal(mean, np.sqrt(var), size=(self.n_gen, len(x)))
            eta = float(mahalanobis_sq(gen, mean, var).max())
            c = Cluster(self.next_id_, mean, var, eta, np.vstack([gen, x[None]]), members=[pos])
            self.next_id_ += 1
            self.clusters_.append(c)
            if c.since_update >= self.tau_update:
                self._refit(c)
        self.labels_.append(c.id)
        return c.id

    def assign_one(self, x: np.ndarray) -> tuple[int, float]:
        """:meth:`learn_one`, and the probability p(u | x) of the cluster x joined, computed
        before it joined (1.0 for a cluster x founded)."""
        probs = self.probabilities(x)
        c = self.learn_one(x)
        return c, probs.get(c, 1.0)

    def _refit(self, c: Cluster) -> None:
        c.mean = c.points.mean(axis=0)
        c.var = np.maximum(c.points.var(axis=0), self.var_floor_)
        c.eta = float(mahalanobis_sq(c.points, c.mean, c.var).max())
        c.since_update = 0
        c.refits += 1

    def remove_outliers(self) -> list[int]:
        """Remove clusters with fewer than ``tau_out`` real points; return their samples' positions."""
        check_fitted(self, "regression_")
        removed: list[int] = []
        keep = []
        for c in self.clusters_:
            if c.n_real < self.tau_out:
                removed.extend(c.members)
            else:
                keep.append(c)
        self.clusters_ = keep
        for pos in removed:
            self.labels_[pos] = -1
        self.removed_.extend(removed)
        return sorted(removed)

    # -- promotion ---------------------------------------------------------------
    def real_points(self, cluster_id: int) -> np.ndarray:
        """The real samples of cluster ``cluster_id`` (its generated points left out)."""
        c = self.cluster(cluster_id)
        return c.points[len(c.points) - c.n_real:]

    def cluster(self, cluster_id: int) -> Cluster:
        """The live cluster with this id; ``KeyError`` naming the live ids if there is none."""
        for c in self.clusters_:
            if c.id == cluster_id:
                return c
        gone = ("promoted" if any(p == cluster_id for p, _ in self.promoted_) else
                "removed as an outlier or never created")
        raise KeyError(f"no cluster {cluster_id} ({gone}); live clusters: "
                       f"{[c.id for c in self.clusters_]}")

    def promote(self, cluster_id: int, name: str) -> np.ndarray:
        """Cluster ``cluster_id`` becomes known class ``name``: it leaves the clusterer and
        its real samples join the regression's training classes (refitted from sums,
        :meth:`ClusterRegression.add_class`). Returns those samples.

        The variance floor stays the original known classes' (a class promoted from a
        handful of samples would otherwise set it from a noisy variance). Past labels
        are kept (``labels_`` says which cluster a sample joined then);
        ``promoted_`` lists (cluster id, class name) in order.
        """
        Z = self.real_points(cluster_id).copy()
        self.regression_.add_class(Z, str(name))
        self.clusters_ = [k for k in self.clusters_ if k.id != cluster_id]
        self.promoted_.append((int(cluster_id), str(name)))
        return Z

    # -- state -------------------------------------------------------------------
    def to_state(self) -> dict[str, Any]:
        check_fitted(self, "regression_")
        return {
            "settings": self.get_params(),
            "regression": self.regression_.to_state(),
            "var_floor": self.var_floor_,
            "widest_var": self.widest_var_,
            "clusters": [c.to_state() for c in self.clusters_],
            "labels": list(self.labels_),
            "removed": list(self.removed_),
            "promoted": [[i, n] for i, n in self.promoted_],
            "next_id": self.next_id_,
            "rng": self.rng_.bit_generator.state,
        }

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> OnlineClusterer:
        cl = cls(**s["settings"])
        cl.regression_ = ClusterRegression.from_state(s["regression"])
        cl.var_floor_ = np.asarray(s["var_floor"], float)
        cl.widest_var_ = np.asarray(s.get("widest_var", cl.regression_.class_var_.max(axis=0)), float)
        cl.clusters_ = [Cluster.from_state(c) for c in s["clusters"]]
        cl.labels_ = [int(v) for v in s["labels"]]
        cl.removed_ = [int(v) for v in s["removed"]]
        cl.promoted_ = [(int(i), str(n)) for i, n in s.get("promoted", [])]
        cl.next_id_ = int(s["next_id"])
        cl.rng_ = np.random.default_rng()
        cl.rng_.bit_generator.state = s["rng"]
        return cl
