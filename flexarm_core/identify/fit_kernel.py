"""The link filter, the running fit and its gauge-noise model per sample, as scalar code compiled with numba.

One definition for the single run and the batch engine (:mod:`flexarm_core.identify.residual`'s
``LinkFilter``, :mod:`flexarm_core.identify.running_fit`, :mod:`flexarm_core.identify.precision`'s ``FitNoise`` keep
their state here): each kernel takes one member ``i`` of a state buffer ``s`` (B, fields) and the
block's constants ``c`` (:data:`CONSTANTS` floats); ``*_batch`` loops over the members inside the
compiled code. One run is a batch of one (B = 1). Compiled without fastmath, every operation is an
IEEE double operation in the order written, as in the Python it replaced (a division by zero gives inf
or NaN, as numpy's does, where a batch member has no data yet: :func:`_div`).

:func:`observe` is the estimator's whole per-sample update in one call (the link filter, the
running fit and the identification window's noise sums), since a call from CPython costs more than
the arithmetic (0.3-0.5 us).

Imported lazily (by the blocks' constructors): numba stays out of ``flexarm --help``.

The fields of a block from its offset ``o`` in a member's row of ``s`` (a member's state is contiguous: in
(fields, B) the kernels ran 5x slower, from cache conflicts between the fields' rows):

- link filter (:data:`LINK_FIELDS`): first sample flag, xi of the previous sample, ``F xi`` and its rate,
  ``F Gamma`` and its rate, ``accel`` and ``phi`` of the latest sample;
- gauge noise (:data:`NOISE_FIELDS`): first sample flag, ``F phi_w`` and its rate, the previous ``phi``,
  the torque one and two samples back, the sums ``S_dd``, ``S_d0``, ``S_00``, ``S_g2``;
- running fit (:data:`FIT_FIELDS`): its sample count, ``S_aa``, ``S_ap``, ``S_pp``, then its noise's fields.

The estimator's buffer (:data:`ESTIMATOR_FIELDS`): its link filter at 0, its running fit at
:data:`RECENT`, its window's noise at :data:`WINDOW`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

# constants c: the fit filter F (wn^2, 2 zeta wn, its ZOH step), n/c, the running fit's alpha, 1 - alpha
# and n_eff, then F's ring-out per (i, j) element of its state: (Q_dd, Q_d0 + Q_d0', Q_00)
WN_SQ, TWO_ZETA_WN, P00, P01, P10, P11, G0, G1, N_OVER_C, ALPHA, DECAY, N_EFF = range(12)
TAIL = 12
CONSTANTS = TAIL + 27

# fields of the link filter
FIRST, XI_PREV, FX_Y, FX_DY, FG_Y, FG_DY, ACCEL, PHI = range(8)
LINK_FIELDS = 8
# fields of the gauge noise
N_FIRST, Y, DY, PHI_PREV, GM1, GM2, S_DD, S_D0, S_00, S_G2 = range(10)
NOISE_FIELDS = 10
# fields of the running fit (its noise from NOISE on)
SAMPLES, S_AA, S_AP, S_PP = range(4)
NOISE = 4
FIT_FIELDS = NOISE + NOISE_FIELDS
# the estimator's buffer
RECENT = LINK_FIELDS
WINDOW = RECENT + FIT_FIELDS
ESTIMATOR_FIELDS = WINDOW + NOISE_FIELDS
# observe()'s mode bits
TAKE_RECENT, TAKE_WINDOW, SKIP_WINDOW = 1, 2, 4


@njit(cache=True, inline="always")
def _values(c):
    """The constants the updates read, as values (loaded once per call: from the array, every store to the
    state made the compiled code load them again)."""
    return (c[WN_SQ], c[TWO_ZETA_WN], c[P00], c[P01], c[P10], c[P11], c[G0], c[G1], c[N_OVER_C], c[ALPHA], c[DECAY])


@njit(cache=True, inline="always")
def _link(r, o, k, theta_m, gamma):
    """The link filter at ``o`` of the member's state ``r`` takes ``theta_m`` [rad], ``gamma`` [N m]: sets
    ``a = (F xi)''`` and ``phi = (n/c) F Gamma`` (residual.filtered_second_derivative on
    ``xi = theta_m - (n/c) Gamma``; F starts at rest at the first sample's values)."""
    wn_sq, two_zeta_wn, p00, p01, p10, p11, g0, g1, n_over_c, _, _ = k
    xi = theta_m - n_over_c * gamma
    first, xi_prev = r[o + FIRST], r[o + XI_PREV]
    fx_y, fx_dy, fg_y, fg_dy = r[o + FX_Y], r[o + FX_DY], r[o + FG_Y], r[o + FG_DY]
    if first != 0.0:
        first, fx_y, fg_y, xi_prev = 0.0, xi, gamma, xi
    r[o + FIRST] = first
    r[o + ACCEL] = wn_sq * (0.5 * (xi_prev + xi) - fx_y) - two_zeta_wn * fx_dy
    r[o + PHI] = n_over_c * fg_y
    r[o + FX_Y] = p00 * fx_y + p01 * fx_dy + g0 * xi
    r[o + FX_DY] = p10 * fx_y + p11 * fx_dy + g1 * xi
    r[o + FG_Y] = p00 * fg_y + p01 * fg_dy + g0 * gamma
    r[o + FG_DY] = p10 * fg_y + p11 * fg_dy + g1 * gamma
    r[o + XI_PREV] = xi


@njit(cache=True, inline="always")
def _take(r, o, k, lam, phi, gamma):
    """The noise sums at ``o`` take a sample of the window, ``phi`` weighed ``lam`` per sample of age."""
    wn_sq, two_zeta_wn, p00, p01, p10, p11, g0, g1, _, _, _ = k
    first, y, dy, phi_prev, gm1, gm2 = r[o + N_FIRST], r[o + Y], r[o + DY], r[o + PHI_PREV], r[o + GM1], r[o + GM2]
    s_dd, s_d0, s_00, s_g2 = r[o + S_DD], r[o + S_D0], r[o + S_00], r[o + S_G2]
    if first != 0.0:
        first, gm1, gm2 = 0.0, gamma, gamma
    if lam != 1.0:  # the weighted window: phi_k weighed lam^(K-k), so F's state and the sums shrink
        y, dy, phi_prev = lam * y, lam * dy, lam * phi_prev
        lam_sq = lam * lam
        s_dd, s_d0, s_00 = lam_sq * s_dd, lam_sq * s_d0, lam_sq * s_00
        s_g2 = lam * s_g2
    dd = wn_sq * (0.5 * (phi_prev + phi) - y) - two_zeta_wn * dy
    d2 = gamma - 2.0 * gm1 + gm2
    r[o + N_FIRST] = first
    r[o + S_DD] = s_dd + dd * dd
    r[o + S_D0] = s_d0 + dd * y
    r[o + S_00] = s_00 + y * y
    r[o + S_G2] = s_g2 + d2 * d2
    r[o + Y] = p00 * y + p01 * dy + g0 * phi
    r[o + DY] = p10 * y + p11 * dy + g1 * phi
    r[o + PHI_PREV] = phi
    r[o + GM2] = gm1
    r[o + GM1] = gamma


@njit(cache=True, inline="always")
def _skip(r, o, gamma):
    """A sample outside a window: only the torque's history at ``o`` moves (the second differences need it)."""
    gm1 = r[o + GM1]
    if r[o + N_FIRST] != 0.0:
        r[o + N_FIRST] = 0.0
        gm1 = gamma
    r[o + GM2] = gm1
    r[o + GM1] = gamma


@njit(cache=True, inline="always")
def _accumulate(r, o, k, accel, phi, gamma):
    """The running fit at ``o`` takes ``accel`` [rad/s^2], ``phi`` [rad] and ``gamma`` [N m] (weights
    alpha (1 - alpha)^k; its noise's decay 1 - alpha)."""
    a = k[9]
    s_aa, s_ap, s_pp, samples = r[o + S_AA], r[o + S_AP], r[o + S_PP], r[o + SAMPLES]
    r[o + S_AA] = s_aa + a * (accel * accel - s_aa)
    r[o + S_AP] = s_ap + a * (accel * phi - s_ap)
    r[o + S_PP] = s_pp + a * (phi * phi - s_pp)
    _take(r, o + NOISE, k, k[10], phi, gamma)
    r[o + SAMPLES] = (1.0 - a) * samples + 1.0


@njit(cache=True, inline="always")
def _energy(r, o, c, w_sq):
    """``S_dd + 2 w^2 S_d0 + w^4 S_00`` and F's ring-out from its state (precision.FitNoise.energy)."""
    z0, z1, z2 = r[o + Y], r[o + DY], r[o + PHI_PREV]
    tail = 0.0 * w_sq
    for k in range(9):
        zi = z0 if k < 3 else (z1 if k < 6 else z2)
        j = k % 3
        zj = z0 if j == 0 else (z1 if j == 1 else z2)
        t = TAIL + 3 * k
        tail = tail + (c[t] + w_sq * c[t + 1] + w_sq * w_sq * c[t + 2]) * zi * zj
    return r[o + S_DD] + 2.0 * w_sq * r[o + S_D0] + w_sq * w_sq * r[o + S_00] + tail


@njit(cache=True, inline="always")
def _div(a, b):
    """``a / b`` as IEEE (and numpy) divide, also by zero: +-inf, or NaN for 0/0 and NaN/0 (numba's own raises
    ZeroDivisionError there; its error_model="numpy" made the kernels 2-3x slower, divisions or not)."""
    if b != 0.0:
        return a / b
    if a != a or a == 0.0:
        return math.nan
    return math.copysign(math.inf, a) * math.copysign(1.0, b)


@njit(cache=True, inline="always")
def _statistics(r, o, c, omega0):
    """``(m, |w_fit^2 - omega0^2|, se)`` of the running fit at ``o`` against ``omega0``
    (:meth:`flexarm_core.identify.running_fit.RunningFit.statistics`): the larger of the unexplained part over n_eff
    samples and the gauge noise's model (precision.fit_variance on these weights, whose ``S_pp`` is this one
    over alpha). ``max(a, b)`` is Python's: ``b`` where ``b > a``."""
    s_aa, s_ap, s_pp = r[o + S_AA], r[o + S_AP], r[o + S_PP]
    w2 = omega0 * omega0
    big_pp = s_pp / c[ALPHA]
    n = o + NOISE
    sigma_sq = _div(r[n + S_G2], 6.0 * r[o + SAMPLES])
    model = _div(sigma_sq * c[N_OVER_C] * c[N_OVER_C] * _energy(r, n, c, w2), big_pp * big_pp)
    fit = _div(s_ap, s_pp)
    unexplained = s_aa - s_ap * fit
    unexplained = 0.0 if unexplained < 0.0 else unexplained
    spread = _div(unexplained, c[N_EFF] * s_pp)
    spread = model if model > spread else spread
    return _div(fit, w2) - 1.0, abs(fit - w2), math.sqrt(spread)


# ---- the entry points: one member (a single run, B = 1) and every member of a batch ----
# (a loop per block: branches on the mode inside one loop made the batch's 5x slower)
# What a single run calls (observe, statistics, energy_batch) is compiled at import, with its signature; the
# rest only a batch calls, so each is compiled at its first call, for the types it is called with (the callers
# pass C-contiguous float64 arrays: residual.as_lane): a cold cache's first single run compiled all nine,
# 5.4-6.2 s of CPU (load 5), for three

_S = "float64[:, ::1]"
_C = "float64[::1]"
_V = "float64[::1]"


@njit(f"void({_S}, {_C}, float64, float64, int64)", cache=True)
def observe(s, c, theta_m, gamma, mode):
    """The estimator's sample (its buffer :data:`ESTIMATOR_FIELDS`): the link filter takes ``theta_m`` [rad] and
    ``gamma`` [N m]; ``mode`` bits: the running fit takes it (:data:`TAKE_RECENT`), the window's noise takes it
    (:data:`TAKE_WINDOW`) or only its torque (:data:`SKIP_WINDOW`)."""
    k, r = _values(c), s[0]
    _link(r, 0, k, theta_m, gamma)
    if mode & TAKE_RECENT:
        _accumulate(r, RECENT, k, r[ACCEL], r[PHI], gamma)
    if mode & TAKE_WINDOW:
        _take(r, WINDOW, k, 1.0, r[PHI], gamma)
    elif mode & SKIP_WINDOW:
        _skip(r, WINDOW, gamma)


@njit(cache=True)  # compiled at its first call (a batch's)
def observe_batch(s, c, theta_m, gamma, mode):
    """:func:`observe` for every member (``theta_m``, ``gamma`` (B,))."""
    k, n = _values(c), s.shape[0]
    for i in range(n):
        _link(s[i], 0, k, theta_m[i], gamma[i])
    if mode & TAKE_RECENT:
        for i in range(n):
            r = s[i]
            _accumulate(r, RECENT, k, r[ACCEL], r[PHI], gamma[i])
    if mode & TAKE_WINDOW:
        for i in range(n):
            r = s[i]
            _take(r, WINDOW, k, 1.0, r[PHI], gamma[i])
    elif mode & SKIP_WINDOW:
        for i in range(n):
            _skip(s[i], WINDOW, gamma[i])


@njit(cache=True)  # compiled at its first call (a batch's)
def link_batch(s, o, c, theta_m, gamma):
    """A link filter at ``o`` takes a sample per member (one run: B = 1)."""
    k = _values(c)
    for i in range(s.shape[0]):
        _link(s[i], o, k, theta_m[i], gamma[i])


@njit(cache=True)  # compiled at its first call (a batch's)
def accumulate_batch(s, o, c, accel, phi, gamma):
    """A running fit at ``o`` takes a sample per member (one run: B = 1)."""
    k = _values(c)
    for i in range(s.shape[0]):
        _accumulate(s[i], o, k, accel[i], phi[i], gamma[i])


@njit(cache=True)  # compiled at its first call (a batch's)
def take_batch(s, o, c, lam, phi, gamma):
    """A noise model at ``o`` (decay ``lam``) takes a sample of the window per member (one run: B = 1)."""
    k = _values(c)
    for i in range(s.shape[0]):
        _take(s[i], o, k, lam, phi[i], gamma[i])


@njit(cache=True)  # compiled at its first call (a batch's)
def skip_batch(s, o, gamma):
    """A noise model at ``o`` keeps each member's torque (a sample outside a window)."""
    for i in range(s.shape[0]):
        _skip(s[i], o, gamma[i])


@njit(f"UniTuple(float64, 3)({_S}, int64, {_C}, float64)", cache=True)
def statistics(s, o, c, omega0):
    """:func:`_statistics` of the one run's running fit at ``o`` against ``omega0`` [rad/s]."""
    return _statistics(s[0], o, c, omega0)


@njit(cache=True)  # compiled at its first call (a batch's)
def statistics_batch(s, o, c, omega0, out):
    """:func:`_statistics` per member into the rows of ``out`` (3, B)."""
    for i in range(s.shape[0]):
        out[0, i], out[1, i], out[2, i] = _statistics(s[i], o, c, omega0[i])


@njit(f"void({_S}, int64, {_C}, {_V}, {_V})", cache=True)
def energy_batch(s, o, c, w_sq, out):
    """:func:`_energy` of the noise model at ``o`` per member (one run: B = 1) into ``out`` (B,)."""
    for i in range(s.shape[0]):
        out[i] = _energy(s[i], o, c, w_sq[i])


def _entry(kernel: Any) -> Any:
    """The compiled code of ``kernel``'s one signature, called without the dispatcher's type resolution
    (0.3 against 0.5-0.6 us a call); with NUMBA_DISABLE_JIT set, the Python function itself."""
    return kernel.overloads[kernel.signatures[0]].entry_point if hasattr(kernel, "overloads") else kernel


observe_compiled = _entry(observe)
statistics_compiled = _entry(statistics)


def constants() -> np.ndarray:
    """A zeroed constants array (:data:`CONSTANTS` floats), to be filled by the block that owns it."""
    return np.zeros(CONSTANTS)
