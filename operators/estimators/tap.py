"""Tapping: the coefficient of restitution from approach and rebound velocities.

``e = -v_out / v_in`` (normal axis positive into the object). The free-space normal
force of the last ``offset_window_s`` before the impact (leaving out the
``guard_samples`` just before it) is averaged as the sensor's offset and removed before
every threshold test; before the impact, the running mean of the last window is. So the
estimate depends only on the last ``max(offset_window_s, approach_window_s)`` before the
impact and what follows it, not on where the trial starts: a trial found from the signals
(``--trials auto``) and the same trial between markers give the same restitution. The impact is the first sample whose force exceeds ``contact_force``;
contact ends when it falls to ``release_force`` (hysteresis against noise).

The state filter is a constant-acceleration Kalman filter on the normal position (a
free finger decelerates under the robot's damping and friction: a constant-velocity
model biased ``e`` by ~5 %). ``v_in``: the filter runs over the last
``approach_window_s`` of the approach (leaving out the ``guard_samples`` just before the
impact) and predicts the velocity at the impact sample. ``v_out``: the positions of the
next ``rebound_window_s`` after release are kept, the filter runs over them backwards
in time (last sample first, the ``guard_samples`` right after release left out, where
the force tail still pushes) and predicts the velocity at the release sample. Both use
free motion only. The variance of ``e`` is propagated to first order. The estimate is
NaN until the rebound window is complete, then constant (the extractor takes it as is).

Only the first impact counts; a new contact inside the rebound window ends the window
early (or, with fewer than ``min_window_samples``, invalidates the trial). Saturation
does not matter here (velocities come from positions, thresholds are low forces), so it
is counted but does not invalidate.

Defaults, justified:

- ``contact_force = 0.5`` N, ``release_force = 0.3`` N: over 10 sd of the sensor noise
  (0.02 N) after offset removal; an impact peaks at several N, so the crossings are
  within a few ms of the surface crossings.
- ``offset_window_s = 0.1``: 100 samples at 1 kHz put the offset's sd at 0.002 N, and a
  sensor's drift over 0.1 s is far less.
- ``guard_samples = 2``; ``approach_window_s = 0.05``, ``rebound_window_s = 0.03``:
  enough samples of 10 um encoder steps for a velocity sd of ~0.1 mm/s, short against
  the motion's changes.
- ``jerk_noise = 1`` m/s^3/sqrt(Hz): over 50 ms nearly a quadratic fit (the
  deceleration is constant); ``accel_sd0 = 10`` m/s^2, ``velocity_sd0 = 1`` m/s:
  uninformative starts.

Measured on the simulator's full session: median absolute error per object <= 0.027 (the plush toy;
``docs/ESTIMATOR_ACCURACY.md``).

>>> import numpy as np
>>> from streamosr_haptics.operators.estimators.testsignals import tap_trial
>>> tr = tap_trial(np.random.default_rng(0), restitution=0.6)
>>> est = TapEstimator()
>>> out = est.update(tr["t_ns"], tr["force_n"], tr["force_t"], tr["pos_n"], tr["pos_t"])
>>> bool(abs(out.values["restitution"][-1] - tr["truth"]["restitution"]) < 0.03), est.reasons()
(True, [])
"""

from __future__ import annotations

import math

import numpy as np

from streamosr.errors import ConfigError
from streamosr.params import Param
from streamosr_haptics.operators.estimators import layout as L
from streamosr_haptics.operators.estimators.base import COMMON_PARAMS, Estimator

__all__ = ["TAP_PARAMS", "TapEstimator"]

_POS = (0.0, None)

TAP_PARAMS: dict[str, Param] = {
    **{k: v for k, v in COMMON_PARAMS.items() if k != "accel_noise"},  # its filters use jerk_noise
    "contact_force": Param(float, 0.5, interval=_POS, open_low=True, doc="impact when F_n exceeds this (N)"),
    "release_force": Param(float, 0.3, interval=_POS, open_low=True,
                           doc="contact ends when F_n falls to this (N); <= contact_force"),
    "guard_samples": Param(int, 2, interval=(0, L.TAP_RING_MAX - 1),
                           doc="v_in is the filtered velocity this many samples before the impact (at "
                               "1 kHz; at a trial's own rate, the samples within that many ms)"),
    "rebound_window_s": Param(float, 0.03, interval=_POS, open_low=True,
                              doc="free rebound smoothed back to the release (s)"),
    "min_window_samples": Param(int, 5, interval=(2, None),
                                doc="fewer rebound samples before a new contact make the trial invalid"),
    "min_impact_samples": Param(int, 3, interval=(1, None),
                                doc="an impact sampled in contact on fewer samples makes the trial invalid "
                                    "(too short for the sample rate)"),
    "offset_window_s": Param(float, 0.1, interval=(0.001, None),
                             doc="free-space force before the impact (and its guard) averaged as the "
                                 "sensor's offset (s)"),
    "approach_window_s": Param(float, 0.05, interval=(0.002, 0.12),
                               doc="free approach before the impact the velocity is fitted on (s)"),
    "jerk_noise": Param(float, 1.0, interval=_POS, open_low=True,
                        doc="constant-acceleration filter white-noise jerk, sd density (m/s^3/sqrt(Hz))"),
    "accel_sd0": Param(float, 10.0, interval=_POS, open_low=True,
                       doc="initial acceleration sd of the window filters (m/s^2)"),
    "min_approach_speed": Param(float, 0.005, interval=_POS, open_low=True,
                                doc="a slower approach makes the trial invalid (m/s)"),
}


class TapEstimator(Estimator):
    """Coefficient of restitution from a tapping trial."""

    primitive = "tap"
    params = TAP_PARAMS
    outputs = ("restitution",)

    def validate(self) -> None:
        if self.release_force > self.contact_force:
            raise ConfigError("release_force", f"<= contact_force ({self.contact_force:g} N)",
                              self.release_force)
        ring = round(self.approach_window_s * self.sample_rate_hz) + self.guard_samples
        if ring > L.TAP_RING_MAX:
            raise ConfigError("approach_window_s", f"at most {L.TAP_RING_MAX} samples with the guard "
                              f"({(L.TAP_RING_MAX - self.guard_samples) / self.sample_rate_hz:g} s at "
                              f"{self.sample_rate_hz:g} Hz)", self.approach_window_s)

        offset = round(self.offset_window_s * self.sample_rate_hz) + self.guard_samples
        if offset > L.TAP_FRING_MAX:
            raise ConfigError("offset_window_s", f"at most {L.TAP_FRING_MAX} samples with the guard "
                              f"({(L.TAP_FRING_MAX - self.guard_samples) / self.sample_rate_hz:g} s at "
                              f"{self.sample_rate_hz:g} Hz)", self.offset_window_s)

    def _capacity(self) -> int:
        return int(math.ceil(self.rebound_s_ * self._rate() * 2)) + 8

    @property
    def rebound_s_(self) -> float:
        """The rebound window in use: ``rebound_window_s``, or at a low rate long enough for
        ``min_window_samples`` after the guard (70 ms at 100 Hz with the defaults)."""
        return max(self.rebound_window_s, (self.min_window_samples + self.guard_) / self._rate())

    @property
    def guard_(self) -> int:
        """The guard in samples at the rate in use: those within ``guard_samples`` ms (2 at 1 kHz,
        0 at 100 Hz, 10 at 5 kHz), at most what the approach ring leaves."""
        rate = self._rate()
        if rate == 1000.0:
            return self.guard_samples
        return min(int(math.floor(self.guard_samples * rate / 1000.0 + 1e-9)), L.TAP_RING_MAX // 2)

    def _rate(self) -> float:
        return getattr(self, "rate_", None) or float(self.sample_rate_hz)

    def _cfg(self) -> np.ndarray:
        cfg = super()._cfg()
        cfg[L.C_CONTACT] = self.contact_force
        cfg[L.C_RELEASE] = self.release_force
        cfg[L.C_GUARD] = self.guard_
        # half a period short: the window ends on the sample ``rebound_window_s`` after the
        # release whatever the stamps' rounding (else 0.750 - 0.720 < 0.03 in floats decides)
        rate = self._rate()
        cfg[L.C_WINDOW] = self.rebound_s_ - 0.5 / rate
        cfg[L.C_CAPACITY] = self._capacity()
        cfg[L.C_MINWIN] = self.min_window_samples
        # the rings hold at most their size (validate() checks the setting's rate; a faster
        # trial's stamps fit the windows' last samples)
        cfg[L.C_APPROACH] = min(max(int(round(self.approach_window_s * rate)), 2),
                                L.TAP_RING_MAX - self.guard_)
        cfg[L.C_QACC] = self.jerk_noise**2
        cfg[L.C_SA0] = self.accel_sd0**2
        cfg[L.C_OFFSET] = min(max(int(round(self.offset_window_s * rate)), 1),
                              L.TAP_FRING_MAX - self.guard_)
        return cfg

    def _initial_state(self) -> np.ndarray:
        return np.zeros(L.state_size("tap", self._capacity()))

    def _run(self, t, fn, ft, pn, pt, vals, var) -> None:
        self._kernel(self.state_, self.cfg_, t, fn, pn, vals, var)

    def _saturation_matters(self) -> bool:
        return False

    @property
    def velocities_(self) -> tuple[float, float]:
        """(v_in, v_out) in m/s; NaN until known."""
        s = self.state_
        vout = s[L.TAP_VOUT] if s[L.TAP_PHASE] == 3 else math.nan
        return float(s[L.TAP_VIN]) if s[L.TAP_PHASE] >= 1 else math.nan, float(vout)

    def _reasons(self, end_ns: int | None) -> list[str]:
        s = self.state_
        phase = s[L.TAP_PHASE]
        if phase == 0:
            why = f"no impact (normal force never above {self.contact_force:g} N)"
            if self.rate_ < 500.0:  # a few-ms impact can fall between samples
                why += (f"; at {self.rate_:.0f} Hz an impact shorter than the {1e3 / self.rate_:.1f} ms "
                        f"period may fall between samples")
            return [why]
        vin = s[L.TAP_VIN]
        if not math.isfinite(vin):
            return ["impact within the first samples: no approach velocity"]
        out = []
        if vin < self.min_approach_speed:
            out.append(f"approach speed {vin:.4f} m/s below {self.min_approach_speed:g} m/s")
        if phase == 1:
            out.append("trial ended in contact (no rebound)")
        elif phase == 2:
            out.append(f"trial ended {int(s[L.TAP_WIN_N])} samples into the rebound window")
        elif phase == 4:
            out.append(f"new contact {int(s[L.TAP_WIN_N])} samples after release "
                       f"(rebound window needs {self.min_window_samples})")
        if phase >= 2:
            contact = s[L.TAP_CONTACT_S]
            spans = int(round(contact * self.rate_))
            if spans < self.min_impact_samples:
                out.append(f"impact of about {contact * 1e3:.0f} ms spans {spans} sample(s) at "
                           f"{self.rate_:.0f} Hz (needs {self.min_impact_samples}): too short for the rate")
        if phase == 3:
            e = s[L.TAP_E]
            if not 0.0 <= e <= 1.0:
                out.append(f"restitution {e:.3f} outside [0, 1]")
        return out
