"""The methods of the experiments, as parts that fit the recogniser's slots.

Every method works on the same scaled features ``Z`` (the recogniser's
:class:`~streamosr_haptics.operators.recogniser.scaling.FeatureScaler`, fitted on the training
split) and sees the same splits and stream order (:mod:`streamosr_haptics.operators.recogniser.protocol`).

* gates: :class:`DetectorGate` wraps a baseline novelty detector; ours is
  :class:`~streamosr_haptics.operators.recogniser.gate.NoveltyGate` (:func:`ours_gate`);
* classifiers: the baselines' ``fit``/``predict`` fit the slot as they are;
  :class:`NNOClassifier` is the NNO's own metric NCM;
* clusterers of routed samples: :data:`CLUSTERERS` builds each (batch or
  online); :class:`RandomParamsClusterer` and :class:`VAEParamsClusterer` are
  ours with the regression replaced (Table III, "ours, but random / VAE").

:data:`GRIDS` lists every method's hyperparameter grid (at most
:data:`BUDGET` configurations each); ``docs/BASELINES.md`` explains them.

>>> sorted(GRIDS["novelty"]) == sorted(NOVELTY)
True
>>> max(len(g) for task in GRIDS.values() for g in task.values()) <= BUDGET
True
"""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr_haptics.operators.baselines.classifiers import MLPKnownClassifier, PolySVMClassifier
from streamosr_haptics.operators.baselines.clustering import (
    DBSCANClusterer,
    DBSTREAMClusterer,
    DenStreamClusterer,
    IOKMClusterer,
    KMeansClusterer,
)
from streamosr_haptics.operators.baselines.novelty import (
    GMMNovelty,
    IsolationForestNovelty,
    NearestNonOutlier,
)
from streamosr_haptics.operators.baselines.vae import TinyVAE
from streamosr_haptics.operators.recogniser.cluster_estimators import BayesianClusterer
from streamosr_haptics.operators.recogniser.clusterer import OnlineClusterer
from streamosr_haptics.operators.recogniser.gate import NaiveBayesClassifier, NoveltyGate
from streamosr_haptics.operators.recogniser.hierarchical import BayesOpenSet
from streamosr_haptics.workflows.experiments.search import BUDGET, grid

__all__ = [
    "BAYES",
    "BAYES_NOVELTY_SPACE",
    "BUDGET",
    "BayesClusterer",
    "CLASSIFIERS",
    "CLUSTERERS",
    "DetectorGate",
    "GRIDS",
    "NNOClassifier",
    "NOVELTY",
    "BATCH",
    "RandomParamsClusterer",
    "SPACES",
    "VAEParamsClusterer",
    "make_clusterer",
    "make_detector",
    "ours_gate",
    "set_gate_rate",
]




# -- novelty ---------------------------------------------------------------------------------
#: display names of the novelty methods, in table order
NOVELTY = ("Isolation Forest", "GMM", "NNO", "ours")


class DetectorGate:
    """A baseline novelty detector in the recogniser's gate slot."""

    def __init__(self, detector: Any) -> None:
        self.detector = detector

    def fit(self, Z: np.ndarray, y: np.ndarray) -> DetectorGate:
        self.detector.fit(Z, y)
        return self

    def is_known(self, Z: np.ndarray) -> np.ndarray:
        return self.detector.predict_known(Z)

    def score_samples(self, Z: np.ndarray) -> np.ndarray:
        return self.detector.score_samples(Z)

    def set_rate(self, rate: float) -> None:
        self.detector.set_known_rate(rate)


def make_detector(name: str, config: dict[str, Any], seed: int) -> Any:
    """A gate for ``name`` with structural ``config`` (its threshold set by :func:`set_gate_rate`)."""
    if name == "Isolation Forest":
        return DetectorGate(IsolationForestNovelty(max_samples=config["max_samples"],
                                                   random_state=seed % 2**31))
    if name == "GMM":
        return DetectorGate(GMMNovelty(covariance_type=config["covariance_type"],
                                       random_state=seed % 2**31))
    if name == "NNO":
        return DetectorGate(NearestNonOutlier(weight_decay=config["weight_decay"]))
    if name == "ours":
        return ours_gate(seed)
    raise KeyError(name)


def ours_gate(seed: int, rate: float = 0.05) -> NoveltyGate:
    """Our Naive-Bayes gate, calibrated on out-of-fold training scores."""
    return NoveltyGate(target_novel_rate=rate, seed=seed)


def set_gate_rate(gate: Any, rate: float) -> None:
    """Move a fitted gate's threshold without refitting.

    For baselines ``rate`` is the known rate (fraction of training samples
    accepted); for ours it is the target rate of known samples called novel,
    applied to the stored out-of-fold calibration scores, exactly as
    :class:`NoveltyGate` does in ``fit``.
    """
    if isinstance(gate, NoveltyGate):
        calib = gate.calibration_scores_
        gate.target_novel_rate = rate
        gate.tau_nov_ = float(np.quantile(calib, rate))
    else:
        gate.set_rate(rate)


# -- classifiers -----------------------------------------------------------------------------
#: display names of the Table II rows and which gate each uses
CLASSIFIERS = {
    "Isolation Forest + NB": "Isolation Forest",
    "GMM + NB": "GMM",
    "NNO (its NCM)": "NNO",
    "ours, but MLP": "ours",
    "ours, but SVM": "ours",
    "ours": "ours",
}


class NNOClassifier:
    """The NNO's own nearest-class-mean in its learned metric (uses the gate's detector)."""

    def __init__(self, gate: DetectorGate) -> None:
        self.gate = gate

    def fit(self, Z: np.ndarray, y: np.ndarray) -> NNOClassifier:
        return self  # fitted with the gate

    def predict(self, Z: np.ndarray) -> np.ndarray:
        return self.gate.detector.predict(Z)


def make_classifier(name: str, config: dict[str, Any], seed: int) -> Any:
    """A classifier for a Table II row that has its own hyperparameters."""
    if name == "ours, but MLP":
        return MLPKnownClassifier(hidden=config["hidden"], alpha=config["alpha"],
                                  random_state=seed % 2**31)
    if name == "ours, but SVM":
        return PolySVMClassifier(C=config["C"], degree=config["degree"])
    if name == "ours":
        return NaiveBayesClassifier(var_smoothing=config["var_smoothing"])
    raise KeyError(name)


# -- clusterers ------------------------------------------------------------------------------
#: the hierarchical Bayes method's name in the tables
#: (:class:`~streamosr_haptics.operators.recogniser.hierarchical.BayesOpenSet`)
BAYES = "hierarchical Bayes"
#: display names of the Table III rows, in order
CLUSTERERS = ("K-means", "IOKM", "DBSCAN", "DenStream", "DBSTREAM",
              "ours, but random", "ours, but VAE", "ours, improved", BAYES, "ours")
#: the online ones that assign each sample as it arrives and keep cluster ids
OURS_FAMILY = ("ours, but random", "ours, but VAE", "ours, improved", BAYES, "ours")
#: batch methods: they need every routed sample before labelling any (IOKM makes
#: passes x (K - 1) full sweeps over them)
BATCH = ("K-means", "IOKM", "DBSCAN")


class RandomParamsClusterer(OnlineClusterer):
    """Ours with random new-cluster parameters ("ours, but random").

    Where ours uses the regression's ``W_mu a_x`` and ``W_sigma2 a_x``, this
    draws a centre uniformly in the bounding box of the training samples and a
    variance per feature uniformly between the smallest and the largest class
    variance of the known classes; alpha, beta, N_gen, tau_update and tau_out
    act exactly as in ours.
    """

    def fit(self, X: np.ndarray, y: np.ndarray) -> RandomParamsClusterer:
        super().fit(X, y)
        X = np.asarray(X, float)
        self.box_ = (X.min(axis=0), X.max(axis=0))
        cv = self.regression_.class_var_
        self.var_range_ = (cv.min(axis=0), cv.max(axis=0))
        return self

    def new_cluster_parameters(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, float)
        centre = self.rng_.uniform(*self.box_)
        var = self.rng_.uniform(*self.var_range_)
        mean = (1.0 - self.alpha) * centre + self.alpha * x
        return mean, np.maximum(self.beta * var, self.var_floor_)


class VAEParamsClusterer(OnlineClusterer):
    """Ours with a VAE as the new-cluster parameter estimator ("ours, but VAE").

    A :class:`~streamosr_haptics.operators.baselines.vae.TinyVAE` is trained on the known training
    samples; a new cluster founded by ``x`` takes the mean and variance of
    ``N_gen`` points the VAE generates from ``x`` (encode, sample the latent,
    decode, sample the output) in place of ``W_mu a_x`` and ``W_sigma2 a_x``;
    alpha, beta and the rest act as in ours.
    """

    def __init__(self, *, vae_epochs: int = 150, **kw: Any) -> None:
        super().__init__(**kw)
        self.vae_epochs = vae_epochs

    vae_: TinyVAE | None = None

    def fit(self, X: np.ndarray, y: np.ndarray) -> VAEParamsClusterer:
        """Fit the regression (for the variance floor) and, unless one was given, the VAE."""
        super().fit(X, y)
        if self.vae_ is None:
            self.vae_ = TinyVAE(epochs=self.vae_epochs, random_state=self.seed % 2**31).fit(X)
        return self

    def new_cluster_parameters(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, float)
        assert self.vae_ is not None
        cloud = self.vae_.generate(x, max(self.n_gen, 2), rng=self.rng_)
        mean = (1.0 - self.alpha) * cloud.mean(axis=0) + self.alpha * x
        return mean, np.maximum(self.beta * cloud.var(axis=0), self.var_floor_)


class BayesClusterer:
    """The hierarchical Bayes method's clustering in Table III's clusterer slot: the samples
    another gate routed, each clustered as novel (:meth:`BayesOpenSet.learn_novel`), on the
    scaled features the other clusterers get (its own scaler then only re-standardises).

    ``fit(Z, y)`` learns the empirical-Bayes prior and the known classes' shapes (no tau_nov:
    the gate is elsewhere); ``learn_one(z)`` -> cluster id; ``remove_outliers()`` -> positions
    among the samples given; ``predict_one(z)`` -> the final model's cluster (hindsight).
    """

    def __init__(self, seed: int = 0, **settings: Any) -> None:
        self.model = BayesOpenSet(seed=seed, log_columns=[], **settings)

    def fit(self, Z: np.ndarray, y: np.ndarray) -> BayesClusterer:
        self.model.fit(Z, y, calibrate=False)
        return self

    def learn_one(self, z: np.ndarray) -> int:
        return self.model.learn_novel(z)

    def remove_outliers(self) -> list[int]:
        return self.model.finish()

    def predict_one(self, z: np.ndarray) -> int:
        return self.model.hindsight_cluster(z)


def make_clusterer(name: str, config: dict[str, Any], *, n_clusters: int, seed: int,
                   fitted_vae: TinyVAE | None = None) -> Any:
    """A clusterer for a Table III row (``n_clusters`` = true number of novel classes)."""
    if name == "K-means":
        return KMeansClusterer(n_clusters=n_clusters, n_init=config["n_init"],
                               init=config.get("init", "k-means++"), random_state=seed % 2**31)
    if name == "IOKM":
        return IOKMClusterer(n_clusters=n_clusters, lr_exponent=config["lr_exponent"],
                             passes=config["passes"])
    if name == "DBSCAN":
        return DBSCANClusterer(eps=config["eps"], min_samples=config["min_samples"])
    if name == "DenStream":
        return DenStreamClusterer(epsilon=config["epsilon"], mu=config["mu"], beta=0.5,
                                  decaying_factor=0.01, n_samples_init=config["n_samples_init"])
    if name == "DBSTREAM":
        return DBSTREAMClusterer(clustering_threshold=config["clustering_threshold"],
                                 minimum_weight=config["minimum_weight"], fading_factor=0.01,
                                 cleanup_interval=2, intersection_factor=0.3)
    if name == BAYES:
        return BayesClusterer(seed=seed, **{k: v for k, v in config.items()
                                            if k in BayesOpenSet.params})
    lam = ({"lambda_mu": config["lambda"], "lambda_sigma2": config["lambda"]}
           if "lambda" in config else {})
    if name == "ours, improved":
        return BayesianClusterer(beta=config.get("beta", 1.5),
                                 prior_strength=config.get("prior_strength", 4.0),
                                 n_gen=config.get("n_gen", 40), tau_out=config.get("tau_out", 3),
                                 seed=seed, **lam)
    kw = {"alpha": config.get("alpha", 0.4), "beta": config.get("beta", 1.5),
          "n_gen": config.get("n_gen", 40), "tau_update": config.get("tau_update", 15),
          "tau_out": config.get("tau_out", 3), "seed": seed, **lam}
    if name == "ours":
        return OnlineClusterer(**kw)
    if name == "ours, but random":
        return RandomParamsClusterer(**kw)
    if name == "ours, but VAE":
        cl = VAEParamsClusterer(**kw)
        if fitted_vae is not None:
            cl.vae_ = fitted_vae
        return cl
    raise KeyError(name)


_RATE = ("float", 0.80, 0.995, False)  # baselines: fraction of training samples accepted
#: the ridge lambda of eqs. 8-9 (both), for the methods that use the regression
_LAMBDA = ("float", 0.001, 10.0, True, 0.5)
_OURS_CLUSTER_SPACE = {"alpha": ("float", 0.0, 1.0, False), "beta": ("float", 1.0, 4.0, False)}

#: every method's search space, per task (:mod:`streamosr_haptics.workflows.experiments.search`); ``rate`` is a
#: threshold applied without refitting
SPACES: dict[str, dict[str, dict[str, tuple]]] = {
    "novelty": {
        "Isolation Forest": {"rate": _RATE, "max_samples": ("float", 0.3, 1.0, False)},
        "GMM": {"rate": _RATE, "covariance_type": ("cat", ("full", "diag"))},
        "NNO": {"rate": _RATE, "weight_decay": ("cat", (0.003, 0.01, 0.03, 0.1, 0.3))},
        "ours": {"rate": ("float", 0.005, 0.30, True)},
    },
    "classification": {
        "ours, but MLP": {"alpha": ("cat", (1e-5, 1e-4, 1e-3, 1e-2, 0.1, 1.0)),
                          "hidden": ("cat", ((16,), (32,), (64, 32)))},
        "ours, but SVM": {"C": ("float", 0.01, 1000.0, True), "degree": ("int", 2, 4, False)},
        "ours": {"var_smoothing": ("float", 1e-10, 1e-1, True)},
    },
    "clustering": {
        "K-means": {"n_init": ("int", 1, 10, False), "init": ("cat", ("k-means++", "random"))},
        "IOKM": {"lr_exponent": ("float", 0.5, 1.0, False), "passes": ("int", 1, 3, False)},
        "DBSCAN": {"eps": ("float", 0.1, 1.5, True), "min_samples": ("int", 2, 6, False)},
        "DenStream": {"epsilon": ("float", 0.1, 1.5, True), "mu": ("float", 2.5, 8.0, False),
                      "n_samples_init": ("fixed", 20)},
        "DBSTREAM": {"clustering_threshold": ("float", 0.2, 2.0, True),
                     "minimum_weight": ("float", 0.25, 4.0, True)},
        "ours, but random": _OURS_CLUSTER_SPACE,
        "ours, but VAE": _OURS_CLUSTER_SPACE,
        "ours, improved": {"beta": ("float", 1.0, 4.0, False),
                           "prior_strength": ("float", 2.0, 30.0, True),
                           "lambda": _LAMBDA},
        BAYES: {"crp_alpha": ("float", 3.0, 300.0, True), "vague_weight": ("cat", (0.25, 1.0))},
        "ours": {**_OURS_CLUSTER_SPACE, "lambda": _LAMBDA},
    },
}

#: the hierarchical Bayes method's novelty settings, tuned end to end on the inner splits by
#: overall accuracy (Tables I-II; decision-time settings: one fit per inner split)
BAYES_NOVELTY_SPACE: dict[str, tuple] = {"target_novel_rate": ("float", 0.005, 0.1, True),
                                         "novelty": ("cat", ("either", "threshold", "posterior"))}

#: every method's grid at the default budget (what the grid tuner evaluates)
GRIDS: dict[str, dict[str, list[dict[str, Any]]]] = {
    task: {m: grid(space, BUDGET) for m, space in methods.items()}
    for task, methods in SPACES.items()}

#: the paper's reported best (used where a method is not tuned: the sweeps)
PAPER_DEFAULTS: dict[str, Any] = {"alpha": 0.4, "beta": 1.5, "n_gen": 40, "tau_update": 15}

