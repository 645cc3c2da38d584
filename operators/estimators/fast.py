"""The production backend: numba-compiled loops of the estimators' equations.

Each kernel runs one batch of one trial through the same per-sample equations
as the filterpy reference (:mod:`streamosr_haptics.operators.estimators.reference`), in the same
floating-point order where it matters (filterpy's ``predict``: ``F P F' + Q``;
``update``: ``K = P H' S^-1``, Joseph form ``(I - K H) P (I - K H)' + K R K'``;
the time-reversed rebound filter), so the two agree to rounding (a test holds them to a relative
1e-9). The whole state lives in one float64 vector (:mod:`.layout`); the kernels
update it in place and write the running estimates into preallocated outputs. The three entry
points release the GIL (``nogil``): the estimator operators' ``threads`` run trials at once.

(Why this module is over 400 lines: the three estimators' kernels share the small
Kalman helpers (``_cv_step``, ``_update_into``, ...) that numba compiles and inlines
into each of them; one module keeps them, their on-disk ``cache=True`` entries and
the reference they must match to 1e-9 side by side.)

>>> import numpy as np
>>> from streamosr_haptics.operators.estimators import layout as L
>>> s = np.zeros(L.SLIDE_SIZE); cfg = np.zeros(L.CFG_SIZE)
>>> cfg[[L.C_SP2, L.C_QACC, L.C_SV0, L.C_GAP, L.C_SAT, L.C_CONTACT, L.C_PERIOD]] = [
...     1e-10, 1.0, 1.0, 1.5e-3, 25.0, 0.3, 1e-3]
>>> cfg[[L.C_RF, L.C_MU0, L.C_PMU0, L.C_QMU, L.C_MINSPEED]] = [1e-3, 0.5, 1.0, 1e-4, 0.005]
>>> t = np.arange(2000) * 1e-3
>>> fn = np.full(2000, 4.0); ft = 0.3 * fn; pt = 0.04 * t
>>> vals = np.empty((2000, 1)); var = np.empty((2000, 1))
>>> slide_run(s, cfg, t, fn, ft, pt, vals, var)
>>> round(float(vals[-1, 0]), 6)
0.3
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from streamosr_haptics.operators.estimators.layout import (
    C_APPROACH,
    C_CAPACITY,
    C_CONTACT,
    C_GAP,
    C_GUARD,
    C_LAG,
    C_METHOD,
    C_MINSPEED,
    C_MINWIN,
    C_OFFSET,
    C_PERIOD,
    C_QACC,
    C_QMU,
    C_QTH,
    C_RELEASE,
    C_RF,
    C_SA0,
    C_SAT,
    C_SETTLE,
    C_SP2,
    C_SV0,
    C_WINDOW,
    CFG_SIZE,
    INDENT_FX,
    INDENT_HEAD,
    INDENT_LAG,
    INDENT_NLAG,
    INDENT_PREV,
    INDENT_PTH,
    INDENT_RUN,
    INDENT_TH,
    INDENT_XS,
    INIT,
    LAG_F,
    LAG_P0J,
    LAG_PJJ,
    LAG_T,
    LAG_UPD,
    LAG_X,
    MAX_GAP,
    MAX_LOSS,
    N_CONTACT,
    N_GAPS,
    N_MISSING,
    N_NONFINITE,
    N_NONMONO,
    N_SAMPLES,
    N_SAT,
    N_UPDATES,
    P00,
    P01,
    P10,
    P11,
    SLIDE_PTH,
    SLIDE_SIZE,
    SLIDE_TH,
    STARTED,
    T_FIRST,
    T_LAST,
    T_PARAM,
    TAP_BIAS,
    TAP_BIAS_N,
    TAP_BIAS_SUM,
    TAP_CONTACT_S,
    TAP_E,
    TAP_FRING,
    TAP_FRING_MAX,
    TAP_FRING_POS,
    TAP_N_IMPACTS,
    TAP_P,
    TAP_PHASE,
    TAP_RING,
    TAP_RING_MAX,
    TAP_RING_N,
    TAP_RING_POS,
    TAP_T_IMPACT,
    TAP_T_RELEASE,
    TAP_VARE,
    TAP_VARIN,
    TAP_VAROUT,
    TAP_VIN,
    TAP_VOUT,
    TAP_WIN,
    TAP_WIN_N,
    TAP_WIN_STRIDE,
    TAP_X,
    TPREV,
    X0,
    X1,
    state_size,
)

__all__ = ["indent_run", "slide_run", "tap_run", "warm_up"]


@njit(cache=True, inline="always")
def _accept(s, cfg, ti):
    """Time bookkeeping of one finite sample: -1 reject, 0 first sample, else dt (s)."""
    if s[INIT] == 0.0:
        s[INIT] = 1.0
        s[TPREV] = ti
        return 0.0
    dt = ti - s[TPREV]
    if not dt > 0.0:
        s[N_NONMONO] += 1.0
        return -1.0
    if dt > cfg[C_GAP]:
        s[N_GAPS] += 1.0
        s[N_MISSING] += max(0.0, math.floor(dt / cfg[C_PERIOD] + 0.5) - 1.0)
    if dt > s[MAX_GAP]:
        s[MAX_GAP] = dt
    s[TPREV] = ti
    return dt


@njit(cache=True)
def _cv_init(s, cfg, z):
    s[X0] = z
    s[X1] = 0.0
    s[P00] = cfg[C_SP2]
    s[P01] = 0.0
    s[P10] = 0.0
    s[P11] = cfg[C_SV0]


@njit(cache=True, inline="always")
def _q(q, dt):
    return q * (dt**3 / 3.0), q * (dt**2 / 2.0), q * dt


@njit(cache=True, inline="always")
def _cv_predict(s, dt, q):
    """filterpy ``predict(F, Q)`` of the constant-velocity filter, in place."""
    s[X0] = s[X0] + dt * s[X1]
    a00 = s[P00] + dt * s[P10]
    a01 = s[P01] + dt * s[P11]
    a10 = s[P10]
    a11 = s[P11]
    q00, q01, q11 = _q(q, dt)
    s[P00] = a00 + a01 * dt + q00
    s[P01] = a01 + q01
    s[P10] = a10 + a11 * dt + q01
    s[P11] = a11 + q11


@njit(cache=True)
def _cv_step(s, dt, z, r, q):
    """filterpy ``predict(F, Q)`` then ``update(z)`` of the constant-velocity filter.

    Returns the Kalman gain ``(k0, k1)`` (to run a second signal through the same filter).
    """
    _cv_predict(s, dt, q)
    x0 = s[X0]
    x1 = s[X1]
    p00 = s[P00]
    p01 = s[P01]
    p10 = s[P10]
    p11 = s[P11]
    y = z - x0
    si = 1.0 / (p00 + r)
    k0 = p00 * si
    k1 = p10 * si
    s[X0] = x0 + k0 * y
    s[X1] = x1 + k1 * y
    i00 = 1.0 - k0
    c00 = i00 * p00
    c01 = i00 * p01
    c10 = -k1 * p00 + p10
    c11 = -k1 * p01 + p11
    s[P00] = c00 * i00 + (k0 * r) * k0
    s[P01] = -c00 * k1 + c01 + (k0 * r) * k1
    s[P10] = c10 * i00 + (k1 * r) * k0
    s[P11] = -c10 * k1 + c11 + (k1 * r) * k1
    return k0, k1


@njit(cache=True)
def _gain_step(s, o, dt, z, k0, k1):
    """The mean update of a filter with the given gain, on the pair at ``s[o], s[o + 1]``."""
    x0 = s[o] + dt * s[o + 1]
    y = z - x0
    s[o] = x0 + k0 * y
    s[o + 1] = s[o + 1] + k1 * y


@njit(cache=True)
def _param_update(s, th, pth, n, h, z, r):
    """filterpy ``update(z, H=h)`` of an n-parameter filter stored at ``th`` / ``pth``."""
    _update_into(s, th, pth, n, h, z, r, np.empty(n * (2 + 2 * n)))


@njit(cache=True)
def _update_into(s, th, pth, n, h, z, r, w):
    """:func:`_param_update` with a scratch vector ``w`` of ``n (2 + 2 n)`` values (no allocation:
    the per-sample loops call it several times a sample)."""
    pht = w[:n]
    k = w[n : 2 * n]
    ikh = w[2 * n : 2 * n + n * n]
    c = w[2 * n + n * n :]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += s[pth + i * n + j] * h[j]
        pht[i] = acc
    hx = 0.0
    sv = 0.0
    for i in range(n):
        hx += h[i] * s[th + i]
        sv += h[i] * pht[i]
    si = 1.0 / (sv + r)
    y = z - hx
    for i in range(n):
        k[i] = pht[i] * si
        s[th + i] = s[th + i] + k[i] * y
    for i in range(n):
        for j in range(n):
            ikh[i * n + j] = (1.0 if i == j else 0.0) - k[i] * h[j]
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for m in range(n):
                acc += ikh[i * n + m] * s[pth + m * n + j]
            c[i * n + j] = acc
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for m in range(n):
                acc += c[i * n + m] * ikh[j * n + m]
            s[pth + i * n + j] = acc + (k[i] * r) * k[j]


@njit(cache=True, inline="always")
def _param_predict(s, cfg, pth, qth, n, ti):
    """Random walk: ``P += diag(q) * (t - t_last_update)`` (no-op before the first update)."""
    if s[N_UPDATES] > 0.0:
        dtp = ti - s[T_PARAM]
        for i in range(n):
            s[pth + i * n + i] += cfg[qth + i] * dtp


@njit(cache=True, inline="always")
def _contact(s, ti):
    s[N_CONTACT] += 1.0
    if s[STARTED] == 0.0:
        s[STARTED] = 1.0
        s[T_FIRST] = ti
    else:
        gap = ti - s[T_LAST]
        if gap > s[MAX_LOSS]:
            s[MAX_LOSS] = gap
    s[T_LAST] = ti


@njit(cache=True, inline="always")
def _indent_gate(s, cfg, f, p, ti, dt):
    """Contact bookkeeping of one accepted sample; True when the parameters are updated on it
    (in contact, unsaturated, after ``settle_s`` of uninterrupted contact)."""
    sat = abs(f) >= cfg[C_SAT]
    if sat:
        s[N_SAT] += 1.0
    if not f > cfg[C_CONTACT]:
        return False
    if s[STARTED] == 0.0:
        s[INDENT_XS] = p
        s[INDENT_RUN] = ti
    elif ti - s[T_LAST] > cfg[C_GAP]:
        s[INDENT_RUN] = ti
    _contact(s, ti)
    if sat:
        s[INDENT_RUN] = ti
        return False
    return dt > 0.0 and ti - s[INDENT_RUN] >= cfg[C_SETTLE]


@njit(cache=True)
def _projection_gate(s, cfg, f, ti, dt):
    """The projection's parameter update on a sample: every unsaturated sample from ``settle_s``
    after the first contact on, in contact or not (the least-squares fit it mirrors has no gate)."""
    return s[STARTED] == 1.0 and dt > 0.0 and abs(f) < cfg[C_SAT] and ti - s[T_FIRST] >= cfg[C_SETTLE]


@njit(cache=True)
def _indent_cascade(s, cfg, dt, ti, f, p, upd, h, w):
    """Cascade: kinematic state filter (the force through its gains), then the parameters
    on the filtered force against the filtered trajectory."""
    s[INDENT_PREV] = s[X0]
    s[INDENT_PREV + 1] = s[INDENT_FX]
    k0, k1 = _cv_step(s, dt, p, cfg[C_SP2], cfg[C_QACC])
    _gain_step(s, INDENT_FX, dt, f, k0, k1)
    if upd:
        _param_predict(s, cfg, INDENT_PTH, C_QTH, 3, ti)
        h[0] = 0.5 * (s[X0] + s[INDENT_PREV]) - s[INDENT_XS]
        h[1] = (s[X0] - s[INDENT_PREV]) / dt
        h[2] = 1.0
        z = 0.5 * (s[INDENT_FX] + s[INDENT_PREV + 1])
        _update_into(s, INDENT_TH, INDENT_PTH, 3, h, z, cfg[C_RF], w)
        s[N_UPDATES] += 1.0
        s[T_PARAM] = ti


@njit(cache=True, inline="always")
def _state_update(s, g0, g1, z, r):
    """filterpy ``update(z, H=h)`` of the 2-parameter filter at ``X0`` / ``P00``: the
    loops of :func:`_update_into` unrolled for n = 2, in their order of operations."""
    p00, p01 = s[P00 + 0], s[P00 + 1]
    p10, p11 = s[P00 + 2], s[P00 + 3]
    t0 = s[X0 + 0]
    t1 = s[X0 + 1]
    pht0 = (0.0 + p00 * g0) + p01 * g1
    pht1 = (0.0 + p10 * g0) + p11 * g1
    hx = (0.0 + g0 * t0) + g1 * t1
    sv = (0.0 + g0 * pht0) + g1 * pht1
    si = 1.0 / (sv + r)
    y = z - hx
    k0 = pht0 * si
    s[X0 + 0] = t0 + k0 * y
    k1 = pht1 * si
    s[X0 + 1] = t1 + k1 * y
    i00 = 1.0 - k0 * g0
    i01 = 0.0 - k0 * g1
    i10 = 0.0 - k1 * g0
    i11 = 1.0 - k1 * g1
    c00 = (0.0 + i00 * p00) + i01 * p10
    c01 = (0.0 + i00 * p01) + i01 * p11
    c10 = (0.0 + i10 * p00) + i11 * p10
    c11 = (0.0 + i10 * p01) + i11 * p11
    s[P00 + 0] = ((0.0 + c00 * i00) + c01 * i01) + (k0 * r) * k0
    s[P00 + 1] = ((0.0 + c00 * i10) + c01 * i11) + (k0 * r) * k1
    s[P00 + 2] = ((0.0 + c10 * i00) + c11 * i01) + (k1 * r) * k0
    s[P00 + 3] = ((0.0 + c10 * i10) + c11 * i11) + (k1 * r) * k1


@njit(cache=True, inline="always")
def _theta_update(s, h0, h1, h2, z, r):
    """filterpy ``update(z, H=h)`` of the 3-parameter filter at ``INDENT_TH`` / ``INDENT_PTH``: the
    loops of :func:`_update_into` unrolled for n = 3, in their order of operations."""
    p00, p01, p02 = s[INDENT_PTH + 0], s[INDENT_PTH + 1], s[INDENT_PTH + 2]
    p10, p11, p12 = s[INDENT_PTH + 3], s[INDENT_PTH + 4], s[INDENT_PTH + 5]
    p20, p21, p22 = s[INDENT_PTH + 6], s[INDENT_PTH + 7], s[INDENT_PTH + 8]
    t0 = s[INDENT_TH + 0]
    t1 = s[INDENT_TH + 1]
    t2 = s[INDENT_TH + 2]
    pht0 = ((0.0 + p00 * h0) + p01 * h1) + p02 * h2
    pht1 = ((0.0 + p10 * h0) + p11 * h1) + p12 * h2
    pht2 = ((0.0 + p20 * h0) + p21 * h1) + p22 * h2
    hx = ((0.0 + h0 * t0) + h1 * t1) + h2 * t2
    sv = ((0.0 + h0 * pht0) + h1 * pht1) + h2 * pht2
    si = 1.0 / (sv + r)
    y = z - hx
    k0 = pht0 * si
    s[INDENT_TH + 0] = t0 + k0 * y
    k1 = pht1 * si
    s[INDENT_TH + 1] = t1 + k1 * y
    k2 = pht2 * si
    s[INDENT_TH + 2] = t2 + k2 * y
    i00 = 1.0 - k0 * h0
    i01 = 0.0 - k0 * h1
    i02 = 0.0 - k0 * h2
    i10 = 0.0 - k1 * h0
    i11 = 1.0 - k1 * h1
    i12 = 0.0 - k1 * h2
    i20 = 0.0 - k2 * h0
    i21 = 0.0 - k2 * h1
    i22 = 1.0 - k2 * h2
    c00 = ((0.0 + i00 * p00) + i01 * p10) + i02 * p20
    c01 = ((0.0 + i00 * p01) + i01 * p11) + i02 * p21
    c02 = ((0.0 + i00 * p02) + i01 * p12) + i02 * p22
    c10 = ((0.0 + i10 * p00) + i11 * p10) + i12 * p20
    c11 = ((0.0 + i10 * p01) + i11 * p11) + i12 * p21
    c12 = ((0.0 + i10 * p02) + i11 * p12) + i12 * p22
    c20 = ((0.0 + i20 * p00) + i21 * p10) + i22 * p20
    c21 = ((0.0 + i20 * p01) + i21 * p11) + i22 * p21
    c22 = ((0.0 + i20 * p02) + i21 * p12) + i22 * p22
    s[INDENT_PTH + 0] = (((0.0 + c00 * i00) + c01 * i01) + c02 * i02) + (k0 * r) * k0
    s[INDENT_PTH + 1] = (((0.0 + c00 * i10) + c01 * i11) + c02 * i12) + (k0 * r) * k1
    s[INDENT_PTH + 2] = (((0.0 + c00 * i20) + c01 * i21) + c02 * i22) + (k0 * r) * k2
    s[INDENT_PTH + 3] = (((0.0 + c10 * i00) + c11 * i01) + c12 * i02) + (k1 * r) * k0
    s[INDENT_PTH + 4] = (((0.0 + c10 * i10) + c11 * i11) + c12 * i12) + (k1 * r) * k1
    s[INDENT_PTH + 5] = (((0.0 + c10 * i20) + c11 * i21) + c12 * i22) + (k1 * r) * k2
    s[INDENT_PTH + 6] = (((0.0 + c20 * i00) + c21 * i01) + c22 * i02) + (k2 * r) * k0
    s[INDENT_PTH + 7] = (((0.0 + c20 * i10) + c21 * i11) + c22 * i12) + (k2 * r) * k1
    s[INDENT_PTH + 8] = (((0.0 + c20 * i20) + c21 * i21) + c22 * i22) + (k2 * r) * k2


@njit(cache=True, inline="always")
def _quad2(s, o, g0, g1, st=1):
    """``g P g'`` of the 2 x 2 covariance at ``o`` (elements ``st`` apart), in filterpy's order
    (``H (P H')``)."""
    r0 = (0.0 + s[o] * g0) + s[o + st] * g1
    r1 = (0.0 + s[o + 2 * st] * g0) + s[o + 3 * st] * g1
    return (0.0 + g0 * r0) + g1 * r1


@njit(cache=True, inline="always")
def _quad3(s, o, h0, h1, h2):
    """``h P h'`` of the 3 x 3 covariance at ``o``, in filterpy's order (``H (P H')``)."""
    r0 = ((0.0 + s[o] * h0) + s[o + 1] * h1) + s[o + 2] * h2
    r1 = ((0.0 + s[o + 3] * h0) + s[o + 4] * h1) + s[o + 5] * h2
    r2 = ((0.0 + s[o + 6] * h0) + s[o + 7] * h1) + s[o + 8] * h2
    return ((0.0 + h0 * r0) + h1 * r1) + h2 * r2


# -- the smoother's slots: field f of ring position q at INDENT_LAG + f * (lag + 1) + q (layout) --
#
# A pass over the slots updates consecutive ring positions with vector loads, stores and IEEE
# multiplies, adds and subtracts, lane by lane the scalar operations of one slot in their order
# (no fast-math, no contraction: the bytes of the scalar loop, tests/estimators/test_indent_kernel.py).
# numba does not vectorise the loop itself (the ten fields of one array may alias, and its
# SLP vectoriser is off), hence the intrinsic.


def _slots_block(width: int):
    """An intrinsic that updates ring positions ``q .. q + width - 1`` by a measurement; when
    ``shift``, each slot's time update ``P_0j = F P_0,j-1`` first (selected, not branched)."""

    @intrinsic
    def block(typingctx, s, n, q, g0, g1, u0, u1, si, y, dt, shift):
        sig = types.void(s, n, q, g0, g1, u0, u1, si, y, dt, shift)

        def codegen(context, builder, signature, args):
            sv, nv, qv, *scalars, shv = args
            data = context.make_array(signature.args[0])(context, builder, sv).data
            vt = ir.VectorType(ir.DoubleType(), width)
            i32, i64 = ir.IntType(32), ir.IntType(64)
            zeros = ir.Constant(ir.VectorType(i32, width), [0] * width)

            def splat(x):
                v = builder.insert_element(ir.Constant(vt, ir.Undefined), x, ir.Constant(i32, 0))
                return builder.shuffle_vector(v, ir.Constant(vt, ir.Undefined), zeros)

            g0s, g1s, u0s, u1s, sis, ys, dts = (splat(x) for x in scalars)
            base = builder.add(ir.Constant(i64, INDENT_LAG), qv)
            ptrs = [builder.bitcast(builder.gep(data, [builder.add(base, builder.mul(nv, ir.Constant(i64, f)))]),
                    vt.as_pointer()) for f in range(LAG_F)]
            x0, x1, j00, j01, j10, j11, a00, a01, a10, a11 = (builder.load(p, align=8) for p in ptrs)
            fm, fa, fs = builder.fmul, builder.fadd, builder.fsub
            on = builder.icmp_unsigned("!=", shv, ir.Constant(shv.type, 0))
            a00 = builder.select(on, fa(a00, fm(dts, a10)), a00)  # P_0j = F P_0,j-1 (one sample back)
            a01 = builder.select(on, fa(a01, fm(dts, a11)), a01)
            c0 = fa(fm(a00, g0s), fm(a10, g1s))  # P_0j' g'
            c1 = fa(fm(a01, g0s), fm(a11, g1s))
            out = (fa(x0, fm(fm(c0, sis), ys)), fa(x1, fm(fm(c1, sis), ys)),
                   fs(j00, fm(fm(c0, c0), sis)), fs(j01, fm(fm(c0, c1), sis)),
                   fs(j10, fm(fm(c1, c0), sis)), fs(j11, fm(fm(c1, c1), sis)),
                   fs(a00, fm(fm(u0s, c0), sis)), fs(a01, fm(fm(u0s, c1), sis)),
                   fs(a10, fm(fm(u1s, c0), sis)), fs(a11, fm(fm(u1s, c1), sis)))
            for v, p in zip(out, ptrs):
                builder.store(v, p, align=8)
            return context.get_dummy_value()

        return sig, codegen

    return block


_slots1, _slots2, _slots4, _slots8 = (_slots_block(w) for w in (1, 2, 4, 8))


@njit(cache=True, inline="always")
def _slots(s, n, lo, hi, g0, g1, u0, u1, si, y, dt, shift):
    """Ring positions ``lo .. hi - 1`` (8 at a time, then the rest)."""
    q = lo
    while q + 8 <= hi:
        _slots8(s, n, q, g0, g1, u0, u1, si, y, dt, shift)
        q += 8
    if q + 4 <= hi:
        _slots4(s, n, q, g0, g1, u0, u1, si, y, dt, shift)
        q += 4
    if q + 2 <= hi:
        _slots2(s, n, q, g0, g1, u0, u1, si, y, dt, shift)
        q += 2
    if q < hi:
        _slots1(s, n, q, g0, g1, u0, u1, si, y, dt, shift)


@njit(cache=True, inline="always")
def _lag_pass(s, head, lag, nlag, g0, g1, z, r, dt, shift):
    """What a measurement ``z = g x + noise(r)`` of the current state tells of the past ones (the
    augmented filter's update, blocks of the past states; before the state's own update: it needs
    the prior ``x``, ``P``). With ``shift``, slots 1 to ``nlag`` first take their time update
    (``P_0j = F P_0,j-1``; :func:`_lag_predict` put ``P_00`` in slot 1), so one pass does both.
    Slots 1..nlag are ring positions head+1 .. head+nlag: one run, or two where it wraps."""
    u0 = s[P00] * g0 + s[P01] * g1  # P_00 g'
    u1 = s[P10] * g0 + s[P11] * g1
    si = 1.0 / (g0 * u0 + g1 * u1 + r)
    y = z - (g0 * s[X0] + g1 * s[X1])
    if nlag == 0:
        return
    n = lag + 1
    first = head + 1
    last = head + nlag
    _slots(s, n, first, min(last, lag) + 1, g0, g1, u0, u1, si, y, dt, shift)
    _slots(s, n, max(first, n) - n, last - n + 1, g0, g1, u0, u1, si, y, dt, shift)


@njit(cache=True, inline="always")
def _lag_predict(s, dt, lag):
    """The smoother's time update, before the state filter's: the ring turns one position (the
    oldest slot becomes slot 0, whose state and covariances are cleared: slot 0 holds only the
    current sample's force, time and flag), slot 1 takes the current state, ``P_11 = P_00`` and
    ``P_01 = P_00`` (``F`` is applied by the first :func:`_lag_pass`). Returns the new head."""
    old = int(s[INDENT_HEAD])
    head = old - 1 if old > 0 else lag
    s[INDENT_HEAD] = head
    n = lag + 1
    o = INDENT_LAG + head
    for f in range(LAG_F):
        s[o + f * n] = 0.0
    o = INDENT_LAG + old  # slot 0 before, slot 1 now: its force, time and flag stay
    a00, a01, a10, a11 = s[P00], s[P01], s[P10], s[P11]
    s[o + LAG_X * n] = s[X0]
    s[o + (LAG_X + 1) * n] = s[X1]
    s[o + LAG_PJJ * n] = a00
    s[o + (LAG_PJJ + 1) * n] = a01
    s[o + (LAG_PJJ + 2) * n] = a10
    s[o + (LAG_PJJ + 3) * n] = a11
    s[o + LAG_P0J * n] = a00
    s[o + (LAG_P0J + 1) * n] = a01
    s[o + (LAG_P0J + 2) * n] = a10
    s[o + (LAG_P0J + 3) * n] = a11
    if s[INDENT_NLAG] < lag:
        s[INDENT_NLAG] += 1.0
    return head


@njit(cache=True, inline="always")
def _indent_dual(s, cfg, dt, ti, f, p, upd, h, g, w):
    """Dual filter (Wan & Nelson), each filter updated with the other's latest estimate: both
    time updates; the state filter's position update; the parameter filter's update on a force
    through that state (``lag`` samples back: the fixed-lag smoothed state and the force of
    that sample); then the state filter's force update through those parameters.
    Each force measurement's variance is inflated by the other filter's covariance."""
    lag = int(cfg[C_LAG])
    sp2 = cfg[C_SP2]
    if lag > 0:
        head = _lag_predict(s, dt, lag)
        _cv_predict(s, dt, cfg[C_QACC])
        nlag = int(s[INDENT_NLAG])
        _lag_pass(s, head, lag, nlag, 1.0, 0.0, p, sp2, dt, True)
        _state_update(s, 1.0, 0.0, p, sp2)
        n = lag + 1
        o = INDENT_LAG + head  # slot 0: this sample's force, time, update flag
        s[o + LAG_F * n] = f
        s[o + LAG_T * n] = ti
        s[o + LAG_UPD * n] = 1.0 if upd else 0.0
        o = INDENT_LAG + (head - 1 if head > 0 else lag)  # slot lag
        if nlag == lag and s[o + LAG_UPD * n] == 1.0:
            _dual_param_update(s, cfg, s[o + LAG_X * n], s[o + (LAG_X + 1) * n], o + LAG_PJJ * n, n,
                               s[o + LAG_F * n], s[o + LAG_T * n])
    else:
        _cv_predict(s, dt, cfg[C_QACC])
        _state_update(s, 1.0, 0.0, p, sp2)
        if upd:
            _dual_param_update(s, cfg, s[X0], s[X1], P00, 1, f, ti)
    if upd and s[N_UPDATES] > 0.0 and cfg[C_METHOD] == 1.0:  # the projection has no force row
        h0 = s[X0] - s[INDENT_XS]
        h1 = s[X1]
        k = s[INDENT_TH]
        rx = cfg[C_RF] + _quad3(s, INDENT_PTH, h0, h1, 1.0)  # the force row of the state filter
        g0 = k
        g1 = s[INDENT_TH + 1]
        z = f - s[INDENT_TH + 2] + k * s[INDENT_XS]
        if lag > 0:
            _lag_pass(s, int(s[INDENT_HEAD]), lag, int(s[INDENT_NLAG]), g0, g1, z, rx, dt, False)
        _state_update(s, g0, g1, z, rx)


@njit(cache=True, inline="always")
def _dual_param_update(s, cfg, x0, x1, pxx, st, f, tf):
    """The dual's parameter filter on force ``f`` at time ``tf`` through the state ``(x0, x1)``
    of covariance ``s[pxx], s[pxx + st], ...`` (row major, elements ``st`` apart)."""
    _param_predict(s, cfg, INDENT_PTH, C_QTH, 3, tf)
    rth = cfg[C_RF] + _quad2(s, pxx, s[INDENT_TH], s[INDENT_TH + 1], st)  # the parameter filter's measurement
    _theta_update(s, x0 - s[INDENT_XS], x1, 1.0, f, rth)
    s[N_UPDATES] += 1.0
    s[T_PARAM] = tf


@njit(cache=True, nogil=True)
def indent_run(s, cfg, t, fn, pn, vals, var):
    """Indentation over one batch: state filter on the normal position, parameters (k, b, f0);
    ``cfg[C_METHOD]`` 1 is the dual filter, 0 the cascade, 2 the projection (the dual's smoother
    and parameter filter without the state filter's force row).

    Writes stiffness / viscosity to ``vals[:, 0:2]`` and their variances to ``var``.
    """
    h = np.empty(3)
    g = np.empty(2)
    w = np.empty(3 * (2 + 2 * 3))  # scratch of the updates (3 parameters; the state's 2 fit)
    dual = cfg[C_METHOD] != 0.0  # the dual and the projection share the smoother
    for i in range(t.shape[0]):
        s[N_SAMPLES] += 1.0
        f = fn[i]
        p = pn[i]
        ti = t[i]
        if math.isfinite(f) and math.isfinite(p):
            dt = _accept(s, cfg, ti)
            upd = _indent_gate(s, cfg, f, p, ti, dt) if dt >= 0.0 else False
            if cfg[C_METHOD] == 2.0:
                upd = _projection_gate(s, cfg, f, ti, dt)
            if dt == 0.0:
                _cv_init(s, cfg, p)
                s[INDENT_FX] = f
                s[INDENT_FX + 1] = 0.0
                if dual and cfg[C_LAG] > 0.0:  # the smoother starts afresh with the state filter
                    s[INDENT_NLAG] = 0.0
                    n = int(cfg[C_LAG]) + 1
                    o = INDENT_LAG + int(s[INDENT_HEAD])
                    s[o + LAG_F * n] = f
                    s[o + LAG_T * n] = ti
                    s[o + LAG_UPD * n] = 0.0
            elif dt > 0.0:
                if dual:
                    _indent_dual(s, cfg, dt, ti, f, p, upd, h, g, w)
                else:
                    _indent_cascade(s, cfg, dt, ti, f, p, upd, h, w)
        else:
            s[N_NONFINITE] += 1.0
        if s[N_UPDATES] > 0.0:
            vals[i, 0] = s[INDENT_TH]
            vals[i, 1] = s[INDENT_TH + 1]
            var[i, 0] = s[INDENT_PTH]
            var[i, 1] = s[INDENT_PTH + 4]
        else:
            vals[i, 0] = np.nan
            vals[i, 1] = np.nan
            var[i, 0] = np.nan
            var[i, 1] = np.nan


@njit(cache=True, nogil=True)
def slide_run(s, cfg, t, fn, ft, pt, vals, var):
    """Friction filter over one batch: state filter on the tangential position, ``|F_t| = mu F_n``."""
    h = np.empty(1)
    sp2 = cfg[C_SP2]
    q = cfg[C_QACC]
    rf = cfg[C_RF]
    for i in range(t.shape[0]):
        s[N_SAMPLES] += 1.0
        f = fn[i]
        g = ft[i]
        p = pt[i]
        ti = t[i]
        if math.isfinite(f) and math.isfinite(g) and math.isfinite(p):
            dt = _accept(s, cfg, ti)
            if dt == 0.0:
                _cv_init(s, cfg, p)
            elif dt > 0.0:
                _cv_step(s, dt, p, sp2, q)
            if dt >= 0.0:
                sat = abs(f) >= cfg[C_SAT] or abs(g) >= cfg[C_SAT]
                if sat:
                    s[N_SAT] += 1.0
                if f > cfg[C_CONTACT]:
                    _contact(s, ti)
                    if not sat and abs(s[X1]) >= cfg[C_MINSPEED]:
                        _param_predict(s, cfg, SLIDE_PTH, C_QMU, 1, ti)
                        h[0] = f
                        _param_update(s, SLIDE_TH, SLIDE_PTH, 1, h, abs(g), rf)
                        s[N_UPDATES] += 1.0
                        s[T_PARAM] = ti
        else:
            s[N_NONFINITE] += 1.0
        if s[N_UPDATES] > 0.0:
            vals[i, 0] = s[SLIDE_TH]
            var[i, 0] = s[SLIDE_PTH]
        else:
            vals[i, 0] = np.nan
            var[i, 0] = np.nan


@njit(cache=True)
def _ca_predict(s, dt, q):
    """filterpy ``predict(F, Q)`` of the constant-acceleration filter at ``TAP_X`` / ``TAP_P``."""
    f = np.zeros((3, 3))
    f[0, 0] = 1.0
    f[0, 1] = dt
    f[0, 2] = 0.5 * dt * dt
    f[1, 1] = 1.0
    f[1, 2] = dt
    f[2, 2] = 1.0
    qm = np.empty((3, 3))
    qm[0, 0] = dt**5 / 20.0
    qm[0, 1] = dt**4 / 8.0
    qm[0, 2] = dt**3 / 6.0
    qm[1, 1] = dt**3 / 3.0
    qm[1, 2] = dt**2 / 2.0
    qm[2, 2] = dt
    qm[1, 0] = qm[0, 1]
    qm[2, 0] = qm[0, 2]
    qm[2, 1] = qm[1, 2]
    x = np.empty(3)
    for i in range(3):
        acc = 0.0
        for j in range(3):
            acc += f[i, j] * s[TAP_X + j]
        x[i] = acc
    a = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for m in range(3):
                acc += f[i, m] * s[TAP_P + 3 * m + j]
            a[i, j] = acc
    for i in range(3):
        s[TAP_X + i] = x[i]
        for j in range(3):
            acc = 0.0
            for m in range(3):
                acc += a[i, m] * f[j, m]
            s[TAP_P + 3 * i + j] = acc + qm[i, j] * q


@njit(cache=True)
def _ca_fit(s, cfg, offs, t_target):
    """Constant-acceleration filter over the (position, time) entries at ``offs``, in order,
    then predicted to ``t_target``; returns the velocity along the entries' time direction
    and its variance."""
    sp2 = cfg[C_SP2]
    q = cfg[C_QACC]
    h = np.zeros(3)
    h[0] = 1.0
    o = offs[0]
    s[TAP_X] = s[o]
    s[TAP_X + 1] = 0.0
    s[TAP_X + 2] = 0.0
    for i in range(9):
        s[TAP_P + i] = 0.0
    s[TAP_P] = sp2
    s[TAP_P + 4] = cfg[C_SV0]
    s[TAP_P + 8] = cfg[C_SA0]
    t_prev = s[o + 1]
    for k in range(1, offs.shape[0]):
        o = offs[k]
        _ca_predict(s, abs(s[o + 1] - t_prev), q)
        _param_update(s, TAP_X, TAP_P, 3, h, s[o], sp2)
        t_prev = s[o + 1]
    dt = abs(t_target - t_prev)
    if dt > 0.0:
        _ca_predict(s, dt, q)
    return s[TAP_X + 1], s[TAP_P + 4]


@njit(cache=True)
def _tap_offset_push(s, cfg, f):
    """Keep ``f`` in the offset ring (the last ``C_OFFSET + guard`` free-space forces) and its sum."""
    m = int(cfg[C_OFFSET]) + int(cfg[C_GUARD])
    pos = int(s[TAP_FRING_POS])
    if s[TAP_BIAS_N] >= m:
        s[TAP_BIAS_SUM] -= s[TAP_FRING + (pos - m) % TAP_FRING_MAX]
    else:
        s[TAP_BIAS_N] += 1.0
    s[TAP_FRING + pos] = f
    s[TAP_BIAS_SUM] += f
    s[TAP_FRING_POS] = float((pos + 1) % TAP_FRING_MAX)


@njit(cache=True)
def _tap_offset_freeze(s, cfg):
    """The offset for the rest of the trial: the mean of the ring's forces before the last
    ``guard`` (summed afresh, so it depends on nothing older than the ring)."""
    guard = int(cfg[C_GUARD])
    nf = int(s[TAP_BIAS_N])
    n = nf - guard
    if n <= 0:
        s[TAP_BIAS] = s[TAP_BIAS_SUM] / nf if nf > 0 else 0.0
        return
    start = int(s[TAP_FRING_POS]) - nf
    acc = 0.0
    for k in range(n):
        acc += s[TAP_FRING + (start + k) % TAP_FRING_MAX]
    s[TAP_BIAS] = acc / n


@njit(cache=True)
def _tap_impact(s, cfg, ti):
    """Approach velocity at the impact sample from the ring (all but the last ``guard``)."""
    guard = int(cfg[C_GUARD])
    n = int(s[TAP_RING_N]) - guard
    if n < int(cfg[C_MINWIN]):
        s[TAP_VIN] = np.nan
        s[TAP_VARIN] = np.nan
        return
    start = int(s[TAP_RING_POS]) - int(s[TAP_RING_N])
    offs = np.empty(n, dtype=np.int64)
    for k in range(n):
        offs[k] = TAP_RING + 2 * ((start + k) % TAP_RING_MAX)
    v, pv = _ca_fit(s, cfg, offs, ti)
    s[TAP_VIN] = v
    s[TAP_VARIN] = pv


@njit(cache=True)
def _tap_finish_window(s, cfg):
    """Rebound velocity at the release sample: the filter over the window backwards in time
    (last sample first, the first ``guard`` samples left out). Sets the restitution; phase 3."""
    guard = int(cfg[C_GUARD])
    n = int(s[TAP_WIN_N]) - guard
    offs = np.empty(n, dtype=np.int64)
    for k in range(n):
        offs[k] = TAP_WIN + TAP_WIN_STRIDE * (int(s[TAP_WIN_N]) - 1 - k)
    w, pw = _ca_fit(s, cfg, offs, s[TAP_WIN + 1])
    vout = -w
    vin = s[TAP_VIN]
    e = -vout / vin
    s[TAP_VOUT] = vout
    s[TAP_VAROUT] = pw
    s[TAP_E] = e
    s[TAP_VARE] = (pw + e * e * s[TAP_VARIN]) / (vin * vin)
    s[TAP_PHASE] = 3.0


@njit(cache=True, nogil=True)
def tap_run(s, cfg, t, fn, pn, vals, var):
    """Impact state machine over one batch; restitution in ``vals[:, 0]`` once the rebound is seen.

    Phases: 0 approach (positions kept in a ring, the free-space forces in a second one
    whose mean is the sensor offset, frozen at the impact), 1 in contact, 2 rebound window, 3 done, 4 failed (a new contact cut
    the rebound window short). Forces are compared with the thresholds after removing
    the offset.
    """
    cap = int(cfg[C_CAPACITY])
    keep = min(int(cfg[C_APPROACH]) + int(cfg[C_GUARD]), TAP_RING_MAX)
    for i in range(t.shape[0]):
        s[N_SAMPLES] += 1.0
        f = fn[i]
        p = pn[i]
        ti = t[i]
        if math.isfinite(f) and math.isfinite(p):
            dt = _accept(s, cfg, ti)
            if dt >= 0.0:
                if abs(f) >= cfg[C_SAT]:
                    s[N_SAT] += 1.0
                phase = s[TAP_PHASE]
                if phase == 0.0:
                    bias = s[TAP_BIAS_SUM] / s[TAP_BIAS_N] if s[TAP_BIAS_N] > 0.0 else 0.0
                else:
                    bias = s[TAP_BIAS]
                fc = f - bias
                if phase == 0.0:
                    if fc > cfg[C_CONTACT]:
                        _contact(s, ti)
                        s[TAP_N_IMPACTS] = 1.0
                        s[TAP_T_IMPACT] = ti
                        s[TAP_PHASE] = 1.0
                        _tap_offset_freeze(s, cfg)
                        _tap_impact(s, cfg, ti)
                    else:
                        _tap_offset_push(s, cfg, f)
                        pos = int(s[TAP_RING_POS])
                        s[TAP_RING + 2 * pos] = p
                        s[TAP_RING + 2 * pos + 1] = ti
                        s[TAP_RING_POS] = float((pos + 1) % TAP_RING_MAX)
                        if s[TAP_RING_N] < keep:
                            s[TAP_RING_N] += 1.0
                elif phase == 1.0:
                    if fc > cfg[C_RELEASE]:
                        _contact(s, ti)
                    else:
                        s[TAP_PHASE] = 2.0
                        s[TAP_T_RELEASE] = ti
                        s[TAP_CONTACT_S] = ti - s[TAP_T_IMPACT]
                        s[TAP_WIN] = p
                        s[TAP_WIN + 1] = ti
                        s[TAP_WIN_N] = 1.0
                elif phase == 2.0:
                    if fc > cfg[C_CONTACT]:
                        s[TAP_N_IMPACTS] += 1.0
                        if s[TAP_WIN_N] - cfg[C_GUARD] >= cfg[C_MINWIN]:
                            _tap_finish_window(s, cfg)
                        else:
                            s[TAP_PHASE] = 4.0
                    else:
                        k = int(s[TAP_WIN_N])
                        s[TAP_WIN + TAP_WIN_STRIDE * k] = p
                        s[TAP_WIN + TAP_WIN_STRIDE * k + 1] = ti
                        s[TAP_WIN_N] = k + 1.0
                        if ti - s[TAP_T_RELEASE] >= cfg[C_WINDOW] or k + 1 >= cap:
                            _tap_finish_window(s, cfg)
        else:
            s[N_NONFINITE] += 1.0
        if s[TAP_PHASE] == 3.0:
            vals[i, 0] = s[TAP_E]
            var[i, 0] = s[TAP_VARE]
        else:
            vals[i, 0] = np.nan
            var[i, 0] = np.nan


def warm_up() -> None:
    """Compile (or load from the cache) every kernel on a tiny input."""
    cfg = np.ones(CFG_SIZE)
    t = np.arange(3, dtype=np.float64) * 1e-3
    x = np.zeros(3)
    out = np.empty((3, 2))
    indent_run(np.zeros(state_size("indent", lag=1)), cfg, t, x, x, out, out.copy())
    o1 = np.empty((3, 1))
    slide_run(np.zeros(SLIDE_SIZE), cfg, t, x, x, x, o1, o1.copy())
    tap_run(np.zeros(state_size("tap", 4)), cfg, t, x, x, o1, o1.copy())
