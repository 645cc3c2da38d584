"""Save and load operator state without pickle.

State is a tree of dicts, lists, strings, numbers, booleans, ``None`` and numpy
arrays. Version 2 (what :func:`dumps_state` writes): a magic line, the length of
a JSON document (the tree, and per array its dtype, shape and offset), the document,
then every array's bytes one after another: one read and one ``json.loads`` (a live
pipeline's state holds hundreds of small arrays, which as npz members cost a zip
entry each to write and to read: 0.1-0.3 s per robot to load on a busy machine).
Version 1 (still read): arrays as npz members (``allow_pickle=False``), the rest
as one JSON document inside the same npz; written for structured dtypes.

>>> import numpy as np, tempfile, os
>>> path = os.path.join(tempfile.mkdtemp(), "s.npz")
>>> save_state(path, {"a": np.arange(3), "b": [1, {"c": "x"}]})
>>> out = load_state(path)
>>> out["a"].tolist(), out["b"]
([0, 1, 2], [1, {'c': 'x'}])
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from streamosr.errors import DataError
from streamosr.io.file_kind import KIND_NAMES, describe_head, sniff_bytes

__all__ = ["dumps_state", "loads_state", "load_state", "save_state"]

_ARRAY_KEY = "__ndarray__"
_VERSION = 1  # npz
_VERSION_RAW = 2  # magic, JSON, then the arrays' bytes
_MAGIC = b"STREAMOSR-STATE 2\n"
_ALIGN = 16


def _split(obj: Any, arrays: dict[str, np.ndarray], where: str) -> Any:
    if isinstance(obj, np.ndarray):
        if obj.dtype == object:
            raise TypeError(f"state at {where}: object arrays cannot be saved without pickle")
        key = f"a{len(arrays)}"
        arrays[key] = obj
        return {_ARRAY_KEY: key}
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise TypeError(f"state at {where}: keys must be strings, got {k!r}")
            out[k] = _split(v, arrays, f"{where}.{k}")
        return out
    if isinstance(obj, (list, tuple)):
        return [_split(v, arrays, f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if obj is None or isinstance(obj, (str, int, float, bool)):
        return obj
    raise TypeError(f"state at {where}: {type(obj).__name__} is not JSON/npz serialisable")


def _join(obj: Any, arrays: Any) -> Any:
    if isinstance(obj, dict):
        if set(obj) == {_ARRAY_KEY}:
            return arrays[obj[_ARRAY_KEY]]
        return {k: _join(v, arrays) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_join(v, arrays) for v in obj]
    return obj


def dumps_state(state: Any) -> bytes:
    """Serialise ``state`` to bytes (version 2; npz, version 1, for structured dtypes).

    >>> out = loads_state(dumps_state({"x": np.ones((2, 3), "<f4"), "s": np.array(["ab", "c"]), "n": 3}))
    >>> out["x"].dtype.str, out["x"].shape, out["x"].flags.writeable, out["s"].tolist(), out["n"]
    ('<f4', (2, 3), True, ['ab', 'c'], 3)
    """
    arrays: dict[str, np.ndarray] = {}
    tree = _split(state, arrays, "state")
    if any(a.dtype.fields is not None or a.dtype.hasobject for a in arrays.values()):
        doc = json.dumps({"version": _VERSION, "tree": tree}, allow_nan=True)
        buf = io.BytesIO()
        np.savez_compressed(buf, __json__=np.frombuffer(doc.encode(), dtype=np.uint8), **arrays)
        return buf.getvalue()
    index: dict[str, list[Any]] = {}
    parts: list[bytes] = []
    off = 0
    for key, a in arrays.items():
        b = np.ascontiguousarray(a).tobytes()
        index[key] = [a.dtype.str, list(a.shape), off]
        pad = -len(b) % _ALIGN
        parts.append(b + b"\0" * pad if pad else b)
        off += len(b) + pad
    doc = json.dumps({"version": _VERSION_RAW, "tree": tree, "arrays": index}, allow_nan=True).encode()
    return b"".join([_MAGIC, len(doc).to_bytes(8, "little"), doc, *parts])


def _loads_raw(data: bytes, name: str) -> Any:
    n = int.from_bytes(data[len(_MAGIC):len(_MAGIC) + 8], "little")
    start = len(_MAGIC) + 8
    doc = json.loads(data[start:start + n])
    blob = memoryview(data)[start + n:]
    arrays = {}
    for key, (dtype, shape, off) in doc["arrays"].items():
        dt = np.dtype(dtype)
        count = int(np.prod(shape, dtype=np.int64)) if shape else 1
        if off + count * dt.itemsize > len(blob):
            raise ValueError(f"array {key} runs past the end of the file")
        arrays[key] = np.frombuffer(blob, dt, count, off).reshape(shape).copy()  # writable, its own
    return doc, arrays


def loads_state(data: bytes, *, name: str = "<bytes>") -> Any:
    """Inverse of :func:`dumps_state` (versions 1 and 2); ``name`` is used in error messages."""
    if not data.startswith((_MAGIC, b"PK\x03\x04")):  # neither kind (np.load would guess a pickle)
        head = bytes(data[:16])
        kind = KIND_NAMES.get(sniff_bytes(head), "")
        raise DataError(f"{name}: not a streamosr state file (expected one beginning {_MAGIC!r} or an .npz "
                        f"archive; it starts with {describe_head(head)}{', ' + kind if kind else ''})")
    try:
        if data.startswith(_MAGIC):
            doc, arrays = _loads_raw(data, name)
        else:
            with np.load(io.BytesIO(data), allow_pickle=False) as npz:
                doc = json.loads(bytes(npz["__json__"]).decode())
                arrays = {k: npz[k] for k in npz.files if k != "__json__"}
    except Exception as exc:
        raise DataError(f"{name}: not a streamosr state file ({type(exc).__name__}: {exc})") from None
    if doc.get("version") not in (_VERSION, _VERSION_RAW):
        raise DataError(f"{name}: state version {doc.get('version')!r}, expected {_VERSION_RAW} or {_VERSION}")
    return _join(doc["tree"], arrays)


def save_state(path: str | os.PathLike[str], state: Any) -> None:
    """Write ``state`` atomically to ``path`` (written aside, then renamed)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(dumps_state(state))
    os.replace(tmp, path)


def load_state(path: str | os.PathLike[str]) -> Any:
    """Read a state file written by :func:`save_state`."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise DataError(f"{path}: cannot read state file ({exc.strerror or exc})") from None
    return loads_state(data, name=str(path))
