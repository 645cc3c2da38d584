"""The open-set recognition methods by name: one place that says which model a ``method`` is.

Every method is a plain model with the same verbs (``fit``, ``predict_one``, ``learn_one``,
``promote``, ``finish``, ``to_state`` / ``from_state``); ``streamosr evaluate --method``, the
``open-set-recogniser`` pipeline step and the experiments build them here.

>>> sorted(METHODS)
['bayes', 'paper']
>>> type(make("paper", seed=3)).__name__
'OpenSetRecogniser'
>>> make("nope")
Traceback (most recent call last):
...
ValueError: method 'nope': expected one of bayes, paper; got 'nope'
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

__all__ = ["METHODS", "from_state", "make", "method_class"]

#: method name -> "module:class" of its model (imported on first use)
METHODS: dict[str, str] = {
    "bayes": "streamosr_haptics.operators.recogniser.hierarchical:BayesOpenSet",
    "paper": "streamosr_haptics.operators.recogniser.open_set:OpenSetRecogniser",
}


def method_class(method: str) -> Any:
    """The model class of ``method``; ``ValueError`` names the methods there are."""
    where = METHODS.get(method)
    if where is None:
        raise ValueError(f"method {method!r}: expected one of {', '.join(sorted(METHODS))}; "
                         f"got {method!r}")
    module, name = where.split(":")
    return getattr(import_module(module), name)


def make(method: str, *, seed: int = 0, settings: dict[str, Any] | None = None) -> Any:
    """A new, unfitted model of ``method`` seeded with ``seed``; ``settings`` are its keyword
    arguments (the paper's: ``gate_settings``, ``clusterer_settings``, ``log_columns``)."""
    return method_class(method)(seed=seed, **(settings or {}))


def from_state(method: str, state: dict[str, Any]) -> Any:
    """The model of ``method`` that ``to_state()`` saved."""
    return method_class(method).from_state(state)
