"""A hierarchical Bayesian open-set recogniser ("bayes"): one model for known classes and novel clusters.

Every class -- a known object, a novel cluster, a promoted cluster -- is made of Gaussians
with unknown mean and covariance under conjugate priors, and every decision uses their
**posterior predictives** (Student-t's): a cluster of two samples is wide and heavy-tailed,
one of fifty sharp. Features are the recogniser's
:class:`~streamosr_haptics.operators.recogniser.scaling.FeatureScaler` output (log stiffness
and viscosity, standardised on the training rows). The default of every setting below was
chosen on seed 0's training splits (``docs/BAYES.md``, "How the defaults were chosen").

* **Known classes** (``covariance="full"``): Normal-Inverse-Wishart posteriors,
  ``mu | S ~ N(m0, S / k0)``, ``S ~ IW(nu0, Psi0)`` (``Psi0`` diagonal), a multivariate-t
  predictive with ``nu_n - D + 1`` degrees of freedom (``"diag"``: a Normal-Inverse-Gamma per
  feature, a product of t's). ``known_modes="split"``: a class is the Gaussians its training
  rows form under the same CRP rule as novel samples (objects with two surfaces are two
  Gaussians, not one wide one covering the gap between them); ``"single"``: one Gaussian.
* **The prior of a new class is learnt from the known ones** (empirical Bayes): ``m0`` is
  the mean of the known class centres and ``(k0, nu0, Psi0)`` maximise the known classes'
  marginal likelihood (type-II maximum likelihood); its predictive is the density of a new
  class's first sample. A new cluster's covariance prior (``cluster_prior="shapes"``) is a
  mixture over the known classes' covariances, ``IW(nu, (nu - D - 1) C_j)``, ``nu`` by
  leave-one-class-out marginal likelihood, plus the vague ``IW(nu0, Psi0)`` with weight
  ``vague_weight``: a new object is shaped like one of the known ones, and its first
  samples say which.
* **Novelty** (``novelty``): ``"threshold"``: known iff the calibrated score -- the log
  predictive of the best known class (``score="max"``) or of their mixture -- is at least
  ``tau_nov_``, the ``target_novel_rate`` quantile of out-of-fold training scores (as
  :class:`~streamosr_haptics.operators.recogniser.gate.NoveltyGate`); ``"posterior"``: the
  open-set posterior of a Dirichlet-process mixture, known iff the best known class
  ``n_k p(x | k)`` beats both every novel cluster ``n_c p(x | c)`` and a new class
  ``crp_alpha p(x | prior)``; ``"either"``: novel when either says so.
* **Latent clusters** (``latent``): the samples the known classes take are clustered too,
  without a label; a latent cluster whose samples a new class explains better than the
  known classes (a Bayes factor with the CRP prior, ``latent_threshold``) becomes a novel
  cluster, so that a tight novel object sitting inside a wide known class is noticed
  once a few of its samples have piled up there (those samples' labels stay known).
* **Known samples** get ``argmax_k pi_k p(x | k)`` over the known classes (and modes).
* **Novel samples** join the cluster of highest CRP posterior ``n_c p(x | c)`` or found
  one (``crp_alpha p(x | prior)``); the label is fixed at arrival, and the cluster's
  posterior is updated at once. ``repair`` (off) merges clusters by Bayes factor.
* ``finish()`` removes clusters of fewer than ``tau_out`` samples (returns their
  stream positions); ``promote(c, name)`` turns cluster ``c`` into known class ``name``
  with its posterior, which keeps learning from the samples it recognises
  (``learn_known="promoted"``; ``"all"`` lets every known class learn, ``"none"`` none).

**Exactness.** Decisions and updates use only IEEE-754 basic operations (``+ - * /``,
``sqrt``, :mod:`~streamosr_haptics.operators.recogniser.portable`'s ``log``/``exp``),
elementwise: no BLAS, no ``np.linalg`` and no CPU-dispatched transcendental after
:meth:`fit`; the log-gamma terms (scipy, at update time) and every derived array are
part of :meth:`to_state`, so a restored model decides as the uninterrupted one, bit for bit.

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> X = np.vstack([rng.normal(m, 0.05 * m, (20, 4)) for m in (1.0, 2.0, 4.0)])
>>> y = np.repeat(["a", "b", "c"], 20)
>>> rec = BayesOpenSet(seed=0).fit(X, y)
>>> step = rec.learn_one(np.array([2.0, 2.0, 2.0, 2.0]))
>>> step.known, step.label
(True, 'b')
>>> [rec.learn_one(np.full(4, v)).label for v in (9.0, 9.1, 0.3)]
['novel-0', 'novel-0', 'novel-1']
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from streamosr.params import Configurable, Param
from streamosr_haptics.operators.recogniser import portable
from streamosr_haptics.operators.recogniser.checks import check_fitted
from streamosr_haptics.operators.recogniser.conjugate import (
    ClassBank,
    MixtureBank,
    Prior,
    cholesky,
    class_stats,
    fit_prior,
    fit_shapes,
    gammaln_cached,
    half_logdet,
    plog,
    pool,
    row_logsumexp,
    sum_last,
)
from streamosr_haptics.operators.recogniser.open_set import Step, novel_label
from streamosr_haptics.operators.recogniser.promotion import Promotion
from streamosr_haptics.operators.recogniser.scaling import FEATURES, LOG_COLUMNS, FeatureScaler

__all__ = ["BAYES_PARAMS", "BayesOpenSet"]

KNOWN, NOVEL, PROMOTED, LATENT = 0, 1, 2, 3

#: the method's settings (:class:`BayesOpenSet`)
BAYES_PARAMS: dict[str, Param] = {
    "covariance": Param(str, "full", choices=("full", "diag"),
                        doc="Normal-Inverse-Wishart (full) or Normal-Inverse-Gamma per feature (diag)"),
    "prior_strength": Param(float, 1.0, interval=(0.0, None), open_low=True,
                            doc="multiplies the empirical-Bayes prior's pseudo-counts (k0, nu0 - D + 1; diag k0, a0)"),
    "novelty": Param(str, "either", choices=("threshold", "posterior", "either"),
                     doc="known iff the calibrated score >= tau_nov (threshold), by the open-set "
                         "posterior (posterior), or both (either: novel when one says so)"),
    "score": Param(str, "max", choices=("max", "mixture"),
                   doc="threshold score: log predictive of the best known class, or of their mixture"),
    "target_novel_rate": Param(float, 0.035, interval=(0.0, 1.0), open_high=True,
                               doc="threshold: share of held-out known samples called novel"),
    "cv_folds": Param(int, 5, interval=(2, None), doc="folds of the out-of-fold calibration"),
    "cluster_prior": Param(str, "shapes", choices=("shapes", "single"),
                           doc="a new class's covariance prior: a mixture over the known classes' "
                               "covariances (shapes; full only) or the single empirical-Bayes NIW"),
    "vague_weight": Param(float, 1.0, interval=(0.0, None),
                          doc="shapes: weight of the single empirical-Bayes IW as one more component "
                              "(each known shape weighs 1; 0: none)"),
    "repair": Param(bool, False,
                    doc="after each update of a novel cluster, merge it with the other novel cluster "
                        "whose union the model prefers (Bayes factor > merge_threshold; shapes only); "
                        "labels already given are kept"),
    "merge_threshold": Param(float, 0.0, doc="repair: least log Bayes factor of a merge"),
    "centre_density": Param(str, "prior", choices=("prior", "centres"),
                            doc="repair: the prior of a cluster's centre: the new-class predictive "
                                "(prior) or a Gaussian over the known class centres (centres)"),
    "known_modes": Param(str, "single", choices=("single", "split"),
                         doc="a known class is one Gaussian (single), or the Gaussians its training "
                             "rows form under the same CRP rule as novel samples (split)"),
    "shapes_from": Param(str, "classes", choices=("classes", "modes"),
                         doc="shapes prior from the known classes' covariances, or from their "
                             "modes' (with known_modes=split)"),
    "latent": Param(bool, True,
                    doc="also cluster the samples the known classes take (latent clusters, no "
                        "label); a latent cluster whose samples a new class explains better than "
                        "the known classes (log Bayes factor > latent_threshold) becomes a novel "
                        "cluster for the samples to come"),
    "latent_threshold": Param(float, 5.0, doc="latent: least log Bayes factor to become novel"),
    "crp_alpha": Param(float, 30.0, interval=(0.0, None), open_low=True,
                       doc="CRP concentration: weight of a new class against n_c of a cluster"),
    "tau_out": Param(int, 3, interval=(0, None), doc="clusters with fewer samples are outliers at finish()"),
    "learn_known": Param(str, "promoted", choices=("promoted", "all", "none"),
                         doc="which known classes learn from the samples they recognise"),
    "log_columns": LOG_COLUMNS,
    "features": FEATURES,
    "seed": Param(int, 0, interval=(0, None), doc="seed of the calibration folds"),
}


# -- the recogniser ------------------------------------------------------------------------------
def _bank_from_state(s: dict[str, Any]) -> ClassBank | MixtureBank:
    return MixtureBank.from_state(s) if s.get("type") == "mixture" else ClassBank.from_state(s)


@dataclass
class _View:
    """What every decision needs of the banks' counts, rebuilt when a bank changes."""

    log_known: np.ndarray  # (K,) log n of the known classes
    log_rows: np.ndarray  # (L,) log n of the clusters' rows
    scored: np.ndarray  # (L,) rows that are known classes (promoted)


class BayesOpenSet(Configurable):
    """Hierarchical Bayesian open-set recogniser (a river-style plain model).

    Verbs: :meth:`fit` (raw features (n, 4), labels), :meth:`predict_one` (no state
    change), :meth:`learn_one` (decide and update), :meth:`promote`, :meth:`finish`
    (outlier removal: the removed stream positions), :meth:`to_state` / :meth:`from_state`.
    The settings are :data:`BAYES_PARAMS`; the module docstring says what each does.

    Two banks of classes: ``known_`` (the training classes, NIW posteriors under the
    empirical-Bayes prior) and ``clusters_`` (novel clusters, promoted classes, and classes
    first met through a label; ``cluster_prior="shapes"``: a :class:`MixtureBank` over the
    known classes' covariances, ``"single"``: a :class:`ClassBank` under the same prior as
    the known classes). A row of ``clusters_`` is one Gaussian; a novel cluster is one row,
    a promoted class holds one row per cluster promoted under its name (an object seen as
    two clusters, e.g. two surfaces, becomes a class of two Gaussians), all with its ``cid``.
    """

    params = BAYES_PARAMS

    def setup(self) -> None:
        self.known_: ClassBank | None = None
        self._novel_only = False
        self._log_alpha = plog(self.crp_alpha)

    # -- fitting ---------------------------------------------------------------------------------
    def fit(self, X: np.ndarray, y: np.ndarray, *, calibrate: bool = True) -> BayesOpenSet:
        """Scaler, empirical-Bayes prior, the known classes' posteriors, the shapes prior and
        tau_nov, from training rows. ``calibrate=False`` skips tau_nov (every sample is then
        novel by the threshold: for :meth:`learn_novel` only, e.g. as a clusterer of samples
        another gate routed)."""
        X = np.asarray(X, float)
        y = np.asarray(y).astype(str)
        d = len(self.features)
        if X.ndim != 2 or X.shape[1] != d or len(y) != len(X):
            raise ValueError(f"fit needs X of shape (n, {d}) ({', '.join(self.features)}) "
                             f"and one label per row; got X {X.shape}, y {y.shape}")
        if not len(y):
            raise ValueError("fit needs at least 1 known class (the prior is learnt from them); got no rows")
        self.scaler_ = FeatureScaler(log_columns=list(self.log_columns), features=list(self.features)).fit(X)
        self._scaling()
        Z = self._scale(X)
        self.fitted_prior_ = fit_prior(Z, y, self.covariance)
        self._shapes = self._fit_shapes(Z, y, self.fitted_prior_)
        self.known_ = self._known_bank(Z, y, self.fitted_prior_, self._shapes)
        if self.shapes_from == "modes" and self._shapes is not None:
            self._shapes = self._fit_shapes(Z, self._mode_labels_, self.fitted_prior_)
        self.clusters_ = self._empty_clusters()
        # the latent clusters: samples the known classes took, clustered apart (update time only)
        self.latent_ = (self._empty_clusters() if self.latent and self._shapes is not None
                        else None)
        self.centres_ = self._fit_centres(Z, y)
        self.merges_: list[tuple[int, int, int]] = []
        self.activated_: list[tuple[int, int, int]] = []
        if calibrate:
            self.tau_nov_ = self._calibrate(Z, y)
        else:
            self.tau_nov_, self.calibration_scores_ = math.inf, np.zeros(0)
        self.next_id_ = 0
        self.n_seen_ = 0
        self.routed_: list[int] = []
        self.removed_: list[int] = []
        self.promoted_: list[tuple[int, str]] = []
        self._counts()
        return self

    def _empty_clusters(self) -> ClassBank | MixtureBank:
        """An empty bank for the clusters (and the classes promoted from them)."""
        if self._shapes is None:
            return ClassBank(self.fitted_prior_.scaled(self.prior_strength))
        psi, nus, w = self._shapes
        return MixtureBank(psi, nus, portable.log(w / w.sum()))

    def _fit_shapes(self, Z: np.ndarray, y: np.ndarray, prior: Prior
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(psi, nu, weight) of the shapes mixture from rows ``Z`` labelled ``y``, the vague
        component last; None unless ``cluster_prior="shapes"`` with full covariances."""
        if self.cluster_prior != "shapes" or self.covariance != "full":
            return None
        psi, nu, _ = fit_shapes(Z, y)
        nus = np.full(len(psi), nu)
        w = np.ones(len(psi))
        if self.vague_weight > 0:  # the single empirical-Bayes IW as one more component
            psi, nus = np.concatenate([psi, prior.psi0[None]]), np.append(nus, prior.nu0)
            w = np.append(w, self.vague_weight)
        return psi, nus, w

    def _known_bank(self, Z: np.ndarray, y: np.ndarray, prior: Prior,
                    shapes: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> ClassBank:
        """The known classes' bank: one row per class, or per mode (``known_modes="split"``).
        Sets ``_mode_labels_`` (each row's class and mode, as "class#mode")."""
        bank = ClassBank(prior.scaled(self.prior_strength))
        classes = sorted(set(y.tolist()))
        mode_labels = np.empty(len(y), dtype=object)
        for k, c in enumerate(classes):
            idx = np.flatnonzero(y == c)
            if self.known_modes == "split" and len(idx) >= 6:
                keep = None
                if shapes is not None:
                    keep = np.ones(len(shapes[0]), bool)
                    keep[k] = False  # the class's own shape left out, as a novel object's
                parts = self._modes(Z[idx], prior, shapes, keep, c)
            else:
                parts = [np.arange(len(idx))]
            for j, part in enumerate(parts):
                Zm = Z[idx[part]]
                m = Zm.mean(axis=0)
                dev = Zm - m
                bank.add(float(len(Zm)), m, (dev[:, :, None] * dev[:, None, :]).sum(axis=0),
                         KNOWN, c, -1, [])
                mode_labels[idx[part]] = f"{c}#{j}"
        self._mode_labels_ = mode_labels.astype(str)
        return bank

    def _modes(self, Zc: np.ndarray, prior: Prior, shapes: Any, keep: np.ndarray | None,
               name: str, min_n: int = 3) -> list[np.ndarray]:
        """Index sets of one known class's modes: its rows clustered in a seeded order by the
        rule novel samples get (CRP with ``crp_alpha``, the prior predictive for a new mode);
        modes of fewer than ``min_n`` rows are dissolved into the others."""
        import zlib

        if shapes is not None:
            psi, nus, w = shapes
            bank: ClassBank | MixtureBank = MixtureBank(psi[keep], nus[keep],
                                                        portable.log(w[keep] / w[keep].sum()))
        else:
            bank = ClassBank(prior.scaled(self.prior_strength))
        p0 = ClassBank(prior.scaled(self.prior_strength))
        d = Zc.shape[1]
        order = np.random.default_rng([self.seed, zlib.crc32(name.encode())]).permutation(len(Zc))
        for i in order:
            z = Zc[i]
            new = self._log_alpha + p0.prior_log_predictive(z)
            if len(bank):
                score = portable.log(bank.n) + bank.log_predictive(z)
                j = int(np.argmax(score))
                if score[j] >= new:
                    bank.observe(j, z)
                    bank.members[j].append(int(i))
                    continue
            bank.add(1.0, z.copy(), np.zeros((d, d)), NOVEL, "", len(bank), [int(i)])
        small = [r for r in range(len(bank)) if bank.n[r] < min_n]
        if len(small) == len(bank):
            return [np.arange(len(Zc))]
        loose = sorted(i for r in small for i in bank.members[r])
        bank.delete(small)
        for i in loose:
            j = int(np.argmax(portable.log(bank.n) + bank.log_predictive(Zc[i])))
            bank.observe(j, Zc[i])
            bank.members[j].append(i)
        return [np.array(sorted(m)) for m in bank.members]

    def _fit_centres(self, Z: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """The density of class centres, N(m, C) over the known classes' means (the proper
        prior of a cluster's mean in the repair's Bayes factor): (m, W = L^-1, const). With one
        known class: the fitted prior's spread of centres, E[S] / k0."""
        _, _, mean, _ = class_stats(Z, y)
        m = mean.mean(axis=0)
        dm = mean - m
        d = Z.shape[1]
        if len(mean) < 2:
            p = self.fitted_prior_
            if p.covariance == "full":
                spread = np.diag(np.diag(p.psi0) / max(p.nu0 - d - 1.0, 1.0))
            else:
                spread = np.diag(p.b0 / np.maximum(p.a0 - 1.0, 1.0))
            C = spread / np.asarray(p.k0) + np.eye(d) * 1e-6
        else:
            C = (dm[:, :, None] * dm[:, None, :]).sum(axis=0) / (len(mean) - 1) + np.eye(d) * 1e-6
        L, inv = cholesky(C)
        return (np.ascontiguousarray(m), np.ascontiguousarray(inv),
                -d / 2.0 * plog(2.0 * math.pi) - float(half_logdet(L)))

    def _log_centre(self, x: np.ndarray) -> float:
        """log density of a cluster centre at ``x``: the new-class predictive (what founding a
        cluster weighs against), so that a merge test agrees with the founding rule."""
        if self.centre_density == "prior":
            return self.known_.prior_log_predictive(x)
        m, W, const = self.centres_
        y = (W * (x - m)[None, :]).sum(axis=-1)
        return const - 0.5 * float((y * y).sum())

    def _repair(self, r: int) -> None:
        """Bounded repair: merge novel row ``r`` with the other novel row (of the three most
        probable at r's mean) whose union has the highest log Bayes factor, if above
        ``merge_threshold``. The older cluster id stays; labels already given are kept."""
        cb = self.clusters_
        if not isinstance(cb, MixtureBank):
            return
        others = [i for i in range(len(cb)) if i != r and cb.kind[i] == NOVEL and cb.cid[i] != cb.cid[r]]
        if not others:
            return
        lp = portable.log(cb.n) + cb.log_predictive(cb.mean[r])
        near = sorted(others, key=lambda i: (-float(lp[i]), i))[:3]
        na, ma, sa = float(cb.n[r]), cb.mean[r], cb.scatter[r]
        la = cb.log_marginal(na, sa) + self._log_centre(ma)
        best, best_bf = -1, -math.inf
        for i in near:
            nb, mb, sb = float(cb.n[i]), cb.mean[i], cb.scatter[i]
            n, m, sc = pool(na, ma, sa, nb, mb, sb)
            bf = (cb.log_marginal(n, sc) + self._log_centre(m) - la
                  - cb.log_marginal(nb, sb) - self._log_centre(mb)
                  + gammaln_cached(n) - gammaln_cached(na) - gammaln_cached(nb) - self._log_alpha)
            if bf > best_bf:
                best, best_bf = i, bf
        if best >= 0 and best_bf > self.merge_threshold:
            keep, drop = (r, best) if cb.cid[r] < cb.cid[best] else (best, r)
            cb.merge_stats(keep, float(cb.n[drop]), cb.mean[drop].copy(), cb.scatter[drop].copy())
            cb.members[keep] = sorted(cb.members[keep] + cb.members[drop])
            self.merges_.append((self.n_seen_ - 1, int(cb.cid[keep]), int(cb.cid[drop])))
            cb.delete([drop])

    def _known_score(self, n: np.ndarray, lp: np.ndarray) -> float:
        """The threshold score over known classes with counts ``n`` and log predictives ``lp``."""
        if not len(lp):
            return -math.inf
        if self.score == "max":
            return float(lp.max())
        w = portable.log(n / sum_last(n[None])[0]) + lp
        return float(row_logsumexp([w[None]])[0][0])

    def _calibrate(self, Z: np.ndarray, y: np.ndarray) -> float:
        """The target_novel_rate quantile of out-of-fold known scores (prior refitted per fold)."""
        from sklearn.model_selection import StratifiedKFold

        _, counts = np.unique(y, return_counts=True)
        folds = min(self.cv_folds, int(counts.min()))
        scores = np.empty(len(Z))
        if folds < 2:
            for i, z in enumerate(Z):
                scores[i] = self._known_score(self.known_.n, self.known_.log_predictive(z))
        else:
            cv = StratifiedKFold(n_splits=folds, shuffle=True, random_state=self.seed % 2**31)
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="The least populated class")
                for tr, te in cv.split(Z, y):
                    prior = fit_prior(Z[tr], y[tr], self.covariance)
                    shapes = (self._fit_shapes(Z[tr], y[tr], prior)
                              if self.known_modes == "split" else None)
                    bank = self._known_bank(Z[tr], y[tr], prior, shapes)
                    for i in te:
                        scores[i] = self._known_score(bank.n, bank.log_predictive(Z[i]))
        self.calibration_scores_ = scores
        return float(np.quantile(scores, self.target_novel_rate))

    # -- the counts every decision uses -------------------------------------------------------------
    def _counts(self) -> _View:
        """The decision's view of the banks' counts, cached until a bank changes; rebuilt at
        update time so that a decision finds it ready."""
        kb, cb = self.known_, self.clusters_
        key = (id(kb), kb.version, id(cb), cb.version)
        if getattr(self, "_view_key", None) != key:
            self._view = _View(portable.log(kb.n), portable.log(cb.n) if len(cb) else np.zeros(0),
                               cb.kind == PROMOTED)
            self._view_key = key
        return self._view

    # -- deciding ---------------------------------------------------------------------------------
    def _decide(self, z: np.ndarray) -> tuple[bool, str, int, float]:
        """(known, action, index, score). Actions: ``"known"`` (row of ``known_``), ``"row"``
        (a row of ``clusters_``: a novel cluster or a promoted class), ``"new"`` (a new cluster)."""
        kb, cb, v = self.known_, self.clusters_, self._counts()
        qk, qc = kb.quad(z), cb.quad(z)
        lq = portable.log(1.0 + np.concatenate([qk.ravel(), qc.ravel()]))
        lpk = kb.from_log1p(lq[:qk.size].reshape(qk.shape))
        lpc = cb.from_log1p(lq[qk.size:].reshape(qc.shape))
        if isinstance(cb, ClassBank):
            lpc = lpc[:-1]
        known_lp, new_lp = lpk[:-1], float(lpk[-1])
        score = self._known_score(np.concatenate([kb.n, cb.n[v.scored]]),
                                  np.concatenate([known_lp, lpc[v.scored]]))
        sk = v.log_known + known_lp
        sr = v.log_rows + lpc
        novel = cb.kind == NOVEL
        best_known = self._best([("known", sk, np.arange(len(sk))),
                                 ("row", sr[v.scored], np.flatnonzero(v.scored))])
        best_novel = self._best([("row", sr[novel], np.flatnonzero(novel)),
                                 ("new", np.array([self._log_alpha + new_lp]), np.array([-1]))])
        by_threshold = score >= self.tau_nov_
        by_posterior = best_known[2] > best_novel[2]
        is_known = {"threshold": by_threshold, "posterior": by_posterior,
                    "either": by_threshold and by_posterior}[self.novelty] and not self._novel_only
        action, index, _ = best_known if is_known else best_novel
        self._last = (sk, sr, new_lp)  # for _learn_latent
        return is_known, action, index, score

    @staticmethod
    def _best(cands: list[tuple[str, np.ndarray, np.ndarray]]) -> tuple[str, int, float]:
        """The highest-scoring candidate (ties: the first listed, then the lowest index)."""
        best = ("none", -1, -math.inf)
        for action, scores, index in cands:
            if len(scores):
                j = int(np.argmax(scores))
                if float(scores[j]) > best[2]:
                    best = (action, int(index[j]), float(scores[j]))
        return best

    def _step(self, z: np.ndarray) -> tuple[Step, str, int]:
        known, action, index, score = self._decide(z)
        cb = self.clusters_
        if known:
            name = self.known_.names[index] if action == "known" else cb.names[index]
            return Step(True, name, score, -1), action, index
        cid = int(cb.cid[index]) if action == "row" else self.next_id_
        return Step(False, novel_label(cid), score, cid), action, index

    def _scaling(self) -> None:
        sc = self.scaler_
        self._log_cols = np.array([p in sc.log_columns for p in self.features])
        self._log_idx = np.flatnonzero(self._log_cols).tolist()
        self._shift, self._inv_scale = sc.mean_.copy(), 1.0 / sc.scale_

    def _scale(self, X: np.ndarray) -> np.ndarray:
        """The scaler's transform (its training mean and scale) with the portable log."""
        Z = np.array(X, dtype=float, ndmin=2)
        if self._log_cols.any():
            Z[:, self._log_cols] = portable.log(Z[:, self._log_cols])
        return np.ascontiguousarray((Z - self._shift) * self._inv_scale)

    def _z(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, float)
        if x.shape != (len(self.features),):
            raise ValueError(f"a sample has {len(self.features)} features ({', '.join(self.features)}); "
                             f"got shape {np.shape(x)}")
        v = x.tolist()
        for j in self._log_idx:
            if not v[j] > 0 or v[j] == math.inf:
                raise ValueError(f"a sample must be finite and positive in "
                                 f"{', '.join(self.log_columns)}; got {v}")
            v[j] = portable.log_scalar(v[j])
        z = (np.array(v) - self._shift) * self._inv_scale
        if not np.isfinite(z).all():
            raise ValueError(f"a sample must be finite; got {x.tolist()}")
        return z

    def predict_one(self, x: np.ndarray) -> Step:
        """The decision for raw sample ``x`` (no state change; a new cluster gets the next id)."""
        check_fitted(self, "known_")
        return self._step(self._z(x))[0]

    def _new_row(self, z: np.ndarray, kind: int, name: str, cid: int, members: list[int]) -> int:
        d = len(z)
        return self.clusters_.add(1.0, z.copy(), np.zeros((d, d)), kind, name, cid, members)

    def learn_one(self, x: np.ndarray, label: str | None = None) -> Step:
        """Decide raw sample ``x`` and update; ``label`` (if given) is the truth to learn from.

        Returns the decision made before updating. Unlabelled: a novel sample joins (or
        founds) its cluster; a known one updates its class if ``learn_known`` allows. Labelled: the class ``label`` learns
        ``x`` (created as a known class if new).
        """
        check_fitted(self, "known_")
        step = self._learn(self._z(x), label)
        self._counts()  # update-time work: the next decision finds the counts ready
        return step

    def learn_novel(self, x: np.ndarray) -> int:
        """Cluster raw sample ``x`` as novel (a gate elsewhere said so): it joins the novel
        cluster of highest CRP posterior or founds one; returns the cluster id."""
        check_fitted(self, "known_")
        self._novel_only = True
        try:
            step = self._learn(self._z(x), None)
        finally:
            self._novel_only = False
        self._counts()
        return step.cluster

    def _learn(self, z: np.ndarray, label: str | None) -> Step:
        step, action, index = self._step(z)
        pos = self.n_seen_
        self.n_seen_ += 1
        kb, cb = self.known_, self.clusters_
        if label is not None:
            self._add_labelled(z, str(label))
            return step
        learns = self.learn_known != "none"
        if action == "known":
            if self.learn_known == "all":
                kb.observe(index, z)
            if self.latent:
                self._learn_latent(z)
        elif action == "row":
            if cb.kind[index] == NOVEL:
                cb.observe(index, z)
                cb.members[index].append(pos)
                if self.repair:
                    self._repair(index)
            elif learns:
                cb.observe(index, z)
        else:
            r = self._found(z, pos)
            if self.repair:
                self._repair(r)
        if not step.known:
            self.routed_.append(pos)
        return step

    def _found(self, z: np.ndarray, pos: int) -> int:
        """A new novel cluster founded by ``z`` (stream position ``pos``); returns its row. (The
        oracle experiment overrides it to found a cluster with its class's true statistics.)"""
        r = self._new_row(z, NOVEL, novel_label(self.next_id_), self.next_id_, [pos])
        self.next_id_ += 1
        return r

    def _learn_latent(self, z: np.ndarray) -> None:
        """A sample the known classes took joins (or founds) a latent cluster by the CRP rule;
        a latent cluster turns novel when a new class explains its samples better than the
        known classes do: log Bayes factor

            log p(rows | new class) + log alpha + log Gamma(n) - n log N - sum_i log p_known(x_i)

        (the cluster's marginal likelihood under the shapes prior with the new-class predictive
        at its mean; N the known classes' count; p_known the known classes' mixture) above
        ``latent_threshold``. Labels already given stay known."""
        lb = self.latent_
        if lb is None:
            return
        sk, _, new_lp = self._last
        kb = self.known_
        n_known = float(kb.n.sum())
        p_known = float(row_logsumexp([sk[None]])[0][0]) - plog(n_known)
        score = (portable.log(lb.n) + lb.log_predictive(z)) if len(lb) else np.zeros(0)
        new = self._log_alpha + new_lp
        if len(score) and float(score.max()) >= new:
            r = int(np.argmax(score))
            lb.observe(r, z)
        else:
            r = lb.add(1.0, z.copy(), np.zeros((len(z), len(z))), LATENT, "", -1, [])
        lb.aux[r] += p_known
        n = float(lb.n[r])
        if n < 2:
            return
        bf = (lb.log_marginal(n, lb.scatter[r]) + kb.prior_log_predictive(lb.mean[r])
              + self._log_alpha + gammaln_cached(n) - n * plog(n_known) - float(lb.aux[r]))
        if bf > self.latent_threshold:
            cid = self.next_id_
            self.clusters_.add(n, lb.mean[r].copy(), lb.scatter[r].copy(), NOVEL, novel_label(cid),
                               cid, [])
            lb.delete([r])
            self.activated_.append((self.n_seen_ - 1, cid, int(n)))
            self.next_id_ += 1

    def _add_labelled(self, z: np.ndarray, name: str) -> None:
        for bank in (self.known_, self.clusters_):
            hit = [i for i, v in enumerate(bank.names) if v == name and bank.kind[i] != NOVEL]
            if hit:
                bank.observe(hit[0], z)
                return
        self._new_row(z, PROMOTED, name, self._class_cid(name), [])

    def _class_cid(self, name: str) -> int:
        """The cluster id rows of promoted class ``name`` share (a fresh one for a new class)."""
        cb = self.clusters_
        for i, v in enumerate(cb.names):
            if v == name and cb.kind[i] == PROMOTED:
                return int(cb.cid[i])
        self.next_id_ += 1
        return self.next_id_ - 1

    # -- clusters -------------------------------------------------------------------------------
    def _rows_of(self, cluster_id: int) -> list[int]:
        """The rows of live novel cluster ``cluster_id``; KeyError names the live ones."""
        cb = self.clusters_
        rows = np.flatnonzero((cb.kind == NOVEL) & (cb.cid == int(cluster_id))).tolist()
        if not rows:
            gone = ("promoted" if any(p == cluster_id for p, _ in self.promoted_) else
                    "merged into another cluster" if any(d == int(cluster_id) for _, _, d in self.merges_) else
                    "removed as an outlier or never created")
            raise KeyError(f"no cluster {cluster_id} ({gone}); live clusters: {self.cluster_ids()}")
        return rows

    def cluster_ids(self) -> list[int]:
        """Ids of the live novel clusters (objects), in order of creation."""
        check_fitted(self, "known_")
        cb = self.clusters_
        return sorted(set(cb.cid[cb.kind == NOVEL].tolist()))

    def cluster_members(self, cluster_id: int) -> list[int]:
        """Stream positions (learn_one calls, from 0) of the samples in cluster ``cluster_id``."""
        check_fitted(self, "known_")
        return sorted(p for r in self._rows_of(cluster_id) for p in self.clusters_.members[r])

    def cluster_size(self, cluster_id: int) -> int:
        """Samples labelled with live cluster ``cluster_id`` (a cluster grown from a latent one
        also holds, in its statistics, the earlier samples the known classes took)."""
        return len(self.cluster_members(cluster_id))

    def hindsight_cluster(self, x: np.ndarray) -> int:
        """The live cluster the final model gives raw sample ``x`` (highest CRP posterior), or -1."""
        check_fitted(self, "known_")
        cb, v = self.clusters_, self._counts()
        novel = cb.kind == NOVEL
        if not novel.any():
            return -1
        post = v.log_rows + cb.log_predictive(self._z(x))
        rows = np.flatnonzero(novel)
        return int(cb.cid[rows[int(np.argmax(post[novel]))]])

    def finish(self) -> list[int]:
        """End of stream: remove clusters with fewer than ``tau_out`` samples labelled with them;
        their stream positions."""
        check_fitted(self, "known_")
        rows = [r for c in self.cluster_ids() if self.cluster_size(c) < self.tau_out
                for r in self._rows_of(c)]
        cb = self.clusters_
        removed = sorted(p for r in rows for p in cb.members[r])
        cb.delete(rows)
        self.removed_.extend(removed)
        self._counts()
        return removed

    def promotion_candidates(self, min_samples: int, max_spread: float) -> list[int]:
        """Ids of the live clusters with at least ``min_samples`` samples whose variance is, in
        every feature, at most ``max_spread`` times the widest known class's (the rule of
        :class:`~streamosr_haptics.operators.recogniser.promotion.AutoPromotion`)."""
        check_fitted(self, "known_")
        kb = self.known_
        if min_samples <= 0:
            return []
        widest = (np.diagonal(kb.scatter, axis1=1, axis2=2) / kb.n[:, None]).max(axis=0)
        out = []
        for c in self.cluster_ids():
            n, mean, scatter = self._pooled(self._rows_of(c))
            if (self.cluster_size(c) >= min_samples
                    and np.all(np.diag(scatter) / n <= max_spread * widest)):
                out.append(c)
        return out

    def _pooled(self, rows: list[int]) -> tuple[float, np.ndarray, np.ndarray]:
        cb = self.clusters_
        n, mean, scatter = float(cb.n[rows[0]]), cb.mean[rows[0]].copy(), cb.scatter[rows[0]].copy()
        for r in rows[1:]:
            n, mean, scatter = pool(n, mean, scatter, float(cb.n[r]), cb.mean[r], cb.scatter[r])
        return n, mean, scatter

    def add_class(self, X: np.ndarray, name: str) -> None:
        """Known class ``name`` learnt from raw samples ``X`` (a new class, or more samples of one)."""
        check_fitted(self, "known_")
        for x in np.atleast_2d(np.asarray(X, float)):
            self._add_labelled(self._z(x), str(name))
        self._counts()

    def promote(self, cluster_id: int, name: str) -> Promotion:
        """Cluster ``cluster_id`` becomes known class ``name``, carrying its posterior.

        If ``name`` is an original known class, the cluster's statistics are pooled into
        it; if it is a promoted class, the cluster joins it as one more Gaussian. The class then
        learns from the samples it recognises (``learn_known``). tau_nov is kept (the
        calibration is the original known classes').
        """
        check_fitted(self, "known_")
        name = str(name)
        if not name.strip() or name.startswith("novel-") or name == "outlier":
            raise ValueError(f"promote: name {name!r} must be a class name (not 'outlier' or novel-*)")
        kb, cb = self.known_, self.clusters_
        rows = self._rows_of(cluster_id)
        members = sorted(p for r in rows for p in cb.members[r])
        n = len(members)
        in_known = [j for j, v in enumerate(kb.names) if v == name]
        in_promoted = [j for j, v in enumerate(cb.names) if v == name and cb.kind[j] == PROMOTED]
        if in_known:
            kb.merge_stats(in_known[0], *self._pooled(rows))
            cb.delete(rows)
        else:
            cid = int(cb.cid[in_promoted[0]]) if in_promoted else int(cluster_id)
            for r in rows:
                cb.kind[r], cb.names[r], cb.cid[r] = PROMOTED, name, cid
            cb.version += 1
        self.promoted_.append((int(cluster_id), name))
        self._counts()
        return Promotion(int(cluster_id), name, n, not (in_known or in_promoted), self.tau_nov_,
                         self.tau_nov_, tuple(members))

    #: settings :meth:`with_settings` changes without refitting
    DECISION_SETTINGS = ("novelty", "target_novel_rate", "crp_alpha", "vague_weight", "tau_out",
                         "learn_known", "repair", "merge_threshold", "centre_density")

    def with_settings(self, **changes: Any) -> BayesOpenSet:
        """A copy of this fitted model with decision-time ``changes`` (no refit: tau_nov is the
        new rate's quantile of the same calibration scores; a new ``vague_weight`` reweighs
        the vague shape, which needs one fitted with a positive weight and no cluster yet).
        What the tuning of ``streamosr experiment`` uses to try settings on one fit.

        >>> import numpy as np
        >>> rng = np.random.default_rng(0)
        >>> X = np.vstack([rng.normal(m, 0.05 * m, (20, 4)) for m in (1.0, 2.0, 4.0)])
        >>> m = BayesOpenSet(seed=0).fit(X, np.repeat(["a", "b", "c"], 20))
        >>> m2 = m.with_settings(target_novel_rate=0.2, crp_alpha=5.0)
        >>> (m2.target_novel_rate, m2.crp_alpha, m2.tau_nov_ > m.tau_nov_, m.crp_alpha)
        (0.2, 5.0, True, 30.0)
        """
        check_fitted(self, "known_")
        bad = sorted(set(changes) - set(self.DECISION_SETTINGS))
        if bad:
            raise ValueError(f"with_settings: {bad[0]!r} needs a refit (these need none: "
                             f"{', '.join(self.DECISION_SETTINGS)})")
        state = self.to_state()
        state["settings"] = {**state["settings"], **changes}
        m = BayesOpenSet.from_state(state)  # checks the new settings
        if "target_novel_rate" in changes:
            m.tau_nov_ = float(np.quantile(m.calibration_scores_, m.target_novel_rate))
        if "vague_weight" in changes and m._shapes is not None:
            if (self.vague_weight > 0) != (m.vague_weight > 0) or len(m.clusters_):
                raise ValueError("with_settings: vague_weight can change between positive values "
                                 "of a model with no cluster yet (else refit)")
            psi, nus, w = m._shapes
            w = w.copy()
            w[-1] = m.vague_weight
            m._shapes = (psi, nus, w)
            m.clusters_ = m._empty_clusters()
            if m.latent_ is not None:
                if len(m.latent_):
                    raise ValueError("with_settings: vague_weight needs a model with no latent "
                                     "cluster yet (else refit)")
                m.latent_ = m._empty_clusters()
            m._counts()
        return m

    # -- state ------------------------------------------------------------------------------------
    def to_state(self) -> dict[str, Any]:
        """Everything the model decides with (dicts, lists, floats and C-contiguous arrays)."""
        check_fitted(self, "known_")
        return {"settings": self.get_params(), "scaler": self.scaler_.to_state(),
                "fitted_prior": self.fitted_prior_.to_state(), "known": self.known_.to_state(),
                "clusters": self.clusters_.to_state(),
                "latent": None if self.latent_ is None else self.latent_.to_state(),
                "centres": list(self.centres_), "merges": [list(m) for m in self.merges_],
                "activated": [list(a) for a in self.activated_],
                "shapes": None if self._shapes is None else list(self._shapes),
                "tau_nov": float(self.tau_nov_), "calibration_scores": self.calibration_scores_,
                "next_id": self.next_id_, "n_seen": self.n_seen_, "routed": list(self.routed_),
                "removed": list(self.removed_), "promoted": [[c, n] for c, n in self.promoted_]}

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> BayesOpenSet:
        """A model restored from :meth:`to_state` (also after ``dumps_state``/``loads_state``)."""
        m = cls(**s["settings"])
        m.scaler_ = FeatureScaler.from_state(s["scaler"])
        m._scaling()
        m.fitted_prior_ = Prior.from_state(s["fitted_prior"])
        m.known_ = ClassBank.from_state(s["known"])
        m.clusters_ = _bank_from_state(s["clusters"])
        m.latent_ = None if s["latent"] is None else _bank_from_state(s["latent"])
        c = s["centres"]
        m.centres_ = (np.ascontiguousarray(np.asarray(c[0], float)),
                      np.ascontiguousarray(np.asarray(c[1], float)), float(c[2]))
        m.merges_ = [(int(a), int(b), int(c)) for a, b, c in s["merges"]]
        m.activated_ = [(int(a), int(b), int(c)) for a, b, c in s["activated"]]
        sh = s.get("shapes")
        m._shapes = None if sh is None else tuple(np.ascontiguousarray(np.asarray(a, float)) for a in sh)
        m.tau_nov_ = float(s["tau_nov"])
        m.calibration_scores_ = np.asarray(s["calibration_scores"], float)
        m.next_id_ = int(s["next_id"])
        m.n_seen_ = int(s["n_seen"])
        m.routed_ = [int(v) for v in s["routed"]]
        m.removed_ = [int(v) for v in s["removed"]]
        m.promoted_ = [(int(c), str(n)) for c, n in s["promoted"]]
        return m
