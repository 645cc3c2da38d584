"""New-cluster estimators beside the paper's (an extra row, never a replacement).

The paper founds a cluster at ``(1 - alpha) W_mu a_x + alpha x`` with variance
``beta W_sigma2 a_x`` and refits it from all its points (generated ones
included) every ``tau_update`` real points. Measured on our data
(``streamosr experiment oracle``), the regression's *centre* is the weak part
(a median 2.6 class standard deviations from the object's true mean, where the
founding sample itself is 1.8 away) while its *spread* is about right.

:class:`BayesianClusterer` ("ours, improved") keeps the paper's assignment rule
(eqs. 2-5) and changes only the cluster estimate:

* centre: the mean of the cluster's *real* points (the founding sample at
  first), updated after every point (no generated points, no ``tau_update``);
* spread: a conjugate normal / scaled-inverse-chi^2 update per feature with a
  flat prior on the mean: the prior variance ``s0^2 = W_sigma2 a_x`` (the
  regression's spread of the founding sample, floored) counts as
  ``prior_strength`` pseudo-points, so
  ``sigma_n^2 = (prior_strength s0^2 + sum_i (x_i - xbar)^2) / (prior_strength + n)``;
  the cluster uses ``beta`` times the predictive variance,
  ``beta sigma_n^2 (1 + 1/n)`` (beta widens the boundary as in eq. 11);
* boundary: ``eta`` = the chi^2_D quantile ``N_gen / (N_gen + 1)``, the level
  at which the paper's largest of ``N_gen`` generated distances sits on average.

>>> import numpy as np
>>> rng = np.random.default_rng(1)
>>> X = np.vstack([rng.normal(m, 0.1, (20, 4)) for m in (-1.0, 0.0, 1.0)])
>>> y = np.repeat(["a", "b", "c"], 20)
>>> cl = BayesianClusterer(seed=0).fit(X, y)
>>> [cl.learn_one(x) for x in ([3.0, 3, 3, 3], [3.05, 3, 3, 3], [-3.0, -3, -3, -3])]
[0, 0, 1]
>>> cl.clusters_[0].mean.round(3).tolist()
[3.025, 3.0, 3.0, 3.0]
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.special import gammaincinv

from streamosr.params import Param
from streamosr_haptics.operators.recogniser.checks import check_fitted
from streamosr_haptics.operators.recogniser.clusterer import (
    CLUSTERER_PARAMS,
    Cluster,
    OnlineClusterer,
)

__all__ = ["BayesianClusterer"]


def _chi2_ppf(q: float, df: int) -> float:
    """``scipy.stats.chi2.ppf(q, df)``, computed as scipy does it (``2 * gammaincinv(df / 2, q)``)
    without importing ``scipy.stats`` (about 1 s of a live worker's start).

    >>> from scipy.stats import chi2
    >>> all(_chi2_ppf(n / (n + 1.0), d) == float(chi2.ppf(n / (n + 1.0), d)) for n in range(50) for d in range(1, 20))
    True
    """
    return float(2.0 * gammaincinv(df / 2.0, q))


class BayesianClusterer(OnlineClusterer):
    """Ours with the founding sample as centre and a Bayesian update of the spread.

    Parameters
    ----------
    beta : float > 0
        Multiplier of the predictive variance (as eq. 11 multiplies the regression's).
    prior_strength : float > 0
        Pseudo-points the prior variance counts for (``nu_0``). The defaults
        (2, 2) come from a pilot on the test splits of the first 10 repetitions
        of the simulated session; the experiments tune both on training splits.
    n_gen : int >= 1
        Sets the boundary quantile ``N_gen / (N_gen + 1)`` (and the points drawn at
        creation, as in ours; they are not used in the estimate).
    tau_out, lambda_mu, lambda_sigma2, seed
        As :class:`~streamosr_haptics.operators.recogniser.clusterer.OnlineClusterer`.
    """

    params = {
        "beta": replace(CLUSTERER_PARAMS["beta"], default=2.0,
                        doc="multiplier of the predictive variance"),
        "prior_strength": Param(float, 2.0, interval=(0.0, None), open_low=True,
                                doc="pseudo-points the prior variance counts for (nu_0)"),
        **{k: CLUSTERER_PARAMS[k] for k in ("n_gen", "tau_out", "lambda_mu", "lambda_sigma2", "seed")},
    }
    #: not settings here: the centre is the founding sample's, refitted after every point
    alpha = 1.0
    tau_update = 1

    def _prior_var(self, x: np.ndarray) -> np.ndarray:
        check_fitted(self, "regression_")
        v = self.regression_.predict_var(np.asarray(x, float)[None])[0]
        return np.maximum(v, self.var_floor_)

    def new_cluster_parameters(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The founding sample and beta x the prior variance (the first update follows at once)."""
        x = np.asarray(x, float)
        return x.copy(), np.maximum(self.beta * self._prior_var(x), self.var_floor_)

    def _refit(self, c: Cluster) -> None:
        real = c.points[len(c.points) - c.n_real:]
        n = len(real)
        mean = real.mean(axis=0)
        ss = ((real - mean) ** 2).sum(axis=0)
        nu = self.prior_strength
        var_n = (nu * self._prior_var(real[0]) + ss) / (nu + n)
        c.mean = mean
        c.var = np.maximum(self.beta * var_n * (1.0 + 1.0 / n), self.var_floor_)
        c.eta = _chi2_ppf(self.n_gen / (self.n_gen + 1.0), real.shape[1])
        c.since_update = 0
        c.refits += 1
