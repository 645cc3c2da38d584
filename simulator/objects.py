"""The 20 household objects and the spot a trial touches.

Each :class:`ObjectSpec` holds the per-object distribution of the four
mechanical properties (median and spread) and how its surface wears with
repetition. :func:`sample_spot` draws the properties of the spot one
exploration (the tap, indent and slide of one repetition) touches, from a
random stream that depends only on ``(seed, object index, repetition)``, so a
trial's values never depend on how many objects, trials or processes a
session uses.

Sources and estimates of every number are in ``docs/SIMULATOR.md``.

>>> [o.name for o in CATALOGUE[:4]]
['sponge', 'wooden_block', 'rubber_ball', 'ceramic_mug']
>>> spot = sample_spot(0, 3, seed=0)
>>> spot.object, spot.repetition, 150 < spot.stiffness < 400
('sponge', 3, True)
>>> sample_spot(0, 3, seed=0) == spot
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from streamosr_haptics.simulator.robot import HMAN

__all__ = [
    "CATALOGUE",
    "MATERIALS",
    "Material",
    "Region",
    "ObjectSpec",
    "Spot",
    "object_names",
    "sample_spot",
    "select_objects",
    "spot_rng",
]


@dataclass(frozen=True)
class Material:
    """What a class of materials adds to the contact beyond the four properties.

    ``exponent``: Hunt-Crossley/Hertz exponent of the elastic force;
    ``relax``: stiffness of the Maxwell (relaxation) branch over the
    stiffness, with time constant ``tau`` (s); ``static``: static over kinetic
    friction; ``stribeck``: Stribeck velocity (m/s); ``temp``: relative
    softening of the stiffness per K (the viscosity softens twice as fast).
    Sources in ``docs/SIMULATOR.md``.
    """

    exponent: float
    relax: float
    tau: float
    static: float
    stribeck: float
    temp: float


MATERIALS: dict[str, Material] = {
    "foam": Material(exponent=1.15, relax=0.25, tau=2.0, static=1.25, stribeck=0.015, temp=0.008),
    "textile": Material(exponent=1.35, relax=0.30, tau=3.0, static=1.20, stribeck=0.010, temp=0.003),
    "rubber": Material(exponent=1.40, relax=0.05, tau=1.0, static=1.45, stribeck=0.030, temp=0.012),
    "shell": Material(exponent=1.05, relax=0.05, tau=1.5, static=1.15, stribeck=0.010, temp=0.004),
    "solid": Material(exponent=1.50, relax=0.03, tau=1.0, static=1.20, stribeck=0.010, temp=0.002),
    "glassy": Material(exponent=1.50, relax=0.01, tau=1.0, static=1.10, stribeck=0.005, temp=0.0005),
}


@dataclass(frozen=True)
class Region:
    """A second kind of place on the object the finger may land on (a mug's handle, a box's edge).

    With probability ``probability`` (times :data:`REGION_WEIGHT`) an
    exploration's spot lies there: its stiffness and viscosity are multiplied
    by ``stiffness`` and ``viscosity``, ``restitution`` and ``friction`` are
    added to the medians.
    """

    probability: float
    stiffness: float
    viscosity: float
    restitution: float
    friction: float
    what: str


@dataclass(frozen=True)
class ObjectSpec:
    """One object's property distribution.

    Medians are of the spot values; ``cv_*`` are the log-normal spreads
    (standard deviation of the natural log) from spot to spot; restitution
    and friction spreads are absolute standard deviations. ``wear_*`` is the
    relative change of the property per repetition (foam softens, surfaces
    polish). ``texture`` is the relative amplitude of the friction's spatial
    modulation along the slide and ``texture_mm`` its main wavelength.
    """

    name: str
    stiffness: float  # N/m, effective contact stiffness of the finger on the object
    viscosity: float  # N s/m, Kelvin-Voigt damping
    restitution: float  # target coefficient of restitution of a tap at ~0.12 m/s
    friction: float  # kinetic Coulomb coefficient
    cv_stiffness: float = 0.10
    cv_viscosity: float = 0.13
    sd_restitution: float = 0.032
    sd_friction: float = 0.048
    wear_stiffness: float = 0.0
    wear_friction: float = 0.0
    texture: float = 0.05
    texture_mm: float = 3.0
    material: str = "solid"
    #: how much the spot matters for (stiffness, viscosity, restitution, friction): times the spreads
    variability: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    region: Region | None = None

    def __post_init__(self) -> None:
        if self.material not in MATERIALS:
            raise ValueError(f"object {self.name!r}: material must be one of {', '.join(MATERIALS)}; "
                             f"got {self.material!r}")
        for field in ("stiffness", "viscosity", "friction"):
            if not getattr(self, field) > 0:
                raise ValueError(f"object {self.name!r}: {field} must be > 0; got {getattr(self, field)!r}")
        if not 0.0 < self.restitution < 1.0:
            raise ValueError(f"object {self.name!r}: restitution must be in (0, 1); got {self.restitution!r}")


# Medians are estimates chosen to be plausible for a rigid fingertip with a thin
# silicone pad (which bounds the contact stiffness of hard objects) -- see
# docs/SIMULATOR.md for the literature ranges they were checked against.
CATALOGUE: tuple[ObjectSpec, ...] = (
    ObjectSpec("sponge", 250.0, 3.0, 0.15, 0.90, wear_stiffness=-0.004, texture=0.10, texture_mm=1.5, material="foam", variability=(1.2, 1.2, 1.0, 1.0),
               region=Region(0.3, 3.0, 1.5, 0.0, 0.2, "abrasive layer")),
    ObjectSpec("wooden_block", 18000.0, 30.0, 0.55, 0.42, texture=0.06, texture_mm=2.0, material="solid", variability=(0.8, 13.3, 1.0, 1.0),
               region=Region(0.2, 1.4, 1.0, 0.0, -0.08, "end grain")),
    ObjectSpec("rubber_ball", 2500.0, 4.0, 0.78, 0.95, texture=0.03, material="rubber", variability=(0.7, 13.3, 0.8, 0.8)),
    ObjectSpec("ceramic_mug", 22000.0, 20.0, 0.70, 0.22, texture=0.02, wear_friction=-0.001, material="glassy", variability=(0.8, 1.0, 1.0, 0.8),
               region=Region(0.15, 0.4, 1.0, -0.15, 0.0, "handle")),
    ObjectSpec("foam_block", 600.0, 5.0, 0.25, 0.75, wear_stiffness=-0.003, texture=0.08, texture_mm=2.0, material="foam", variability=(1.0, 13.3, 1.0, 1.0)),
    ObjectSpec("cardboard_box", 3500.0, 20.0, 0.35, 0.50, wear_stiffness=-0.002, texture=0.07, material="shell", variability=(3.0, 1.5, 1.0, 8.3),
               region=Region(0.25, 3.0, 2.0, 0.1, 0.0, "edge or corner")),
    ObjectSpec("plastic_bottle", 1500.0, 8.0, 0.45, 0.35, material="shell", variability=(2.0, 1.2, 1.0, 0.8),
               region=Region(0.25, 3.0, 1.5, 0.1, 0.0, "shoulder near the cap")),
    ObjectSpec("tennis_ball", 3000.0, 10.0, 0.62, 0.80, texture=0.09, texture_mm=1.0, material="rubber", variability=(0.7, 13.3, 0.8, 2.0),
               region=Region(0.15, 1.0, 1.0, 0.0, -0.25, "rubber seam")),
    ObjectSpec("scouring_pad", 400.0, 2.0, 0.20, 1.10, texture=0.12, texture_mm=1.0, wear_friction=-0.002, material="foam", variability=(1.0, 1.0, 1.0, 3.0)),
    ObjectSpec("rolled_towel", 800.0, 12.0, 0.10, 0.85, texture=0.10, texture_mm=1.5, material="textile", variability=(1.5, 1.2, 1.0, 8.3),
               region=Region(0.2, 0.5, 0.8, 0.0, 0.0, "end of the roll")),
    ObjectSpec("glass_jar", 25000.0, 15.0, 0.80, 0.18, texture=0.02, material="glassy", variability=(0.8, 1.0, 1.0, 0.8),
               region=Region(0.25, 0.5, 1.0, -0.1, 0.1, "metal lid")),
    ObjectSpec("silicone_mat", 5000.0, 15.0, 0.50, 1.20, texture=0.04, material="rubber", variability=(0.7, 0.8, 0.8, 1.2)),
    ObjectSpec("cork_board", 7000.0, 25.0, 0.40, 0.60, texture=0.08, texture_mm=2.5, material="solid", variability=(1.0, 1.0, 1.0, 1.0),
               region=Region(0.2, 2.0, 1.0, 0.1, -0.15, "wooden frame")),
    ObjectSpec("rubber_eraser", 8000.0, 18.0, 0.45, 1.00, wear_friction=-0.002, material="rubber", variability=(0.7, 0.8, 0.8, 1.0),
               region=Region(0.3, 1.0, 1.0, 0.0, -0.4, "paper sleeve")),
    ObjectSpec("metal_can", 12000.0, 8.0, 0.65, 0.30, texture=0.03, material="shell", variability=(2.0, 13.3, 1.5, 0.8),
               region=Region(0.2, 3.0, 1.0, 0.1, 0.0, "rim")),
    ObjectSpec("bubble_wrap", 1000.0, 6.0, 0.30, 0.55, wear_stiffness=-0.005, texture=0.10, texture_mm=10.0, material="foam", variability=(3.0, 1.5, 1.2, 1.0),
               region=Region(0.3, 2.5, 1.0, -0.1, 0.0, "between bubbles")),
    ObjectSpec("paper_cup", 700.0, 4.0, 0.38, 0.45, wear_stiffness=-0.003, material="shell", variability=(2.0, 1.2, 1.0, 1.0),
               region=Region(0.25, 2.5, 1.5, 0.0, 0.0, "rim")),
    ObjectSpec("leather_wallet", 4000.0, 22.0, 0.30, 0.70, texture=0.05, material="textile", variability=(1.5, 1.2, 1.0, 1.0),
               region=Region(0.2, 1.8, 1.0, 0.0, -0.1, "stitched edge")),
    ObjectSpec("plush_toy", 150.0, 2.0, 0.14, 1.00, texture=0.12, texture_mm=1.0, material="textile", variability=(1.5, 1.2, 1.0, 3.0),
               region=Region(0.1, 3.0, 1.0, 0.2, -0.5, "plastic eye or nose")),
    ObjectSpec("stress_ball", 450.0, 9.0, 0.12, 0.88, wear_stiffness=-0.002, texture=0.04, material="foam", variability=(0.8, 1.0, 1.0, 1.0)),
)

_INDEX = {o.name: i for i, o in enumerate(CATALOGUE)}

#: the difficulty calibration's knobs (``docs/SIMULATOR.md``, "Difficulty calibration"): every
#: spread of property ``p`` of object ``o`` is multiplied by
#: ``SPREAD_SCALE * o.variability[p] ** SPREAD_HETEROGENEITY``
#: and stiffness and viscosity of a spot correlate with ``KB_CORRELATION``
SPREAD_SCALE = 0.3
SPREAD_HETEROGENEITY = 1.0
KB_CORRELATION = 0.5
#: the largest multiplier per property (keeps every spread physically plausible: stiffness
#: cv <= 0.4, viscosity cv <= 0.52, restitution sd <= 0.064, friction sd <= 0.12)
SPREAD_CAP = (4.0, 4.0, 2.0, 2.5)
#: multiplies every object's :class:`Region` probability
REGION_WEIGHT = 1.5
#: scales every region's difference from the rest of its object (factors as powers, shifts as products)
REGION_STRENGTH = 1.0


def object_names(n: int = len(CATALOGUE)) -> list[str]:
    """Names of the first ``n`` catalogue objects (the session's objects)."""
    return [o.name for o in select_objects(n)]


def select_objects(n: int) -> tuple[ObjectSpec, ...]:
    """The first ``n`` objects of :data:`CATALOGUE` (1 <= n <= 20).

    >>> len(select_objects(4))
    4
    >>> select_objects(0)
    Traceback (most recent call last):
    ...
    ValueError: objects must be an integer in [1, 20]; got 0
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= len(CATALOGUE):
        raise ValueError(f"objects must be an integer in [1, {len(CATALOGUE)}]; got {n!r}")
    return CATALOGUE[: int(n)]


def spot_rng(seed: int, obj_index: int, repetition: int, stream: int = 0) -> np.random.Generator:
    """The random stream of one (object, repetition); ``stream`` separates uses.

    Stream 0 draws the spot, streams 1..3 the sensor noise of the tap, indent
    and slide trials, stream 4 which region of the object the spot lies in. Built from ``SeedSequence(seed, spawn_key=...)``: no
    dependence on order or process count.
    """
    ss = np.random.SeedSequence(entropy=int(seed), spawn_key=(int(obj_index), int(repetition), int(stream)))
    return np.random.Generator(np.random.PCG64(ss))


@dataclass(frozen=True)
class Spot:
    """The true properties of the spot one exploration touches.

    ``restitution_target`` is what the object's impact damping was set for;
    the *true* restitution is the velocity ratio that emerges in the tap's
    noise-free dynamics (:func:`streamosr_haptics.simulator.truth.true_features`).
    """

    object: str
    obj_index: int
    repetition: int
    stiffness: float
    viscosity: float
    restitution_target: float
    friction: float
    static_friction: float
    texture_amp: tuple[float, float]
    texture_wavelength: tuple[float, float]  # m
    texture_phase: tuple[float, float]
    gap: float  # m, tap start gap
    push_force: float  # N, tap push
    exponent: float = 1.0  # Hunt-Crossley exponent at this spot
    relax_stiffness: float = 0.0  # N/m, Maxwell branch
    relax_tau: float = 1.0  # s
    stribeck_v: float = 0.01  # m/s
    temperature: float = 0.0  # K, offset from the nominal temperature during this exploration
    motor_gain: tuple[float, float, float] = (1.0, 1.0, 1.0)  # normal axis in tap/indent/slide
    motor_gain_t: float = 1.0  # tangential axis while sliding
    ripple_phase: float = 0.0


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def _expit(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


def sample_spot(obj: int | str, repetition: int, *, seed: int = 0) -> Spot:
    """Draw the spot of exploration ``repetition`` of object ``obj`` (index or name).

    Stiffness and viscosity are log-normal around the medians with a
    correlation of 0.5 (a firmer spot is also more viscous), shifted by the
    wear of ``repetition`` earlier explorations and softened by the
    exploration's temperature offset; restitution is logit-normal; friction is
    normal, clipped to >= 0.05. The material's contact exponent and
    relaxation vary by a few per cent from spot to spot (where the finger
    lands); the motors' gain errors are drawn per trial.
    """
    if isinstance(obj, str):
        if obj not in _INDEX:
            raise ValueError(f"unknown object {obj!r}; known: {', '.join(_INDEX)}")
        idx = _INDEX[obj]
    else:
        idx = int(obj)
        if not 0 <= idx < len(CATALOGUE):
            raise ValueError(f"object index must be in [0, {len(CATALOGUE) - 1}]; got {obj!r}")
    if repetition < 0:
        raise ValueError(f"repetition must be >= 0; got {repetition!r}")
    spec = CATALOGUE[idx]
    rng = spot_rng(seed, idx, repetition, 0)
    z = rng.standard_normal(6)
    mk, mb, me, mmu = (min(SPREAD_SCALE * v ** SPREAD_HETEROGENEITY, cap)
                       for v, cap in zip(spec.variability, SPREAD_CAP))
    rho = KB_CORRELATION
    zk = z[0]
    zb = rho * z[0] + math.sqrt(1 - rho * rho) * z[1]
    wear_k = (1.0 + spec.wear_stiffness) ** repetition
    wear_mu = (1.0 + spec.wear_friction) ** repetition
    stiffness = spec.stiffness * math.exp(mk * spec.cv_stiffness * zk) * wear_k
    viscosity = spec.viscosity * math.exp(mb * spec.cv_viscosity * zb) * math.sqrt(wear_k)
    # logit-normal with a standard deviation of about sd_restitution on the probability scale
    e0 = spec.restitution
    mu0 = spec.friction
    u_region = float(spot_rng(seed, idx, repetition, 4).random())  # stream 4: where the finger lands
    if spec.region is not None and u_region < spec.region.probability * REGION_WEIGHT:
        r, st = spec.region, REGION_STRENGTH
        stiffness *= r.stiffness ** st
        viscosity *= r.viscosity ** st
        e0 = min(0.95, max(0.03, e0 + st * r.restitution))
        mu0 = max(0.1, mu0 + st * r.friction)
    s_logit = me * spec.sd_restitution / (e0 * (1 - e0))
    restitution = _expit(_logit(e0) + s_logit * z[2])
    friction = max(0.05, mu0 * wear_mu + mmu * spec.sd_friction * z[3])
    amp1 = spec.texture * (0.8 + 0.4 * rng.random())
    amp2 = 0.5 * amp1
    lam1 = spec.texture_mm * 1e-3 * (0.9 + 0.2 * rng.random())
    lam2 = lam1 / 2.7
    ph = rng.uniform(0, 2 * math.pi, 2)
    gap = 0.050 + 0.002 * rng.uniform(-1, 1)
    push = 0.40 * (1 + 0.02 * z[5])
    mat = MATERIALS[spec.material]
    y = rng.standard_normal(8)
    temp = HMAN.temperature_sd * y[0]
    soft = math.exp(-mat.temp * temp)
    stiffness *= soft
    viscosity *= soft * soft
    static = friction * mat.static * (1.0 + 0.03 * abs(z[4]))
    gains = tuple(float(1.0 + HMAN.motor_gain_sd * g) for g in y[1:4])
    return Spot(
        spec.name, idx, int(repetition), stiffness, viscosity, restitution, friction, static,
        (amp1, amp2), (lam1, lam2), (float(ph[0]), float(ph[1])), gap, push,
        exponent=mat.exponent * (1.0 + 0.03 * y[4]),
        relax_stiffness=mat.relax * stiffness * math.exp(0.2 * y[5]),
        relax_tau=mat.tau * math.exp(0.2 * y[6]),
        stribeck_v=mat.stribeck, temperature=float(temp), motor_gain=gains,
        motor_gain_t=float(1.0 + HMAN.motor_gain_sd * y[7]), ripple_phase=float(rng.uniform(0, 2 * math.pi)),
    )
