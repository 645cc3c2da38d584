"""Online adjusted Rand index and recognition metrics, O(1) work per update.

:class:`OnlineARI` keeps the contingency table of (true label, predicted label)
as counts, plus the three sums of squares the ARI needs — sum n_ij^2,
sum a_i^2, sum b_j^2 — as exact Python integers. Adding (or removing) one sample
changes one n_ij, one a_i and one b_j, so each sum changes by 2c + 1 (2c - 1):
the work per update does not depend on how many samples were seen. The value
is computed from the same integer pair counts and with the same final float
expression as :func:`sklearn.metrics.adjusted_rand_score`, so the two agree to
the last bit (the tests ask for 1e-12 at every step).

>>> from sklearn.metrics import adjusted_rand_score
>>> ari = OnlineARI()
>>> for t, p in [(0, 0), (0, 0), (1, 1), (1, 2), (2, 2)]:
...     ari.add(t, p)
>>> ari.value == adjusted_rand_score([0, 0, 1, 1, 2], [0, 0, 1, 2, 2])
True
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable
from typing import Any

import numpy as np

__all__ = ["OnlineARI", "RecognitionMonitor", "adjusted_rand"]


def _ari(tn: int, fp: int, fn: int, tp: int) -> float:
    """sklearn's final expression of the ARI from the pair confusion counts."""
    if fn == 0 and fp == 0:
        return 1.0
    return 2.0 * (tp * tn - fn * fp) / ((tp + fn) * (fn + tn) + (tp + fp) * (fp + tn))


def adjusted_rand(truth: Any, pred: Any) -> float:
    """The ARI of two labellings, equal to :func:`sklearn.metrics.adjusted_rand_score` to the bit.

    The same integer pair counts and final expression as sklearn, from a dense
    contingency table (``numpy.unique`` + ``bincount``), without sklearn's
    input validation: ~40x less time on the experiments' few hundred labels,
    where tuning computes thousands of them.

    >>> from sklearn.metrics import adjusted_rand_score
    >>> t, p = ["a", "a", "b", "b", "c"], [0, 0, 1, 2, 2]
    >>> adjusted_rand(t, p) == adjusted_rand_score(t, p)
    True
    """
    t = np.unique(np.asarray(truth).ravel(), return_inverse=True)[1].ravel().astype(np.int64)
    p = np.unique(np.asarray(pred).ravel(), return_inverse=True)[1].ravel().astype(np.int64)
    if t.size != p.size:
        raise ValueError(f"labellings of different lengths: {t.size} true, {p.size} predicted")
    n = int(t.size)
    if n == 0:
        return 1.0
    sij = int((np.bincount(t * (int(p.max()) + 1) + p) ** 2).sum())
    sa, sb = int((np.bincount(t) ** 2).sum()), int((np.bincount(p) ** 2).sum())
    fp, fn = sb - sij, sa - sij
    return _ari(n * n - fp - fn - sij, fp, fn, sij - n)


class OnlineARI:
    """Adjusted Rand index of a growing labelling, updated one sample at a time."""

    def __init__(self) -> None:
        self.n = 0
        self._nij: Counter = Counter()
        self._a: Counter = Counter()
        self._b: Counter = Counter()
        self._sij = 0  # sum n_ij^2
        self._sa = 0  # sum a_i^2
        self._sb = 0  # sum b_j^2

    def add(self, true: Hashable, pred: Hashable) -> None:
        """Count one sample with true label ``true`` and predicted label ``pred``."""
        c = self._nij[(true, pred)]
        self._nij[(true, pred)] = c + 1
        self._sij += 2 * c + 1
        c = self._a[true]
        self._a[true] = c + 1
        self._sa += 2 * c + 1
        c = self._b[pred]
        self._b[pred] = c + 1
        self._sb += 2 * c + 1
        self.n += 1

    def remove(self, true: Hashable, pred: Hashable) -> None:
        """Forget one sample previously added with these labels."""
        c = self._nij[(true, pred)]
        if c <= 0:
            raise KeyError(f"no sample with true label {true!r} and predicted label {pred!r}")
        self._dec(self._nij, (true, pred))
        self._sij -= 2 * c - 1
        c = self._a[true]
        self._dec(self._a, true)
        self._sa -= 2 * c - 1
        c = self._b[pred]
        self._dec(self._b, pred)
        self._sb -= 2 * c - 1
        self.n -= 1

    @staticmethod
    def _dec(counter: Counter, key: Hashable) -> None:
        if counter[key] == 1:
            del counter[key]
        else:
            counter[key] -= 1

    def pair_confusion(self) -> tuple[int, int, int, int]:
        """(tn, fp, fn, tp) as :func:`sklearn.metrics.cluster.pair_confusion_matrix` gives them."""
        n = self.n
        tp = self._sij - n
        fp = self._sb - self._sij  # same predicted, different true ("C[0, 1]")
        fn = self._sa - self._sij
        tn = n * n - fp - fn - self._sij
        return tn, fp, fn, tp

    @property
    def value(self) -> float:
        """The ARI of the samples so far (1.0 with fewer than two samples, as sklearn)."""
        return _ari(*self.pair_confusion())

    def to_state(self) -> dict[str, Any]:
        return {"pairs": [[_key(t), _key(p), c] for (t, p), c in self._nij.items()]}

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> OnlineARI:
        a = cls()
        for t, p, c in s["pairs"]:
            for _ in range(int(c)):
                a.add(t, p)
        return a


def _key(v: Hashable) -> Any:
    return v if isinstance(v, (str, int, float, bool)) or v is None else str(v)


def _ratio(num: int, den: int) -> float:
    return num / den if den else float("nan")


class RecognitionMonitor:
    """Running open-set metrics over a stream of decisions.

    Feed :meth:`update` once per decision; it returns the metrics so far:

    - ``known_accuracy``: truly known samples the gate called known / truly known;
    - ``novel_accuracy``: truly novel samples called novel / truly novel;
    - ``overall_accuracy``: correct gate decisions / all samples;
    - ``recognition_rate``: truly known samples called known *and* given their
      class / truly known samples (the paper's Table II);
    - ``classifier_accuracy``: correct classes / truly known samples the gate accepted;
    - ``ari``: ARI over every sample routed to the clusterer (true label = object
      label, so known objects the gate let through count too), samples removed as
      outliers excluded (they are "removed from the framework");
    - ``ari_truly_novel``: the same over truly novel routed samples only.

    :meth:`remove_outliers` takes removed samples out of both ARIs.

    >>> m = RecognitionMonitor()
    >>> _ = m.update(truth_known=True, known=True, true_label="cup", label="cup")
    >>> r = m.update(truth_known=False, known=True, true_label="box", label="cup")
    >>> r["known_accuracy"], r["novel_accuracy"], r["recognition_rate"]
    (1.0, 0.0, 1.0)
    """

    def __init__(self) -> None:
        self.n = 0
        self.n_known_truth = 0
        self.n_known_ok = 0
        self.n_novel_truth = 0
        self.n_novel_ok = 0
        self.n_recognised = 0
        self.n_accepted_known = 0
        self.n_routed = 0
        self.n_removed = 0
        self.ari_routed = OnlineARI()
        self.ari_novel = OnlineARI()
        self._routed: dict[int, tuple[str, str, bool]] = {}

    def update(self, *, truth_known: bool, known: bool, true_label: str, label: str,
               index: int | None = None) -> dict[str, Any]:
        """Count one decision; ``label`` is a class or a cluster name; returns :meth:`metrics`."""
        self.n += 1
        if truth_known:
            self.n_known_truth += 1
            if known:
                self.n_known_ok += 1
                self.n_accepted_known += 1
                if label == true_label:
                    self.n_recognised += 1
        else:
            self.n_novel_truth += 1
            if not known:
                self.n_novel_ok += 1
        if not known:
            self.n_routed += 1
            self.ari_routed.add(true_label, label)
            if not truth_known:
                self.ari_novel.add(true_label, label)
            if index is not None:
                self._routed[index] = (true_label, label, truth_known)
        return self.metrics()

    def is_routed(self, index: int) -> bool:
        """Whether sample ``index`` was counted as routed to the clusterer (and not removed)."""
        return index in self._routed

    def remove_outliers(self, indices: list[int]) -> dict[str, Any]:
        """Take the routed samples ``indices`` (as given to :meth:`update`) out of the ARIs."""
        for i in indices:
            if i not in self._routed:
                raise KeyError(f"sample {i} was not routed to the clusterer")
            t, p, tk = self._routed.pop(i)
            self.ari_routed.remove(t, p)
            if not tk:
                self.ari_novel.remove(t, p)
            self.n_removed += 1
        return self.metrics()

    def metrics(self) -> dict[str, Any]:
        ok = self.n_known_ok + self.n_novel_ok
        return {
            "n": self.n,
            "known_accuracy": _ratio(self.n_known_ok, self.n_known_truth),
            "novel_accuracy": _ratio(self.n_novel_ok, self.n_novel_truth),
            "overall_accuracy": _ratio(ok, self.n),
            "recognition_rate": _ratio(self.n_recognised, self.n_known_truth),
            "classifier_accuracy": _ratio(self.n_recognised, self.n_accepted_known),
            "ari": self.ari_routed.value if self.ari_routed.n else float("nan"),
            "ari_truly_novel": self.ari_novel.value if self.ari_novel.n else float("nan"),
            "n_routed": self.n_routed,
            "n_removed": self.n_removed,
        }

    def to_state(self) -> dict[str, Any]:
        return {
            "counts": [self.n, self.n_known_truth, self.n_known_ok, self.n_novel_truth,
                       self.n_novel_ok, self.n_recognised, self.n_accepted_known, self.n_routed,
                       self.n_removed],
            "ari_routed": self.ari_routed.to_state(),
            "ari_novel": self.ari_novel.to_state(),
            "routed": [[i, t, p, tk] for i, (t, p, tk) in self._routed.items()],
        }

    @classmethod
    def from_state(cls, s: dict[str, Any]) -> RecognitionMonitor:
        m = cls()
        (m.n, m.n_known_truth, m.n_known_ok, m.n_novel_truth, m.n_novel_ok, m.n_recognised,
         m.n_accepted_known, m.n_routed, m.n_removed) = (int(v) for v in s["counts"])
        m.ari_routed = OnlineARI.from_state(s["ari_routed"])
        m.ari_novel = OnlineARI.from_state(s["ari_novel"])
        m._routed = {int(i): (t, p, bool(tk)) for i, t, p, tk in s["routed"]}
        return m
