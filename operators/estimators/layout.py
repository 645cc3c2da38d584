"""Layout of the estimator state vectors, shared by both backends.

Every estimator keeps its whole state in one flat ``float64`` vector (the
numba kernels in :mod:`streamosr_haptics.operators.estimators.fast` work on it in place, the
filterpy reference in :mod:`streamosr_haptics.operators.estimators.reference` mirrors its filter
matrices into it). One layout means one snapshot format and one piece of code
that turns the counters into validity reasons, whatever the backend.

>>> state_size("indent") > INDENT_PTH
True
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "COMMON",
    "INDENT_FX",
    "INDENT_HEAD",
    "INDENT_LAG",
    "INDENT_NLAG",
    "INDENT_PREV",
    "INDENT_PTH",
    "INDENT_RUN",
    "INDENT_SIZE",
    "INDENT_TH",
    "INDENT_XS",
    "LAG_MAX",
    "LAYOUT",
    "LAG_STRIDE",
    "SLIDE_PTH",
    "SLIDE_SIZE",
    "SLIDE_TH",
    "TAP_E",
    "TAP_PHASE",
    "TAP_RING",
    "TAP_RING_MAX",
    "TAP_WIN",
    "lag_view",
    "state_size",
    "upgrade_indent",
]

# -- common to all primitives: the kinematic state filter and the counters ----------
INIT = 0  # 1 once the state filter holds a sample
TPREV = 1  # time of the last accepted sample (s from trial start)
X0, X1 = 2, 3  # state filter mean: position (m), velocity (m/s)
P00, P01, P10, P11 = 4, 5, 6, 7  # state filter covariance
N_SAMPLES = 8  # samples seen
N_NONFINITE = 9  # samples skipped for NaN / inf
N_NONMONO = 10  # samples skipped for a stamp not after the previous one
N_GAPS = 11  # intervals longer than 1.5 nominal sample periods
MAX_GAP = 12  # longest interval between accepted samples (s)
N_SAT = 13  # samples at or beyond the force saturation level
N_CONTACT = 14  # samples in contact
STARTED = 15  # 1 after the first contact
T_FIRST = 16  # time of the first contact (s)
T_LAST = 17  # time of the last contact sample (s)
MAX_LOSS = 18  # longest loss of contact after the first contact (s)
N_UPDATES = 19  # parameter-filter updates
T_PARAM = 20  # time of the last parameter-filter update (s)
N_MISSING = 21  # samples estimated missing inside gaps

COMMON = {
    "init": INIT, "t_prev": TPREV, "n_samples": N_SAMPLES, "n_nonfinite": N_NONFINITE,
    "n_nonmonotonic": N_NONMONO, "n_gaps": N_GAPS, "max_gap_s": MAX_GAP, "n_saturated": N_SAT,
    "n_contact": N_CONTACT, "max_contact_loss_s": MAX_LOSS, "n_updates": N_UPDATES,
    "n_missing": N_MISSING,
}

# -- indent: surface position, parameters (k, b, f0) and their covariance -------------
INDENT_XS = 24
INDENT_TH = 25  # 3 values
INDENT_PTH = 28  # 3 x 3, row major
INDENT_FX = 37  # the force through the state filter's gains: value, rate
INDENT_RUN = 39  # start of the current run of contact samples (s)
INDENT_PREV = 40  # previous filtered position and filtered force
INDENT_NLAG = 42  # dual: lag slots filled (0 after a re-initialisation of the state filter)
INDENT_HEAD = 43  # dual: where slot 0 of the smoother's ring is (0 in states written before the ring)
INDENT_SIZE = 44
#: dual's fixed-lag smoother: slots j = 0..lag from INDENT_LAG on, each of LAG_STRIDE fields: the
#: sample j steps back's smoothed state (2), its covariance P_jj (2 x 2), the cross covariance
#: P_0j of the current state with it (2 x 2), and that sample's force, time and update flag
#: (slot 0: the current sample's force, time and flag only; its state is the filter's). The slots
#: are a ring of lag + 1 positions, slot j at position ``q = (head + j) mod (lag + 1)`` with
#: ``head = s[INDENT_HEAD]`` (a time update turns the ring instead of moving every slot), and each
#: field is contiguous over the positions: field f of position q at ``INDENT_LAG + f (lag + 1) + q``
#: (:func:`lag_view`), so a pass over the slots is a pass over vectors. States written before this
#: layout (``LAYOUT`` 1: slot j at ``INDENT_LAG + j LAG_STRIDE``, field f after it) are converted
#: on loading (:func:`upgrade_indent`).
INDENT_LAG = INDENT_SIZE
LAG_X, LAG_PJJ, LAG_P0J, LAG_F, LAG_T, LAG_UPD = 0, 2, 6, 10, 11, 12
LAG_STRIDE = 13
#: the largest ``lag_samples``
LAG_MAX = 200
#: the indentation state's layout version (1: the smoother's slots one after another)
LAYOUT = 2

# -- slide: friction coefficient and its variance ---------------------------------------
SLIDE_TH = 24
SLIDE_PTH = 25
SLIDE_SIZE = 28

# -- tap: impact state machine, approach ring, rebound window -----------------------------
TAP_PHASE = 24  # 0 approach, 1 contact, 2 rebound window, 3 done, 4 failed
TAP_VIN, TAP_VARIN = 25, 26
TAP_T_IMPACT, TAP_T_RELEASE = 27, 28
TAP_VOUT, TAP_VAROUT = 29, 30
TAP_E, TAP_VARE = 31, 32
TAP_RING_N, TAP_RING_POS = 33, 34  # ring fill and next write position
TAP_WIN_N = 35  # samples in the rebound window
TAP_N_IMPACTS = 36  # contacts that started (a second one ends the rebound window)
TAP_CONTACT_S = 37  # duration of the first contact (s)
TAP_BIAS_SUM, TAP_BIAS_N = 38, 39  # free-space force: sum and count of the offset ring's entries
TAP_X = 40  # constant-acceleration filter: 3 means then 3 x 3 covariance (scratch)
TAP_P = 43
TAP_RING = 52  # ring of (position, time) of the approach, TAP_RING_MAX entries
TAP_RING_MAX = 128
TAP_FRING_POS = TAP_RING + 2 * TAP_RING_MAX  # the offset ring's next write position
TAP_BIAS = TAP_FRING_POS + 1  # the offset frozen at the impact
TAP_FRING = TAP_BIAS + 1  # ring of the free-space forces before the impact, TAP_FRING_MAX entries
TAP_FRING_MAX = 256
TAP_WIN = TAP_FRING + TAP_FRING_MAX  # rebound window entries: position, time
TAP_WIN_STRIDE = 2


def lag_view(s: np.ndarray, lag: int) -> np.ndarray:
    """The smoother's fields of state ``s`` as a ``(LAG_STRIDE, lag + 1)`` view: ``[field, ring
    position]``.

    >>> s = np.zeros(state_size("indent", lag=3))
    >>> lag_view(s, 3).shape
    (13, 4)
    """
    return s[INDENT_LAG : INDENT_LAG + LAG_STRIDE * (lag + 1)].reshape(LAG_STRIDE, lag + 1)


def upgrade_indent(s: np.ndarray, lag: int, layout: int) -> np.ndarray:
    """An indentation state of ``layout`` in the current one (a copy when it changes).

    >>> old = np.arange(state_size("indent", lag=1), dtype=float)
    >>> new = upgrade_indent(old, 1, 1)
    >>> bool(lag_view(new, 1)[LAG_T, 1] == old[INDENT_LAG + LAG_STRIDE + LAG_T])
    True
    """
    if layout >= LAYOUT or not lag:
        return s
    out = s.copy()
    slots = s[INDENT_LAG : INDENT_LAG + LAG_STRIDE * (lag + 1)].reshape(lag + 1, LAG_STRIDE)
    lag_view(out, lag)[:] = slots.T
    return out


def state_size(primitive: str, window_capacity: int = 0, lag: int = 0) -> int:
    """Length of the state vector of ``primitive`` (tap: with its window capacity; indent: with
    its smoother's lag slots)."""
    if primitive == "indent":
        return INDENT_LAG + (LAG_STRIDE * (lag + 1) if lag else 0)
    if primitive == "slide":
        return SLIDE_SIZE
    if primitive == "tap":
        return TAP_WIN + TAP_WIN_STRIDE * window_capacity
    raise ValueError(f"unknown primitive {primitive!r}; expected tap, indent or slide")

# -- settings vectors (``cfg``) handed to the kernels ------------------------------------
C_SP2 = 0  # position measurement variance (m^2)
C_QACC = 1  # white-noise acceleration spectral density ((m/s^2)^2 / Hz)
C_SV0 = 2  # initial velocity variance ((m/s)^2)
C_GAP = 3  # an interval longer than this is a gap (s)
C_SAT = 4  # force saturation level (N)
C_CONTACT = 5  # contact force threshold (N)
C_PERIOD = 6  # nominal sample period (s)
C_RF = 8  # force measurement variance (N^2)
# indent
C_TH0 = 9  # 3 initial parameters
C_PTH0 = 12  # 3 initial variances
C_QTH = 15  # 3 random-walk rates (variance per s)
C_SETTLE = 18  # contact time before the parameters are updated (s)
C_METHOD = 19  # 1 the dual filter, 0 the cascade, 2 the projection
C_LAG = 20  # dual and projection: the parameter filter's lag (samples) behind the state filter's smoother
# slide
C_MU0, C_PMU0, C_QMU, C_MINSPEED = 9, 10, 11, 12
# tap
C_RELEASE, C_GUARD, C_WINDOW, C_CAPACITY, C_MINWIN, C_APPROACH, C_SA0 = 9, 10, 11, 12, 13, 14, 15
C_OFFSET = 16  # samples of free-space force the offset is the mean of (before the guard)
CFG_SIZE = 21
