"""The hierarchical Bayesian open-set recogniser (BayesOpenSet, "bayes")."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from streamosr.errors import ConfigError
from streamosr.state import dumps_state, loads_state
from streamosr_haptics.operators.recogniser.conjugate import ClassBank, MixtureBank, fit_prior
from streamosr_haptics.operators.recogniser.hierarchical import BayesOpenSet
from streamosr_haptics.operators.recogniser.promotion import AutoPromotion
from streamosr_haptics.operators.recogniser.protocol import evaluate, run_stream, splits

from .synthetic import table

#: each object's spread, a factor on the table's (cycled): objects differ in how much their
#: features vary, as real ones do (with one spread for every class the empirical-Bayes prior's
#: likelihood grows without bound in nu0, and each fit ran its optimiser to the iteration cap);
#: the novel objects of the default split (the 7th and 8th) get 0.5 and 0.8, no wider than the
#: known ones, so that a cluster of many of their samples is sharper than the prior's guess
SPREADS = (1.1, 1.4, 0.5, 0.8)


def _varied(t):
    """The synthetic table with each object's spread scaled by its factor of :data:`SPREADS`."""
    X = t.X.copy()
    for i, o in enumerate(sorted(set(t.labels.tolist()))):
        rows = t.labels == o
        f = SPREADS[i % len(SPREADS)]
        logs = np.log(X[rows, :2])  # stiffness and viscosity are log-normal, the others normal
        X[rows, :2] = np.exp(logs.mean(axis=0) + f * (logs - logs.mean(axis=0)))
        X[rows, 2:] = X[rows, 2:].mean(axis=0) + f * (X[rows, 2:] - X[rows, 2:].mean(axis=0))
    return dataclasses.replace(t, X=X)


def _objects(n_known=6, n_novel=2, per=24, seed=0):
    """Raw features of well separated objects, each with a spread of its own (:func:`_varied`):
    (X_train, y_train, X_novel per object, the table)."""
    t = _varied(table(objects=n_known + n_novel, trials=per, seed=seed, spread=0.05))
    names = sorted(set(t.labels.tolist()))
    known, novel = names[:n_known], names[n_known:]
    train = np.isin(t.labels, known)
    return t.X[train], t.labels[train], [t.X[t.labels == o] for o in novel], t


def test_known_samples_are_recognised_and_two_new_objects_make_two_clusters():
    Xtr, ytr, novel, t = _objects()
    m = BayesOpenSet(seed=0).fit(Xtr[::2], ytr[::2])
    held = [m.learn_one(x) for x in Xtr[1::2]]
    assert np.mean([s.known and s.label == y for s, y in zip(held, ytr[1::2])]) >= 0.85
    a = [m.learn_one(x) for x in novel[0]]
    b = [m.learn_one(x) for x in novel[1]]
    assert all(not s.known for s in a + b)
    ca, cb = {s.cluster for s in a}, {s.cluster for s in b}
    assert len(ca) == 1 and len(cb) == 1 and ca != cb
    assert a[0].label == f"novel-{a[0].cluster}"
    assert ca | cb <= set(m.cluster_ids())
    assert m.cluster_size(a[0].cluster) == len(novel[0])
    offset = len(held)
    assert m.cluster_members(a[0].cluster) == list(range(offset, offset + len(novel[0])))
    assert len(m.routed_) == sum(not s.known for s in held) + len(a) + len(b)


def test_predict_one_changes_nothing():
    Xtr, ytr, novel, _ = _objects()
    m = BayesOpenSet(seed=0).fit(Xtr, ytr)
    before = dumps_state(m.to_state())
    steps = [m.predict_one(x) for x in novel[0][:5]]
    assert dumps_state(m.to_state()) == before
    assert {s.cluster for s in steps} == {0}  # each would found cluster 0: nothing was learnt


@pytest.mark.parametrize("cluster_prior", ["shapes", "single"])
def test_a_small_cluster_is_uncertain_and_a_large_one_sharp(cluster_prior):
    Xtr, ytr, novel, _ = _objects(per=60)
    m = BayesOpenSet(seed=0, cluster_prior=cluster_prior).fit(Xtr, ytr)
    Z = m._scale(novel[0])
    bank = m._empty_clusters()
    d = Z.shape[1]
    for n in (2, 50):
        rows = Z[:n]
        c = rows.mean(axis=0)
        dev = rows - c
        bank.add(float(n), c, (dev[:, :, None] * dev[:, None, :]).sum(axis=0), 1, f"n{n}", n, [])
    centre = bank.mean.mean(axis=0)
    far = centre + 6 * Z[:50].std(axis=0)
    at_centre = bank.log_predictive(centre) if isinstance(bank, MixtureBank) else bank.log_predictive(centre)
    at_far = bank.log_predictive(far)
    # the 50-sample cluster is sharper (higher density at its centre, lower far away)
    assert at_centre[1] > at_centre[0]
    assert at_far[1] < at_far[0]
    assert d == 4


def test_the_prior_of_a_new_class_is_learnt_from_the_known_classes():
    rng = np.random.default_rng(2)
    for spread in (0.05, 0.5):
        Z = np.vstack([rng.normal(rng.normal(0, 3, 2), spread, (30, 2)) for _ in range(10)])
        p = fit_prior(Z, np.repeat(np.arange(10), 30), "full")
        # the prior predictive of one sample's cluster has about the known classes' spread
        bank = ClassBank(p)
        bank.add(1.0, np.zeros(2), np.zeros((2, 2)), 1, "c", 0, [])
        drop = bank.log_predictive(np.zeros(2))[0] - bank.log_predictive(np.full(2, 3 * spread))[0]
        assert 0.5 < drop < 20


def test_classes_of_one_spread_put_the_prior_at_its_cap_without_running_to_the_iteration_limit(monkeypatch):
    """Homoscedastic classes: the marginal likelihood rises along nu0 without bound; the fit stops
    at NU0_CAP and fits the scale there, in a few hundred evaluations (not the 28,000 of maxiter)."""
    import scipy.optimize

    from streamosr_haptics.operators.recogniser.conjugate import NU0_CAP

    runs = []
    minimize = scipy.optimize.minimize

    def counted(*a, **kw):
        res = minimize(*a, **kw)
        runs.append(res.nfev)
        return res

    monkeypatch.setattr(scipy.optimize, "minimize", counted)
    rng = np.random.default_rng(4)
    Z = np.vstack([rng.normal(rng.normal(0, 3, 3), 0.2, (40, 3)) for _ in range(8)])  # one spread
    p = fit_prior(Z, np.repeat(np.arange(8), 40), "full")
    assert p.nu0 - 3 + 1 == pytest.approx(NU0_CAP)
    assert sum(runs) < 3000 and len(runs) == 2  # the ridge, then the scale at the cap
    assert np.diag(p.psi0) / p.nu0 == pytest.approx(np.full(3, 0.04), rel=0.15)  # the shared variance
    runs.clear()
    spreads = np.repeat(rng.uniform(0.05, 1.0, 8), 40)[:, None]  # classes of their own spreads
    Z2 = np.vstack([rng.normal(rng.normal(0, 3, 3), 1.0, (40, 3)) for _ in range(8)]) * spreads
    q = fit_prior(Z2, np.repeat(np.arange(8), 40), "full")
    assert q.nu0 - 3 + 1 < NU0_CAP / 100 and len(runs) == 1  # an interior optimum: one run, no cap


def test_a_known_class_of_one_row_still_gives_finite_decisions():
    """No within-class spread to learn (one known class, one training row, as a tiny recording
    gives): the prior's and the shapes' variance floor keeps every predictive finite, so no
    distance is inf and no decision NaN (it was, for every seed here, before the floor)."""
    import warnings

    for seed in range(3):
        rng = np.random.default_rng(seed)
        Xtr = np.exp(rng.normal(0, 1, (1, 4)))
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # an inf - inf in the distances is a RuntimeWarning
            m = BayesOpenSet(seed=0).fit(Xtr, np.array(["a"]))
            steps = [m.learn_one(x) for x in np.exp(rng.normal(0, 1, (8, 4)))]
            steps.append(m.learn_one(Xtr[0]))
        assert all(np.isfinite(s.score) for s in steps)
        assert (steps[-1].known, steps[-1].label) == (True, "a")  # its own row: the class


def test_promoted_class_is_recognised_and_keeps_learning():
    Xtr, ytr, novel, _ = _objects()
    m = BayesOpenSet(seed=0).fit(Xtr, ytr)
    first = [m.learn_one(x) for x in novel[0][:5]]
    c = first[0].cluster
    p = m.promote(c, "mug")
    assert (p.cluster, p.name, p.n, p.new_class, p.indices) == (c, "mug", 5, True, (0, 1, 2, 3, 4))
    assert c not in m.cluster_ids()
    with pytest.raises(KeyError, match="promoted"):
        m.cluster_members(c)
    row = m.clusters_.names.index("mug")
    z0 = m._z(novel[0][5:].mean(axis=0))
    sharp_before = m.clusters_.log_predictive(z0)[row]
    later = [m.learn_one(x) for x in novel[0][5:]]
    named = [s.known and s.label == "mug" for s in later]
    assert np.mean(named) >= 0.8
    assert m.clusters_.n[row] == 5 + sum(named)  # it learnt every sample it recognised
    assert m.clusters_.log_predictive(z0)[row] > sharp_before


def test_promoting_under_a_known_name_pools_into_that_class_and_names_are_checked():
    Xtr, ytr, novel, _ = _objects()
    m = BayesOpenSet(seed=0).fit(Xtr, ytr)
    c = m.learn_one(novel[0][0]).cluster
    k = m.known_.names.index(ytr[0])
    n0 = m.known_.n[k]
    assert not m.promote(c, ytr[0]).new_class
    assert m.known_.n[k] == n0 + 1
    c2 = m.learn_one(novel[1][0]).cluster
    with pytest.raises(ValueError, match="name 'novel-3'"):
        m.promote(c2, "novel-3")
    with pytest.raises(KeyError, match="no cluster 99"):
        m.promote(99, "x")


def test_learn_known_none_freezes_promoted_classes():
    Xtr, ytr, novel, _ = _objects()
    m = BayesOpenSet(seed=0, learn_known="none").fit(Xtr, ytr)
    c = [m.learn_one(x) for x in novel[0][:5]][0].cluster
    m.promote(c, "mug")
    row = m.clusters_.names.index("mug")
    for x in novel[0][5:]:
        m.learn_one(x)
    assert m.clusters_.n[row] == 5


def test_finish_removes_small_clusters_and_returns_their_stream_positions():
    Xtr, ytr, novel, _ = _objects()
    m = BayesOpenSet(seed=0, tau_out=3).fit(Xtr, ytr)
    steps = [m.learn_one(x) for x in novel[0][:10]] + [m.learn_one(novel[1][0])]
    lonely = steps[-1].cluster
    assert m.finish() == [10]
    assert lonely not in m.cluster_ids() and steps[0].cluster in m.cluster_ids()
    assert m.finish() == []


def _resume(cfg, promote_at=None):
    Xtr, ytr, novel, t = _objects(n_known=6, n_novel=2, per=24, seed=3)
    rng = np.random.default_rng(4)
    stream = np.vstack([Xtr[1::3], *novel])[rng.permutation(len(Xtr[1::3]) + 48)]
    a = BayesOpenSet(seed=5, **cfg).fit(Xtr[::3], ytr[::3])
    half = len(stream) // 2
    da = [a.learn_one(x) for x in stream[:half]]
    if promote_at is not None:
        c = max(a.cluster_ids(), key=a.cluster_size)
        a.promote(c, "promoted")
    b = BayesOpenSet.from_state(loads_state(dumps_state(a.to_state())))
    db = list(da)
    for x in stream[half:]:
        da.append(a.learn_one(x))
        db.append(b.learn_one(x))
    return da, db, a.finish(), b.finish()


@pytest.mark.parametrize("cfg", [{}, {"covariance": "diag"}, {"cluster_prior": "single"},
                                 {"novelty": "posterior", "repair": True},
                                 {"score": "mixture", "learn_known": "all"}])
def test_decisions_after_a_restore_are_bit_identical(cfg):
    da, db, fa, fb = _resume(cfg)
    assert da == db  # Step equality: known, label, score (a float, compared exactly), cluster
    assert fa == fb


def test_decisions_after_a_promotion_and_a_restore_are_bit_identical():
    da, db, fa, fb = _resume({}, promote_at=True)
    assert da == db and fa == fb
    assert any(s.label == "promoted" for s in da[len(da) // 2:])


def test_restored_arrays_are_c_contiguous_and_the_state_is_plain():
    Xtr, ytr, novel, _ = _objects()
    m = BayesOpenSet(seed=0).fit(Xtr, ytr)
    for x in novel[0][:4]:
        m.learn_one(x)
    r = BayesOpenSet.from_state(loads_state(dumps_state(m.to_state())))
    for bank in (r.known_, r.clusters_):
        for v in vars(bank).values():
            if isinstance(v, np.ndarray):
                assert v.flags.c_contiguous


def test_settings_errors_name_the_setting():
    with pytest.raises(ConfigError, match=r"setting 'crp_alpha' must be a float > 0.0; got 0"):
        BayesOpenSet(crp_alpha=0)
    with pytest.raises(ConfigError, match=r"setting 'covariance' must be one of 'full', 'diag'"):
        BayesOpenSet(covariance="spherical")
    with pytest.raises(ConfigError, match=r"setting 'target_novel_rate'"):
        BayesOpenSet(target_novel_rate=1.0)
    with pytest.raises(ConfigError, match=r"setting 'tau_out' must be an integer >= 0"):
        BayesOpenSet(tau_out=-1)


def test_bad_inputs_say_what_came():
    Xtr, ytr, _, _ = _objects()
    with pytest.raises(ValueError, match="fit needs X of shape"):
        BayesOpenSet().fit(Xtr[:, :3], ytr)
    with pytest.raises(ValueError, match="at least 1 known class"):
        BayesOpenSet().fit(Xtr[:0], ytr[:0])
    m = BayesOpenSet().fit(Xtr, ytr)
    with pytest.raises(ValueError, match="positive in stiffness, viscosity"):
        m.learn_one(np.array([0.0, 1.0, 0.5, 0.5]))
    with pytest.raises(ValueError, match="a sample has 4 features"):
        m.predict_one(np.ones(3))


@pytest.mark.slow  # full tier (CI): the fast tier keeps a shorter case of the same path
def test_protocol_runs_the_model_promotes_it_and_reads_its_threshold():
    t = _varied(table(objects=8, trials=12, seed=1, spread=0.08))
    split = next(splits(t.labels, repetitions=1, known_classes=5, seed=0))
    res = run_stream(t.X, t.labels, split, BayesOpenSet(seed=split.seed))
    assert res.metrics["overall_accuracy"] > 0.8 and np.isfinite(res.metrics["tau_nov"])
    promoted = run_stream(t.X, t.labels, split, BayesOpenSet(seed=split.seed), promote_after=4)
    assert promoted.promotions and all(p["n"] >= 4 for p in promoted.promotions)
    auto = run_stream(t.X, t.labels, split, BayesOpenSet(seed=split.seed),
                      auto_promotion=AutoPromotion(min_samples=4))
    assert all(p["name"].startswith("auto-") for p in auto.promotions)
    out = evaluate(t, repetitions=2, known_classes=5,
                   make_recogniser=lambda s: BayesOpenSet(seed=s.seed))
    assert len(out["repetitions"]) == 2 and "ari" in out["summary"]


def test_evaluate_cli_method_bayes(tmp_path, capsys):
    import json

    from streamosr.cli import main
    from streamosr_haptics.operators.recogniser.features_io import write_features

    path = tmp_path / "f.csv"
    write_features(path, _varied(table(objects=8, trials=12, seed=1, spread=0.08)))
    assert main(["evaluate", str(path), "--repetitions", "2", "--known-classes", "5",
                 "--method", "bayes", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["setup"]["method"] == "bayes" and len(out["per_repetition"]) == 2
    assert 0.0 <= out["ari"]["mean"] <= 1.0
    assert main(["evaluate", str(path), "--repetitions", "2", "--known-classes", "5",
                 "--method", "paper", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["setup"]["method"] == "paper"


def test_a_tight_object_inside_a_wide_known_class_becomes_a_novel_cluster():
    rng = np.random.default_rng(7)
    centres = np.array([[1e3, 10, 0.3, 0.5], [3e4, 30, 0.8, 0.2], [5e3, 20, 0.5, 0.9]])
    spread = np.array([0.5, 0.04, 0.04])  # log-normal / absolute spreads: class 0 is wide
    X, y = [], []
    for k, (c, sd) in enumerate(zip(centres, spread)):
        for _ in range(30):
            X.append([c[0] * np.exp(rng.normal(0, sd)), c[1] * np.exp(rng.normal(0, sd)),
                      c[2] + rng.normal(0, sd / 4), c[3] + rng.normal(0, sd / 4)])
            y.append(f"k{k}")
    tight = np.array([[1.6e3 * np.exp(rng.normal(0, 0.01)), 14 * np.exp(rng.normal(0, 0.01)),
                       0.33 + rng.normal(0, 0.003), 0.52 + rng.normal(0, 0.003)] for _ in range(25)])
    for latent in (False, True):
        m = BayesOpenSet(seed=0, latent=latent, known_modes="single").fit(np.array(X), np.array(y))
        steps = [m.learn_one(x) for x in tight]
        if not latent:
            assert sum(not s.known for s in steps) <= 5  # the wide class takes the tight object
        else:
            assert m.activated_, "a latent cluster must have become novel"
            assert all(not s.known for s in steps[-10:])
            c = steps[-1].cluster
            labelled = m.cluster_size(c)
            assert labelled == len(m.cluster_members(c)) < len(tight)  # the first went to k0
            assert m.promote(c, "tight").n == labelled


def _shifted(obj):
    """Every float array of a state tree copied to memory 8 bytes off its usual alignment."""
    if isinstance(obj, np.ndarray) and obj.dtype == np.float64 and obj.size:
        buf = np.empty(obj.size + 1)[1:].reshape(obj.shape)
        buf[...] = obj
        return buf
    if isinstance(obj, dict):
        return {k: _shifted(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_shifted(v) for v in obj]
    return obj


def test_decisions_do_not_depend_on_where_the_arrays_lie():
    Xtr, ytr, novel, _ = _objects(seed=4)
    m = BayesOpenSet(seed=2).fit(Xtr[::2], ytr[::2])
    stream = np.vstack([Xtr[1::2], *novel])[np.random.default_rng(1).permutation(len(Xtr[1::2]) + 48)]
    for x in stream[:40]:
        m.learn_one(x)
    a = BayesOpenSet.from_state(m.to_state())
    b = BayesOpenSet.from_state(_shifted(m.to_state()))
    assert b.clusters_.W.ctypes.data % 16 == 8  # off the usual alignment indeed
    assert [a.learn_one(x) for x in stream[40:]] == [b.learn_one(x) for x in stream[40:]]
