"""Steady-state extraction: one feature row per exploration (paper section V.B).

For indentation and sliding the steady-state value of each running estimate is
its mean over the last ``window_s`` (2 s) of the trial; the restitution is used
as is (the tap estimator's final value). The three primitives of one exploration
(same session, object and repetition) are joined into one
:class:`~streamosr_haptics.operators.messages.FeatureRow`. A row is emitted when its third trial
ends; rows of explorations still incomplete at the end of the stream are emitted
by :meth:`SteadyState.flush`. Nothing is dropped: a missing, invalid or unconverged
primitive gives a row with ``valid=False`` and the reasons (``"indent: ..."``).

A session with only some primitives (slides only, say) gives rows with the properties it
has: at the end of the stream, a primitive its session never performed is not measured
(its properties NaN, the row valid), where one it performed for other explorations but
not this one flags the row (``"indent: no trial"``). Set ``primitives`` to the ones a
session has to get its rows as each exploration ends (a live worker).

A steady state is refused (with the reason) when:

- the trial was flagged invalid (by the decoder or its estimator);
- there is no estimate, or the running estimate spans less than ``window_s``
  (a trial shorter than its steady state);
- fewer than ``min_coverage`` of the window's samples carry an estimate;
- it is unconverged: the means of the window's two halves differ by more than
  ``max_drift`` of the mean, or the filter's own sd exceeds ``max_rel_sd`` of it;
- it is non-physical (stiffness <= 0, viscosity < 0, friction < 0).

>>> import numpy as np
>>> from streamosr_haptics.operators.messages import EstimateBatch, TrialEnd, TrialInfo
>>> ss = SteadyState()
>>> t = np.arange(3000, dtype=np.int64) * 1_000_000
>>> rows = []
>>> for prim, vals in [("tap", {"restitution": 0.5}), ("indent", {"stiffness": 800.0, "viscosity": 4.0}),
...                    ("slide", {"friction": 0.25})]:
...     info = TrialInfo(f"s/cup/{prim}/0", "s", "cup", prim, 0, 0)
...     ss.add(EstimateBatch(info, t, {k: np.full(3000, v) for k, v in vals.items()}))
...     rows += ss.end_trial(TrialEnd(info, int(t[-1]), 3000))
>>> r = rows[0]
>>> (r.stiffness, r.viscosity, r.restitution, r.friction, r.valid)
(800.0, 4.0, 0.5, 0.25, True)
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np

from streamosr.params import Configurable, Param
from streamosr_haptics.operators.messages import (
    PRIMITIVES,
    EstimateBatch,
    FeatureRow,
    TrialEnd,
    TrialInfo,
)

__all__ = ["OUTPUTS", "STEADY_PARAMS", "SteadyState"]

#: the properties each primitive measures
OUTPUTS: dict[str, tuple[str, ...]] = {
    "tap": ("restitution",),
    "indent": ("stiffness", "viscosity"),
    "slide": ("friction",),
}

STEADY_PARAMS: dict[str, Param] = {
    "window_s": Param(float, 2.0, interval=(0.0, None), open_low=True,
                      doc="steady state: mean of the last this many seconds (paper: 2 s)"),
    "min_coverage": Param(float, 0.9, interval=(0.0, 1.0),
                          doc="fraction of the window's samples that must carry an estimate"),
    "max_drift": Param(float, 0.1, interval=(0.0, None), open_low=True,
                       doc="unconverged when the window's half means differ by more than this fraction"),
    "max_rel_sd": Param(float, 0.25, interval=(0.0, None), open_low=True,
                        doc="unconverged when the filter's sd exceeds this fraction of the estimate"),
    "primitives": Param(list, list(PRIMITIVES), items=str,
                        check_fn=lambda v: None if v and set(v) <= set(PRIMITIVES) and len(set(v)) == len(v)
                        else "a non-empty list of distinct primitives out of tap, indent, slide",
                        doc="the primitives an exploration needs (a row lacking one is flagged)"),
}

_PHYSICAL = {"stiffness": (0.0, False), "viscosity": (0.0, True), "friction": (0.0, True)}


def _key(info: TrialInfo) -> tuple[str, str, int]:
    return info.exploration


class _Buffer:
    """The last ``window`` of one trial's running estimates."""

    __slots__ = ("chunks", "first_ns", "last_value", "last_var")

    def __init__(self) -> None:
        self.chunks: list[tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]] = []
        self.first_ns: int | None = None
        self.last_value: dict[str, float] = {}
        self.last_var: dict[str, float] = {}


class SteadyState(Configurable):
    """Joins the estimates of an exploration's trials into one feature row.

    Use :meth:`add` for every :class:`EstimateBatch`, :meth:`end_trial` for every
    (estimator-forwarded) :class:`TrialEnd`, and :meth:`flush` at the end.
    """

    params = STEADY_PARAMS
    owner_in_errors = False  # the operator shares the table: same messages

    def setup(self) -> None:
        self._window_ns = int(round(self.window_s * 1e9))
        self._buffers: dict[str, _Buffer] = {}
        self._pending: dict[tuple[str, str, int], dict[str, dict[str, Any]]] = {}
        self._performed: dict[str, set[str]] = {}  # session -> the primitives it performed
        self._counts: Counter = Counter()

    # -- input ------------------------------------------------------------------------
    def add(self, batch: EstimateBatch) -> None:
        """Keep the part of ``batch`` that can still fall in its trial's last window."""
        if not len(batch.t_ns):
            return
        buf = self._buffers.setdefault(batch.trial.trial_id, _Buffer())
        t = np.asarray(batch.t_ns, dtype=np.int64)
        vals = {k: np.asarray(v, dtype=np.float64) for k, v in batch.values.items()}
        var = {k: np.asarray(v, dtype=np.float64) for k, v in batch.variances.items()}
        if buf.first_ns is None and vals:
            fin = np.ones(len(t), dtype=bool)
            for v in vals.values():
                fin &= np.isfinite(v)
            if fin.any():
                buf.first_ns = int(t[np.argmax(fin)])
        for k, v in vals.items():
            last = float(v[-1])
            if math.isfinite(last):  # the usual case: the batch's last estimate (no numpy call)
                i = len(v) - 1
            else:
                idx = np.flatnonzero(np.isfinite(v))
                if not len(idx):
                    continue
                i = int(idx[-1])
                last = float(v[i])
            buf.last_value[k] = last
            buf.last_var[k] = float(var[k][i]) if k in var else math.nan
        buf.chunks.append((t, vals, var))
        cut = int(t[-1]) - self._window_ns
        while len(buf.chunks) > 1 and int(buf.chunks[0][0][-1]) < cut:
            buf.chunks.pop(0)

    def end_trial(self, end: TrialEnd) -> list[FeatureRow]:
        """Summarise the trial; returns the exploration's row once it is complete."""
        info = end.trial
        buf = self._buffers.pop(info.trial_id, None)
        if info.primitive not in OUTPUTS:
            self._counts["unknown_primitive"] += 1
            return []
        values, reasons = self._summarise(info.primitive, buf)
        if not end.valid:
            reasons = list(end.reasons or ("flagged invalid",)) + reasons
        part = {"values": values, "reasons": reasons, "truth": dict(end.truth) if end.truth else None,
                "end_ns": int(end.end_ns)}
        self._performed.setdefault(info.session, set()).add(info.primitive)
        parts = self._pending.setdefault(_key(info), {})
        if info.primitive in parts:
            self._counts["duplicate_trials"] += 1
        parts[info.primitive] = part
        self._counts["trials"] += 1
        if all(p in parts for p in self.primitives):
            del self._pending[_key(info)]
            return [self._row(_key(info), parts)]
        return []

    def flush(self) -> list[FeatureRow]:
        """Rows of the explorations still incomplete: flagged with what is missing of the
        primitives their session performed (the others were not measured)."""
        rows = [self._row(k, parts, [p for p in self.primitives
                                     if p in self._performed.get(k[0], ())])
                for k, parts in self._pending.items()]
        self._pending.clear()
        for tid in list(self._buffers):
            self._counts["trials_without_end"] += 1
            del self._buffers[tid]
        return rows

    # -- summaries --------------------------------------------------------------------
    def _summarise(self, primitive: str, buf: _Buffer | None) -> tuple[dict[str, float], list[str]]:
        names = OUTPUTS[primitive]
        values = dict.fromkeys(names, math.nan)
        if buf is None or not buf.chunks:
            return values, ["no estimates"]
        if primitive == "tap":
            for k in names:
                values[k] = buf.last_value.get(k, math.nan)
            return values, ([] if all(math.isfinite(v) for v in values.values()) else ["no restitution estimate"])
        t = np.concatenate([c[0] for c in buf.chunks])
        t_last = int(t[-1])
        inside = t >= t_last - self._window_ns
        reasons: list[str] = []
        if buf.first_ns is None:
            return values, ["no estimate"]
        span = (t_last - buf.first_ns) * 1e-9
        if span < self.window_s:
            reasons.append(f"only {span:.2f} s of running estimate (the steady state is the last {self.window_s:g} s)")
        for k in names:
            v = np.concatenate([c[1].get(k, np.full(len(c[0]), np.nan)) for c in buf.chunks])[inside]
            var = np.concatenate([c[2].get(k, np.full(len(c[0]), np.nan)) for c in buf.chunks])[inside]
            fin = np.isfinite(v)
            cover = float(fin.mean()) if len(v) else 0.0
            if not fin.any():
                reasons.append(f"no {k} estimate in the last {self.window_s:g} s")
                continue
            mean = float(v[fin].mean())
            values[k] = mean
            if cover < self.min_coverage:
                reasons.append(f"{k} estimated on {cover:.0%} of the last {self.window_s:g} s "
                               f"(need {self.min_coverage:.0%})")
            w = v[fin]
            half = len(w) // 2
            if half >= 1 and mean != 0.0:
                drift = abs(float(w[half:].mean()) - float(w[:half].mean())) / abs(mean)
                if drift > self.max_drift:
                    reasons.append(f"{k} unconverged: drifted {drift:.1%} over the window "
                                   f"(limit {self.max_drift:.0%})")
            vfin = var[fin & np.isfinite(var)] if len(var) else var
            if len(vfin) and mean != 0.0:
                rel = math.sqrt(max(float(vfin.mean()), 0.0)) / abs(mean)
                if rel > self.max_rel_sd:
                    reasons.append(f"{k} unconverged: sd {rel:.0%} of the estimate (limit {self.max_rel_sd:.0%})")
            lo, inclusive = _PHYSICAL.get(k, (None, True))
            if lo is not None and (mean < lo or (not inclusive and mean <= lo)):
                reasons.append(f"non-physical {k} {mean:.4g}")
        return values, reasons

    def _row(self, key: tuple[str, str, int], parts: dict[str, dict[str, Any]],
             required: list[str] | None = None) -> FeatureRow:
        session, obj, rep = key
        row = FeatureRow(session, obj, rep)
        reasons: list[str] = []
        truth: dict[str, float] = {}
        end_ns = 0
        for prim in self.primitives if required is None else required:
            part = parts.get(prim)
            if part is None:
                reasons.append(f"{prim}: no trial")
                continue
            for k, v in part["values"].items():
                setattr(row, k, v)
            reasons.extend(f"{prim}: {r}" for r in part["reasons"])
            end_ns = max(end_ns, part["end_ns"])
        for prim, part in parts.items():  # the primitive's own truth first, then any other trial's
            if part["truth"]:
                for k in OUTPUTS[prim]:
                    if k in part["truth"]:
                        truth[k] = float(part["truth"][k])
        for part in parts.values():
            for k, v in (part["truth"] or {}).items():
                truth.setdefault(k, float(v))
        row.truth = {k: truth[k] for k in ("stiffness", "viscosity", "restitution", "friction") if k in truth} or None
        row.valid = not reasons
        row.reason = "; ".join(reasons)
        row.t_ns = end_ns
        self._counts["rows"] += 1
        self._counts["invalid_rows"] += not row.valid
        return row

    # -- state ------------------------------------------------------------------------
    def to_state(self) -> dict[str, Any]:
        """Buffers and pending explorations as JSON values and arrays."""
        return {
            "buffers": {
                tid: {"chunks": [{"t": t, "values": v, "variances": var} for t, v, var in b.chunks],
                      "first_ns": b.first_ns, "last_value": dict(b.last_value), "last_var": dict(b.last_var)}
                for tid, b in self._buffers.items()
            },
            "pending": [{"key": list(k), "parts": parts} for k, parts in self._pending.items()],
            "performed": {s: sorted(p) for s, p in self._performed.items()},
            "counts": dict(self._counts),
        }

    @classmethod
    def from_state(cls, state: dict[str, Any], **settings: Any) -> SteadyState:
        """An extractor built from ``settings`` holding what :meth:`to_state` returned."""
        ss = cls(**settings)
        ss._buffers = {}
        for tid, b in state.get("buffers", {}).items():
            buf = _Buffer()
            buf.chunks = [(np.asarray(c["t"], dtype=np.int64), dict(c["values"]), dict(c["variances"]))
                          for c in b["chunks"]]
            buf.first_ns = None if b["first_ns"] is None else int(b["first_ns"])
            buf.last_value = {k: float(v) for k, v in b["last_value"].items()}
            buf.last_var = {k: float(v) for k, v in b["last_var"].items()}
            ss._buffers[tid] = buf
        ss._pending = {(str(p["key"][0]), str(p["key"][1]), int(p["key"][2])): p["parts"]
                       for p in state.get("pending", [])}
        ss._counts = Counter(state.get("counts", {}))
        ss._performed = {str(s): set(p) for s, p in state.get("performed", {}).items()}
        return ss

    def stats(self) -> dict[str, Any]:
        """Counters: trials, rows, invalid rows, duplicates, open explorations."""
        return {**{k: int(v) for k, v in self._counts.items()}, "pending_explorations": len(self._pending)}
