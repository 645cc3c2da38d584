import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from streamosr_haptics.operators.recogniser.ari import OnlineARI, RecognitionMonitor


@pytest.mark.parametrize("seed", range(4))
def test_equals_sklearn_at_every_step(seed):
    rng = np.random.default_rng(seed)
    n = 300
    true = rng.integers(0, 6, n)
    pred = np.where(rng.random(n) < 0.7, true, rng.integers(0, 9, n))
    a = OnlineARI()
    for k in range(n):
        a.add(int(true[k]), int(pred[k]))
        assert abs(a.value - adjusted_rand_score(true[: k + 1], pred[: k + 1])) <= 1e-12


def test_removal_matches_sklearn():
    rng = np.random.default_rng(9)
    true = rng.integers(0, 4, 80).tolist()
    pred = rng.integers(0, 5, 80).tolist()
    a = OnlineARI()
    for t, p in zip(true, pred):
        a.add(t, p)
    drop = sorted(rng.choice(80, 20, replace=False).tolist())
    for i in drop:
        a.remove(true[i], pred[i])
    keep = [i for i in range(80) if i not in drop]
    assert abs(a.value - adjusted_rand_score([true[i] for i in keep], [pred[i] for i in keep])) <= 1e-12
    with pytest.raises(KeyError, match="no sample with true label 'x'"):
        a.remove("x", 0)


def test_special_cases_as_sklearn():
    a = OnlineARI()
    assert a.value == 1.0 == adjusted_rand_score([], [])
    a.add("a", 0)
    assert a.value == adjusted_rand_score(["a"], [0])
    for t, p in [("a", 1), ("a", 2)]:
        a.add(t, p)
    assert a.value == adjusted_rand_score(["a"] * 3, [0, 1, 2])


def test_state_is_bounded_by_distinct_label_pairs():
    a = OnlineARI()
    for k in range(20000):
        a.add(k % 3, k % 4)
    assert len(a._nij) == 12 and a.n == 20000  # work per update is a few dict operations
    b = OnlineARI.from_state(a.to_state())
    assert b.value == a.value


def test_monitor_metrics_by_hand():
    m = RecognitionMonitor()
    m.update(truth_known=True, known=True, true_label="cup", label="cup", index=0)
    m.update(truth_known=True, known=True, true_label="cup", label="box", index=1)
    m.update(truth_known=True, known=False, true_label="cup", label="novel-0", index=2)
    m.update(truth_known=False, known=False, true_label="ball", label="novel-0", index=3)
    r = m.update(truth_known=False, known=False, true_label="ball", label="novel-1", index=4)
    assert r["known_accuracy"] == pytest.approx(2 / 3)
    assert r["novel_accuracy"] == 1.0
    assert r["overall_accuracy"] == pytest.approx(4 / 5)
    assert r["recognition_rate"] == pytest.approx(1 / 3)
    assert r["classifier_accuracy"] == pytest.approx(1 / 2)
    assert r["ari"] == adjusted_rand_score(["cup", "ball", "ball"], ["novel-0", "novel-0", "novel-1"])
    assert r["ari_truly_novel"] == adjusted_rand_score(["ball", "ball"], ["novel-0", "novel-1"])
    r = m.remove_outliers([4])
    assert r["ari"] == adjusted_rand_score(["cup", "ball"], ["novel-0", "novel-0"])
    assert r["n_removed"] == 1
    with pytest.raises(KeyError, match="sample 0 was not routed"):
        m.remove_outliers([0])
    assert RecognitionMonitor.from_state(m.to_state()).metrics() == m.metrics()


def test_batch_adjusted_rand_equals_sklearn_to_the_bit():
    from streamosr_haptics.operators.recogniser.ari import adjusted_rand

    rng = np.random.default_rng(5)
    for _ in range(500):
        n = int(rng.integers(0, 120))
        t = rng.integers(0, int(rng.integers(1, 9)), n).astype(str)
        p = rng.integers(-1, int(rng.integers(1, 12)), n)
        if rng.random() < 0.2:  # full agreement under other names
            p = np.unique(t, return_inverse=True)[1] + 7
        assert adjusted_rand(t, p) == adjusted_rand_score(t, p)
    with pytest.raises(ValueError, match="different lengths: 3 true, 2 predicted"):
        adjusted_rand([0, 1, 1], [0, 1])
