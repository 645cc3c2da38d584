"""river's DenStream, with the defects of the installed river release fixed.

:class:`FixedDenStream` subclasses :class:`river.cluster.DenStream` and
overrides only what is broken *in the installed release* (read from
``river.__version__``), so the comparison is with DenStream itself (Cao et al.
2006), not with a defect of one implementation. The defects, and the river
release that fixed each (docs/BASELINES.md has the table):

1. **predict_one changes stored micro-clusters** (online-ml/river #1555 point 1;
   still in 0.27.0): the offline step builds each final cluster as
   ``copy.copy`` of its first p-micro-cluster and merges the others into it; the
   shallow copy shares the ``linear_sum`` / ``squared_sum`` dicts, so every
   prediction adds the sums of the other members into a stored micro-cluster.
   Fixed on every version: final clusters are built from fresh copies of the sums.
2. **cluster expansion stopped after one hop** (#2006; fixed in 0.27.0 by PR
   #2008): neighbours of neighbours were queued only when already labelled.
3. **micro-cluster keys could collide after deletions** (#1555 point 2; fixed
   in 0.27.0 by PR #2008): a new micro-cluster got ``len(dict)`` as key, which
   can be a live key after a deletion, silently replacing that micro-cluster.
4. **the radius was not translation invariant** (#2004; fixed in 0.27.0 by PR
   #2005): ``sqrt(||SS|| / N - ||LS||^2 / N^2)`` with ``||SS||`` the Euclidean
   norm of the per-feature square sums; the same cloud of points had a
   different radius at a different place. The fix is the root of the summed
   per-feature variances, ``sqrt(sum_k SS_k / N - (LS_k / N)^2)``.

On river 0.26.x the mix-in :class:`River026Fixes` replaces the online phase
(keys, and the micro-cluster class for the radius) and the offline labelling
(full density-reachability); from 0.27.0 river's own methods run unchanged.

Also, on every version: the settings are validated before anything is
computed from them (river computes ``log(mu*beta/(mu*beta-1))`` before checking
``beta``); ``predict_one`` returns -1 before any cluster exists (river: 0); and
the offline clustering is cached until the next ``learn_one``, so labelling
many points after learning costs one DBSCAN pass instead of one per point.

>>> ds = FixedDenStream(decaying_factor=0.01, beta=0.5, mu=2.5, epsilon=0.5, n_samples_init=10)
>>> X = [[-1, -0.5], [-1, -0.625], [-1, -0.75], [-1, -1], [-1, -1.125], [-1, -1.25],
...      [-1.5, -0.5], [-1.5, -0.625], [-1.5, -0.75], [-1.5, -1], [-1.5, -1.125],
...      [-1.5, -1.25], [1, 1.5], [1, 1.75], [1, 2], [4, 1.25], [4, 1.5], [4, 2.25],
...      [4, 2.5], [4, 3], [4, 3.25], [4, 3.5], [4, 3.75], [4, 4]]
>>> for x in X:
...     ds.learn_one(dict(enumerate(x)))
>>> ds.predict_one({0: -1, 1: -2}) != ds.predict_one({0: 5, 1: 4})
True
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import river
from packaging.version import Version
from river.cluster import DenStream
from river.cluster.denstream import DenStreamMicroCluster

from streamosr.errors import ConfigError
from streamosr.params import Configurable, Param

__all__ = ["DENSTREAM_PARAMS", "RIVER_VERSION", "UPSTREAM_FIXED", "FixedDenStream", "River026Fixes",
           "VarianceMicroCluster", "check_mu_beta"]

#: the installed river release
RIVER_VERSION = Version(river.__version__)
#: True from river 0.27.0 on: defects 2-4 are fixed upstream (PRs #2005, #2008)
UPSTREAM_FIXED = RIVER_VERSION >= Version("0.27.0")


def _next_key(d: dict[int, Any]) -> int:
    return max(d) + 1 if d else 0


class VarianceMicroCluster(DenStreamMicroCluster):
    """A micro-cluster whose radius is the root of its summed variances (river >= 0.27.0's
    formula; used on river 0.26.x, whose formula is not translation invariant).

    >>> a = VarianceMicroCluster(x={0: 0.0}, timestamp=0, decaying_factor=0.1)
    >>> a.insert({0: 2.0}, 0)
    >>> b = VarianceMicroCluster(x={0: 100.0}, timestamp=0, decaying_factor=0.1)
    >>> b.insert({0: 102.0}, 0)
    >>> a.calc_radius(0), b.calc_radius(0), a.radius_with({0: 1.0}) < a.calc_radius(0)
    (1.0, 1.0, True)
    """

    __slots__ = ()

    @staticmethod
    def _radius(n: float, ls: dict, ss: dict) -> float:
        var = sum(ss[k] / n - (ls[k] / n) ** 2 for k in ls)
        return math.sqrt(var) if var > 0 else 0.0

    def calc_radius(self, timestamp: float) -> float:
        return self._radius(self.N, self.linear_sum, self.squared_sum)

    def radius_with(self, x: dict) -> float:
        ls = dict(self.linear_sum)
        ss = dict(self.squared_sum)
        for k, v in x.items():
            ls[k] = ls.get(k, 0.0) + v
            ss[k] = ss.get(k, 0.0) + v * v
        return self._radius(self.N + 1, ls, ss)


def _fresh_copy(mc: DenStreamMicroCluster) -> DenStreamMicroCluster:
    out = type(mc)(x=mc.x, timestamp=mc.creation_time, decaying_factor=mc.decaying_factor)
    out.last_edit_time = mc.last_edit_time
    out.N = mc.N
    out.linear_sum = dict(mc.linear_sum)
    out.squared_sum = dict(mc.squared_sum)
    out._center = None
    return out


class River026Fixes(DenStream):
    """river 0.26.x's DenStream with defects 2-4 fixed: collision-free keys (``max + 1``),
    micro-clusters of class ``micro_cluster_cls``, and a full density-reachability
    expansion in ``predict_one``. Used as a base of :class:`FixedDenStream` on 0.26.x only;
    these are river 0.27.0's methods, line for line in behaviour."""

    micro_cluster_cls: type[DenStreamMicroCluster] = VarianceMicroCluster

    def _new_mc(self, x: dict) -> DenStreamMicroCluster:
        return self.micro_cluster_cls(x=x, timestamp=self.timestamp,
                                      decaying_factor=self.decaying_factor)

    def _merge(self, point: dict) -> None:
        if self.p_micro_clusters:
            key = self._get_closest_cluster_key(point, self.p_micro_clusters)
            pmc = self.p_micro_clusters[key]
            if pmc.radius_with(point) <= self.epsilon:
                pmc.insert(point, self.timestamp)
                return
        if self.o_micro_clusters:
            key = self._get_closest_cluster_key(point, self.o_micro_clusters)
            omc = self.o_micro_clusters[key]
            if omc.radius_with(point) <= self.epsilon:
                omc.insert(point, self.timestamp)
                if omc.calc_weight(self.timestamp) > self.mu * self.beta:
                    del self.o_micro_clusters[key]
                    self.p_micro_clusters[_next_key(self.p_micro_clusters)] = omc
                return
        self.o_micro_clusters[_next_key(self.o_micro_clusters)] = self._new_mc(point)

    def _initial_dbscan(self) -> None:
        for item in self._init_buffer:
            if item.covered:
                continue
            item.covered = True
            neighborhood = self._get_neighborhood_ids(item)
            if len(neighborhood) > self.mu:
                mc = self._new_mc(item.x)
                self._expand_cluster(mc, neighborhood)
                self.p_micro_clusters[_next_key(self.p_micro_clusters)] = mc
            else:
                item.covered = False

    def predict_one(self, x: dict, w: float | None = None) -> int:
        """river's offline DBSCAN over the p-micro-clusters, expanded to all hops."""
        if not self.initialized:
            return 0
        labels: dict[DenStreamMicroCluster, int | None] = {
            pmc: None for pmc in self.p_micro_clusters.values()}
        c = -1
        for pmc in self.p_micro_clusters.values():
            if labels[pmc] is not None:
                continue
            c += 1
            labels[pmc] = c
            seeds = deque(self._query_neighbor(pmc))
            while seeds:
                q = seeds.popleft()
                if labels[q] is not None:
                    continue
                labels[q] = c
                for nn in self._query_neighbor(q):
                    if labels[nn] is None:  # river 0.26.1 had `is not None`
                        seeds.append(nn)
        self.n_clusters, self.clusters = self._generate_clusters_for_labels(labels)
        return self._get_closest_cluster_key(x, self.clusters)


_BASE: type[DenStream] = DenStream if UPSTREAM_FIXED else River026Fixes


#: the settings of river's DenStream (its defaults), validated before anything is computed
DENSTREAM_PARAMS: dict[str, Param] = {
    "decaying_factor": Param(float, 0.25, interval=(0.0, None), open_low=True,
                             doc="lambda of the fading function 2^(-lambda t)"),
    "beta": Param(float, 0.75, interval=(0.0, 1.0), open_low=True,
                  doc="potential micro-cluster weight threshold, a fraction of mu"),
    "mu": Param(float, 2.0, doc="core weight; mu * beta must exceed 1"),
    "epsilon": Param(float, 0.02, interval=(0.0, None), open_low=True,
                     doc="micro-cluster radius limit"),
    "n_samples_init": Param(int, 1000, interval=(1, None), doc="points buffered for the initial DBSCAN"),
    "stream_speed": Param(int, 100, interval=(1, None), doc="points per time unit"),
}


def check_mu_beta(obj: Any) -> None:
    """DenStream needs ``mu * beta > 1`` (river takes ``log(mu beta / (mu beta - 1))``)."""
    if not obj.mu * obj.beta > 1:
        raise ConfigError("mu", f"a float > 1/beta = {1 / obj.beta:g}", obj.mu)


class FixedDenStream(Configurable, _BASE):  # type: ignore[misc, valid-type]
    """DenStream with the installed river's defects fixed (see the module docstring);
    settings as :class:`river.cluster.DenStream` (:data:`DENSTREAM_PARAMS`), plus
    ``radius``: ``"variance"`` (the translation-invariant radius) or ``"river"`` (the
    installed river's formula, which is the same from 0.27.0 on)."""

    params = {
        **DENSTREAM_PARAMS,
        "radius": Param(str, "variance", choices=("variance", "river"),
                        doc="'variance' (translation invariant) or 'river' (the installed formula)"),
    }

    def validate(self) -> None:
        check_mu_beta(self)

    def setup(self) -> None:
        #: the class of the micro-clusters this model makes
        self.micro_cluster_cls = (VarianceMicroCluster
                                  if self.radius == "variance" and not UPSTREAM_FIXED
                                  else DenStreamMicroCluster)
        _BASE.__init__(self, decaying_factor=self.decaying_factor, beta=self.beta, mu=self.mu,
                       epsilon=self.epsilon, n_samples_init=self.n_samples_init,
                       stream_speed=self.stream_speed)
        self._offline_fresh = False

    def _get_params(self) -> dict[str, Any]:
        """river's parameter hook (``clone``): the settings of the table."""
        return self.get_params()

    def learn_one(self, x: dict, w: float | None = None) -> None:
        """Learn one point (river's online phase); the next prediction re-clusters."""
        self._offline_fresh = False
        super().learn_one(x, w)

    def end_initialisation(self) -> None:
        """Run the initial DBSCAN on the buffered points now, if the buffer is not full yet
        (a stream shorter than ``n_samples_init``; river would stay uninitialised)."""
        if self.initialized or not self._init_buffer:
            return
        self._initial_dbscan()
        self.initialized = True
        self._offline_fresh = False
        del self._init_buffer

    # -- defect 1, on every version: fresh final clusters -----------------------------------
    @staticmethod
    def _generate_clusters_for_labels(
            cluster_labels: dict[DenStreamMicroCluster, int]
    ) -> tuple[int, dict[int, DenStreamMicroCluster]]:
        groups: dict[int, list[DenStreamMicroCluster]] = {}
        for mc, lab in cluster_labels.items():
            groups.setdefault(lab, []).append(mc)
        clusters = {}
        for lab, members in groups.items():
            merged = _fresh_copy(members[0])  # river: copy.copy (shares the sums)
            for other in members[1:]:
                merged.merge(other)
            clusters[lab] = merged
        return len(clusters), clusters

    def predict_one(self, x: dict, w: float | None = None) -> int:
        """Label of the final cluster nearest to ``x`` (-1 when there is none yet).

        This does not change the model. Before the initialisation buffer is full
        there is no clustering: -1 (river: 0, the label of a real cluster later).
        """
        if not self.initialized:
            return -1
        if not self._offline_fresh:
            label = int(super().predict_one(x, w))
            self._offline_fresh = True
            return label
        return int(self._get_closest_cluster_key(x, self.clusters))
