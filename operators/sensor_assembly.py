"""Trial assembly for the sensor decoder: sensor batches in, aligned SampleBatches and TrialEnds out.

The functions here move a :class:`~streamosr_haptics.operators.sensor_state.DecoderState`
on, under a :class:`~streamosr_haptics.operators.sensor_state.DecoderConfig`:
:func:`add_sensor` checks a CDR batch's layout and buffers it; :func:`activate`,
:func:`advance` and :func:`close` open and close trials (releasing the samples
outside them); :func:`emit_ready` aligns position and command to the force stamps
(:func:`align`), checks gaps and non-finite values and emits a ``SampleBatch``;
:func:`finish` closes what is open at end of stream. The rules are the decoder's
(module docstring of :mod:`streamosr_haptics.operators.sensor`).

>>> t = np.array([0, 10, 20], np.int64)
>>> s = SensorStream("position")
>>> s.add_arrays(t, [np.array([0.0, 1.0, 2.0]), np.zeros(3)])
>>> s.pack()
[]
>>> (x, _), ok = align(s, np.array([5, 20, 40], np.int64), gap=15)
>>> x.tolist(), ok.tolist()
([0.5, 2.0, nan], [True, True, False])
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np

from streamosr.message import Message
from streamosr.operator import Emit
from streamosr_haptics.operators.codec import CHANNELS, decode_batch, empty_batch_problem
from streamosr_haptics.operators.messages import TOPIC, SampleBatch, TrialEnd
from streamosr_haptics.operators.sensor_buffers import (
    INF,
    SENSORS,
    OpenTrial,
    SensorStream,
    batch_layout,
)
from streamosr_haptics.operators.sensor_state import DecoderConfig, DecoderState

__all__ = ["activate", "add_sensor", "advance", "align", "close", "emit_ready", "finish", "release_old"]

MAX_TRUTH = 100_000  # ground truth records waiting for their trial, ids of closed trials
MAX_DETAIL = 200  # invalid trials listed with their reasons in stats()
_TRUE = None  # "every sample aligned" from align (saves building an all-True mask)
_HEAD = struct.Struct("<BB2xI")
#: the number of True values of a boolean array: the hot path's "all" (``ndarray.all`` goes
#: through a Python wrapper that costs more than the test itself on a 10-sample batch)
_count = np.count_nonzero
_SAMPLE_KEY = {k: f"samples_{k}" for k in SENSORS}


# -- sensor messages ----------------------------------------------------------------------
def add_sensor(st: DecoderState, kind: str, log_time: int, data: Any) -> None:
    """Check a CDR batch of stream ``kind`` and buffer it (undecoded when its stamps increase)."""
    s = st.streams[kind]
    size = len(data)
    problem = None
    if size < 12:
        problem = f"not little-endian CDR ({size} bytes)"
    else:
        b0, b1, n = _HEAD.unpack_from(data, 0)
        if b0 != 0 or b1 != 1:
            problem = f"not little-endian CDR (header {bytes(data[:4]).hex()})"
        elif n == 0:
            problem = empty_batch_problem(data, s.n_ch)
        else:
            lay = s.layouts.get(n)
            if lay is None:
                lay = s.layouts[n] = batch_layout(n, s.n_ch)
            need, fields, counts, at = lay
            if size < need:
                problem = f"batch of {n} samples needs {need} bytes, got {size}"
            else:
                vals = fields.unpack_from(data, 0)
                if vals[at:] != counts:
                    k = next(i for i, v in enumerate(vals[at:]) if v != n)
                    problem = f"channel {k} has {vals[at + k]} samples, stamp_ns has {n}"
    if problem is not None:
        st.counts["malformed_messages"] += 1
        st.flag(f"malformed {kind}", f"malformed {kind} message at log time {log_time} ns ({problem})", log_time)
        return
    if n == 0:
        st.counts["empty_batches"] += 1
        return
    first = vals[0]
    last = vals[1] if n > 1 else first
    st.counts[_SAMPLE_KEY[kind]] += n
    span = s.span
    if first < span[0]:
        span[0] = first
    if last > span[1]:
        span[1] = last
    if last > first:  # sample steps and their total time, within messages
        span[2] += n - 1
        span[3] += last - first
    if first > s.last and last >= first:
        s.add_raw(data, n, size, last)
        return
    # stamps go backwards against the stream: decode now and keep what increases
    t, ch = decode_batch(data, s.n_ch)
    prev = np.maximum.accumulate(np.concatenate(([s.last], t[:-1])))
    good = t > prev
    bad = int(n - good.sum())
    st.counts[_SAMPLE_KEY[kind]] -= bad
    st.problem_at(int(t[~good][0]), f"{kind} time backwards", bad, kind)
    if good.any():
        s.add_arrays(t[good], [c[good] for c in ch])


# -- trials -------------------------------------------------------------------------------
def advance(cfg: DecoderConfig, st: DecoderState, emit: Emit) -> None:
    """After a close: open the next waiting trial; close it too if it is already over."""
    while st.trial is None and st.queue:
        tr = st.queue.pop(0)
        activate(st, tr)
        if tr.end_ns is None and st.queue:  # a later start came before any end event
            close(cfg, st, emit, st.queue[0].info.start_ns)
        elif tr.end_ns is not None and st.max_lt > tr.end_ns and st.caught_up(tr.end_ns):
            close(cfg, st, emit, None)


def activate(st: DecoderState, trial: OpenTrial) -> None:
    """Make ``trial`` the open one: release older samples, apply pending flags."""
    st.trial = trial
    start = trial.info.start_ns
    if st.pending_flags:
        for stamp, key, text in st.pending_flags:
            if stamp >= start:
                trial.flag(key, text)
            else:
                st.counts[f"outside_trial_{key}"] += 1
        st.pending_flags = []
    for s in st.streams.values():
        st.pack(s)
        k = int(np.searchsorted(s.t, start, "left"))
        if s.kind != "force" and k > 0:
            k -= 1  # keep one sample before the start to interpolate from
        if s.kind == "force":
            st.outside["force"] += k
        s.drop_before(k)


def release_old(cfg: DecoderConfig, st: DecoderState) -> None:
    """While no trial is open: release samples older than the lookback (counted as outside)."""
    if st.max_lt == -INF:
        return
    horizon = st.max_lt - cfg.lookback_ns
    for s in st.streams.values():
        if not s.raw and (not len(s.t) or s.t[0] >= horizon):
            continue
        st.pack(s)
        k = int(np.searchsorted(s.t, horizon, "left"))
        if s.kind == "force":
            st.outside["force"] += k
        s.drop_before(k)


def align(s: SensorStream, t: np.ndarray, gap: int) -> tuple[list[np.ndarray], np.ndarray | None]:
    """Values of stream ``s`` at stamps ``t``: exact match, else linear interpolation
    between neighbours at most ``gap`` ns apart; the mask says which stamps got a value
    (None: all of them)."""
    n = len(t)
    if not len(s.t):
        return [np.full(n, np.nan) for _ in range(s.n_ch)], np.zeros(n, bool)
    st = s.t
    j = int(st.searchsorted(t[0], "left"))
    if j + n <= len(st) and st[j + n - 1] == t[-1] and _count(st[j : j + n] == t) == n:
        return s.ch[:, j : j + n], _TRUE
    idx = st.searchsorted(t, "left")
    inside = idx < len(st)
    idc = np.minimum(idx, len(st) - 1)
    exact = inside & (st[idc] == t)
    if _count(exact) == n:
        return s.ch[:, idc], exact
    left = np.maximum(idx - 1, 0)
    ok_interp = inside & (idx > 0) & ((st[idc] - st[left]) <= gap)
    # before the first / after the last sample: hold the nearest one if it is close enough
    hold = (inside & (idx == 0) & (st[0] - t <= gap)) | (~inside & (t - st[-1] <= gap))
    ok = exact | ok_interp | hold
    base = t[0]
    x = (t - base).astype(np.float64)
    xp = (st - base).astype(np.float64)
    out = []
    for c in s.ch:
        v = np.interp(x, xp, c)
        v[exact] = c[idc[exact]]
        v[~ok] = np.nan
        out.append(v)
    return out, ok


def trial_gap(cfg: DecoderConfig, tr: OpenTrial, t: np.ndarray | None) -> int:
    """The largest step (ns) that is not a gap in ``tr``: ``max_gap_ms``, or 1.5 sample periods
    when that is longer; the period is the median stamp interval of the trial's first batch of
    at least 3 force samples (``t``), so a 100 Hz trial is judged at 100 Hz, from its stamps.

    >>> from streamosr_haptics.operators.sensor_buffers import OpenTrial, TrialInfo
    >>> cfg = DecoderConfig({}, {}, 1_500_000, 1.5, 0, True, 100, True)
    >>> tr = OpenTrial(TrialInfo("s/o/tap/0", "s", "o", "tap", 0, 0))
    >>> trial_gap(cfg, tr, np.array([10, 20, 30]) * 1_000_000), tr.period_ns
    (15000000, 10000000)
    """
    if tr.period_ns is None and t is not None and len(t) >= 3:
        tr.period_ns = int(np.median(np.diff(t)))
    if tr.period_ns is None:
        return cfg.gap_ns
    return max(cfg.gap_ns, (3 * tr.period_ns + 1) // 2)


def emit_ready(cfg: DecoderConfig, st: DecoderState, emit: Emit, *, final: bool, limit: int | None = None) -> None:
    """Emit the open trial's force samples every stream has covered (``final``: all up to
    its end, or ``limit``) as one SampleBatch, flagging gaps, missing and non-finite values."""
    tr = st.trial
    assert tr is not None
    streams = st.streams
    f = streams["force"]
    st.pack(f)
    if len(f.t) and f.t[0] < tr.info.start_ns:
        # a batch logged after the start event may begin before it (a sensor streaming
        # between trials): those samples are outside the trial, whatever the batching
        lo = int(f.t.searchsorted(tr.info.start_ns, "left"))
        st.outside["force"] += lo
        f.drop_before(lo)
    if not len(f.t):
        return
    hi = tr.end_ns if tr.end_ns is not None else (INF if limit is None else limit)
    if not final:
        for s in streams.values():
            if s.seen and s is not f:
                hi = min(hi, s.last)
        hi = min(hi, f.last)
    k = int(f.t.searchsorted(hi, "right"))
    if k == 0:
        return
    t = f.t[:k]
    fn, ft = f.ch[0][:k], f.ch[1][:k]
    f.drop_before(k)
    c = st.counts
    max_gap_ms = cfg.max_gap_ms
    # gaps in the force stream (against the trial's start for its first samples)
    prev = tr.last_t if tr.last_t is not None else tr.info.start_ns
    if tr.first_t is None:
        tr.first_t = int(t[0])
    gap = trial_gap(cfg, tr, t)
    lim = max_gap_ms if gap == cfg.gap_ns else f"{gap / 1e6:.3g}"  # the setting's own text at 1 kHz
    if int(t[0]) - prev > gap or (k > 1 and _count((t[1:] - t[:-1]) > gap)):
        steps = np.diff(t, prepend=prev)
        gaps = steps > gap
        g = int(gaps.sum())
        c["gaps"] += g
        tr.flag("gap", f"gap in the force stream: {g} step(s) > {lim} ms, the largest "
                f"{steps.max() / 1e6:.3f} ms (first before {int(t[gaps][0])} ns)")
    tr.last_t = int(t[-1])
    good = None  # None: every sample is good
    pos = streams["position"]
    # live, each stream sends one message per force message, with the same stamps: take its
    # values as they are (a bytes comparison) instead of packing, searching and releasing
    t_bytes = t.tobytes()
    fast = pos.take_aligned(t, t_bytes)
    if fast is not None:
        (pn, pt), okp = fast, _TRUE
    else:
        st.pack(pos)
        (pn, pt), okp = align(pos, t, gap)
    if okp is not None and _count(okp) != k:
        bad_pos = int((~okp).sum())
        c["samples_without_position"] += bad_pos
        tr.flag("position missing", f"no position within {lim} ms for {bad_pos} force samples "
                f"(first at {int(t[~okp][0])} ns)")
        good = okp.copy()
    total = fn + ft
    total += pn
    total += pt
    if _count(np.isfinite(total)) != k:
        fin_f = np.isfinite(fn) & np.isfinite(ft)
        fin_p = np.isfinite(pn) & np.isfinite(pt)
        nf = int((~fin_f).sum())
        if nf:
            c["nonfinite_force_samples"] += nf
            tr.flag("non-finite force", f"{nf} force samples are NaN or infinite (first at {int(t[~fin_f][0])} ns)")
        nonfin_p = int((~fin_p if okp is None else okp & ~fin_p).sum())
        if nonfin_p:
            c["nonfinite_position_samples"] += nonfin_p
            tr.flag("non-finite position", f"{nonfin_p} position samples are NaN or infinite")
        good = fin_f & fin_p if good is None else good & fin_f & fin_p
    if fast is None and len(pos.t):
        j = int(pos.t.searchsorted(t[-1], "right")) - 1
        pos.drop_before(max(j, 0))
    command = None
    cmd = streams["command"]
    if cmd.seen:
        fast = cmd.take_aligned(t, t_bytes)
        if fast is not None:
            cvals, okc = fast, _TRUE
        else:
            st.pack(cmd)
            cvals, okc = align(cmd, t, gap)
        if okc is not None and _count(okc) != k:
            bad_c = int((~okc).sum())
            c["samples_without_command"] += bad_c
            tr.flag("command missing", f"no command within {lim} ms for {bad_c} force samples")
            good = okc.copy() if good is None else good & okc
        command = dict(zip(CHANNELS["command"], cvals))
        if fast is None and len(cmd.t):
            j = int(cmd.t.searchsorted(t[-1], "right")) - 1
            cmd.drop_before(max(j, 0))
    n_good = k if good is None else int(good.sum())
    if tr.reasons and cfg.drop_flagged:
        n_good = 0
    c["samples_withheld"] += k - n_good
    if n_good == 0:
        return
    if n_good < k:
        sel = good
        t = t[sel]
        batch = SampleBatch(
            tr.info, t, fn[sel], ft[sel], pn[sel], pt[sel],
            None if command is None else {ch: v[sel] for ch, v in command.items()},
        )
    else:
        batch = SampleBatch(tr.info, t, fn, ft, pn, pt, command)
    tr.emitted += n_good
    c["samples_emitted"] += n_good
    emit(Message(TOPIC["samples"], int(t[-1]), batch))


def close(cfg: DecoderConfig, st: DecoderState, emit: Emit, next_start: int | None) -> None:
    """Emit what is left of the open trial and its TrialEnd."""
    tr = st.trial
    assert tr is not None
    limit = None if next_start is None else next_start - 1
    st.started = True
    emit_ready(cfg, st, emit, final=True, limit=limit)
    if tr.end_ns is None:
        where = ("closed at the next trial's start" if next_start is not None
                 else "the recording ends inside this trial")
        tr.flag("no end event", f"no end event ({where})")
        end = max(tr.last_t or tr.info.start_ns, tr.info.start_ns)
    else:
        end = tr.end_ns
        if tr.last_t is not None and end - tr.last_t > trial_gap(cfg, tr, None):
            st.counts["gaps"] += 1
            tr.flag("gap at end", f"the last force sample is {(end - tr.last_t) / 1e6:.3f} ms before the end event")
    if tr.last_t is None:
        tr.flag("no samples", "no force samples in the trial")
    # release position/command samples of the trial (keep one for the next trial)
    for s in st.streams.values():
        if s is st.streams["force"]:
            continue
        st.pack(s)
        j = int(np.searchsorted(s.t, end, "right")) - 1
        s.drop_before(max(j, 0))
    truth = st.truth.pop(tr.info.trial_id, None)
    st.finished[tr.info.trial_id] = None
    if len(st.finished) > MAX_TRUTH:
        st.finished.pop(next(iter(st.finished)))
    valid = not tr.reasons
    if valid:
        st.counts["valid_trials"] += 1
    else:
        st.counts["invalid_trials"] += 1
        for key in tr.reasons:
            st.invalid[key] += 1
        if len(st.invalid_detail) < MAX_DETAIL:
            st.invalid_detail.append({"trial_id": tr.info.trial_id, "reasons": list(tr.reasons.values())})
    st.trial = None
    emit(Message(TOPIC["end"], int(end), TrialEnd(tr.info, int(end), tr.emitted, valid, tuple(tr.reasons.values()),
                                                  truth)))


def finish(cfg: DecoderConfig, st: DecoderState, emit: Emit) -> None:
    """End of stream: close the open and waiting trials, count what was left over."""
    while st.trial is not None or st.queue:
        if st.trial is None:
            activate(st, st.queue.pop(0))
        close(cfg, st, emit, st.queue[0].info.start_ns if st.queue else None)
    f = st.streams["force"]
    st.pack(f)
    st.outside["force"] += len(f.t)
    st.drop_streams()
    if st.truth:
        st.counts["unmatched_ground_truth"] += len(st.truth)
        st.truth.clear()
