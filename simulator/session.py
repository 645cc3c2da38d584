"""A session: every object explored ``trials`` times by tap, indent and slide.

:func:`simulate_trial` is the per-trial signal API (what the estimators'
tests use); :func:`session_plan` is the deterministic timeline of a session;
:func:`iter_session` yields each planned trial with its signals, optionally
from several worker processes (results do not depend on how many).

>>> plan = session_plan(objects=2, trials=1, seed=0)
>>> [(p.object, p.primitive, p.n_samples) for p in plan[:3]]
[('sponge', 'tap', 1500), ('sponge', 'indent', 20000), ('sponge', 'slide', 5500)]
>>> tr = simulate_trial("sponge", "slide", 0, seed=0)
>>> tr["t_ns"][:2].tolist(), round(float(tr["force_n"][-2000:].mean()), 1)
([1000000, 2000000], 4.0)
"""

from __future__ import annotations

import functools
import os
from collections.abc import Iterator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from streamosr.errors import ignore_interrupts
from streamosr_haptics.simulator import primitives
from streamosr_haptics.simulator.objects import Spot, sample_spot, select_objects, spot_rng
from streamosr_haptics.simulator.robot import ATI, HMAN, ForceSensor, Robot
from streamosr_haptics.simulator.truth import simulate_exploration, spot_truth

__all__ = [
    "EPOCH_NS",
    "GAP_NS",
    "PRIMITIVES",
    "TrialPlan",
    "iter_session",
    "sampling",
    "session_id",
    "session_plan",
    "simulate_trial",
    "trial_samples",
]

PRIMITIVES = primitives.PRIMITIVES
#: session start (any epoch is allowed by the format; this is 2023-11-14T22:13:20Z)
EPOCH_NS = 1_700_000_000_000_000_000
#: idle time between two trials (the robot repositions), ns
GAP_NS = 1_000_000_000
_RUN = {"tap": primitives.tap, "indent": primitives.indent, "slide": primitives.slide}


def session_id(seed: int) -> str:
    """The session name of a simulated session: ``sim-<seed>``."""
    return f"sim-{seed}"


def sampling(rate_hz: int, robot: Robot = HMAN) -> tuple[Robot, int]:
    """How a trial sampled at ``rate_hz`` is simulated: ``(robot that runs it, decimation)``.

    At or below the control rate (1 kHz) the trial runs as at 1 kHz and every
    ``decimation``-th control period is sampled (``rate_hz`` must divide it), so the motion,
    the truth and the noise of each kept sample are those of the 1 kHz session. Above it
    (``rate_hz`` must divide the 10 kHz physics rate) the control loop runs at ``rate_hz`` on
    the same 0.1 ms physics step, its velocity filter keeping its time constant.

    >>> sampling(250)[1], sampling(5000)[0].substeps, sampling(1000)[0] is HMAN
    (4, 2, True)
    """
    base = robot.sample_rate_hz
    physics = base * robot.substeps
    ok = isinstance(rate_hz, int) and not isinstance(rate_hz, bool) and rate_hz >= 1 and (
        (rate_hz <= base and base % rate_hz == 0) or (base < rate_hz <= physics and physics % rate_hz == 0))
    if not ok or 10**9 % rate_hz:
        raise ValueError(f"rate_hz must be an integer dividing the {base} Hz control rate (e.g. 100, 250, "
                         f"500) or dividing the {physics} Hz physics rate above it (2000, 5000, {physics}); "
                         f"got {rate_hz!r}")
    if rate_hz <= base:
        return robot, base // rate_hz
    alpha = 1.0 - (1.0 - robot.velocity_alpha) ** (base / rate_hz)
    return replace(robot, sample_rate_hz=rate_hz, substeps=physics // rate_hz, velocity_alpha=alpha), 1


def trial_samples(primitive: str, robot: Robot = HMAN, rate_hz: int | None = None) -> int:
    """Number of samples of a trial of ``primitive`` (at ``rate_hz``, default the robot's 1 kHz)."""
    fs = robot.sample_rate_hz if rate_hz is None else rate_hz
    if primitive == "tap":
        return int(round(robot.tap_total_s * fs))
    if primitive == "indent":
        return int(round(robot.indent_s * fs))
    if primitive == "slide":
        return int(round((robot.slide_ramp_s + robot.slide_move_s) * fs))
    raise ValueError(f"primitive must be one of {', '.join(PRIMITIVES)}; got {primitive!r}")


@dataclass(frozen=True)
class TrialPlan:
    """Where one trial sits in the session."""

    session: str
    obj_index: int
    object: str
    primitive: str
    repetition: int
    start_ns: int  # the trial-start event; sample i is at start_ns + (i + 1) periods
    n_samples: int
    period_ns: int = 1_000_000  # the nominal sample interval

    @property
    def rate_hz(self) -> int:
        """The nominal sample rate."""
        return 10**9 // self.period_ns

    @property
    def trial_id(self) -> str:
        return f"{self.session}/{self.object}/{self.primitive}/{self.repetition}"

    @property
    def end_ns(self) -> int:
        """Stamp of the last sample (the trial-end event)."""
        return self.start_ns + self.n_samples * self.period_ns


def session_plan(objects: int = 20, trials: int = 25, seed: int = 0, *, robot: Robot = HMAN,
                 start_ns: int = EPOCH_NS, rate_hz: int = 1000,
                 primitives: tuple[str, ...] = PRIMITIVES) -> list[TrialPlan]:
    """Timeline: for each object, for each repetition, tap then indent then slide.

    ``rate_hz`` is the sampling rate (:func:`sampling`); a trial lasts as long at any rate.
    ``primitives``: the ones the session performs (a slide-only texture study: ``("slide",)``);
    each trial is the one of the full session (same spot, motion and noise).
    """
    bad = [p for p in primitives if p not in PRIMITIVES]
    if not primitives or bad or len(set(primitives)) != len(primitives):
        raise ValueError(f"primitives must be distinct ones of {', '.join(PRIMITIVES)}; got {list(primitives)}")
    specs = select_objects(objects)
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ValueError(f"trials must be an integer >= 1; got {trials!r}")
    if robot.sample_rate_hz != 1000:
        raise ValueError(f"the session timeline assumes a 1000 Hz control loop; got {robot.sample_rate_hz!r}")
    sampling(rate_hz, robot)  # validates the rate
    period = 10**9 // rate_hz
    sess = session_id(seed)
    plan = []
    t = int(start_ns)
    for idx, spec in enumerate(specs):
        for rep in range(trials):
            for prim in (p for p in PRIMITIVES if p in primitives):
                n = trial_samples(prim, robot, rate_hz)
                plan.append(TrialPlan(sess, idx, spec.name, prim, rep, t, n, period))
                t += n * period + GAP_NS
    return plan


@functools.lru_cache(maxsize=2)
def _exploration(seed: int, idx: int, rep: int, robot: Robot, sensor: ForceSensor
                 ) -> tuple[dict[str, dict[str, Any]], dict[str, float]]:
    """The recorded exploration (its three trials and truth), kept for its next trials."""
    return simulate_exploration(sample_spot(idx, rep, seed=seed), seed, robot=robot, sensor=sensor)


def simulate_trial(obj: int | str | Spot, primitive: str, repetition: int = 0,
                   rng: np.random.Generator | None = None, *, seed: int = 0, t0_ns: int = 0,
                   noise: bool = True, robot: Robot = HMAN, sensor: ForceSensor = ATI,
                   rate_hz: int | None = None, jitter: float = 0.0) -> dict[str, Any]:
    """Simulate one trial; a dict of numpy arrays plus ``truth``.

    Parameters
    ----------
    obj
        Catalogue index or name (the spot is :func:`~streamosr_haptics.simulator.objects.sample_spot`
        of ``(obj, repetition, seed)``) or a :class:`~streamosr_haptics.simulator.objects.Spot`.
    primitive
        ``"tap"``, ``"indent"`` or ``"slide"``.
    rng
        Sensor-noise generator; by default the trial's own deterministic
        stream (the one ``streamosr simulate`` uses).
    t0_ns
        Stamp of the trial start; sample ``i`` is at ``t0_ns + (i + 1)`` periods.
    noise
        ``False`` gives ideal (noise-, bias- and drift-free, still quantised) sensors.
    rate_hz
        Sampling rate (:func:`sampling`); default the robot's control rate (1 kHz).
    jitter
        Sampling jitter, a fraction of the period in ``[0, 0.5)``: each sample is taken (and
        stamped, exactly) a uniform offset within ``+-jitter`` periods from its nominal
        instant (seeded per trial); its values are the control-rate signals linearly
        interpolated there (between two noisy, quantised neighbours: slightly less noise).

    Returns
    -------
    dict
        ``t_ns`` (int64), ``force_n``, ``force_t`` (N), ``pos_n``, ``pos_t`` (m),
        ``ref_normal``, ``ref_tangential``, ``force_normal``, ``force_tangential``
        (also as the ``command`` dict), ``true_*`` noise-free signals, and
        ``truth`` (stiffness, viscosity, restitution, friction of the
        exploration as recorded, :mod:`streamosr_haptics.simulator.truth`; for ``noise=False`` or
        another ``rng`` still the recorded exploration's).
    """
    if primitive not in _RUN:
        raise ValueError(f"primitive must be one of {', '.join(PRIMITIVES)}; got {primitive!r}")
    if not 0.0 <= jitter < 0.5:
        raise ValueError(f"jitter must be a fraction of the period in [0, 0.5); got {jitter!r}")
    rate = robot.sample_rate_hz if rate_hz is None else rate_hz
    robot, every = sampling(rate, robot)
    if isinstance(obj, Spot):
        spot = obj
        truth = spot_truth(spot, seed, robot, sensor)
    else:
        spot = sample_spot(obj, repetition, seed=seed)
        trials, truth = _exploration(int(seed), spot.obj_index, spot.repetition, robot, sensor)
    if noise and rng is None and not isinstance(obj, Spot):
        tr = dict(trials[primitive])  # the recorded trial (arrays shared with the cache: read-only use)
    else:
        if noise and rng is None:
            rng = spot_rng(seed, spot.obj_index, spot.repetition, 1 + PRIMITIVES.index(primitive))
        tr = _RUN[primitive](spot, rng if noise else None, robot=robot, sensor=sensor)
    n = tr["force_n"].size
    period = 10**9 // rate
    m = n // every
    t_ns = np.int64(t0_ns) + np.arange(1, m + 1, dtype=np.int64) * period
    series = [k for k, v in tr.items() if isinstance(v, np.ndarray) and v.shape == (n,)]
    if jitter:  # sampled at the jittered instants (the stamps are exact)
        jrng = np.random.default_rng([int(seed), spot.obj_index, spot.repetition, 7919,
                                      PRIMITIVES.index(primitive)])
        t_ns = t_ns + np.rint(jrng.uniform(-jitter, jitter, m) * period).astype(np.int64)
        fine = np.arange(1, n + 1, dtype=np.float64) * (period / every)
        at = (t_ns - np.int64(t0_ns)).astype(np.float64)
        tr = {**tr, **{k: np.interp(at, fine, tr[k]) for k in series}}
    elif every > 1:  # sampled every `every`-th control period, the last of each group
        tr = {**tr, **{k: tr[k][every - 1::every] for k in series}}
    tr["t_ns"] = t_ns
    tr["command"] = {k: tr[k] for k in ("ref_normal", "ref_tangential", "force_normal", "force_tangential")}
    tr["truth"] = dict(truth)
    tr["object"] = spot.object
    tr["primitive"] = primitive
    tr["repetition"] = spot.repetition
    return tr


def _run_plan(args: tuple[TrialPlan, int, float]) -> dict[str, Any]:
    p, seed, jitter = args
    return simulate_trial(p.obj_index, p.primitive, p.repetition, seed=seed, t0_ns=p.start_ns,
                          rate_hz=p.rate_hz, jitter=jitter)


def iter_session(objects: int = 20, trials: int = 25, seed: int = 0, *, jobs: int = 1,
                 rate_hz: int = 1000, jitter: float = 0.0) -> Iterator[tuple[TrialPlan, dict[str, Any]]]:
    """Yield ``(plan, signals)`` for every trial in timeline order.

    ``jobs > 1`` simulates in that many worker processes (``fork``); the
    values are identical for any ``jobs``. ``rate_hz`` and ``jitter`` as in :func:`simulate_trial`.
    """
    plan = session_plan(objects, trials, seed, rate_hz=rate_hz)
    jobs = max(1, min(int(jobs), os.cpu_count() or 1))
    if jobs == 1:
        for p in plan:
            yield p, _run_plan((p, seed, jitter))
        return
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    with ctx.Pool(jobs, initializer=ignore_interrupts) as pool:
        for p, tr in zip(plan, pool.imap(_run_plan, [(p, seed, jitter) for p in plan], chunksize=3)):
            yield p, tr

