"""Declarative settings: one constraint table, one message format, one engine.

Every configurable class (operators, estimators, baselines, the recogniser's
parts) lists its settings as :class:`Param` objects in a ``params`` table and
derives from :class:`Configurable`; they are checked when the object is built,
before anything is computed from them. The table is the only place a default
is written.

>>> p = Param(float, 0.4, interval=(0.0, 1.0), doc="centre weight")
>>> p.check("alpha", 0.5)
0.5
>>> p.check("alpha", 2)
Traceback (most recent call last):
...
streamosr.errors.ConfigError: setting 'alpha' must be a float in [0.0, 1.0]; got 2 (int)
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

from streamosr.errors import ConfigError

__all__ = ["Configurable", "Param", "REQUIRED"]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()

_TYPE_NAMES = {
    float: "a float",
    int: "an integer",
    bool: "a boolean",
    str: "a string",
    list: "a list",
    dict: "a table",
}


@dataclass(frozen=True)
class Param:
    """One setting: its type, default, constraint and documentation.

    ``kind`` is ``float``, ``int``, ``bool``, ``str``, ``list`` or ``dict``; ints are
    accepted for floats, and numpy's numbers for both (stored as Python numbers).
    ``interval`` is a closed ``(lo, hi)`` (``None`` for no bound; ``open_low`` /
    ``open_high`` exclude an end), ``choices`` a set
    of allowed values, ``items`` the element kind of a list, ``check_fn`` a callable
    returning an error text or ``None``. ``nullable`` allows ``None`` (TOML has no
    null: a setting left out keeps its default). ``path`` marks a file or folder path
    (a string or a list of them): written in a spec file, a relative one is relative to
    the spec (:class:`~streamosr.pipeline.Pipeline`).
    """

    kind: type
    default: Any = REQUIRED
    doc: str = ""
    interval: tuple[float | None, float | None] | None = None
    open_low: bool = False
    open_high: bool = False
    choices: Sequence[Any] | None = None
    items: type | None = None
    nullable: bool = False
    check_fn: Callable[[Any], str | None] | None = field(default=None, compare=False)
    path: bool = False

    def expected(self) -> str:
        base = _TYPE_NAMES.get(self.kind, self.kind.__name__)
        if self.kind is list and self.items is not None:
            base = f"a list of {_TYPE_NAMES.get(self.items, self.items.__name__)[2:]}s".replace(
                "an ", ""
            )
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.interval is not None:
            lo, hi = self.interval
            left = "(" if self.open_low else "["
            right = ")" if self.open_high else "]"
            if lo is not None and hi is not None:
                base += f" in {left}{lo}, {hi}{right}"
            elif lo is not None:
                base += f" > {lo}" if self.open_low else f" >= {lo}"
            elif hi is not None:
                base += f" < {hi}" if self.open_high else f" <= {hi}"
        if self.nullable:
            base += " or null"
        return base

    def _coerce(self, value: Any, kind: type) -> Any:
        if kind is float:
            if type(value) not in (float, int) and (isinstance(value, bool)
                                                    or not isinstance(value, numbers.Real)):
                raise TypeError
            value = float(value)
            if math.isnan(value):
                raise TypeError
            return value
        if kind is int:
            if type(value) is not int and (isinstance(value, bool)
                                           or not isinstance(value, numbers.Integral)):
                if isinstance(value, float) and value.is_integer():
                    return int(value)
                raise TypeError
            return int(value)
        if kind is bool:
            if not isinstance(value, bool):
                raise TypeError
            return value
        if kind is str:
            if not isinstance(value, str):
                raise TypeError
            return value
        if kind is list:
            if isinstance(value, tuple):
                value = list(value)
            if not isinstance(value, list):
                raise TypeError
            if self.items is not None:
                value = [self._coerce(v, self.items) for v in value]
            return value
        if kind is dict:
            if not isinstance(value, dict):
                raise TypeError
            return dict(value)
        if not isinstance(value, kind):
            raise TypeError
        return value

    def check(self, name: str, value: Any) -> Any:
        """Return the validated (coerced) value or raise :class:`ConfigError`."""
        if value is None and self.nullable:
            return None
        try:
            value2 = self._coerce(value, self.kind)
        except TypeError:
            raise ConfigError(name, self.expected(), value) from None
        if self.choices is not None and value2 not in self.choices:
            raise ConfigError(name, self.expected(), value)
        if self.interval is not None:
            lo, hi = self.interval
            if lo is not None and (value2 < lo or (self.open_low and value2 == lo)):
                raise ConfigError(name, self.expected(), value)
            if hi is not None and (value2 > hi or (self.open_high and value2 == hi)):
                raise ConfigError(name, self.expected(), value)
        if self.check_fn is not None:
            problem = self.check_fn(value2)
            if problem:
                raise ConfigError(name, problem, value)
        return value2


class Configurable:
    """Keyword-only construction from a :class:`Param` table (river's / scikit-learn's
    "configuration is the constructor", with one declarative constraint table).

    ``__init__(**settings)`` rejects unknown settings, asks for required ones, checks
    and coerces each given value with its :class:`Param`, copies list/dict defaults,
    stores every setting under its own name, then calls :meth:`validate`
    (cross-setting checks only, no state) and :meth:`setup` (the runtime state).
    ``owner_in_errors`` names the class in the :class:`ConfigError` (plain algorithm
    classes); operators leave it off, their step name is added by the pipeline.

    >>> class Smoother(Configurable):
    ...     params = {"alpha": Param(float, 0.5, interval=(0.0, 1.0)),
    ...               "window": Param(int, 4, interval=(1, None))}
    ...     def setup(self):
    ...         self.buffer_ = [0.0] * self.window
    >>> Smoother(window=2)
    Smoother(alpha=0.5, window=2)
    >>> Smoother(window=2).buffer_, Smoother().get_params()
    ([0.0, 0.0], {'alpha': 0.5, 'window': 4})
    >>> Smoother(widow=2)
    Traceback (most recent call last):
    ...
    streamosr.errors.ConfigError: step 'Smoother': setting 'widow' must be one of the known settings (alpha, window); got 2 (int)
    """

    params: ClassVar[dict[str, Param]] = {}
    #: name the class in configuration errors (``step 'KMeansClusterer': setting ...``)
    owner_in_errors: ClassVar[bool] = True

    def __init__(self, **settings: Any):
        try:
            self._configure(settings)
            self.validate()
        except ConfigError as exc:
            if self.owner_in_errors and exc.step is None:
                raise exc.in_step(type(self).__name__) from None
            raise
        self.setup()

    def _configure(self, settings: dict[str, Any]) -> None:
        params = self.params
        unknown = sorted(set(settings) - set(params))
        if unknown:
            known = ", ".join(sorted(params)) or "none"
            raise ConfigError(unknown[0], f"one of the known settings ({known})", settings[unknown[0]])
        for key, param in params.items():
            if key in settings:
                value = param.check(key, settings[key])
            elif param.default is REQUIRED:
                raise ConfigError(key, f"given ({param.expected()})", None)
            else:
                value = param.default
                if isinstance(value, (list, dict)):
                    value = type(value)(value)
            setattr(self, key, value)

    def validate(self) -> None:
        """Cross-setting checks only (no state): raise :class:`ConfigError`. Default: nothing."""

    def setup(self) -> None:
        """Allocate the runtime state from the validated settings (called once, after
        :meth:`validate`). Default: nothing."""

    def check_setting(self, name: str, value: Any) -> Any:
        """``value`` checked against setting ``name``'s :class:`Param` (for a setter that
        changes one setting after construction), with this class's error format.

        >>> class Rate(Configurable):
        ...     params = {"rate": Param(float, 0.5, interval=(0.0, 1.0))}
        >>> Rate().check_setting("rate", 1)
        1.0
        >>> Rate().check_setting("rate", 2)
        Traceback (most recent call last):
        ...
        streamosr.errors.ConfigError: step 'Rate': setting 'rate' must be a float in [0.0, 1.0]; got 2 (int)
        """
        try:
            return self.params[name].check(name, value)
        except ConfigError as exc:
            raise (exc.in_step(type(self).__name__) if self.owner_in_errors else exc) from None

    def get_params(self) -> dict[str, Any]:
        """The settings as given (after validation), by name."""
        return {k: getattr(self, k) for k in self.params}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={getattr(self, k)!r}" for k in self.params)
        return f"{type(self).__name__}({args})"
