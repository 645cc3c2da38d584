"""Indentation: stiffness and viscosity with a dual Kalman filter (or a cascade, or a projection).

Contact model (Kelvin-Voigt): ``F_n = k * delta + b * d(delta)/dt`` while in contact,
``delta`` the indentation depth: the position minus the surface position, taken where
the force first exceeds ``contact_force``. Both structures (the ``method`` setting) keep a
**state filter** (constant-velocity model, white-noise acceleration, on the normal
position) and a **parameter filter** (random walk on ``theta = (k, b, f0)``; ``f0``
absorbs the offset ``k * (surface error)`` of a threshold-detected surface, the sensor
bias and its drift; it is not reported).

``method = "dual"`` (default; the paper's "dual Kalman filter technique", in the form of
Wan & Nelson's dual estimation: Kalman Filtering and Neural Networks, S. Haykin ed.,
Wiley 2001, ch. 5). On every sample both filters make their time update, then each makes
its measurement update with the *other's prior estimate* (the latest before this sample):

- the state filter measures the position (``H = [1, 0]``, ``sigma_position``) and, in
  contact, the force through the parameters: ``F - f0 + k x_s = [k, b] x`` with the
  parameter filter's ``(k, b, f0)``, variance ``sigma_force^2 + h P_theta h'``
  (``h = [depth, rate, 1]``: the parameters' uncertainty seen by the state);
- the parameter filter measures the raw force with ``H = [depth, rate, 1]`` of the state
  after its position update, variance ``sigma_force^2 + [k, b] P_x [k, b]'`` (the state's
  uncertainty seen by the parameters); with ``lag_samples = L > 0`` (default 20) it takes each
  force ``L`` samples late, against the **fixed-lag smoothed** state of that sample and its
  covariance (the augmented-state smoother: Simon, Optimal State Estimation, 2006, sec. 9.3).
  The filtered state's amplitude response ``1 + (w/w_n)^2`` read the stiffness 0.9-1.8 % low on
  signals of this very model (``testsignals``); the smoother's ``1 / (1 + (w/w_n)^4)`` does not
  (``docs/ESTIMATOR_ACCURACY.md``). The fast path keeps the smoother's blocks that enter the
  estimate only (each past state, its covariance, its covariance with the current state):
  O(L) per sample.

Wan & Nelson's weight filter linearises the measurement through the state's dependence on
the weights (a recurrent derivative); here the parameters enter the measurement only, and
the static derivative ``[depth, rate, 1]`` is used. A measurement of two rows is processed
as two scalar updates (position, then force: the same posterior for a diagonal ``R``).

``method = "cascade"`` (the design before the dual filter; kept as a setting): the state
filter is kinematic (position only), the measured force is run through the *same* filter
(a twin with the same covariance sequence, hence the same gains), and the parameter
filter takes that filtered force as measurement with ``H = [depth, depth rate, 1]`` of
the filtered trajectory (mid-sample values and the rate between consecutive filtered
positions).

Why the cascade runs the force through the state filter: the filter is linear, so the filtered
force obeys the same law as the filtered trajectory, ``G(F) = k G(x) + b G(x')``, and the
filter's phase lag cancels exactly. The state filter can then be slow enough to average
the encoder's 10 um quantisation (on a hard object the indentation swings only ~20
steps, and a fast filter's velocity, correlated with the quantisation error, biased
``b`` by -50 % to -180 %). With the filtered velocity estimate instead of the filtered
trajectory's rate, a slow filter biases ``b`` by ``(2 zeta omega / omega_c)^2`` (measured:
+19 % at ``accel_noise = 1e-4``); the rate of the filtered trajectory removes it.

``method = "projection"`` (for contact that is not Kelvin-Voigt; not the paper's): the dual's
state filter and fixed-lag smoother on the position only (no force row: the state never sees
the parameters), and the same parameter filter on the raw force against the smoothed state of
its sample, updated on *every* unsaturated sample from ``settle_s`` after the first contact, in
contact or not. It estimates what the simulated world calls the truth of a contact of any law
(Hunt-Crossley ``k x^n (1 + a x')`` with relaxation there): the least-squares Kelvin-Voigt
``(k, b, f0)`` of the force over the trial's trajectory (``docs/SIMULATOR.md``, "Ground
truth"), recursively. A Kelvin-Voigt law's parameters read through the dual's coupled filters
are not that projection once the law is nonlinear and relaxing (the dual's force row pulls the
state towards its own model; the contact gate drops the samples where a soft object lets go);
on the simulated session the projection's worst object is within 1 % (stiffness) and 6.5 %
(viscosity), the dual's 9.5 % and 54 % (``docs/ESTIMATOR_ACCURACY.md``).

In the dual and the cascade, the parameter filter is updated (and the dual's state filter
measures the force) only in contact (force above ``contact_force``, not saturated, finite) after ``settle_s``
of uninterrupted contact (the filter's memory must hold contact samples only:
Kelvin-Voigt is not linear across a loss of contact).

Defaults, justified (measured on the simulator's 20 objects, ``docs/ESTIMATORS.md``):

- ``sigma_force = 0.1`` N (both methods; the dual's sweep is below): what the cascade's
  parameter filter sees is the filtered force against
  the filtered trajectory, whose misfit is dominated not by the sensor's 0.02 N noise but
  by the encoder quantisation times the stiffness (and it is correlated over the filter's
  memory). Median viscosity error of the hardest object (10 trials): 19 % at 0.02 N,
  5.3 % at 0.05, 4.3 % at 0.1, 4.1 % at 0.2 (with the variances growing with it);
  ``contact_force = 0.15`` N: above noise and bias (~5 sd), well below the simulated
  robot's 0.5 N preload (at 0.3 N the preload's minimum plus noise broke contact runs
  every cycle on hard objects).
- ``accel_noise`` unset: the method's own default. Cascade ``4e-5`` m/s^2/sqrt(Hz) with
  ``sigma_position = 3e-6`` m: a state filter of a few rad/s. Median viscosity error of
  the hardest object (glass jar, 10 trials): 5.3 % at ``4e-5``, 6.5 % at ``6e-5``, 9.6 % at
  ``1e-4``, 13 % at ``3e-4``, 40 % at ``1e-3``; stiffness stays under 0.3 % throughout.
  Dual ``1e-3``: the dual's parameter filter compares the raw force with the state
  prediction, so a slow state filter's lag biases it (at ``4e-5``, synthetic trials of
  ``testsignals``: stiffness -20 %, viscosity +100 % to +1800 %) and a fast one's quantisation noise in the rate dilutes
  ``b`` on hard objects. Worst object's median (stiffness, viscosity) error on the full
  simulated session: ``5e-4`` (3.9 %, 38 %), ``7e-4`` (3.2 %, 22 %), ``1e-3`` (2.5 %,
  11 %), ``1.5e-3`` (2.0 %, 23 %), ``2e-3`` (1.7 %, 36 %), ``5e-3`` (1.0 %, 49 %),
  ``1e-2`` (0.7 %, 70 %); ``sigma_force`` 0.02 / 0.05 at ``1e-3``: viscosity 174 % / 36 %
  (this sweep was of the dual without its smoother, ``lag_samples = 0``).
- ``lag_samples = 20``: two time constants of the dual's state filter (``1/w_n`` about 10 ms);
  on the model's own signals lag 10 left -0.1 to -0.4 % of stiffness, 20 and 30 gave the same
  (+0.1 %); on the simulated session it halved the viscosity error over all explorations
  (8.5 % to 4.5 %).
- ``settle_s = 0.5``: about the filter's memory, shorter than one indentation cycle.
- ``stiffness0 = 1000`` N/m (sd 1e4), ``viscosity0 = 5`` N s/m (sd 100), offset 0 (sd 5 N):
  uninformative (150 to 25000 N/m, 2 to 30 N s/m); the first cycle fixes them.
- random walks ``stiffness_rw = 2`` N/m/sqrt(s), ``viscosity_rw = 0.05`` N s/m/sqrt(s),
  ``offset_rw = 0.02`` N/sqrt(s): follow a slow drift (the sensor's 0.002 N/s, object
  wear) while averaging over several cycles; ``viscosity_rw = 0.2`` gave 20 % more
  viscosity error on hard objects.
- ``max_contact_loss_s = 0.4``: a loss shorter than half a cycle is the finger leaving a
  soft surface at the top of a cycle; a longer one means the object moved or the
  controller failed.

>>> import numpy as np
>>> from streamosr_haptics.operators.estimators.testsignals import indent_trial
>>> tr = indent_trial(np.random.default_rng(0), stiffness=800.0, viscosity=4.0, duration=6.0)
>>> est = IndentEstimator()
>>> out = est.update(tr["t_ns"], tr["force_n"], tr["force_t"], tr["pos_n"], tr["pos_t"])
>>> bool(abs(out.values["stiffness"][-1] / 800.0 - 1) < 0.03), est.reasons()
(True, [])
>>> proj = IndentEstimator(method="projection")
>>> out = proj.update(tr["t_ns"], tr["force_n"], tr["force_t"], tr["pos_n"], tr["pos_t"])
>>> bool(abs(out.values["stiffness"][-1] / 800.0 - 1) < 0.03), proj.reasons()
(True, [])
"""

from __future__ import annotations

import numpy as np

from streamosr.params import Param
from streamosr_haptics.operators.estimators import layout as L
from streamosr_haptics.operators.estimators.base import COMMON_PARAMS, Estimator

__all__ = ["INDENT_PARAMS", "METHODS", "IndentEstimator"]

_POS = (0.0, None)

#: the indentation's two filter structures (the ``method`` setting)
METHODS = ("dual", "cascade", "projection")
#: default state-filter acceleration noise of each method (m/s^2/sqrt(Hz)), justified above
ACCEL_NOISE = {"dual": 1e-3, "cascade": 4e-5, "projection": 1e-3}
#: ``cfg[C_METHOD]`` of each method
_METHOD_CODE = {"cascade": 0.0, "dual": 1.0, "projection": 2.0}

INDENT_PARAMS: dict[str, Param] = {
    **COMMON_PARAMS,
    "method": Param(str, "dual", choices=METHODS,
                    doc="'dual' (state and parameter filters side by side, the paper's), 'cascade' "
                        "(kinematic state filter, then the parameters on the filtered force) or "
                        "'projection' (the least-squares Kelvin-Voigt fit of the raw force on the "
                        "smoothed state, every sample after the first contact: contact that is not "
                        "Kelvin-Voigt)"),
    "accel_noise": Param(float, None, interval=_POS, open_low=True, nullable=True,
                         doc="state filter white-noise acceleration, sd density (m/s^2/sqrt(Hz)); "
                             "unset: the method's default (dual and projection 1e-3, cascade 4e-5)"),
    "contact_force": Param(float, 0.15, interval=_POS, open_low=True, doc="contact when F_n exceeds this (N)"),
    "sigma_force": Param(float, 0.1, interval=_POS, open_low=True,
                         doc="force misfit sd against the model (N) per sample at 1 kHz (above it: the same density "
                             "per second): the raw force (dual), the filtered force (cascade)"),
    "stiffness0": Param(float, 1000.0, doc="initial stiffness (N/m)"),
    "stiffness_sd0": Param(float, 1e4, interval=_POS, open_low=True, doc="initial stiffness sd (N/m)"),
    "viscosity0": Param(float, 5.0, doc="initial viscosity (N s/m)"),
    "viscosity_sd0": Param(float, 100.0, interval=_POS, open_low=True, doc="initial viscosity sd (N s/m)"),
    "offset_sd0": Param(float, 5.0, interval=_POS, open_low=True, doc="initial force-offset sd (N)"),
    "stiffness_rw": Param(float, 2.0, interval=(0.0, None), doc="stiffness random walk (N/m/sqrt(s))"),
    "viscosity_rw": Param(float, 0.05, interval=(0.0, None), doc="viscosity random walk (N s/m/sqrt(s))"),
    "offset_rw": Param(float, 0.02, interval=(0.0, None), doc="force-offset random walk (N/sqrt(s))"),
    "lag_samples": Param(int, 20, interval=(0, L.LAG_MAX),
                         doc="dual and projection: the parameter filter takes each force this many samples late (at 1 kHz; "
                             "the same time at a trial's own rate, at most the layout's maximum), against "
                             "the fixed-lag smoothed state of its sample (0: the filtered state at once)"),
    "settle_s": Param(float, 0.5, interval=(0.0, None),
                      doc="contact time before the parameter filter is updated (s): the filter memory"),
    "max_contact_loss_s": Param(float, 0.4, interval=_POS, open_low=True,
                                doc="a longer loss of contact after the first makes the trial invalid (s)"),
    "max_final_release_s": Param(float, 1.0, interval=_POS, open_low=True,
                                 doc="longer without contact at the end of the trial makes it invalid (s)"),
    "min_updates": Param(int, 200, interval=(1, None), doc="fewer contact samples make the trial invalid"),
}


class IndentEstimator(Estimator):
    """Dual Kalman filter (or cascade, or projection): stiffness (N/m) and viscosity (N s/m) from an
    indentation trial."""

    primitive = "indent"
    params = INDENT_PARAMS
    outputs = ("stiffness", "viscosity")

    @property
    def accel_noise_(self) -> float:
        """The state filter's acceleration noise in use (``accel_noise``, else the method's default)."""
        return ACCEL_NOISE[self.method] if self.accel_noise is None else self.accel_noise

    @property
    def lag_(self) -> int:
        """The smoother's lag in samples at the rate in use: ``lag_samples`` ms of it."""
        rate = getattr(self, "rate_", None) or float(self.sample_rate_hz)
        if not self.lag_samples or rate == 1000.0:
            return self.lag_samples
        return min(max(int(round(self.lag_samples * rate / 1000.0)), 1), L.LAG_MAX)

    def _cfg(self) -> np.ndarray:
        cfg = super()._cfg()
        cfg[L.C_QACC] = self.accel_noise_**2
        cfg[L.C_CONTACT] = self.contact_force
        cfg[L.C_RF] = self.force_variance_()
        cfg[L.C_TH0 : L.C_TH0 + 3] = [self.stiffness0, self.viscosity0, 0.0]
        cfg[L.C_PTH0 : L.C_PTH0 + 3] = [self.stiffness_sd0**2, self.viscosity_sd0**2, self.offset_sd0**2]
        cfg[L.C_QTH : L.C_QTH + 3] = [self.stiffness_rw**2, self.viscosity_rw**2, self.offset_rw**2]
        cfg[L.C_SETTLE] = self.settle_s
        cfg[L.C_METHOD] = _METHOD_CODE[self.method]
        cfg[L.C_LAG] = 0 if self.method == "cascade" else self.lag_
        return cfg

    def _initial_state(self) -> np.ndarray:
        s = np.zeros(L.state_size("indent", lag=int(self.cfg_[L.C_LAG])))
        s[L.INDENT_TH : L.INDENT_TH + 3] = self.cfg_[L.C_TH0 : L.C_TH0 + 3]
        s[L.INDENT_PTH : L.INDENT_PTH + 9] = np.diag(self.cfg_[L.C_PTH0 : L.C_PTH0 + 3]).ravel()
        return s

    layout = L.LAYOUT

    def _upgrade(self, vec: np.ndarray, layout: int) -> np.ndarray:
        return L.upgrade_indent(vec, int(self.cfg_[L.C_LAG]), layout)

    def _run(self, t, fn, ft, pn, pt, vals, var) -> None:
        self._kernel(self.state_, self.cfg_, t, fn, pn, vals, var)

    def _reasons(self, end_ns: int | None) -> list[str]:
        s = self.state_
        if not s[L.STARTED]:
            return [f"no contact (normal force never above {self.contact_force:g} N)"]
        out = self._contact_loss(end_ns, self.max_contact_loss_s, self.max_final_release_s)
        if s[L.N_UPDATES] < self.min_updates:
            what = ("samples from settle_s after the first contact" if self.method == "projection"
                    else "contact samples")
            out.append(f"only {int(s[L.N_UPDATES])} {what} at {self.rate_:.0f} Hz "
                       f"(need {self.min_updates})")
        return out

