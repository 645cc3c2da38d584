"""A small variational autoencoder in numpy ("ours, but VAE", paper Table III).

Gaussian encoder ``q(z|x) = N(mu(x), diag exp(logvar(x)))`` and Gaussian
decoder ``p(x|z) = N(g(z), diag exp(log_obs_var))`` (one learned observation
variance per feature), one tanh hidden layer each, trained on the
standardised known training samples by minimising the negative ELBO with the
reparameterisation trick ``z = mu + exp(logvar / 2) * eps`` and Adam, in
minibatches, for a fixed number of epochs. Everything is seeded.

:meth:`generate` draws a cloud of points "like" a test sample: ``z ~ q(z|x)``,
then ``x' ~ p(x|z)``. The paper's VAE estimator turns that cloud into a new
cluster's centre and variance.

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> X = np.vstack([rng.normal(-2, 0.3, (100, 2)), rng.normal(2, 0.3, (100, 2))])
>>> vae = TinyVAE(epochs=300, random_state=0).fit(X)
>>> cloud = vae.generate(np.array([2.0, 2.0]), 200, rng=np.random.default_rng(1))
>>> bool(np.all(np.abs(cloud.mean(axis=0) - 2.0) < 1.0))
True
"""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr.params import Configurable, Param
from streamosr_haptics.operators.recogniser.checks import check_fitted, check_matrix

__all__ = ["TinyVAE"]


class TinyVAE(Configurable):
    """One-hidden-layer Gaussian VAE trained by Adam (numpy only).

    Parameters
    ----------
    latent : int
        Latent dimensions.
    hidden : int
        Hidden units of the encoder and of the decoder.
    epochs : int
        Passes over the training samples.
    batch_size : int
        Minibatch size.
    learning_rate : float
        Adam step size.
    random_state : int
        Seed of the initialisation, the minibatches and the reparameterisation noise.
    """

    params = {
        "latent": Param(int, 2, interval=(1, None), doc="latent dimensions"),
        "hidden": Param(int, 32, interval=(1, None), doc="hidden units of encoder and decoder"),
        "epochs": Param(int, 200, interval=(1, None), doc="passes over the training samples"),
        "batch_size": Param(int, 32, interval=(1, None), doc="minibatch size"),
        "learning_rate": Param(float, 5e-3, interval=(0.0, None), open_low=True, doc="Adam step"),
        "random_state": Param(int, 0, doc="seed of initialisation, minibatches and noise"),
    }

    def setup(self) -> None:
        self.params_: dict[str, np.ndarray] | None = None
        self.mean_: np.ndarray | None = None
        self.scale_: np.ndarray | None = None
        self.loss_curve_: list[float] = []

    # -- the network ----------------------------------------------------------------------
    def _init(self, d: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        h, k = self.hidden, self.latent

        def glorot(a: int, b: int) -> np.ndarray:
            return rng.normal(0.0, np.sqrt(2.0 / (a + b)), (a, b))

        return {"W1": glorot(d, h), "b1": np.zeros(h), "Wm": glorot(h, k), "bm": np.zeros(k),
                "Wv": glorot(h, k), "bv": np.zeros(k), "W3": glorot(k, h), "b3": np.zeros(h),
                "W4": glorot(h, d), "b4": np.zeros(d), "lo": np.zeros(d)}

    @staticmethod
    def _encode(P: dict[str, np.ndarray], X: np.ndarray) -> tuple[np.ndarray, ...]:
        h = np.tanh(X @ P["W1"] + P["b1"])
        return h, h @ P["Wm"] + P["bm"], np.clip(h @ P["Wv"] + P["bv"], -10, 10)

    @staticmethod
    def _decode(P: dict[str, np.ndarray], Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h2 = np.tanh(Z @ P["W3"] + P["b3"])
        return h2, h2 @ P["W4"] + P["b4"]

    def _loss_grad(self, P: dict[str, np.ndarray], X: np.ndarray,
                   eps: np.ndarray) -> tuple[float, dict[str, np.ndarray]]:
        n = X.shape[0]
        h, mu, lv = self._encode(P, X)
        s = np.exp(0.5 * lv)
        Z = mu + s * eps
        h2, xh = self._decode(P, Z)
        lo = np.clip(P["lo"], -8, 4)
        ov = np.exp(lo)
        r = xh - X
        rec = 0.5 * np.sum(r * r / ov + lo + np.log(2 * np.pi))
        kl = -0.5 * np.sum(1 + lv - mu * mu - np.exp(lv))
        g: dict[str, np.ndarray] = {}
        dxh = r / ov
        g["lo"] = 0.5 * np.sum(1 - r * r / ov, axis=0)
        g["W4"] = h2.T @ dxh
        g["b4"] = dxh.sum(axis=0)
        da3 = (dxh @ P["W4"].T) * (1 - h2 * h2)
        g["W3"] = Z.T @ da3
        g["b3"] = da3.sum(axis=0)
        dz = da3 @ P["W3"].T
        dmu = dz + mu
        dlv = dz * eps * 0.5 * s + 0.5 * (np.exp(lv) - 1)
        g["Wm"] = h.T @ dmu
        g["bm"] = dmu.sum(axis=0)
        g["Wv"] = h.T @ dlv
        g["bv"] = dlv.sum(axis=0)
        da1 = (dmu @ P["Wm"].T + dlv @ P["Wv"].T) * (1 - h * h)
        g["W1"] = X.T @ da1
        g["b1"] = da1.sum(axis=0)
        return float(rec + kl) / n, {k: v / n for k, v in g.items()}

    # -- public API -----------------------------------------------------------------------
    def fit(self, X: Any) -> TinyVAE:
        """Train on ``X`` (standardised internally with its mean and standard deviation)."""
        X = check_matrix(X, min_rows=2)
        rng = np.random.default_rng(self.random_state)
        self.mean_ = X.mean(axis=0)
        sd = X.std(axis=0)
        self.scale_ = np.where(sd > 0, sd, 1.0)
        Z = (X - self.mean_) / self.scale_
        P = self._init(Z.shape[1], rng)
        m = {k: np.zeros_like(v) for k, v in P.items()}
        v2 = {k: np.zeros_like(v) for k, v in P.items()}
        b1, b2, t = 0.9, 0.999, 0
        self.loss_curve_ = []
        for _ in range(self.epochs):
            order = rng.permutation(Z.shape[0])
            total = 0.0
            for start in range(0, Z.shape[0], self.batch_size):
                batch = Z[order[start:start + self.batch_size]]
                eps = rng.standard_normal((batch.shape[0], self.latent))
                loss, g = self._loss_grad(P, batch, eps)
                total += loss * batch.shape[0]
                t += 1
                for k in P:
                    m[k] = b1 * m[k] + (1 - b1) * g[k]
                    v2[k] = b2 * v2[k] + (1 - b2) * g[k] * g[k]
                    mh = m[k] / (1 - b1 ** t)
                    vh = v2[k] / (1 - b2 ** t)
                    P[k] -= self.learning_rate * mh / (np.sqrt(vh) + 1e-8)
            self.loss_curve_.append(total / Z.shape[0])
        self.params_ = P
        return self

    def generate(self, x: Any, n: int, *, rng: np.random.Generator) -> np.ndarray:
        """``n`` points drawn from ``p(x'|z)``, ``z ~ q(z|x)``, in the original units."""
        check_fitted(self, "params_")
        assert self.params_ is not None and self.mean_ is not None and self.scale_ is not None
        x = check_matrix(np.atleast_2d(np.asarray(x, dtype=float)), name="x",
                         n_features=self.mean_.shape[0])
        P = self.params_
        _, mu, lv = self._encode(P, (x - self.mean_) / self.scale_)
        Z = mu + np.exp(0.5 * lv) * rng.standard_normal((n, self.latent))
        _, xh = self._decode(P, Z)
        out = xh + np.exp(0.5 * np.clip(P["lo"], -8, 4)) * rng.standard_normal(xh.shape)
        return out * self.scale_ + self.mean_
