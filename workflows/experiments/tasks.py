"""The work of one repetition of each experiment (runs in a worker process).

Each function takes the feature matrix, the labels and one
:class:`~streamosr_haptics.operators.recogniser.protocol.Split` and returns plain data (floats,
lists, dicts), so results can be gathered from processes in any order: every
random choice inside comes from ``split.seed``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from streamosr_haptics.operators.baselines.vae import TinyVAE
from streamosr_haptics.operators.recogniser.ari import OnlineARI
from streamosr_haptics.operators.recogniser.clusterer import OnlineClusterer
from streamosr_haptics.operators.recogniser.hierarchical import BayesOpenSet
from streamosr_haptics.operators.recogniser.open_set import OpenSetRecogniser
from streamosr_haptics.operators.recogniser.protocol import Split, run_stream
from streamosr_haptics.operators.recogniser.scaling import FeatureScaler
from streamosr_haptics.workflows.experiments.labelling import online_and_hindsight
from streamosr_haptics.workflows.experiments.methods import (
    BAYES,
    BUDGET,
    CLASSIFIERS,
    CLUSTERERS,
    NOVELTY,
    PAPER_DEFAULTS,
    NNOClassifier,
    make_classifier,
    make_detector,
    ours_gate,
    set_gate_rate,
)
from streamosr_haptics.workflows.experiments.tuning import (
    ari_all,
    ari_kept,
    cluster_routed,
    inner_splits,
    tune_bayes_novelty,
    tune_classifiers,
    tune_clusterers,
    tune_novelty,
)

__all__ = ["fraction_task", "hyperparameter_task", "tables_task", "update_task"]

_GATE_KEYS = ("known_accuracy", "novel_accuracy", "overall_accuracy", "recognition_rate")


def _gate(name: str, cfg: dict[str, Any], seed: int) -> Any:
    gate = make_detector(name, {k: v for k, v in cfg.items() if k != "rate"}, seed)
    return gate


class _RatedGate:
    """A gate whose threshold is moved to ``rate`` right after fitting.

    Every gate here is "known iff score >= threshold", so ``is_known`` reuses
    the score of the same input (the recogniser asks for both, one sample at a
    time; an Isolation Forest costs milliseconds per call). The gate does not
    learn from the stream, so the scores of the rows to come (``prime``, scaled
    as the recogniser will scale them) are computed in one call after fitting
    and looked up; a row not among them is scored on its own.
    """

    def __init__(self, gate: Any, rate: float, prime: np.ndarray | None = None) -> None:
        self.gate, self.rate, self.prime = gate, rate, prime
        self._memo: tuple[bytes, np.ndarray] | None = None
        self._primed: dict[bytes, float] = {}

    def fit(self, Z: np.ndarray, y: np.ndarray) -> _RatedGate:
        self.gate.fit(Z, y)
        set_gate_rate(self.gate, self.rate)
        self._memo = None
        self.threshold_ = float(getattr(self.gate, "tau_nov_", None)
                                if hasattr(self.gate, "tau_nov_") else self.gate.detector.threshold_)
        self._primed = {}
        if self.prime is not None and len(self.prime):
            rows = np.ascontiguousarray(self.prime, dtype=float)
            scores = np.asarray(self.gate.score_samples(rows), float)
            self._primed = {r.tobytes(): float(s) for r, s in zip(rows, scores)}
        return self

    def score_samples(self, Z: np.ndarray) -> np.ndarray:
        Z = np.ascontiguousarray(np.atleast_2d(Z), dtype=float)
        found = [self._primed.get(r.tobytes()) for r in Z]
        if all(v is not None for v in found):
            return np.array(found, float)
        key = Z.tobytes()
        if self._memo is None or self._memo[0] != key:
            self._memo = (key, np.asarray(self.gate.score_samples(Z), float))
        return self._memo[1]

    def is_known(self, Z: np.ndarray) -> np.ndarray:
        return self.score_samples(Z) >= self.threshold_

    @property
    def tau_nov_(self) -> float:
        return float(getattr(self.gate, "tau_nov_", np.nan))


def _routed(X: np.ndarray, labels: np.ndarray, split: Split, rec: OpenSetRecogniser,
            res: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Scaled training rows, their labels, the routed rows (stream order), their labels, K."""
    Zf = rec.scaler.transform(X[split.train])
    routed = split.test[~res.known]
    Zr = rec.scaler.transform(X[routed]) if len(routed) else np.zeros((0, X.shape[1]))
    k = int(res.metrics["n_novel_classes"])
    return Zf, labels[split.train], Zr, labels[routed], k


def _cluster_scores(truth: np.ndarray, lab: np.ndarray,
                    hindsight: np.ndarray | None = None) -> dict[str, float]:
    kept = lab[lab >= 0]
    out = {"ari_all": ari_all(truth, lab), "ari_kept": ari_kept(truth, lab),
           "n_clusters": float(len(set(kept.tolist()))),
           "unassigned": float(np.mean(lab < 0)) if len(lab) else float("nan")}
    if hindsight is not None:
        out["ari_hindsight"] = ari_all(truth, hindsight)
    return out


def tables_task(X: np.ndarray, labels: np.ndarray, split: Split, *, folds: int = 3,
                vae_epochs: int = 150, tuner: str = "grid", budget: int = BUDGET
                ) -> dict[str, Any]:
    """Tables I-III for one repetition: tune every method on the training split, then test.

    Table III scores every clusterer on its online labels (``ari_all``, the
    headline) and its hindsight labels (``ari_hindsight``;
    :mod:`streamosr_haptics.workflows.experiments.labelling`).
    """
    seed = split.seed
    Xtr, ytr = X[split.train], labels[split.train]
    n_classes = len(np.unique(labels))
    share = 1.0 - len(split.known) / n_classes
    inner = inner_splits(ytr, seed=seed, folds=folds, novel_share=share)
    kw = {"tuner": tuner, "budget": budget}
    chosen = {"novelty": tune_novelty(Xtr, ytr, inner, seed, **kw),
              "classification": tune_classifiers(Xtr, ytr, inner, seed, **kw),
              "clustering": tune_clusterers(Xtr, ytr, inner, seed, vae_epochs=vae_epochs, **kw)}
    chosen["novelty"][BAYES] = tune_bayes_novelty(Xtr, ytr, inner, seed, **kw)
    out: dict[str, Any] = {"repetition": split.repetition, "seed": seed,
                           "known": list(split.known), "novelty": {}, "classification": {},
                           "clustering": {}, "chosen": chosen}
    # Table I, and the Table II rows that reuse a gate with NB (or NNO's own NCM)
    ours_rec = ours_res = None
    stream = FeatureScaler().fit(Xtr).transform(X[split.test])  # as the recogniser scales it
    for name in NOVELTY:
        cfg = chosen["novelty"][name]["config"]
        gate = _RatedGate(_gate(name, cfg, seed), cfg["rate"], prime=stream)
        classifier = NNOClassifier(gate.gate) if name == "NNO" else None
        if name == "ours":
            classifier = make_classifier(
                "ours", chosen["classification"]["ours"]["config"], seed)
        rec = OpenSetRecogniser(seed=seed, gate=gate, classifier=classifier)
        res = run_stream(X, labels, split, rec)
        out["novelty"][name] = {k: res.metrics[k] for k in _GATE_KEYS[:3]}
        row = next(r for r, g in CLASSIFIERS.items() if g == name and
                   (name != "ours" or r == "ours"))
        out["classification"][row] = _recognition(res.metrics)
        if name == "ours":
            ours_rec, ours_res = rec, res
    rec = OpenSetRecogniser(seed=seed)  # ours with every default (calibrated tau_nov, paper values)
    res = run_stream(X, labels, split, rec)
    out["novelty"]["ours (defaults)"] = {k: res.metrics[k] for k in _GATE_KEYS[:3]}
    out["classification"]["ours (defaults)"] = _recognition(res.metrics)
    # Table II: other classifiers behind our tuned gate
    assert ours_rec is not None and ours_res is not None
    for row in ("ours, but MLP", "ours, but SVM"):
        cfg = chosen["classification"][row]["config"]
        gate = _RatedGate(ours_gate(seed), chosen["novelty"]["ours"]["config"]["rate"],
                          prime=stream)
        rec = OpenSetRecogniser(seed=seed, gate=gate, classifier=make_classifier(row, cfg, seed))
        out["classification"][row] = {
            "recognition_rate": run_stream(X, labels, split, rec).metrics["recognition_rate"]}
    # Table III: every clusterer on the samples our (tuned) gate routed, in stream order
    Zf, yf, Zr, yr, k = _routed(X, labels, split, ours_rec, ours_res)
    vae = TinyVAE(epochs=vae_epochs, random_state=seed % 2**31).fit(Zf)
    for name in CLUSTERERS:
        cfg = chosen["clustering"][name]["config"]
        on, hind = online_and_hindsight(name, cfg, Zf, yf, Zr, n_clusters=k, seed=seed, vae=vae)
        out["clustering"][name] = _cluster_scores(yr, on, hind)
    for name in ("ours, but random", "ours, but VAE", "ours"):
        on, hind = online_and_hindsight(name, PAPER_DEFAULTS, Zf, yf, Zr, n_clusters=k,
                                        seed=seed, vae=vae)
        out["clustering"][f"{name} (paper values)"] = _cluster_scores(yr, on, hind)
    on, hind = online_and_hindsight(BAYES, {}, Zf, yf, Zr, n_clusters=k, seed=seed)
    out["clustering"][f"{BAYES} (defaults)"] = _cluster_scores(yr, on, hind)
    # the hierarchical Bayes method end to end: its own gate, classifier and clustering
    for row, cfg in ((BAYES, chosen["novelty"][BAYES]["config"]), (f"{BAYES} (defaults)", {})):
        nov, cla, clu = _bayes_rows(X, labels, split, cfg)
        out["novelty"][row], out["classification"][row] = nov, cla
        out["clustering"][f"{row}, own gate"] = clu
    out["n_routed"] = int(len(yr))
    out["n_novel_classes"] = k
    return out


def _recognition(metrics: dict[str, float]) -> dict[str, float]:
    """A Table II row: the recognition rate, and what it is made of: the share of known samples
    the gate called known, and the classifier's accuracy on those."""
    return {k: metrics[k] for k in ("recognition_rate", "known_accuracy", "classifier_accuracy")}


def _bayes_rows(X: np.ndarray, labels: np.ndarray, split: Split, cfg: dict[str, Any]
                ) -> tuple[dict[str, float], dict[str, float], dict[str, float]]:
    """Tables I-II rows of the hierarchical Bayes method run end to end with ``cfg``, and its
    Table III row on the samples its own gate routed (online and hindsight labels)."""
    model = BayesOpenSet(seed=split.seed, **cfg)
    res = run_stream(X, labels, split, model)
    routed = ~res.known
    online = np.where(res.outlier[routed], -1, res.cluster[routed]).astype(np.int64)
    hind = np.array([model.hindsight_cluster(x) for x in X[split.test[routed]]], dtype=np.int64)
    return ({k: res.metrics[k] for k in _GATE_KEYS[:3]},
            _recognition(res.metrics),
            _cluster_scores(labels[split.test[routed]], online, hind))


def _ours_routing(X: np.ndarray, labels: np.ndarray, split: Split):
    rec = OpenSetRecogniser(seed=split.seed)
    res = run_stream(X, labels, split, rec)
    return rec, res


def fraction_task(X: np.ndarray, labels: np.ndarray, split: Split, *,
                  denstream: dict[str, Any]) -> dict[str, Any]:
    """Fig. 3: online and hindsight ARI of ours (paper values) and DenStream (fixed ``denstream``)."""
    rec, res = _ours_routing(X, labels, split)
    Zf, yf, Zr, yr, k = _routed(X, labels, split, rec, res)
    out = {"known_classes": len(split.known), "n_routed": int(len(yr))}
    for name, cfg in (("ours", PAPER_DEFAULTS), ("DenStream", denstream)):
        on, hind = online_and_hindsight(name, cfg, Zf, yf, Zr, n_clusters=k, seed=split.seed)
        out[name] = _cluster_scores(yr, on, hind)
    return out


def hyperparameter_task(X: np.ndarray, labels: np.ndarray, split: Split, *,
                        sweeps: dict[str, Sequence[float]]) -> dict[str, Any]:
    """Fig. 4: ARI of ours for each value of alpha, beta and N_gen (others at paper values)."""
    rec, res = _ours_routing(X, labels, split)
    Zf, yf, Zr, yr, k = _routed(X, labels, split, rec, res)
    out: dict[str, Any] = {}
    for param, values in sweeps.items():
        out[param] = {}
        for v in values:
            cfg = dict(PAPER_DEFAULTS, **{param: v})
            lab = cluster_routed("ours", cfg, Zf, yf, Zr, n_clusters=k, seed=split.seed)
            out[param][str(v)] = _cluster_scores(yr, lab)
    return out


def update_task(X: np.ndarray, labels: np.ndarray, split: Split, *,
                taus: Sequence[int]) -> dict[str, Any]:
    """Fig. 5: online ARI after each routed sample, for each tau_update (others paper values)."""
    rec, res = _ours_routing(X, labels, split)
    Zf, yf, Zr, yr, _ = _routed(X, labels, split, rec, res)
    out: dict[str, Any] = {}
    for tau in taus:
        cl = OnlineClusterer(seed=split.seed, **dict(PAPER_DEFAULTS, tau_update=int(tau)))
        cl.fit(Zf, yf)
        ari = OnlineARI()
        curve = []
        for z, t in zip(Zr, yr):
            ari.add(str(t), cl.learn_one(z))
            curve.append(ari.value)
        lab = np.array(cl.labels_, dtype=np.int64)
        lab[list(cl.remove_outliers())] = -1
        out[str(tau)] = {"curve": [float(c) for c in curve], **_cluster_scores(yr, lab)}
    return out
