"""The fast (numba) backend equals the filterpy reference to a relative 1e-9.

Random trials of every primitive (random properties, noise and seeds, random batch
cuts), plus one trial of the simulator per primitive: running estimates, variances
and the whole state vector agree. "Relative" is to the size of the series: an
estimate that sweeps through zero during the first contact cycle (from its initial
value to the truth) is compared with ``|a - b| <= 1e-9 * max(|a|, |series|)``, since
rounding differences are relative to the quantities being combined, not to a value
that happens to be near zero.
"""

from __future__ import annotations

import numpy as np
import pytest

from streamosr_haptics.operators.estimators import IndentEstimator, SlideEstimator, TapEstimator
from streamosr_haptics.operators.estimators.testsignals import indent_trial, slide_trial, tap_trial

RTOL = 1e-9
CLASSES = {"tap": TapEstimator, "indent": IndentEstimator, "slide": SlideEstimator}


def _random_trial(primitive: str, rng: np.random.Generator) -> dict:
    if primitive == "tap":
        return tap_trial(rng, restitution=rng.uniform(0.1, 0.9), k=10 ** rng.uniform(3.5, 5.5),
                         push_force=rng.uniform(0.04, 0.1), duration=0.9)
    if primitive == "indent":
        return indent_trial(rng, stiffness=10 ** rng.uniform(2.2, 4.3), viscosity=rng.uniform(1, 30),
                            duration=2.5, lag_s=rng.uniform(0.001, 0.01))
    return slide_trial(rng, friction=rng.uniform(0.1, 1.2), duration=1.5, texture=rng.uniform(0, 0.15))


def _run(est, tr: dict, cuts: list[int]) -> tuple[dict, dict]:
    vals: dict[str, list] = {}
    var: dict[str, list] = {}
    bounds = [0, *cuts, len(tr["t_ns"])]
    for a, b in zip(bounds[:-1], bounds[1:]):
        out = est.update(tr["t_ns"][a:b], tr["force_n"][a:b], tr["force_t"][a:b], tr["pos_n"][a:b], tr["pos_t"][a:b])
        for k in out.values:
            vals.setdefault(k, []).append(out.values[k])
            var.setdefault(k, []).append(out.variances[k])
    return ({k: np.concatenate(v) for k, v in vals.items()}, {k: np.concatenate(v) for k, v in var.items()})


def _assert_close(a: np.ndarray, b: np.ndarray, what: str) -> None:
    fa, fb = np.isfinite(a), np.isfinite(b)
    assert np.array_equal(fa, fb), f"{what}: NaN pattern differs"
    assert fa.any(), f"{what}: no estimate at all"
    scale = float(np.max(np.abs(b[fb])))
    np.testing.assert_allclose(a[fa], b[fb], rtol=RTOL, atol=RTOL * scale, err_msg=what)


def _compare(primitive: str, tr: dict, cuts_fast: list[int], cuts_ref: list[int], **settings) -> None:
    cls = CLASSES[primitive]
    fast, ref = cls(backend="fast", **settings), cls(backend="filterpy", **settings)
    vf, pf = _run(fast, tr, cuts_fast)
    vr, pr = _run(ref, tr, cuts_ref)
    for k in vf:
        _assert_close(vf[k], vr[k], f"{primitive} {k}")
        _assert_close(pf[k], pr[k], f"{primitive} {k} variance")
    sf, sr = fast.state_, ref.state_
    np.testing.assert_allclose(sf, sr, rtol=RTOL, atol=1e-300)
    assert fast.reasons() == ref.reasons()


#: every primitive, the indentation with each of its filter structures
KINDS = [("tap", {}), ("indent", {"method": "dual"}), ("indent", {"method": "dual", "lag_samples": 0}),
         ("indent", {"method": "cascade"}), ("indent", {"method": "projection"}),
         ("indent", {"method": "projection", "lag_samples": 0}), ("slide", {})]
KIND_IDS = ["tap", "indent-dual", "indent-dual-unsmoothed", "indent-cascade", "indent-projection",
            "indent-projection-unsmoothed", "slide"]


# exact tier: a stated tolerance (the fast path and filterpy are different arithmetic; see the test)
@pytest.mark.exact
@pytest.mark.parametrize("primitive,settings", KINDS, ids=KIND_IDS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_equals_filterpy_on_random_trials(primitive, settings, seed):
    rng = np.random.default_rng(1000 * seed + len(primitive))
    tr = _random_trial(primitive, rng)
    n = len(tr["t_ns"])
    cuts_fast = sorted(rng.choice(np.arange(1, n), size=3, replace=False).tolist())
    _compare(primitive, tr, cuts_fast, [n // 2], **settings)


# exact tier: a stated tolerance (the fast path and filterpy are different arithmetic; see the test)
@pytest.mark.exact
@pytest.mark.parametrize("primitive,settings", KINDS, ids=KIND_IDS)
def test_fast_equals_filterpy_on_a_simulated_trial(primitive, settings):
    from streamosr_haptics.simulator.session import simulate_trial

    tr = simulate_trial("rubber_ball", primitive, 1, seed=0)
    keep = {"tap": 1500, "indent": 2500, "slide": 1500}[primitive]  # the reference is slow
    if primitive == "slide":
        sl = slice(len(tr["t_ns"]) - keep - 500, len(tr["t_ns"]) - 500)  # sliding part
    else:
        sl = slice(0, keep)
    part = {k: tr[k][sl] for k in ("t_ns", "force_n", "force_t", "pos_n", "pos_t")}
    _compare(primitive, part, [keep // 3], [], **settings)


@pytest.mark.parametrize("method", ["dual", "cascade", "projection"])
def test_equivalence_holds_through_gaps_nan_and_saturation(method):
    rng = np.random.default_rng(7)
    tr = indent_trial(rng, stiffness=3000.0, viscosity=10.0, duration=2.0)
    keep = np.ones(len(tr["t_ns"]), dtype=bool)
    keep[700:760] = False  # dropped samples
    tr = {k: (v[keep] if isinstance(v, np.ndarray) else v) for k, v in tr.items()}
    tr["force_n"][300] = np.nan
    tr["pos_n"][900] = np.inf
    tr["force_n"][1200:1210] = 25.0
    _compare("indent", tr, [500, 1000], [1], method=method)
