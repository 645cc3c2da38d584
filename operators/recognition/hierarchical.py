"""A hierarchical Bayesian open-set recogniser ("bayes"): one model for known classes and novel clusters.

Every class -- a known object, a novel cluster, a promoted cluster -- is a Gaussian with
unknown mean and covariance under a conjugate prior, and every decision uses its
**posterior predictive** (a Student-t): a cluster of two samples is wide and
heavy-tailed, one of fifty sharp. Features are the recogniser's
:class:`~streamosr_haptics.operators.recognition.scaling.FeatureScaler` output (log stiffness
and viscosity, standardised on the training rows).

* ``covariance="full"``: Normal-Inverse-Wishart, ``mu | S ~ N(m0, S / k0)``, ``S ~ IW(nu0, Psi0)``
  (``Psi0`` diagonal); the predictive is a multivariate t with ``nu_n - D + 1`` degrees of
  freedom. ``"diag"``: a Normal-Inverse-Gamma per feature (the predictive a product of t's).
* **The prior of a new class is learnt from the known ones** (empirical Bayes): ``m0`` is
  the mean of the known class centres and ``(k0, nu0, Psi0)`` (diag: ``k0, a0, b0`` per
  feature) maximise the known classes' marginal likelihood (type-II maximum likelihood):
  the spread of their centres and of their covariances. ``prior_strength`` scales the
  prior's pseudo-counts (``nu0 - D - 1`` and ``k0``; same mean covariance).
* **Novelty** (``novelty``): ``"threshold"``: known iff the calibrated score -- the log
  predictive of the best known class (``score="max"``) or of their mixture -- is at least
  ``tau_nov_``, the ``target_novel_rate`` quantile of out-of-fold training scores (as
  :class:`~streamosr_haptics.operators.recognition.gate.NoveltyGate`); ``"posterior"``: the
  open-set posterior of a Dirichlet-process mixture, known iff the best known class
  ``n_k p(x | k)`` beats both every novel cluster ``n_c p(x | c)`` and a new class
  ``crp_alpha p(x | prior)``; ``"either"``: novel when either says so.
* **Known samples** get ``argmax_k pi_k p(x | k)`` over the known classes.
* **Novel samples** join the cluster of highest CRP posterior ``n_c p(x | c)`` or found
  one (``crp_alpha p(x | prior)``); the label is fixed at arrival, and the cluster's
  posterior is updated at once.
* ``finish()`` removes clusters of fewer than ``tau_out`` samples (returns their
  stream positions); ``promote(c, name)`` turns cluster ``c`` into known class ``name``
  with its posterior, which keeps learning from the samples it recognises
  (``learn_known="promoted"``; ``"all"`` lets every known class learn, ``"none"`` none).

**Exactness.** Decisions and updates use only IEEE-754 basic operations (``+ - * /``,
``sqrt``, :mod:`~streamosr_haptics.operators.recognition.portable`'s ``log``/``exp``),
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
from typing import Any

import numpy as np

from streamosr.params import Configurable, Param
from streamosr_haptics.operators.baselines._checks import check_fitted
from streamosr_haptics.operators.messages import PROPERTIES
from streamosr_haptics.operators.recognition import portable
from streamosr_haptics.operators.recognition.conjugate import (
    ClassBank,
    MixtureBank,
    Prior,
    class_stats,
    fit_prior,
    fit_shapes,
    plog,
    sum_last,
)
from streamosr_haptics.operators.recognition.promotion import Promotion
from streamosr_haptics.operators.recognition.recogniser import Step
from streamosr_haptics.operators.recognition.rows import novel_label
from streamosr_haptics.operators.recognition.scaling import LOG_COLUMNS, FeatureScaler

__all__ = ["BAYES_PARAMS", "BayesOpenSet"]

KNOWN, NOVEL, PROMOTED = 0, 1, 2

#: the method's settings (:class:`BayesOpenSet`)
BAYES_PARAMS: dict[str, Param] = {
    "covariance": Param(str, "full", choices=("full", "diag"),
                        doc="Normal-Inverse-Wishart (full) or Normal-Inverse-Gamma per feature (diag)"),
    "prior_strength": Param(float, 1.0, interval=(0.0, None), open_low=True,
                            doc="multiplies the empirical-Bayes prior's pseudo-counts (k0, nu0 - D + 1; diag k0, a0)"),
    "novelty": Param(str, "threshold", choices=("threshold", "posterior", "either"),
                     doc="known iff the calibrated score >= tau_nov (threshold), by the open-set "
                         "posterior (posterior), or both (either: novel when one says so)"),
    "score": Param(str, "max", choices=("max", "mixture"),
                   doc="threshold score: log predictive of the best known class, or of their mixture"),
    "target_novel_rate": Param(float, 0.05, interval=(0.0, 1.0), open_high=True,
                               doc="threshold: share of held-out known samples called novel"),
    "cv_folds": Param(int, 5, interval=(2, None), doc="folds of the out-of-fold calibration"),
    "cluster_prior": Param(str, "shapes", choices=("shapes", "single"),
                           doc="a new class's covariance prior: a mixture over the known classes' "
                               "covariances (shapes; full only) or the single empirical-Bayes NIW"),
    "vague_weight": Param(float, 0.0, interval=(0.0, None),
                          doc="shapes: weight of the single empirical-Bayes IW as one more component "
                              "(each known shape weighs 1; 0: none)"),
    "crp_alpha": Param(float, 1.0, interval=(0.0, None), open_low=True,
                       doc="CRP concentration: weight of a new class against n_c of a cluster"),
    "tau_out": Param(int, 3, interval=(0, None), doc="clusters with fewer samples are outliers at finish()"),
    "learn_known": Param(str, "promoted", choices=("promoted", "all", "none"),
                         doc="which known classes learn from the samples they recognise"),
    "log_columns": LOG_COLUMNS,
    "seed": Param(int, 0, interval=(0, None), doc="seed of the calibration folds"),
}


# -- the recogniser ------------------------------------------------------------------------------
def _bank_from_state(s: dict[str, Any]) -> ClassBank | MixtureBank:
    return MixtureBank.from_state(s) if s.get("type") == "mixture" else ClassBank.from_state(s)


class BayesOpenSet(Configurable):
    """Hierarchical Bayesian open-set recogniser (a river-style plain model).

    Verbs: :meth:`fit` (raw features (n, 4), labels), :meth:`predict_one` (no state
    change), :meth:`learn_one` (decide and update), :meth:`promote`, :meth:`finish`
    (outlier removal: the removed stream positions), :meth:`to_state` / :meth:`from_state`.
    The settings are :data:`BAYES_PARAMS`; the module docstring says what each does.

    Two banks of classes: ``known_`` (the training classes, NIW posteriors under the
    empirical-Bayes prior) and ``clusters_`` (novel clusters, promoted clusters and classes
    first met through a label; ``cluster_prior="shapes"``: a :class:`MixtureBank` over the
    known classes' covariances, ``"single"``: a :class:`ClassBank` under the same prior
    as the known classes). A new class's predictive is the empirical-Bayes prior's.
    """

    params = BAYES_PARAMS

    def setup(self) -> None:
        self.known_: ClassBank | None = None
        self._log_alpha = plog(self.crp_alpha)

    # -- fitting ---------------------------------------------------------------------------------
    def fit(self, X: np.ndarray, y: np.ndarray) -> BayesOpenSet:
        """Scaler, empirical-Bayes prior, the known classes' posteriors and tau_nov, from training rows."""
        X = np.asarray(X, float)
        y = np.asarray(y).astype(str)
        if X.ndim != 2 or X.shape[1] != len(PROPERTIES) or len(y) != len(X):
            raise ValueError(f"fit needs X of shape (n, {len(PROPERTIES)}) ({', '.join(PROPERTIES)}) "
                             f"and one label per row; got X {X.shape}, y {y.shape}")
        if len(set(y.tolist())) < 2:
            raise ValueError("fit needs at least 2 known classes (the prior is learnt from them)")
        self.scaler_ = FeatureScaler(log_columns=list(self.log_columns)).fit(X)
        self._scaling()
        Z = self._scale(X)
        self.fitted_prior_ = fit_prior(Z, y, self.covariance)
        self.known_ = self._known_bank(Z, y, self.fitted_prior_)
        if self.cluster_prior == "shapes" and self.covariance == "full":
            psi, nu, _ = fit_shapes(Z, y)
            nus = np.full(len(psi), nu)
            if self.vague_weight > 0:  # the single empirical-Bayes IW as one more component
                p = self.fitted_prior_
                psi, nus = np.concatenate([psi, p.psi0[None]]), np.append(nus, p.nu0)
            w = np.append(np.full(len(psi) - (self.vague_weight > 0), 1.0), [self.vague_weight] if self.vague_weight > 0 else [])
            self.clusters_: ClassBank | MixtureBank = MixtureBank(psi, nus, portable.log(w / w.sum()))
        else:
            self.clusters_ = ClassBank(self.fitted_prior_.scaled(self.prior_strength))
        self.tau_nov_ = self._calibrate(Z, y)
        self.next_id_ = 0
        self.n_seen_ = 0
        self.routed_: list[int] = []
        self.removed_: list[int] = []
        self.promoted_: list[tuple[int, str]] = []
        return self

    def _known_bank(self, Z: np.ndarray, y: np.ndarray, prior: Prior) -> ClassBank:
        bank = ClassBank(prior.scaled(self.prior_strength))
        classes, n, mean, scatter = class_stats(Z, y)
        for k, c in enumerate(classes):
            bank.add(float(n[k]), mean[k], scatter[k], KNOWN, c, -1, [])
        return bank

    def _known_score(self, n: np.ndarray, lp: np.ndarray) -> float:
        """The threshold score over known classes with counts ``n`` and log predictives ``lp``."""
        if not len(lp):
            return -math.inf
        if self.score == "max":
            return float(lp.max())
        w = portable.log(n / sum_last(n[None])[0]) + lp
        top = w.max()
        return float(top + portable.log(np.array([sum_last(portable.exp(w - top)[None])[0]]))[0])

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
                    bank = self._known_bank(Z[tr], y[tr], fit_prior(Z[tr], y[tr], self.covariance))
                    for i in te:
                        scores[i] = self._known_score(bank.n, bank.log_predictive(Z[i]))
        self.calibration_scores_ = scores
        return float(np.quantile(scores, self.target_novel_rate))

    # -- deciding ---------------------------------------------------------------------------------
    def _decide(self, z: np.ndarray) -> tuple[bool, int, float]:
        """(known, row, score): a row of ``known_`` (r < len(known_)), of ``clusters_``
        (r - len(known_)), or -1 for a new cluster."""
        kb, cb = self.known_, self.clusters_
        qk, qc = kb.quad(z), cb.quad(z)
        lq = portable.log(1.0 + np.concatenate([qk.ravel(), qc.ravel()]))
        lpk = kb.from_log1p(lq[:qk.size].reshape(qk.shape))
        lp = np.concatenate([lpk[:-1], cb.from_log1p(lq[qk.size:].reshape(qc.shape))])
        n, logn, known = self._counts()
        score = self._known_score(n[known], lp[known])
        post = logn + lp
        best_known = int(np.flatnonzero(known)[np.argmax(post[known])])
        new_score = self._log_alpha + float(lpk[-1])
        best_novel, best_novel_score = -1, new_score
        novel = ~known
        if novel.any():
            rows = np.flatnonzero(novel)
            j = int(rows[np.argmax(post[novel])])
            if post[j] >= new_score:
                best_novel, best_novel_score = j, float(post[j])
        by_threshold = score >= self.tau_nov_
        by_posterior = float(post[best_known]) > best_novel_score
        is_known = {"threshold": by_threshold, "posterior": by_posterior,
                    "either": by_threshold and by_posterior}[self.novelty]
        return (True, best_known, score) if is_known else (False, best_novel, score)

    def _counts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(n, log n, known mask) over both banks' rows, cached until a bank changes."""
        kb, cb = self.known_, self.clusters_
        key = (id(kb), kb.version, id(cb), cb.version)
        if getattr(self, "_counts_key", None) != key:
            n = np.concatenate([kb.n, cb.n])
            self._counts_cache = (n, portable.log(n), np.concatenate([np.ones(len(kb), bool), cb.kind != NOVEL]))
            self._counts_key = key
        return self._counts_cache

    def _bank_row(self, row: int) -> tuple[ClassBank | MixtureBank, int]:
        k = len(self.known_)
        return (self.known_, row) if row < k else (self.clusters_, row - k)

    def _step(self, z: np.ndarray) -> tuple[Step, int]:
        known, row, score = self._decide(z)
        if known:
            bank, i = self._bank_row(row)
            return Step(True, bank.names[i], score, -1), row
        cid = int(self.clusters_.cid[row - len(self.known_)]) if row >= 0 else self.next_id_
        return Step(False, novel_label(cid), score, cid), row

    def _scaling(self) -> None:
        sc = self.scaler_
        self._log_cols = np.array([p in sc.log_columns for p in PROPERTIES])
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
        if x.shape != (len(PROPERTIES),):
            raise ValueError(f"a sample has {len(PROPERTIES)} features ({', '.join(PROPERTIES)}); "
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
        founds) its cluster; a known one updates its class if ``learn_known`` allows.
        Labelled: the class ``label`` learns ``x`` (created as a known class if new).
        """
        check_fitted(self, "known_")
        step = self._learn(self._z(x), label)
        self._counts()  # update-time work: the next decision finds the counts ready
        return step

    def _learn(self, z: np.ndarray, label: str | None) -> Step:
        step, row = self._step(z)
        pos = self.n_seen_
        self.n_seen_ += 1
        if label is not None:
            label = str(label)
            for bank in (self.known_, self.clusters_):
                hit = [i for i, v in enumerate(bank.names) if v == label and bank.kind[i] != NOVEL]
                if hit:
                    bank.observe(hit[0], z)
                    return step
            self._new_row(z, PROMOTED, label, -1, [])
            return step
        if step.known:
            bank, i = self._bank_row(row)
            if self.learn_known == "all" or (self.learn_known == "promoted" and bank.kind[i] == PROMOTED):
                bank.observe(i, z)
            return step
        self.routed_.append(pos)
        if row >= 0:
            i = row - len(self.known_)
            self.clusters_.observe(i, z)
            self.clusters_.members[i].append(pos)
        else:
            self._new_row(z, NOVEL, novel_label(self.next_id_), self.next_id_, [pos])
            self.next_id_ += 1
        return step

    # -- clusters -------------------------------------------------------------------------------
    def _row_of(self, cluster_id: int) -> int:
        """The row of live novel cluster ``cluster_id`` in ``clusters_``; KeyError names the live ones."""
        cb = self.clusters_
        rows = np.flatnonzero((cb.kind == NOVEL) & (cb.cid == int(cluster_id)))
        if not len(rows):
            gone = ("promoted" if any(p == cluster_id for p, _ in self.promoted_) else
                    "removed as an outlier or never created")
            raise KeyError(f"no cluster {cluster_id} ({gone}); live clusters: {self.cluster_ids()}")
        return int(rows[0])

    def cluster_ids(self) -> list[int]:
        """Ids of the live novel clusters."""
        check_fitted(self, "known_")
        return self.clusters_.cid[self.clusters_.kind == NOVEL].tolist()

    def cluster_members(self, cluster_id: int) -> list[int]:
        """Stream positions (learn_one calls, from 0) of the samples in cluster ``cluster_id``."""
        check_fitted(self, "known_")
        return list(self.clusters_.members[self._row_of(cluster_id)])

    def cluster_size(self, cluster_id: int) -> int:
        """Samples in live cluster ``cluster_id``."""
        return int(self.clusters_.n[self._row_of(cluster_id)])

    def hindsight_cluster(self, x: np.ndarray) -> int:
        """The live cluster the final model gives raw sample ``x`` (highest CRP posterior), or -1."""
        check_fitted(self, "known_")
        cb = self.clusters_
        novel = cb.kind == NOVEL
        if not novel.any():
            return -1
        post = portable.log(cb.n) + cb.log_predictive(self._z(x))
        rows = np.flatnonzero(novel)
        return int(cb.cid[rows[int(np.argmax(post[novel]))]])

    def finish(self) -> list[int]:
        """End of stream: remove clusters with fewer than ``tau_out`` samples; their stream positions."""
        check_fitted(self, "known_")
        cb = self.clusters_
        rows = [i for i in range(len(cb)) if cb.kind[i] == NOVEL and cb.n[i] < self.tau_out]
        removed = sorted(p for i in rows for p in cb.members[i])
        cb.delete(rows)
        self.removed_.extend(removed)
        self._counts()
        return removed

    def promotion_candidates(self, min_samples: int, max_spread: float) -> list[int]:
        """Ids of the live clusters with at least ``min_samples`` samples whose variance is, in
        every feature, at most ``max_spread`` times the widest known class's (the rule of
        :class:`~streamosr_haptics.operators.recognition.promotion.AutoPromotion`)."""
        check_fitted(self, "known_")
        kb, cb = self.known_, self.clusters_
        if min_samples <= 0:
            return []
        diag = lambda b: np.array([np.diag(s) for s in b.scatter]).reshape(-1, b.d)  # noqa: E731
        widest = (diag(kb) / kb.n[:, None]).max(axis=0)
        out = []
        for i in range(len(cb)):
            if cb.kind[i] == NOVEL and cb.n[i] >= min_samples:
                if np.all(diag(cb)[i] / cb.n[i] <= max_spread * widest):
                    out.append(int(cb.cid[i]))
        return out

    def add_class(self, X: np.ndarray, name: str) -> None:
        """Known class ``name`` learnt from raw samples ``X`` (a new class, or more samples of one)."""
        check_fitted(self, "known_")
        for x in np.atleast_2d(np.asarray(X, float)):
            z = self._z(x)
            hit = [(b, i) for b in (self.known_, self.clusters_) for i, v in enumerate(b.names)
                   if v == str(name) and b.kind[i] != NOVEL]
            if hit:
                hit[0][0].observe(hit[0][1], z)
            else:
                self._new_row(z, PROMOTED, str(name), -1, [])
        self._counts()

    def promote(self, cluster_id: int, name: str) -> Promotion:
        """Cluster ``cluster_id`` becomes known class ``name``, carrying its posterior.

        If ``name`` is already a known class, the cluster's statistics join it. The
        class then learns from the samples it recognises (``learn_known``). tau_nov is
        kept (the calibration is the original known classes').
        """
        check_fitted(self, "known_")
        name = str(name)
        if not name.strip() or name.startswith("novel-") or name == "outlier":
            raise ValueError(f"promote: name {name!r} must be a class name (not 'outlier' or novel-*)")
        cb = self.clusters_
        i = self._row_of(cluster_id)
        n, members = int(cb.n[i]), list(cb.members[i])
        target = None
        for bank in (self.known_, cb):
            hit = [j for j, v in enumerate(bank.names) if v == name and bank.kind[j] != NOVEL]
            if hit:
                target = (bank, hit[0])
                break
        if target is not None:
            bank, j = target
            bank.merge_stats(j, float(cb.n[i]), cb.mean[i].copy(), cb.scatter[i].copy())
            bank.members[j] = sorted(bank.members[j] + members)
            cb.delete([i])
        else:
            cb.kind[i] = PROMOTED
            cb.version += 1
            cb.names[i] = name
        self.promoted_.append((int(cluster_id), name))
        self._counts()
        return Promotion(int(cluster_id), name, n, target is None, self.tau_nov_, self.tau_nov_,
                         tuple(members))

    # -- state ------------------------------------------------------------------------------------
    def to_state(self) -> dict[str, Any]:
        """Everything the model decides with (dicts, lists, floats and C-contiguous arrays)."""
        check_fitted(self, "known_")
        return {"settings": self.get_params(), "scaler": self.scaler_.snapshot(),
                "fitted_prior": self.fitted_prior_.to_state(), "known": self.known_.to_state(),
                "clusters": self.clusters_.to_state(), "tau_nov": float(self.tau_nov_),
                "calibration_scores": self.calibration_scores_, "next_id": self.next_id_,
                "n_seen": self.n_seen_, "routed": list(self.routed_),
                "removed": list(self.removed_), "promoted": [[c, n] for c, n in self.promoted_]}

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> BayesOpenSet:
        """A model restored from :meth:`to_state` (also after ``dumps_state``/``loads_state``)."""
        m = cls(**s["settings"])
        m.scaler_ = FeatureScaler.from_snapshot(s["scaler"])
        m._scaling()
        m.fitted_prior_ = Prior.from_state(s["fitted_prior"])
        m.known_ = ClassBank.from_state(s["known"])
        m.clusters_ = _bank_from_state(s["clusters"])
        m.tau_nov_ = float(s["tau_nov"])
        m.calibration_scores_ = np.asarray(s["calibration_scores"], float)
        m.next_id_ = int(s["next_id"])
        m.n_seen_ = int(s["n_seen"])
        m.routed_ = [int(v) for v in s["routed"]]
        m.removed_ = [int(v) for v in s["removed"]]
        m.promoted_ = [(int(c), str(n)) for c, n in s["promoted"]]
        return m
