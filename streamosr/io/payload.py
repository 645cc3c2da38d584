"""Turn payloads into JSON-able values for generic sinks.

A payload is converted by its ``to_json()`` method if it has one, else as a
dataclass, dict, list, numpy array or scalar.

>>> import numpy as np
>>> to_jsonable({"a": np.arange(2), "b": np.float32(0.5)})
{'a': [0, 1], 'b': 0.5}
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

__all__ = ["to_jsonable"]


_PLAIN = (str, int, bool, type(None))


def to_jsonable(obj: Any) -> Any:
    """``obj`` as JSON-able values; non-finite floats become ``None``.

    Plain values (exact ``str``, ``int``, ``bool``, ``None``, finite ``float``) and lists of
    them are taken as they are, before any other test: a live worker's metrics are mostly
    histogram counts, and the generic tests cost it a millisecond per robot per second.

    >>> to_jsonable([1, 2, float("nan"), (3, "x")])
    [1, 2, None, [3, 'x']]
    """
    t = type(obj)
    if t in _PLAIN:
        return obj
    if t is float:
        return obj if math.isfinite(obj) else None
    if t is list and all(type(v) is int for v in obj):
        return list(obj)
    if t is dict:  # before the generic tests (a live worker converts one per running estimate)
        return {k if type(k) is str else str(k): to_jsonable(v) for k, v in obj.items()}
    if hasattr(obj, "to_json") and callable(obj.to_json):
        return to_jsonable(obj.to_json())
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if obj is None or isinstance(obj, (str, int, float, bool)):
        return obj
    if isinstance(obj, bytes):
        return {"bytes": len(obj)}
    return repr(obj)
