"""Sliding: the friction coefficient with a parameter Kalman filter.

Coulomb friction: ``|F_t| = mu * F_n`` while sliding. A state filter (constant
velocity, measurement: the tangential position) gives the sliding velocity; the
parameter filter (random walk on ``mu``) takes ``|F_t|`` as measurement with
``H = F_n``, on samples in contact (``F_n > contact_force``), sliding
(``|v_t| >= min_speed``: stiction at the start is not Coulomb friction), finite and not
saturated. A texture makes ``mu`` vary along the surface; the steady state (mean of
the last 2 s) averages it.

Defaults, justified:

- ``sigma_force = 0.05`` N: sensor noise (as indentation); ``contact_force = 0.5`` N:
  the protocol holds 4 N, so anything below 0.5 N is a loss of contact.
- ``min_speed = 0.01`` m/s: a quarter of the protocol's 0.04 m/s.
- ``friction0 = 0.5`` (sd 1): uninformative over [0, 2].
- ``friction_rw = 0.05`` /sqrt(s): follows texture at the scale of centimetres at
  0.04 m/s while averaging the force noise (posterior sd ~0.005 at 4 N).
- ``max_contact_loss_s = 0.1``: the force controller keeps contact; a tenth of a second
  without it is a failed slide.

>>> import numpy as np
>>> from streamosr_haptics.operators.estimators.testsignals import slide_trial
>>> tr = slide_trial(np.random.default_rng(0), friction=0.4, duration=4.0)
>>> est = SlideEstimator()
>>> out = est.update(tr["t_ns"], tr["force_n"], tr["force_t"], tr["pos_n"], tr["pos_t"])
>>> bool(abs(np.nanmean(out.values["friction"][-2000:]) - 0.4) < 0.02), est.reasons()
(True, [])
"""

from __future__ import annotations

import numpy as np

from streamosr.params import Param
from streamosr_haptics.operators.estimators import layout as L
from streamosr_haptics.operators.estimators.base import COMMON_PARAMS, Estimator

__all__ = ["SLIDE_PARAMS", "SlideEstimator"]

_POS = (0.0, None)

SLIDE_PARAMS: dict[str, Param] = {
    **COMMON_PARAMS,
    "contact_force": Param(float, 0.5, interval=_POS, open_low=True, doc="contact when F_n exceeds this (N)"),
    "sigma_force": Param(float, 0.05, interval=_POS, open_low=True, doc="tangential force noise sd (N) per sample at 1 kHz (above it: the same density)"),
    "min_speed": Param(float, 0.01, interval=_POS, open_low=True, doc="sliding when |v_t| >= this (m/s)"),
    "friction0": Param(float, 0.5, interval=(0.0, None), doc="initial friction coefficient"),
    "friction_sd0": Param(float, 1.0, interval=_POS, open_low=True, doc="its initial sd"),
    "friction_rw": Param(float, 0.05, interval=(0.0, None), doc="friction random walk (1/sqrt(s))"),
    "max_contact_loss_s": Param(float, 0.1, interval=_POS, open_low=True,
                                doc="a longer loss of contact after the first makes the trial invalid (s)"),
    "max_final_release_s": Param(float, 1.0, interval=_POS, open_low=True,
                                 doc="longer without contact at the end of the trial makes it invalid (s)"),
    "min_updates": Param(int, 200, interval=(1, None), doc="fewer sliding samples make the trial invalid"),
}


class SlideEstimator(Estimator):
    """Friction coefficient from a sliding trial."""

    primitive = "slide"
    params = SLIDE_PARAMS
    outputs = ("friction",)

    def _cfg(self) -> np.ndarray:
        cfg = super()._cfg()
        cfg[L.C_CONTACT] = self.contact_force
        cfg[L.C_RF] = self.force_variance_()
        cfg[L.C_MU0] = self.friction0
        cfg[L.C_PMU0] = self.friction_sd0**2
        cfg[L.C_QMU] = self.friction_rw**2
        cfg[L.C_MINSPEED] = self.min_speed
        return cfg

    def _initial_state(self) -> np.ndarray:
        s = np.zeros(L.SLIDE_SIZE)
        s[L.SLIDE_TH] = self.cfg_[L.C_MU0]
        s[L.SLIDE_PTH] = self.cfg_[L.C_PMU0]
        return s

    def _run(self, t, fn, ft, pn, pt, vals, var) -> None:
        self._kernel(self.state_, self.cfg_, t, fn, ft, pt, vals, var)

    def _reasons(self, end_ns: int | None) -> list[str]:
        s = self.state_
        if not s[L.STARTED]:
            return [f"no contact (normal force never above {self.contact_force:g} N)"]
        out = self._contact_loss(end_ns, self.max_contact_loss_s, self.max_final_release_s)
        if s[L.N_UPDATES] < self.min_updates:
            out.append(f"only {int(s[L.N_UPDATES])} sliding samples at {self.rate_:.0f} Hz "
                       f"(need {self.min_updates})")
        return out
