"""Simulated trials as an arm with an estimated wrench records them: free space before the first
contact and after the release, and (optionally) a force offset that drifts during the trial."""

from __future__ import annotations

from typing import Any

import numpy as np

from streamosr.builtins import ArraySource
from streamosr.pipeline import Pipeline
from streamosr.runner import Runner
from streamosr_haptics.operators.example_inputs import trial_info, trial_messages
from streamosr_haptics.simulator.session import simulate_trial

PROPS = ("stiffness", "viscosity", "restitution", "friction")


def padded_trial(obj: int, primitive: str, *, seed: int, t0_ns: int, rng: np.random.Generator,
                 free_s: float = 0.3, ramp_s: float = 0.2, noise: float = 0.02) -> dict[str, Any]:
    """A simulated trial with free space before its first contact and after its release, as an
    arm records it: ``free_s`` out of contact, then (indentation) an approach of ``ramp_s`` onto the
    preload along the object's stiffness; at the end the release (indentation: the tool retracts
    over ``ramp_s`` along the same law; sliding: the normal force ramps down, the friction ratio
    kept), then ``free_s`` out of contact. A tap starts and ends out of contact already."""
    m, r = int(free_s * 1000), int(ramp_s * 1000)
    tr = simulate_trial(obj, primitive, 0, seed=seed, t0_ns=t0_ns + (m + r) * 1_000_000)
    if primitive == "tap":
        return dict(tr)
    fn, ft, pn, pt = (np.asarray(tr[k], np.float64) for k in ("force_n", "force_t", "pos_n", "pos_t"))
    ramp = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, r))  # 0 -> 1, smooth
    free = noise * rng.standard_normal((4, m))
    if primitive == "indent":
        k = float(tr["truth"]["stiffness"])
        surf0, surf1 = pn[0] - fn[0] / k, pn[-1] - fn[-1] / k
        up = surf0 - 0.002 + ramp * (pn[0] - surf0 + 0.002)  # the approach onto the preload
        down = pn[-1] - ramp * (pn[-1] - surf1 + 0.002)  # the retreat off the object
        pre = [free[0], np.maximum(0.0, k * (up - surf0))], [free[1], np.zeros(r)], [np.full(m, up[0]), up]
        post = [np.maximum(0.0, k * (down - surf1)), free[2]], [np.zeros(r), free[3]], [down, np.full(m, down[-1])]
        fn = np.concatenate([*pre[0], fn, *post[0]])
        ft = np.concatenate([*pre[1], ft, *post[1]])
        pn = np.concatenate([*pre[2], pn, *post[2]])
    else:  # slide: out of contact before it (where it starts), the normal force released at its end
        ratio = ft[-1] / fn[-1] if fn[-1] else 0.0
        rel = fn[-1] * (1.0 - ramp)
        fn = np.concatenate([free[0], np.zeros(r), fn, rel, free[2]])
        ft = np.concatenate([free[1], np.zeros(r), ft, ratio * rel, free[3]])
        pn = np.concatenate([np.full(m + r, pn[0]), pn, np.full(m + r, pn[-1])])
    pt = np.concatenate([np.full(m + r, pt[0]), pt, np.full(m + r, pt[-1])])
    t = t0_ns + np.arange(1, fn.size + 1, dtype=np.int64) * 1_000_000
    return {**tr, "t_ns": t, "force_n": fn, "force_t": ft, "pos_n": pn, "pos_t": pt}


def with_offset(tr: dict[str, Any], offset_n: float, offset_t: float, drift_n: float,
                drift_t: float) -> dict[str, Any]:
    """The trial with a force offset that drifts linearly by ``drift_*`` N over the trial."""
    t = tr["t_ns"]
    x = (t - t[0]) / max(1, int(t[-1] - t[0]))
    return {**tr, "force_n": tr["force_n"] + offset_n + drift_n * x, "force_t": tr["force_t"] + offset_t + drift_t * x}


def session(objects: tuple[int, ...], *, seed: int = 0, offset: float = 5.0, drift: float = 1.0,
            positive: bool = False) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """(clean trials, the same with offsets of +-``offset`` N drifting +-``drift`` N over each
    trial, the signs drawn per trial and axis; ``positive``: + only), seeded."""
    rng = np.random.default_rng(seed)
    clean, biased = [], []
    t = 1_000_000_000_000
    for obj in objects:
        for prim in ("tap", "indent", "slide"):
            tr = padded_trial(obj, prim, seed=seed, t0_ns=t, rng=rng)
            signs = np.ones(4) if positive else rng.choice([-1.0, 1.0], size=4)
            clean.append(tr)
            biased.append(with_offset(tr, signs[0] * offset, signs[1] * offset, signs[2] * drift, signs[3] * drift))
            t = int(tr["t_ns"][-1]) + 1_000_000_000
    return clean, biased


def estimate_rows(trials: list[dict[str, Any]], *, compensate: bool) -> dict[str, dict[str, Any]]:
    """Feature rows per object: the trials through [wrench-offset ->] tap / indent / slide -> steady state."""
    msgs = []
    for tr in trials:
        info = trial_info(tr["primitive"], obj=tr["object"], rep=0, session="arm", start_ns=int(tr["t_ns"][0]) - 1_000_000)
        msgs += trial_messages(tr, info, batch=500)
    p = Pipeline("offsets")
    p.add("src", ArraySource, messages=msgs, chunk=64)
    p.add("offset", "wrench-offset", inputs=["src"], enabled=compensate)
    for prim in ("tap", "indent", "slide"):
        p.add(prim, f"{prim}-estimator", inputs=["offset"])
    p.add("steady", "steady-state", inputs=["tap", "indent", "slide"])
    p.add("out", "memory-sink", inputs=["steady"])
    built = p.build()
    Runner(built, handle_signals=False).run()
    return {m.payload.object: m.payload for m in built.operators["out"].messages}


def errors(rows: dict[str, Any], trials: list[dict[str, Any]], *, valid_only: bool = True) -> dict[str, float]:
    """Median over objects of the stiffness relative error and the friction absolute error, and
    the invalid rows; an invalid row (``valid_only``) or a missing estimate counts as an infinite
    error."""
    truth = {tr["object"]: tr["truth"] for tr in trials}
    ks, mus, bad = [], [], 0
    for obj, tru in truth.items():
        r = rows.get(obj)
        bad += r is None or not bool(r.valid)
        ok = r is not None and (bool(r.valid) or not valid_only)
        k = float(r.stiffness) if r is not None else np.nan
        mu = float(r.friction) if r is not None else np.nan
        ks.append(abs(k / tru["stiffness"] - 1.0) if ok and np.isfinite(k) else np.inf)
        mus.append(abs(mu - tru["friction"]) if ok and np.isfinite(mu) else np.inf)
    return {"stiffness": float(np.median(ks)), "friction": float(np.median(mus)), "invalid": bad}
