"""Per-trial offset and drift compensation of an estimated wrench: the ``wrench-offset`` operator.

Arms such as UR or Kinova give a wrench estimated from joint torques, whose offset is several
newtons and drifts during a trial. :func:`free_space_offset` estimates it from the trial's two
free-space windows, the samples before the first contact and after the release: the mean force of
each window at the window's mean time, and through these two points a line in time (the drift is
taken as linear over the trial); the operator subtracts that line from the normal and the
tangential force of every sample of the trial. A window is the trial's first (last) ``window_s`` seconds, cut where the normal
force leaves the window's first ``min_window_s`` by more than ``contact_jump`` N (a contact). A
trial with only one window long enough gets a constant offset; with none it is passed on as it
came (counted in ``stats()["uncompensated"]``). Two windows whose mean normal forces differ by more
than ``max_drift`` N cannot both be free space (a trial that ends in a steady contact): the first,
the approach, is used alone, as a constant offset.

The operator holds each trial's samples until its ``TrialEnd`` (the second window is at its end),
then emits them corrected, batch for batch, and the ``TrialEnd``. With ``enabled = false`` it
passes everything on unchanged: the estimators see exactly the decoder's output (the published
estimators on a measured wrench). ``streamosr estimate`` enables it when the profile says the
wrench is estimated (``force.estimated = true``; docs/TABLES.md).

>>> import numpy as np
>>> t = np.arange(1000, dtype=np.int64) * 1_000_000
>>> f = np.where((t > 300e6) & (t < 700e6), 10.0, 0.0) + 5.0 + t / 1e9  # offset 5 N drifting 1 N/s
>>> line = free_space_offset(t, f, window_s=0.2, min_window_s=0.02, contact_jump=1.0)
>>> [round(float(x), 3) + 0.0 for x in (f - line(t))[[0, 500, 999]]]
[0.0, 10.0, 0.0]
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np

from streamosr.errors import ConfigError
from streamosr.message import Message
from streamosr.operator import Emit, Operator, Param
from streamosr_haptics.operators.messages import TOPIC, SampleBatch, TrialEnd, TrialInfo

__all__ = ["WrenchOffsetOperator", "free_space_offset"]

_POS = (0.0, None)


def _window(t: np.ndarray, f: np.ndarray, window_s: float, min_window_s: float, jump: float) -> int:
    """How many leading samples are free space: within ``window_s`` of the first and within
    ``jump`` of the median of the first ``min_window_s``; 0 when fewer than that."""
    if not t.size:
        return 0
    span = np.abs(t - t[0]) / 1e9
    short = int(np.searchsorted(span, min_window_s, side="right"))
    if short < 2 or span[-1] < min_window_s:
        return 0
    base = float(np.median(f[:short]))
    limit = int(np.searchsorted(span, window_s, side="right"))
    away = np.flatnonzero(np.abs(f[:limit] - base) > jump)
    n = int(away[0]) if away.size else limit
    return n if n >= short else 0


def free_space_offset(t: np.ndarray, f: np.ndarray, *, window_s: float, min_window_s: float,
                      contact_jump: float, max_drift: float = np.inf, other: np.ndarray | None = None
                      ) -> Callable[[np.ndarray], np.ndarray] | None:
    """The offset line of one trial's force ``f`` at stamps ``t`` (ns) from its free-space windows
    (see the module's text), as a function of the stamps; ``other`` (the tangential force): the
    same windows, its own means. Two windows whose mean normal forces differ by more than
    ``max_drift`` cannot both be free space: the first alone is used. None when neither window is
    long enough."""
    t = np.asarray(t, np.int64)
    head = _window(t, f, window_s, min_window_s, contact_jump)
    tail = _window(t[::-1], f[::-1], window_s, min_window_s, contact_jump)
    if head + tail > t.size:  # no contact at all: one window, the whole trial
        head, tail = t.size, 0
    windows = [w for w, n in ((slice(0, head), head), (slice(t.size - tail, t.size), tail)) if n]
    if not windows:
        return None
    if len(windows) == 2 and abs(float(np.mean(f[windows[0]])) - float(np.mean(f[windows[1]]))) > max_drift:
        windows = windows[:1]  # the trial ends in contact (a steady force): the approach is free space
    series = f if other is None else other
    t0 = int(t[0])
    xs = np.array([float(np.mean(t[w] - t0)) for w in windows])
    ys = np.array([float(np.mean(series[w])) for w in windows])

    def line(stamps: np.ndarray) -> np.ndarray:
        x = (np.asarray(stamps, np.int64) - t0).astype(np.float64)
        if xs.size == 1 or xs[1] == xs[0]:
            return np.full(x.shape, ys[0])
        return ys[0] + (ys[1] - ys[0]) * (x - xs[0]) / (xs[1] - xs[0])

    return line


class WrenchOffsetOperator(Operator):
    """Subtract each trial's free-space offset and drift from its force (an estimated wrench)."""

    name = "wrench-offset"
    params = {
        "enabled": Param(bool, True, doc="compensate (false: pass everything on unchanged)"),
        "window_s": Param(float, 0.2, interval=_POS, open_low=True,
                          doc="the longest free-space window at each end of a trial (s)"),
        "min_window_s": Param(float, 0.02, interval=_POS, open_low=True,
                              doc="a shorter free-space window is not used (s)"),
        "contact_jump": Param(float, 1.0, interval=_POS, open_low=True,
                              doc="a window ends where the normal force leaves its start by more than this (N)"),
        "max_drift": Param(float, 2.0, interval=_POS, open_low=True,
                           doc="two windows further apart than this (N) are not both free space: the first "
                           "alone is used"),
    }

    def validate(self) -> None:
        if self.min_window_s > self.window_s:
            raise ConfigError("min_window_s", f"at most window_s ({self.window_s:g})", self.min_window_s)

    def setup(self) -> None:
        self._held: dict[str, list[SampleBatch]] = {}
        self._c: Counter = Counter()

    def process(self, msg: Message, emit: Emit) -> None:
        p = msg.payload
        if not self.enabled:
            emit(msg)
            return
        if isinstance(p, SampleBatch):
            self._held.setdefault(p.trial.trial_id, []).append(p)
            return
        if isinstance(p, TrialEnd):
            self._release(p.trial.trial_id, emit)
        emit(msg)

    def _release(self, trial_id: str, emit: Emit) -> None:
        batches = self._held.pop(trial_id, [])
        if not batches:
            return
        t = np.concatenate([b.t_ns for b in batches])
        fn = np.concatenate([b.force_n for b in batches])
        ft = np.concatenate([b.force_t for b in batches])
        kw = {"window_s": self.window_s, "min_window_s": self.min_window_s, "contact_jump": self.contact_jump,
              "max_drift": self.max_drift}
        ln = free_space_offset(t, fn, **kw)
        lt = free_space_offset(t, fn, other=ft, **kw)
        self._c["trials"] += 1
        if ln is None or lt is None:
            self._c["uncompensated"] += 1
        for b in batches:
            if ln is not None and lt is not None:
                b = dataclasses.replace(b, force_n=b.force_n - ln(b.t_ns), force_t=b.force_t - lt(b.t_ns))
            emit(Message(TOPIC["samples"], int(b.t_ns[-1]) if len(b) else b.trial.start_ns, b))

    def flush(self, emit: Emit) -> None:
        for tid in list(self._held):  # a trial without its end: passed on as it is held
            for b in self._held.pop(tid):
                emit(Message(TOPIC["samples"], int(b.t_ns[-1]) if len(b) else b.trial.start_ns, b))

    def snapshot(self) -> dict[str, Any]:
        out: dict[str, Any] = {"counts": dict(self._c), "trials": []}
        for batches in self._held.values():
            out["trials"].append({"trial": batches[0].trial.to_json(), "sizes": [len(b) for b in batches],
                                  "command": sorted((batches[0].command or {}).keys()),
                                  **{k: np.concatenate([getattr(b, k) for b in batches])
                                     for k in ("t_ns", "force_n", "force_t", "pos_n", "pos_t")},
                                  **{f"command_{c}": np.concatenate([b.command[c] for b in batches])
                                     for c in (batches[0].command or {})}})
        return out

    def restore(self, state: dict[str, Any]) -> None:
        if not state:
            return
        self.setup()
        self._c = Counter(state["counts"])
        for tr in state["trials"]:
            info = TrialInfo(**tr["trial"])
            edges = np.concatenate([[0], np.cumsum(tr["sizes"])]).astype(int)
            for a, b in zip(edges[:-1], edges[1:]):
                cmd = {c: np.asarray(tr[f"command_{c}"])[a:b] for c in tr["command"]} or None
                self._held.setdefault(info.trial_id, []).append(SampleBatch(
                    info, *(np.asarray(tr[k])[a:b] for k in ("t_ns", "force_n", "force_t", "pos_n", "pos_t")),
                    command=cmd))

    def stats(self) -> dict[str, Any]:
        return {"enabled": self.enabled, **dict(self._c), "held_trials": len(self._held)}

    @classmethod
    def contract_case(cls, tmp_path: Any) -> Any:
        """Two taps whose force has an offset drifting during the trial."""
        # deferred: contract suite only; a run loads neither streamosr.testing nor example inputs
        from streamosr.testing import Case
        from streamosr_haptics.operators.estimators.testsignals import tap_trial
        from streamosr_haptics.operators.example_inputs import trial_info, trial_messages

        msgs = []
        rng = np.random.default_rng(5)
        for rep in range(2):
            tr = tap_trial(rng, t0_ns=rep * 2_000_000_000)
            tr["force_n"] = tr["force_n"] + 3.0 + np.linspace(0.0, 1.0, tr["force_n"].size)
            msgs += trial_messages(tr, trial_info("tap", rep=rep, start_ns=int(tr["t_ns"][0])), batch=300)
        return Case({}, msgs)
