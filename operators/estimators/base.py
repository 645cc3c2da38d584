"""What the three estimators share: settings, backends, time base, validity reasons.

An :class:`Estimator` is a plain algorithm object (river's ``learn_one`` style, on
numpy batches): :meth:`Estimator.update` takes one batch of one trial and returns
the running estimates per sample; :meth:`Estimator.reasons` says, at the end of
the trial, why the estimate must not be used (empty when it can).
Its whole state is one float64 vector plus the trial's time origin, so
:meth:`Estimator.snapshot` / :meth:`Estimator.restore` are trivial and identical
for both backends.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from importlib import import_module
from typing import Any, ClassVar

import numpy as np

from streamosr.params import Configurable, Param
from streamosr_haptics.operators.estimators import layout as L

__all__ = ["BACKENDS", "COMMON_PARAMS", "Estimate", "Estimator"]

#: backend name -> the module with ``indent_run``, ``slide_run``, ``tap_run``, imported when an
#: estimator first uses it (the reference imports filterpy and scipy.stats: 1.4 s that every
#: command estimating with the fast backend, and every live worker, paid at start-up)
BACKENDS: dict[str, str] = {"fast": "streamosr_haptics.operators.estimators.fast",
                            "filterpy": "streamosr_haptics.operators.estimators.reference"}

COMMON_PARAMS: dict[str, Param] = {
    "backend": Param(str, "fast", choices=("fast", "filterpy"),
                     doc="'fast' (numba loops, production) or 'filterpy' (the reference; 500-4000x slower)"),
    "sample_rate_hz": Param(float, 1000.0, interval=(1.0, None),
                            doc="sensor rate assumed until a trial's stamps give theirs (the median "
                                "interval of its first batch of >= 3 samples); an interval > 1.5 "
                                "periods counts as a gap"),
    "sigma_position": Param(float, 3e-6, interval=(0.0, None), open_low=True,
                            doc="position measurement noise sd (m): a 10 um encoder step / sqrt(12)"),
    "accel_noise": Param(float, 0.3, interval=(0.0, None), open_low=True,
                         doc="state filter white-noise acceleration, sd density (m/s^2/sqrt(Hz))"),
    "velocity_sd0": Param(float, 1.0, interval=(0.0, None), open_low=True,
                          doc="initial velocity sd of the state filter (m/s)"),
    "saturation_force": Param(float, 25.0, interval=(0.0, None), open_low=True,
                              doc="|force| at or above this is saturated (N); ATI SI-25-0.25 range"),
    "max_gap_s": Param(float, 0.05, interval=(0.0, None), open_low=True,
                       doc="a longer interval without samples makes the trial invalid (s)"),
    "max_nonfinite_fraction": Param(float, 0.01, interval=(0.0, 1.0),
                                    doc="a larger fraction of NaN/inf samples makes the trial invalid"),
    "max_saturated_fraction": Param(float, 0.01, interval=(0.0, 1.0),
                                    doc="a larger fraction of saturated contact samples makes the trial invalid"),
}


@dataclass
class Estimate:
    """Running estimates of one batch: ``values[name]`` and ``variances[name]`` per sample."""

    values: dict[str, np.ndarray]
    variances: dict[str, np.ndarray]


class Estimator(Configurable):
    """Base of the per-primitive estimators; subclasses set the class attributes.

    Settings are keyword-only, validated against :attr:`params` (the same table the
    operators expose) before anything is computed (:class:`~streamosr.params.Configurable`;
    cross-setting checks in :meth:`validate`).
    """

    primitive: ClassVar[str] = ""
    params: ClassVar[dict[str, Param]] = {}
    outputs: ClassVar[tuple[str, ...]] = ()

    owner_in_errors: ClassVar[bool] = False  # the operators share the table: same messages

    # -- configuration ----------------------------------------------------------------
    def setup(self) -> None:
        """The kernel's configuration vector and backend, and a fresh trial."""
        #: the rate the configuration is for: ``sample_rate_hz`` until a trial's stamps give theirs
        self.rate_ = float(self.sample_rate_hz)
        self.cfg_ = self._cfg()
        self._kernel: Callable[..., None] = getattr(import_module(BACKENDS[self.backend]),
                                                    f"{self.primitive}_run")
        self.reset()

    def _cfg(self) -> np.ndarray:
        cfg = np.zeros(L.CFG_SIZE)
        period = 1.0 / self.rate_
        cfg[L.C_SP2] = self.sigma_position**2
        cfg[L.C_QACC] = (getattr(self, "accel_noise", None) or 0.0) ** 2
        cfg[L.C_SV0] = self.velocity_sd0**2
        cfg[L.C_GAP] = 1.5 * period
        cfg[L.C_SAT] = self.saturation_force
        cfg[L.C_PERIOD] = period
        return cfg

    def force_variance_(self) -> float:
        """The force measurement variance per sample at the rate in use: ``sigma_force`` is the
        1 kHz sd. The misfit against the model is mostly model error, correlated over more than a
        millisecond: faster samples are not independent, so above 1 kHz the variance grows with the
        rate (the parameter filter gathers per second what it does at 1 kHz); below, a sample is
        no better than at 1 kHz and the sd stays (measured: scaling it down there left more rows
        unconverged at 250 and 500 Hz)."""
        var = float(self.sigma_force) ** 2
        return var * self.rate_ / 1000.0 if self.rate_ > 1000.0 else var

    def _initial_state(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- data path --------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the trial: the next :meth:`update` starts a new one."""
        self.state_ = self._initial_state()
        self.origin_ns_: int | None = None
        #: the trial's rate is known (from its first 3 stamps); until then its samples are kept
        self.rated_ = False
        self.early_t_ = np.empty(0, dtype=np.int64)
        self.early_x_ = np.empty((0, 4))

    def _use_rate(self, rate: float) -> None:
        """Configure for ``rate`` (Hz) and start the trial afresh (before its first sample)."""
        if rate != self.rate_:
            self.rate_ = rate
            self.cfg_ = self._cfg()
            self.state_ = self._initial_state()

    def stamp_rate(self, t_ns: np.ndarray) -> float | None:
        """The rate of a batch's stamps: 1 / the median interval (None below 3 samples or
        without an increasing interval)."""
        if len(t_ns) < 3:
            return None
        step = float(np.median(np.diff(np.asarray(t_ns, dtype=np.int64))))
        return 1e9 / step if step > 0 else None

    def times(self, t_ns: np.ndarray) -> np.ndarray:
        """Stamps (int ns) as float seconds from the trial's first stamp."""
        t_ns = np.asarray(t_ns)
        if self.origin_ns_ is None and len(t_ns):
            self.origin_ns_ = int(t_ns[0])
        return (t_ns - (self.origin_ns_ or 0)) * 1e-9  # int64 -> float64, then the product (one call)

    def _rate_from(self, t_ns: np.ndarray, *chans: Any) -> None:
        """The trial's rate from its first 3 stamps (a first batch of 1 or 2 samples is kept and,
        when the rate is not the configured one, run again under the new configuration; its
        running estimates, NaN that early, were already returned)."""
        t_all = np.concatenate([self.early_t_, t_ns])
        rate = self.stamp_rate(t_all)
        if rate is None:
            self.early_t_ = t_all
            self.early_x_ = np.vstack([self.early_x_, np.column_stack([np.asarray(c, np.float64) for c in chans])])
            return
        self.rated_ = True
        early_t, early_x = self.early_t_, self.early_x_
        self.early_t_, self.early_x_ = np.empty(0, dtype=np.int64), np.empty((0, 4))
        if rate == self.rate_:
            return
        self._use_rate(rate)
        m = len(early_t)
        if m:
            k = len(self.outputs)
            cols = [np.ascontiguousarray(early_x[:, j]) for j in range(4)]
            self._run(self.times(early_t), *cols, np.empty((m, k)), np.empty((m, k)))

    def _run(self, t: np.ndarray, fn: np.ndarray, ft: np.ndarray, pn: np.ndarray,
             pt: np.ndarray, vals: np.ndarray, var: np.ndarray) -> None:  # pragma: no cover
        raise NotImplementedError

    def update(self, t_ns: np.ndarray, force_n: np.ndarray, force_t: np.ndarray,
               pos_n: np.ndarray, pos_t: np.ndarray) -> Estimate:
        """Run one batch; returns the running estimate (NaN until there is one) per sample."""
        n = len(t_ns)
        if not self.rated_ and n:
            self._rate_from(np.asarray(t_ns, dtype=np.int64), force_n, force_t, pos_n, pos_t)
        t = self.times(t_ns)
        f64 = np.float64
        vals = np.empty((n, len(self.outputs)))
        var = np.empty((n, len(self.outputs)))
        if n:
            self._run(t, np.asarray(force_n, f64), np.asarray(force_t, f64), np.asarray(pos_n, f64),
                      np.asarray(pos_t, f64), vals, var)
        return Estimate({k: vals[:, j] for j, k in enumerate(self.outputs)},
                        {k: var[:, j] for j, k in enumerate(self.outputs)})

    # -- validity ---------------------------------------------------------------------
    def counters(self) -> dict[str, float]:
        """The bookkeeping counters (samples, gaps, saturation, contact, updates)."""
        s = self.state_
        return {k: float(s[i]) for k, i in L.COMMON.items() if k not in ("init", "t_prev")}

    def reasons(self, end_ns: int | None = None) -> list[str]:
        """Why this trial's estimate must not be used (empty: it may)."""
        s = self.state_
        out: list[str] = []
        n = s[L.N_SAMPLES]
        if n == 0:
            return ["no samples"]
        bad = s[L.N_NONFINITE] / n
        if bad > self.max_nonfinite_fraction:
            out.append(f"{int(s[L.N_NONFINITE])} of {int(n)} samples non-finite "
                       f"({bad:.1%} > {self.max_nonfinite_fraction:.1%})")
        if s[L.N_NONMONO]:
            out.append(f"{int(s[L.N_NONMONO])} samples with a stamp not after the previous one")
        if s[L.MAX_GAP] > self.max_gap_s:
            out.append(f"gap of {s[L.MAX_GAP] * 1e3:.0f} ms without samples (limit {self.max_gap_s * 1e3:.0f} ms)")
        if s[L.N_CONTACT] and self._saturation_matters():
            frac = s[L.N_SAT] / s[L.N_CONTACT]
            if frac > self.max_saturated_fraction:
                out.append(f"force saturated (>= {self.saturation_force:g} N) on {frac:.1%} of contact "
                           f"samples (limit {self.max_saturated_fraction:.1%})")
        out.extend(self._reasons(end_ns))
        return out

    def _saturation_matters(self) -> bool:
        return True

    def _reasons(self, end_ns: int | None) -> list[str]:
        return []

    def _end_s(self, end_ns: int | None) -> float:
        if end_ns is None or self.origin_ns_ is None:
            return float(self.state_[L.TPREV])
        return max(float(self.state_[L.TPREV]), (end_ns - self.origin_ns_) * 1e-9)

    def _contact_loss(self, end_ns: int | None, limit: float, final_limit: float) -> list[str]:
        """A loss of contact between contacts longer than ``limit``, or at the end longer
        than ``final_limit`` (the retraction that ends a trial)."""
        s = self.state_
        if not s[L.STARTED]:
            return []
        out = []
        if s[L.MAX_LOSS] > limit:
            out.append(f"contact lost for {s[L.MAX_LOSS]:.2f} s mid-trial (limit {limit:g} s)")
        final = self._end_s(end_ns) - s[L.T_LAST]
        if final > final_limit:
            out.append(f"no contact in the last {final:.2f} s of the trial (limit {final_limit:g} s)")
        return out

    # -- state ------------------------------------------------------------------------
    #: the state vector's layout version (:mod:`.layout`); a state without one is version 1
    layout: ClassVar[int] = 1

    def to_state(self) -> dict[str, Any]:
        """The whole state (a float vector and the time origin)."""
        return {"state": self.state_.copy(), "origin_ns": self.origin_ns_, "rate_hz": self.rate_,
                "rated": self.rated_, "early_t": self.early_t_.copy(), "early_x": self.early_x_.copy(),
                "layout": self.layout}

    def _upgrade(self, vec: np.ndarray, layout: int) -> np.ndarray:
        """``vec``, a state vector of ``layout``, in this class's layout (default: unchanged)."""
        return vec

    @classmethod
    def from_state(cls, state: dict[str, Any], **settings: Any) -> Estimator:
        """An estimator built from ``settings`` holding what :meth:`to_state` returned."""
        est = cls(**settings)
        if "rate_hz" in state:  # else a state written before rates were derived: the setting's
            est._use_rate(float(state["rate_hz"]))
        vec = np.asarray(state["state"], dtype=np.float64)
        if vec.shape != est.state_.shape:
            raise ValueError(f"{est.primitive} estimator state has {vec.size} values, expected {est.state_.size}")
        est.state_ = est._upgrade(vec.copy(), int(state.get("layout", 1)))
        est.origin_ns_ = None if state.get("origin_ns") is None else int(state["origin_ns"])
        est.rated_ = bool(state.get("rated", est.origin_ns_ is not None))
        if "early_t" in state:
            est.early_t_ = np.asarray(state["early_t"], dtype=np.int64).reshape(-1)
            est.early_x_ = np.asarray(state["early_x"], dtype=np.float64).reshape(-1, 4)
        return est
