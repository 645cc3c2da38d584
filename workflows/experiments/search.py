"""Search spaces and the two tuners (grid, optuna TPE) at a given budget.

A *space* maps each hyperparameter to an axis:

* ``("float", lo, hi, log)`` / ``("int", lo, hi, log)``: a range (an optional
  fifth element, a weight < 1, makes the grid give that axis fewer values);
* ``("cat", (v1, v2, ...))``: choices (a grid of fewer takes them evenly spread);
* ``("fixed", v)``: not tuned.

:func:`grid` spreads at most ``budget`` configurations over a space: axes get
values in turn (the axis with the fewest values per weight first, ties in space order) while the
product of the counts stays within the budget; a range's values are evenly
spaced (log-spaced when ``log``) from ``lo`` to ``hi`` (one value: the middle),
rounded to 3 significant digits. :func:`search` evaluates a grid, or ``budget``
trials of optuna's TPE sampler (seeded, ``n_startup_trials`` random ones first),
and returns the best configuration by validation score (ties: the first
evaluated). Trials run one after the other, so the same seed gives the same
trials; the first ``b`` trials of a TPE search of budget ``B >= b`` are those of
the search of budget ``b`` (:func:`best_of_first`).

>>> space = {"alpha": ("float", 0.0, 1.0, False), "beta": ("float", 1.0, 4.0, False)}
>>> [(c["alpha"], c["beta"]) for c in grid(space, 6)]
[(0.0, 1.0), (0.0, 4.0), (0.5, 1.0), (0.5, 4.0), (1.0, 1.0), (1.0, 4.0)]
>>> len(grid(space, 12)), len(grid(space, 50))
(12, 49)
>>> best, score, hist = search(space, 8, lambda c: -abs(c["alpha"] - 0.3), tuner="tpe", seed=1)
>>> len(hist), score == max(s for _, s in hist)
(8, True)
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["BUDGET", "BUDGETS", "QUICK_BUDGETS", "TUNERS", "best_of_first", "grid", "search"]

TUNERS = ("grid", "tpe")
#: the tuner of the tables, measured the better at the default budget (docs/BASELINES.md)
DEFAULT_TUNER = "grid"
#: configurations each method may try per tuning (the same for every method)
BUDGET = 12
#: the budgets ``experiment tuning`` compares (full run / --quick)
BUDGETS = (6, 12, 25, 50)
QUICK_BUDGETS = (6, 12)
#: random trials before TPE models the scores
N_STARTUP = 5

Space = dict[str, tuple]


def _round(v: float) -> float:
    return float(f"{v:.3g}")


def _values(axis: tuple, n: int) -> list[Any]:
    kind = axis[0]
    if kind == "fixed":
        return [axis[1]]
    if kind == "cat":
        idx = np.unique(np.round(np.linspace(0, len(axis[1]) - 1, n)).astype(int))
        return [axis[1][i] for i in idx]
    lo, hi, log = axis[1], axis[2], axis[3]
    if n == 1:
        vals = [math.sqrt(lo * hi) if log else (lo + hi) / 2]
    elif log:
        vals = list(np.geomspace(lo, hi, n))
    else:
        vals = list(np.linspace(lo, hi, n))
    if kind == "int":
        return sorted({int(round(v)) for v in vals})
    return [_round(v) for v in vals]


def _size(axis: tuple) -> float:
    if axis[0] == "fixed":
        return 1
    if axis[0] == "cat":
        return len(axis[1])
    if axis[0] == "int":
        return axis[2] - axis[1] + 1
    return math.inf


def _weight(axis: tuple) -> float:
    return float(axis[4]) if axis[0] in ("float", "int") and len(axis) > 4 else 1.0


def grid(space: Space, budget: int) -> list[dict[str, Any]]:
    """At most ``budget`` configurations spread over ``space`` (see module docstring)."""
    names = list(space)
    counts = {k: 1 for k in names}
    while True:
        open_ = [k for k in names if counts[k] < _size(space[k])]
        grown = False
        for k in sorted(open_, key=lambda k: (counts[k] / _weight(space[k]), names.index(k))):
            trial = math.prod(counts[j] + (j == k) for j in names)
            if trial <= budget:
                counts[k] += 1
                grown = True
                break
        if not grown:
            break
    axes = [_values(space[k], counts[k]) for k in names]
    return [dict(zip(names, vals)) for vals in itertools.product(*axes)]


def _suggest(trial: Any, name: str, axis: tuple) -> Any:
    kind = axis[0]
    if kind == "fixed":
        return axis[1]
    if kind == "cat":
        choices = list(axis[1])
        i = trial.suggest_categorical(name, list(range(len(choices))))
        return choices[i]
    if kind == "int":
        return trial.suggest_int(name, axis[1], axis[2], log=axis[3])
    return _round(trial.suggest_float(name, axis[1], axis[2], log=axis[3]))


def search(space: Space, budget: int, evaluate: Callable[[dict[str, Any]], float], *,
           tuner: str = "grid", seed: int = 0
           ) -> tuple[dict[str, Any], float, list[tuple[dict[str, Any], float]]]:
    """Best ``(config, score, history)`` of ``budget`` evaluations by ``tuner``.

    A score that is NaN counts as the worst. ``history`` lists every evaluated
    ``(config, score)`` in order.
    """
    if tuner not in TUNERS:
        raise ValueError(f"tuner must be one of {TUNERS}; got {tuner!r}")
    if budget < 1:
        raise ValueError(f"budget must be >= 1; got {budget}")
    hist: list[tuple[dict[str, Any], float]] = []
    if tuner == "grid":
        for cfg in grid(space, budget):
            hist.append((cfg, float(evaluate(cfg))))
    else:
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        sampler = optuna.samplers.TPESampler(seed=seed % 2**32, n_startup_trials=N_STARTUP)
        study = optuna.create_study(direction="maximize", sampler=sampler)
        for _ in range(budget):
            trial = study.ask()
            cfg = {k: _suggest(trial, k, ax) for k, ax in space.items()}
            score = float(evaluate(cfg))
            hist.append((cfg, score))
            study.tell(trial, score if np.isfinite(score) else -1e9)
    cfg, score = best_of_first(hist, len(hist))
    return cfg, score, hist


def best_of_first(hist: list[tuple[dict[str, Any], float]], b: int) -> tuple[dict[str, Any], float]:
    """The best of the first ``b`` evaluations (ties: the earliest; NaN the worst)."""
    scores = [s if np.isfinite(s) else -np.inf for _, s in hist[:b]]
    i = int(np.argmax(scores))
    return hist[i][0], hist[i][1]
