"""Parameters of the simulated HMan robot, its controllers and its sensors.

Every number is documented (source or "estimate") in ``docs/SIMULATOR.md``.
The defaults are the nominal robot; a :class:`Robot` is immutable and can be
varied with :func:`dataclasses.replace`.

>>> HMAN.sample_rate_hz, HMAN.substeps, HMAN.dt_physics
(1000, 10, 0.0001)
>>> ATI.resolution_n
0.00625
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ATI", "HMAN", "ForceSensor", "Robot"]


@dataclass(frozen=True)
class Robot:
    """HMan-like 2-DOF planar robot: one effective mass per axis, 1 kHz control."""

    sample_rate_hz: int = 1000
    substeps: int = 10  # physics steps per control period (10 kHz integration)
    # effective masses and passive losses (cable transmission, carriage bearings)
    mass_n: float = 0.9  # kg, normal axis
    mass_t: float = 1.2  # kg, tangential axis
    damping_n: float = 1.5  # N s/m
    damping_t: float = 3.0  # N s/m
    coulomb_n: float = 0.03  # N
    coulomb_t: float = 0.08  # N
    coulomb_v: float = 1e-3  # m/s, smoothing velocity of the tanh Coulomb friction
    force_max: float = 20.0  # N, motor/amplifier saturation per axis
    encoder_step: float = 1e-5  # m, position quantum of the encoders
    velocity_alpha: float = 0.2  # first-order filter weight of the velocity estimate
    # indentation: impedance (PD) position control with velocity feed-forward
    indent_kp: float = 400.0  # N/m
    indent_kd: float = 15.0  # N s/m
    indent_preload: float = 0.5  # N, contact preload at which r = 0 (keeps the finger in contact)
    # tapping
    tap_hold_s: float = 0.1  # s, position hold at the start gap
    tap_push_s: float = 0.5  # s, constant force
    tap_total_s: float = 1.5  # s, trial length (free movement after the push)
    tap_hold_kp: float = 400.0
    tap_hold_kd: float = 15.0
    # sliding: normal force control (PI + damping injection), tangential PD tracking a ramp
    slide_force_n: float = 4.0  # N
    slide_speed: float = 0.04  # m/s
    slide_ramp_s: float = 0.5  # s, normal force ramp 0 -> 4 N before moving
    slide_move_s: float = 5.0  # s of sliding
    slide_kf: float = 0.8  # 1, proportional force gain
    slide_ki: float = 15.0  # 1/s, integral force gain
    slide_kv: float = 12.0  # N s/m, damping injection on the normal axis
    slide_kp_t: float = 2000.0  # N/m
    slide_kd_t: float = 60.0  # N s/m
    # indentation reference r(t) = amp * sin(omega t) + offset (paper section V.A)
    indent_amp: float = 0.01  # m
    indent_omega: float = 8.0  # rad/s
    indent_offset: float = 0.01  # m
    indent_s: float = 20.0  # s
    # contact models
    stribeck_v: float = 0.01  # m/s, Stribeck velocity
    viscous_friction: float = 0.05  # N s/m, viscous sliding term
    tap_v_nominal: float = 0.12  # m/s, nominal impact speed used to set the impact damping
    contact_ref_force: float = 2.0  # N, F_r: the catalogue stiffness is the secant stiffness at this force
    lugre_s0: float = 2000.0  # 1/m, LuGre bristle stiffness per unit normal force (pad shear compliance)
    lugre_s1: float = 2.0  # s/m, LuGre bristle damping per unit normal force
    # fingertip: the sensor's tool side and a silicone pad between the carriage and the object
    finger_mass: float = 0.012  # kg
    pad_stiffness: float = 4.0e4  # N/m
    pad_damping: float = 10.0  # N s/m
    # actuators: per-trial gain error (torque constant, amplifier) and cogging ripple
    motor_gain_sd: float = 0.03  # relative
    motor_ripple: float = 0.03  # N, amplitude of the position-dependent force ripple
    ripple_period: float = 1.6e-3  # m of travel per ripple cycle
    temperature_sd: float = 1.0  # K, exploration-to-exploration temperature of object and sensor

    @property
    def dt_physics(self) -> float:
        """Integration step in s."""
        return 1.0 / (self.sample_rate_hz * self.substeps)


@dataclass(frozen=True)
class ForceSensor:
    """ATI Nano25 (SI-25-0.25 calibration) class 6-axis sensor, two axes used."""

    resolution_n: float = 1.0 / 160.0  # N, quantum of the digitised force
    noise_n: float = 0.02  # N, Gaussian noise std, normal axis
    noise_t: float = 0.015  # N, Gaussian noise std, tangential axis
    bias_sd: float = 0.02  # N, per-trial residual offset after taring
    drift_sd: float = 0.002  # N/s, per-trial linear offset drift
    range_n: float = 25.0  # N, saturation (sensing range)
    gain_error: float = 0.005  # relative, calibration error of the sensitivity (the same every trial)
    gain_temp: float = 0.001  # relative per K of temperature change (uncompensated sensitivity drift)


HMAN = Robot()
ATI = ForceSensor()
