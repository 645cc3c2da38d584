"""The reference backend: the estimators written on filterpy's ``KalmanFilter``.

Same signatures and the same state vector (:mod:`.layout`) as the kernels in
:mod:`streamosr_haptics.operators.estimators.fast`; the filter algebra is filterpy's own
(``KalmanFilter.predict`` / ``update`` and
``Q_continuous_white_noise``), the bookkeeping around it (contact detection,
gating, counters) is the same per-sample logic. It is the definition the fast
path is tested against, and the baseline of ``streamosr bench estimators``.
It costs tens of microseconds per sample (filterpy allocates several small arrays
per call), so it suits checks, not whole sessions.

(Why this module is over 400 lines: it mirrors :mod:`~streamosr_haptics.operators.estimators.fast`
function for function, so that each kernel and its reference can be read side by side.)

>>> import numpy as np
>>> from streamosr_haptics.operators.estimators import layout as L
>>> s = np.zeros(L.SLIDE_SIZE); cfg = np.zeros(L.CFG_SIZE)
>>> cfg[[L.C_SP2, L.C_QACC, L.C_SV0, L.C_GAP, L.C_SAT, L.C_CONTACT, L.C_PERIOD]] = [
...     1e-10, 1.0, 1.0, 1.5e-3, 25.0, 0.3, 1e-3]
>>> cfg[[L.C_RF, L.C_MU0, L.C_PMU0, L.C_QMU, L.C_MINSPEED]] = [1e-3, 0.5, 1.0, 1e-4, 0.005]
>>> s[L.SLIDE_TH], s[L.SLIDE_PTH] = 0.5, 1.0
>>> t = np.arange(300) * 1e-3
>>> fn = np.full(300, 4.0); ft = 0.3 * fn; pt = 0.04 * t
>>> vals = np.empty((300, 1)); var = np.empty((300, 1))
>>> slide_run(s, cfg, t, fn, ft, pt, vals, var)
>>> round(float(vals[-1, 0]), 6)
0.3
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter

from streamosr_haptics.operators.estimators import layout as L

__all__ = ["indent_run", "slide_run", "tap_run"]


def _cv_filter(s: np.ndarray, cfg: np.ndarray) -> KalmanFilter:
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.x = np.array([[s[L.X0]], [s[L.X1]]])
    kf.P = np.array([[s[L.P00], s[L.P01]], [s[L.P10], s[L.P11]]])
    kf.H = np.array([[1.0, 0.0]])
    kf.R = np.array([[cfg[L.C_SP2]]])
    return kf


def _cv_init(kf: KalmanFilter, cfg: np.ndarray, z: float) -> None:
    kf.x = np.array([[z], [0.0]])
    kf.P = np.array([[cfg[L.C_SP2], 0.0], [0.0, cfg[L.C_SV0]]])


def _fq(dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    return np.array([[1.0, dt], [0.0, 1.0]]), Q_continuous_white_noise(2, dt, q)


def _cv_step(kf: KalmanFilter, dt: float, z: float, q: float) -> None:
    F, Q = _fq(dt, q)
    kf.predict(F=F, Q=Q)
    kf.update(z)


def _sync(s: np.ndarray, kf: KalmanFilter) -> None:
    s[L.X0], s[L.X1] = kf.x[0, 0], kf.x[1, 0]
    s[L.P00], s[L.P01], s[L.P10], s[L.P11] = kf.P[0, 0], kf.P[0, 1], kf.P[1, 0], kf.P[1, 1]


def _param_filter(s: np.ndarray, th: int, pth: int, n: int, rf: float) -> KalmanFilter:
    pf = KalmanFilter(dim_x=n, dim_z=1)
    pf.x = s[th : th + n].reshape(n, 1).copy()
    pf.P = s[pth : pth + n * n].reshape(n, n).copy()
    pf.F = np.eye(n)
    pf.R = np.array([[rf]])
    return pf


def _param_step(s: np.ndarray, cfg: np.ndarray, pf: KalmanFilter, qth: int, n: int, ti: float,
                h: list[float], z: float) -> None:
    if s[L.N_UPDATES] > 0:
        pf.predict(Q=np.diag(cfg[qth : qth + n] * (ti - s[L.T_PARAM])))
    pf.update(np.array([[z]]), H=np.array([h]))
    s[L.N_UPDATES] += 1
    s[L.T_PARAM] = ti


def _accept(s: np.ndarray, cfg: np.ndarray, ti: float) -> float:
    if s[L.INIT] == 0:
        s[L.INIT] = 1
        s[L.TPREV] = ti
        return 0.0
    dt = ti - s[L.TPREV]
    if not dt > 0:
        s[L.N_NONMONO] += 1
        return -1.0
    if dt > cfg[L.C_GAP]:
        s[L.N_GAPS] += 1
        s[L.N_MISSING] += max(0.0, math.floor(dt / cfg[L.C_PERIOD] + 0.5) - 1.0)
    s[L.MAX_GAP] = max(s[L.MAX_GAP], dt)
    s[L.TPREV] = ti
    return dt


def _contact(s: np.ndarray, ti: float) -> None:
    s[L.N_CONTACT] += 1
    if s[L.STARTED] == 0:
        s[L.STARTED] = 1
        s[L.T_FIRST] = ti
    else:
        s[L.MAX_LOSS] = max(s[L.MAX_LOSS], ti - s[L.T_LAST])
    s[L.T_LAST] = ti


def _indent_gate(s: np.ndarray, cfg: np.ndarray, f: float, p: float, ti: float, dt: float) -> bool:
    """Contact bookkeeping of one accepted sample; whether the parameters are updated on it."""
    sat = abs(f) >= cfg[L.C_SAT]
    s[L.N_SAT] += sat
    if not f > cfg[L.C_CONTACT]:
        return False
    if s[L.STARTED] == 0:
        s[L.INDENT_XS] = p
        s[L.INDENT_RUN] = ti
    elif ti - s[L.T_LAST] > cfg[L.C_GAP]:
        s[L.INDENT_RUN] = ti
    _contact(s, ti)
    if sat:
        s[L.INDENT_RUN] = ti
        return False
    return dt > 0 and ti - s[L.INDENT_RUN] >= cfg[L.C_SETTLE]


def _indent_cascade(s, cfg, kf, ff, pf, dt, ti, f, p, upd) -> None:
    """Kinematic state filter and its force twin, then the parameters on the filtered force."""
    s[L.INDENT_PREV], s[L.INDENT_PREV + 1] = kf.x[0, 0], ff.x[0, 0]
    _cv_step(kf, dt, p, cfg[L.C_QACC])
    _cv_step(ff, dt, f, cfg[L.C_QACC])
    _sync(s, kf)
    if upd:
        x_prev, f_prev = s[L.INDENT_PREV], s[L.INDENT_PREV + 1]
        h = [0.5 * (s[L.X0] + x_prev) - s[L.INDENT_XS], (s[L.X0] - x_prev) / dt, 1.0]
        _param_step(s, cfg, pf, L.C_QTH, 3, ti, h, 0.5 * (ff.x[0, 0] + f_prev))


def _indent_dual(s, cfg, kf, pf, dt, ti, f, p, upd, force_row=True) -> None:
    """Both time updates, the position update, then each force update with the other's latest estimate."""
    F, Q = _fq(dt, cfg[L.C_QACC])
    kf.predict(F=F, Q=Q)
    kf.update(p)
    if upd:
        _dual_param(s, cfg, pf, kf.x[0, 0], kf.x[1, 0], kf.P, f, ti)
        if force_row:
            _dual_force_row(s, cfg, kf, pf, f, np.array([[pf.x[0, 0], pf.x[1, 0]]]))
    _sync(s, kf)


def _dual_param(s, cfg, pf, x0, x1, pxx, f, tf) -> None:
    """The dual's parameter filter on force ``f`` at ``tf`` through the state ``(x0, x1)`` of covariance ``pxx``."""
    if s[L.N_UPDATES] > 0:
        pf.predict(Q=np.diag(cfg[L.C_QTH : L.C_QTH + 3] * (tf - s[L.T_PARAM])))
    h_th = np.array([[x0 - s[L.INDENT_XS], x1, 1.0]])
    h_x = np.array([[pf.x[0, 0], pf.x[1, 0]]])
    r_th = cfg[L.C_RF] + (h_x @ (pxx @ h_x.T))[0, 0]  # the parameter filter's measurement
    pf.update(np.array([[f]]), R=np.array([[r_th]]), H=h_th)
    s[L.N_UPDATES] += 1
    s[L.T_PARAM] = tf


def _dual_force_row(s, cfg, kf, pf, f, pad) -> None:
    """The state filter's force row ``F - f0 + k x_s = [k, b] x`` (``pad``: ``H`` over the whole state)."""
    k, b, f0 = pf.x[0, 0], pf.x[1, 0], pf.x[2, 0]
    h_th = np.array([[kf.x[0, 0] - s[L.INDENT_XS], kf.x[1, 0], 1.0]])
    r_x = cfg[L.C_RF] + (h_th @ (pf.P @ h_th.T))[0, 0]
    pad[0, 0], pad[0, 1] = k, b
    kf.update(np.array([[f - f0 + k * s[L.INDENT_XS]]]), R=np.array([[r_x]]), H=pad)


def _pos(s: np.ndarray, lag: int, j: int) -> int:
    """Ring position of the smoother's slot ``j`` samples back (``layout.INDENT_HEAD``)."""
    return (int(s[L.INDENT_HEAD]) + j) % (lag + 1)


def _lagged_filter(s: np.ndarray, cfg: np.ndarray, lag: int) -> KalmanFilter:
    """The textbook fixed-lag smoother: a filterpy filter on the augmented state
    ``(x_t, x_t-1, ..., x_t-lag)``. The state vector keeps its blocks ``P_00``, ``P_0j``, ``P_jj``
    only; the blocks between two past samples never enter them and start at zero."""
    n = 2 * (lag + 1)
    ka = KalmanFilter(dim_x=n, dim_z=1)
    ka.x = np.zeros((n, 1))
    ka.P = np.zeros((n, n))
    ka.R = np.array([[cfg[L.C_SP2]]])
    ka.x[0, 0], ka.x[1, 0] = s[L.X0], s[L.X1]
    ka.P[:2, :2] = [[s[L.P00], s[L.P01]], [s[L.P10], s[L.P11]]]
    v = L.lag_view(s, lag)
    for j in range(1, lag + 1):
        q, b = _pos(s, lag, j), 2 * j
        ka.x[b : b + 2, 0] = v[L.LAG_X : L.LAG_X + 2, q]
        ka.P[b : b + 2, b : b + 2] = v[L.LAG_PJJ : L.LAG_PJJ + 4, q].reshape(2, 2)
        ka.P[:2, b : b + 2] = v[L.LAG_P0J : L.LAG_P0J + 4, q].reshape(2, 2)
        ka.P[b : b + 2, :2] = ka.P[:2, b : b + 2].T
    return ka


def _lagged_sync(s: np.ndarray, ka: KalmanFilter, lag: int) -> None:
    s[L.X0], s[L.X1] = ka.x[0, 0], ka.x[1, 0]
    s[L.P00], s[L.P01], s[L.P10], s[L.P11] = ka.P[0, 0], ka.P[0, 1], ka.P[1, 0], ka.P[1, 1]
    v = L.lag_view(s, lag)
    v[: L.LAG_F, _pos(s, lag, 0)] = 0.0  # slot 0 holds the current sample's force, time and flag only
    for j in range(1, lag + 1):
        q, b = _pos(s, lag, j), 2 * j
        v[L.LAG_X : L.LAG_X + 2, q] = ka.x[b : b + 2, 0]
        v[L.LAG_PJJ : L.LAG_PJJ + 4, q] = ka.P[b : b + 2, b : b + 2].ravel()
        v[L.LAG_P0J : L.LAG_P0J + 4, q] = ka.P[:2, b : b + 2].ravel()


def _indent_dual_lagged(s, cfg, ka, pf, lag, dt, ti, f, p, upd, force_row=True) -> None:
    """The dual with the parameter filter ``lag`` samples behind, on the smoothed state of that
    sample: the augmented filter's time update (a shift), the position update, the parameter
    update on the sample ``lag`` back, the force row of this sample."""
    n = 2 * (lag + 1)
    F, Q = _fq(dt, cfg[L.C_QACC])
    Fa = np.zeros((n, n))
    Fa[:2, :2] = F
    Fa[2:, :-2] = np.eye(n - 2)
    Qa = np.zeros((n, n))
    Qa[:2, :2] = Q
    ka.predict(F=Fa, Q=Qa)
    # each slot's force, time and flag one sample further back: the ring turns (the oldest slot is
    # slot 0 now); the states and covariances are the augmented filter's, written by _lagged_sync
    s[L.INDENT_HEAD] = (int(s[L.INDENT_HEAD]) - 1) % (lag + 1)
    s[L.INDENT_NLAG] = min(s[L.INDENT_NLAG] + 1, lag)
    h = np.zeros((1, n))
    h[0, 0] = 1.0
    ka.update(p, H=h)
    v = L.lag_view(s, lag)
    v[L.LAG_F : L.LAG_UPD + 1, _pos(s, lag, 0)] = f, ti, float(upd)
    q = _pos(s, lag, lag)
    if s[L.INDENT_NLAG] == lag and v[L.LAG_UPD, q] == 1:
        b = 2 * lag
        _dual_param(s, cfg, pf, ka.x[b, 0], ka.x[b + 1, 0], ka.P[b : b + 2, b : b + 2], v[L.LAG_F, q],
                    v[L.LAG_T, q])
    if upd and s[L.N_UPDATES] > 0 and force_row:
        _dual_force_row(s, cfg, ka, pf, f, np.zeros((1, n)))
    s[L.X0], s[L.X1] = ka.x[0, 0], ka.x[1, 0]


def indent_run(s, cfg, t, fn, pn, vals, var) -> None:
    """Reference of :func:`streamosr_haptics.operators.estimators.fast.indent_run` (``cfg[C_METHOD]``: 1 dual, 0 cascade,
    2 projection: the dual without the state filter's force row)."""
    kf = _cv_filter(s, cfg)
    # the cascade's force through a twin of the state filter: same P sequence, hence the same gains
    ff = _cv_filter(s, cfg)
    ff.x = np.array([[s[L.INDENT_FX]], [s[L.INDENT_FX + 1]]])
    pf = _param_filter(s, L.INDENT_TH, L.INDENT_PTH, 3, cfg[L.C_RF])
    dual = cfg[L.C_METHOD] != 0
    force_row = cfg[L.C_METHOD] == 1
    lag = int(cfg[L.C_LAG]) if dual else 0
    ka = _lagged_filter(s, cfg, lag) if lag else None
    for i in range(len(t)):
        s[L.N_SAMPLES] += 1
        f, p, ti = float(fn[i]), float(pn[i]), float(t[i])
        if math.isfinite(f) and math.isfinite(p):
            dt = _accept(s, cfg, ti)
            upd = _indent_gate(s, cfg, f, p, ti, dt) if dt >= 0 else False
            if cfg[L.C_METHOD] == 2:  # the projection: every unsaturated sample after settle_s from the first contact
                upd = bool(s[L.STARTED] == 1 and dt > 0 and abs(f) < cfg[L.C_SAT]
                           and ti - s[L.T_FIRST] >= cfg[L.C_SETTLE])
            if dt == 0:
                _cv_init(kf, cfg, p)
                _cv_init(ff, cfg, f)
                _sync(s, kf)
                if ka is not None:  # the smoother starts afresh with the state filter
                    ka.x[:2], ka.P[:2, :], ka.P[:, :2] = kf.x, 0.0, 0.0
                    ka.P[:2, :2] = kf.P
                    s[L.INDENT_NLAG] = 0
                    L.lag_view(s, lag)[L.LAG_F : L.LAG_UPD + 1, _pos(s, lag, 0)] = f, ti, 0.0
            elif dt > 0:
                if ka is not None:
                    _indent_dual_lagged(s, cfg, ka, pf, lag, dt, ti, f, p, upd, force_row)
                elif dual:
                    _indent_dual(s, cfg, kf, pf, dt, ti, f, p, upd, force_row)
                else:
                    _indent_cascade(s, cfg, kf, ff, pf, dt, ti, f, p, upd)
        else:
            s[L.N_NONFINITE] += 1
        if s[L.N_UPDATES] > 0:
            vals[i, 0], vals[i, 1] = pf.x[0, 0], pf.x[1, 0]
            var[i, 0], var[i, 1] = pf.P[0, 0], pf.P[1, 1]
        else:
            vals[i] = np.nan
            var[i] = np.nan
    if ka is not None:
        _lagged_sync(s, ka, lag)
    s[L.INDENT_FX], s[L.INDENT_FX + 1] = ff.x[0, 0], ff.x[1, 0]
    s[L.INDENT_TH : L.INDENT_TH + 3] = pf.x[:, 0]
    s[L.INDENT_PTH : L.INDENT_PTH + 9] = pf.P.ravel()


def slide_run(s, cfg, t, fn, ft, pt, vals, var) -> None:
    """Reference of :func:`streamosr_haptics.operators.estimators.fast.slide_run`."""
    kf = _cv_filter(s, cfg)
    pf = _param_filter(s, L.SLIDE_TH, L.SLIDE_PTH, 1, cfg[L.C_RF])
    q = cfg[L.C_QACC]
    for i in range(len(t)):
        s[L.N_SAMPLES] += 1
        f, g, p, ti = float(fn[i]), float(ft[i]), float(pt[i]), float(t[i])
        if math.isfinite(f) and math.isfinite(g) and math.isfinite(p):
            dt = _accept(s, cfg, ti)
            if dt == 0:
                _cv_init(kf, cfg, p)
            elif dt > 0:
                _cv_step(kf, dt, p, q)
            _sync(s, kf)
            if dt >= 0:
                sat = abs(f) >= cfg[L.C_SAT] or abs(g) >= cfg[L.C_SAT]
                s[L.N_SAT] += sat
                if f > cfg[L.C_CONTACT]:
                    _contact(s, ti)
                    if not sat and abs(s[L.X1]) >= cfg[L.C_MINSPEED]:
                        _param_step(s, cfg, pf, L.C_QMU, 1, ti, [f], abs(g))
        else:
            s[L.N_NONFINITE] += 1
        if s[L.N_UPDATES] > 0:
            vals[i, 0], var[i, 0] = pf.x[0, 0], pf.P[0, 0]
        else:
            vals[i, 0] = var[i, 0] = np.nan
    s[L.SLIDE_TH] = pf.x[0, 0]
    s[L.SLIDE_PTH] = pf.P[0, 0]


def _ca_fit(s: np.ndarray, cfg: np.ndarray, offs: list[int], t_target: float) -> tuple[float, float]:
    """filterpy's constant-acceleration filter over (position, time) entries, then predicted
    to ``t_target``; the velocity along the entries' time direction and its variance."""
    q = cfg[L.C_QACC]
    kf = KalmanFilter(dim_x=3, dim_z=1)
    kf.H = np.array([[1.0, 0.0, 0.0]])
    kf.R = np.array([[cfg[L.C_SP2]]])
    kf.x = np.array([[s[offs[0]]], [0.0], [0.0]])
    kf.P = np.diag([cfg[L.C_SP2], cfg[L.C_SV0], cfg[L.C_SA0]])
    t_prev = s[offs[0] + 1]

    def predict(dt: float) -> None:
        F = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        kf.predict(F=F, Q=Q_continuous_white_noise(3, dt, q))

    for o in offs[1:]:
        predict(abs(s[o + 1] - t_prev))
        kf.update(np.array([[s[o]]]), H=kf.H)
        t_prev = s[o + 1]
    dt = abs(t_target - t_prev)
    if dt > 0:
        predict(dt)
    s[L.TAP_X : L.TAP_X + 3] = kf.x[:, 0]
    s[L.TAP_P : L.TAP_P + 9] = kf.P.ravel()
    return float(kf.x[1, 0]), float(kf.P[1, 1])


def _tap_offset_push(s: np.ndarray, cfg: np.ndarray, f: float) -> None:
    m = int(cfg[L.C_OFFSET]) + int(cfg[L.C_GUARD])
    pos = int(s[L.TAP_FRING_POS])
    if s[L.TAP_BIAS_N] >= m:
        s[L.TAP_BIAS_SUM] -= s[L.TAP_FRING + (pos - m) % L.TAP_FRING_MAX]
    else:
        s[L.TAP_BIAS_N] += 1
    s[L.TAP_FRING + pos] = f
    s[L.TAP_BIAS_SUM] += f
    s[L.TAP_FRING_POS] = (pos + 1) % L.TAP_FRING_MAX


def _tap_offset_freeze(s: np.ndarray, cfg: np.ndarray) -> None:
    nf = int(s[L.TAP_BIAS_N])
    n = nf - int(cfg[L.C_GUARD])
    if n <= 0:
        s[L.TAP_BIAS] = s[L.TAP_BIAS_SUM] / nf if nf > 0 else 0.0
        return
    start = int(s[L.TAP_FRING_POS]) - nf
    acc = 0.0
    for k in range(n):
        acc += s[L.TAP_FRING + (start + k) % L.TAP_FRING_MAX]
    s[L.TAP_BIAS] = acc / n


def _tap_impact(s: np.ndarray, cfg: np.ndarray, ti: float) -> None:
    guard = int(cfg[L.C_GUARD])
    n = int(s[L.TAP_RING_N]) - guard
    if n < int(cfg[L.C_MINWIN]):
        s[L.TAP_VIN] = s[L.TAP_VARIN] = np.nan
        return
    start = int(s[L.TAP_RING_POS]) - int(s[L.TAP_RING_N])
    offs = [L.TAP_RING + 2 * ((start + k) % L.TAP_RING_MAX) for k in range(n)]
    s[L.TAP_VIN], s[L.TAP_VARIN] = _ca_fit(s, cfg, offs, ti)


def _tap_finish_window(s: np.ndarray, cfg: np.ndarray) -> None:
    guard = int(cfg[L.C_GUARD])
    total = int(s[L.TAP_WIN_N])
    offs = [L.TAP_WIN + L.TAP_WIN_STRIDE * (total - 1 - k) for k in range(total - guard)]
    w, pw = _ca_fit(s, cfg, offs, s[L.TAP_WIN + 1])
    vout, vin = -w, s[L.TAP_VIN]
    e = -vout / vin
    s[L.TAP_VOUT], s[L.TAP_VAROUT], s[L.TAP_E] = vout, pw, e
    s[L.TAP_VARE] = (pw + e * e * s[L.TAP_VARIN]) / (vin * vin)
    s[L.TAP_PHASE] = 3


def tap_run(s, cfg, t, fn, pn, vals, var) -> None:
    """Reference of :func:`streamosr_haptics.operators.estimators.fast.tap_run`."""
    cap = int(cfg[L.C_CAPACITY])
    keep = min(int(cfg[L.C_APPROACH]) + int(cfg[L.C_GUARD]), L.TAP_RING_MAX)
    ring, win, stride = L.TAP_RING, L.TAP_WIN, L.TAP_WIN_STRIDE
    for i in range(len(t)):
        s[L.N_SAMPLES] += 1
        f, p, ti = float(fn[i]), float(pn[i]), float(t[i])
        if math.isfinite(f) and math.isfinite(p):
            dt = _accept(s, cfg, ti)
            if dt >= 0:
                s[L.N_SAT] += abs(f) >= cfg[L.C_SAT]
                phase = s[L.TAP_PHASE]
                if phase == 0:
                    bias = s[L.TAP_BIAS_SUM] / s[L.TAP_BIAS_N] if s[L.TAP_BIAS_N] > 0 else 0.0
                else:
                    bias = s[L.TAP_BIAS]
                fc = f - bias
                if phase == 0:
                    if fc > cfg[L.C_CONTACT]:
                        _contact(s, ti)
                        s[L.TAP_N_IMPACTS] = 1
                        s[L.TAP_T_IMPACT] = ti
                        s[L.TAP_PHASE] = 1
                        _tap_offset_freeze(s, cfg)
                        _tap_impact(s, cfg, ti)
                    else:
                        _tap_offset_push(s, cfg, f)
                        pos = int(s[L.TAP_RING_POS])
                        s[ring + 2 * pos], s[ring + 2 * pos + 1] = p, ti
                        s[L.TAP_RING_POS] = (pos + 1) % L.TAP_RING_MAX
                        s[L.TAP_RING_N] = min(s[L.TAP_RING_N] + 1, keep)
                elif phase == 1:
                    if fc > cfg[L.C_RELEASE]:
                        _contact(s, ti)
                    else:
                        s[L.TAP_PHASE] = 2
                        s[L.TAP_T_RELEASE] = ti
                        s[L.TAP_CONTACT_S] = ti - s[L.TAP_T_IMPACT]
                        s[win], s[win + 1] = p, ti
                        s[L.TAP_WIN_N] = 1
                elif phase == 2:
                    if fc > cfg[L.C_CONTACT]:
                        s[L.TAP_N_IMPACTS] += 1
                        if s[L.TAP_WIN_N] - cfg[L.C_GUARD] >= cfg[L.C_MINWIN]:
                            _tap_finish_window(s, cfg)
                        else:
                            s[L.TAP_PHASE] = 4
                    else:
                        k = int(s[L.TAP_WIN_N])
                        s[win + stride * k], s[win + stride * k + 1] = p, ti
                        s[L.TAP_WIN_N] = k + 1
                        if ti - s[L.TAP_T_RELEASE] >= cfg[L.C_WINDOW] or k + 1 >= cap:
                            _tap_finish_window(s, cfg)
        else:
            s[L.N_NONFINITE] += 1
        if s[L.TAP_PHASE] == 3:
            vals[i, 0], var[i, 0] = s[L.TAP_E], s[L.TAP_VARE]
        else:
            vals[i, 0] = var[i, 0] = np.nan
