"""Text for a command's JSON-like result: what ``streamosr bench`` prints without ``--json``.

Scalars become ``key value`` lines, nested dicts indented sections, and lists of dicts (a
benchmark's steps) and dicts of dicts (a breakdown by stage) tables with one column per item
and one row per field, so that a ramp of five steps stays readable in a terminal. Fields nested
deeper than a table can show are left to ``--json`` and the table says which.

>>> print(render({"robots_sustained": 20, "p99_ms": 4.04321, "note": None,
...               "ramp": [{"robots": 5, "p99_ms": 1.5, "ok": True, "machine": {"steal_pct": 0.3}},
...                        {"robots": 10, "p99_ms": 12.25, "ok": False, "machine": {"steal_pct": 8.0}}]}))
robots_sustained  20
p99_ms            4.043
note              -
ramp:
  robots             5    10
  p99_ms             1.5  12.25
  ok                 yes  no
  machine.steal_pct  0.3  8
"""

from __future__ import annotations

from typing import Any

__all__ = ["render"]

_SCALARS = (str, int, float, bool, type(None))


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:,.4g}"
    if isinstance(v, list) and all(isinstance(x, _SCALARS) for x in v):
        return ", ".join(_fmt(x) for x in v) or "[]"
    return str(v)


def _scalar(v: Any) -> bool:
    return isinstance(v, _SCALARS) or (isinstance(v, list) and all(isinstance(x, _SCALARS) for x in v))


def _flat(item: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """An item's scalar fields, its nested dicts' scalars as ``outer.inner``; the fields left out."""
    out: dict[str, Any] = {}
    left: list[str] = []
    for k, v in item.items():
        if _scalar(v):
            out[k] = v
        elif isinstance(v, dict) and v and all(_scalar(x) for x in v.values()):
            out.update({f"{k}.{kk}": vv for kk, vv in v.items()})
        else:
            left.append(k)
    return out, left


def _table(headers: list[str] | None, items: list[dict[str, Any]], pad: str) -> list[str]:
    flats = [_flat(it) for it in items]
    fields: list[str] = []
    left: list[str] = []
    for f, lo in flats:
        fields += [k for k in f if k not in fields]
        left += [k for k in lo if k not in left]
    rows = ([[""] + headers] if headers else []) + [[k] + [_fmt(f.get(k)) if k in f else "" for f, _ in flats]
                                                   for k in fields]
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))] if rows else []
    out = [pad + "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    if left:
        out.append(f"{pad}(not shown: {', '.join(left)}; see --json)")
    return out


def _lines(d: dict[str, Any], pad: str) -> list[str]:
    out: list[str] = []
    width = max((len(k) for k, v in d.items() if _scalar(v)), default=0)
    for k, v in d.items():
        if _scalar(v):
            out.append(f"{pad}{k.ljust(width)}  {_fmt(v)}".rstrip())
        elif isinstance(v, list) and all(isinstance(x, dict) for x in v):
            out.append(f"{pad}{k}:" + ("" if v else " none"))
            if v:
                out += _table(None, v, pad + "  ")
        elif isinstance(v, dict) and v and all(isinstance(x, dict) and all(_scalar(y) for y in x.values())
                                               for x in v.values()):
            out.append(f"{pad}{k}:")
            out += _table(list(v), list(v.values()), pad + "  ")
        elif isinstance(v, dict):
            out.append(f"{pad}{k}:" + ("" if v else " none"))
            out += _lines(v, pad + "  ")
        else:
            out.append(f"{pad}{k}  {v}")
    return out


def render(result: dict[str, Any]) -> str:
    """``result`` as aligned text (see the module documentation).

    >>> print(render({"latency_breakdown": {"queue": {"p50_ms": 0.1, "p99_ms": 2.0},
    ...                                     "compute": {"p50_ms": 0.5, "p99_ms": 1.25}}}))
    latency_breakdown:
              queue  compute
      p50_ms  0.1    0.5
      p99_ms  2      1.25
    """
    return "\n".join(_lines(result, ""))
