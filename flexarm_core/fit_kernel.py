"""The link filter, the running fit and its gauge-noise model per sample, as scalar code compiled with numba.

One definition for the single run and the batch engine (:mod:`flexarm_core.residual`'s
``LinkFilter``, :mod:`flexarm_core.running_fit`, :mod:`flexarm_core.precision`'s ``FitNoise`` keep
their state here): each kernel takes one member ``i`` of a state buffer ``s`` (rows, B) and the
block's constants ``c`` (:data:`CONSTANTS` floats); ``*_batch`` loops over the members inside the
compiled code. One run is a batch of one (B = 1). Compiled without fastmath, every operation is an
IEEE double operation in the order written, as in the Python it replaced (``error_model="numpy"``:
a division by zero gives inf or NaN, as numpy's does, where a batch member has no data yet).

:func:`observe` is the estimator's whole per-sample update in one call (the link filter, the
running fit and the identification window's noise sums), since a call from CPython costs more than
the arithmetic (0.3-0.5 us).

Imported lazily (by the blocks' constructors): numba stays out of ``flexarm --help``.

State rows of a block at its offset ``o`` in ``s``:

- link filter (:data:`LINK_ROWS`): first sample flag, xi of the previous sample, ``F xi`` and its rate,
  ``F Gamma`` and its rate, ``accel`` and ``phi`` of the latest sample;
- gauge noise (:data:`NOISE_ROWS`): first sample flag, ``F phi_w`` and its rate, the previous ``phi``,
  the torque one and two samples back, the sums ``S_dd``, ``S_d0``, ``S_00``, ``S_g2``;
- running fit (:data:`FIT_ROWS`): its sample count, ``S_aa``, ``S_ap``, ``S_pp``, then its noise's rows.

The estimator's buffer (:data:`ESTIMATOR_ROWS`): its link filter at 0, its running fit at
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

# rows of the link filter
FIRST, XI_PREV, FX_Y, FX_DY, FG_Y, FG_DY, ACCEL, PHI = range(8)
LINK_ROWS = 8
# rows of the gauge noise
N_FIRST, Y, DY, PHI_PREV, GM1, GM2, S_DD, S_D0, S_00, S_G2 = range(10)
NOISE_ROWS = 10
# rows of the running fit (its noise from NOISE on)
SAMPLES, S_AA, S_AP, S_PP = range(4)
NOISE = 4
FIT_ROWS = NOISE + NOISE_ROWS
# the estimator's buffer
RECENT = LINK_ROWS
WINDOW = RECENT + FIT_ROWS
ESTIMATOR_ROWS = WINDOW + NOISE_ROWS
# observe()'s mode bits
TAKE_RECENT, TAKE_WINDOW, SKIP_WINDOW = 1, 2, 4


@njit(cache=True, error_model="numpy")
def _link(s, o, i, c, theta_m, gamma):
    """The link filter takes ``theta_m`` [rad], ``gamma`` [N m]: ``a = (F xi)''`` and ``phi = (n/c) F Gamma``
    (residual.filtered_second_derivative on ``xi = theta_m - (n/c) Gamma``; F starts at rest at the first
    sample's values)."""
    xi = theta_m - c[N_OVER_C] * gamma
    if s[o + FIRST, i] != 0.0:
        s[o + FIRST, i] = 0.0
        s[o + FX_Y, i] = xi
        s[o + FG_Y, i] = gamma
        s[o + XI_PREV, i] = xi
    p00, p01, p10, p11, g0, g1 = c[P00], c[P01], c[P10], c[P11], c[G0], c[G1]
    y, dy = s[o + FX_Y, i], s[o + FX_DY, i]
    s[o + ACCEL, i] = c[WN_SQ] * (0.5 * (s[o + XI_PREV, i] + xi) - y) - c[TWO_ZETA_WN] * dy
    s[o + PHI, i] = c[N_OVER_C] * s[o + FG_Y, i]
    s[o + FX_Y, i] = p00 * y + p01 * dy + g0 * xi
    s[o + FX_DY, i] = p10 * y + p11 * dy + g1 * xi
    y, dy = s[o + FG_Y, i], s[o + FG_DY, i]
    s[o + FG_Y, i] = p00 * y + p01 * dy + g0 * gamma
    s[o + FG_DY, i] = p10 * y + p11 * dy + g1 * gamma
    s[o + XI_PREV, i] = xi


@njit(cache=True, error_model="numpy")
def _take(s, o, i, c, lam, phi, gamma):
    """The noise sums take a sample of the window, ``phi`` weighed ``lam`` per sample of age (precision.py)."""
    if s[o + N_FIRST, i] != 0.0:
        s[o + N_FIRST, i] = 0.0
        s[o + GM1, i] = gamma
        s[o + GM2, i] = gamma
    y, dy, phi_prev = s[o + Y, i], s[o + DY, i], s[o + PHI_PREV, i]
    s_dd, s_d0, s_00, s_g2 = s[o + S_DD, i], s[o + S_D0, i], s[o + S_00, i], s[o + S_G2, i]
    if lam != 1.0:  # the weighted window: phi_k weighed lam^(K-k), so F's state and the sums shrink
        y, dy, phi_prev = lam * y, lam * dy, lam * phi_prev
        lam_sq = lam * lam
        s_dd, s_d0, s_00 = lam_sq * s_dd, lam_sq * s_d0, lam_sq * s_00
        s_g2 = lam * s_g2
    dd = c[WN_SQ] * (0.5 * (phi_prev + phi) - y) - c[TWO_ZETA_WN] * dy
    d2 = gamma - 2.0 * s[o + GM1, i] + s[o + GM2, i]
    s[o + S_DD, i] = s_dd + dd * dd
    s[o + S_D0, i] = s_d0 + dd * y
    s[o + S_00, i] = s_00 + y * y
    s[o + S_G2, i] = s_g2 + d2 * d2
    s[o + Y, i] = c[P00] * y + c[P01] * dy + c[G0] * phi
    s[o + DY, i] = c[P10] * y + c[P11] * dy + c[G1] * phi
    s[o + PHI_PREV, i] = phi
    s[o + GM2, i] = s[o + GM1, i]
    s[o + GM1, i] = gamma


@njit(cache=True, error_model="numpy")
def _skip(s, o, i, gamma):
    """A sample outside a window: only the torque's history moves (the second differences need it)."""
    if s[o + N_FIRST, i] != 0.0:
        s[o + N_FIRST, i] = 0.0
        s[o + GM1, i] = gamma
    s[o + GM2, i] = s[o + GM1, i]
    s[o + GM1, i] = gamma


@njit(cache=True, error_model="numpy")
def _accumulate(s, o, i, c, accel, phi, gamma):
    """The running fit takes ``accel`` [rad/s^2], ``phi`` [rad] and ``gamma`` [N m] (weights alpha (1 - alpha)^k)."""
    a = c[ALPHA]
    s[o + S_AA, i] += a * (accel * accel - s[o + S_AA, i])
    s[o + S_AP, i] += a * (accel * phi - s[o + S_AP, i])
    s[o + S_PP, i] += a * (phi * phi - s[o + S_PP, i])
    _take(s, o + NOISE, i, c, c[DECAY], phi, gamma)
    s[o + SAMPLES, i] = (1.0 - a) * s[o + SAMPLES, i] + 1.0


@njit(cache=True, error_model="numpy")
def _energy(s, o, i, c, w_sq):
    """``S_dd + 2 w^2 S_d0 + w^4 S_00`` and F's ring-out from its state (precision.FitNoise.energy)."""
    z0, z1, z2 = s[o + Y, i], s[o + DY, i], s[o + PHI_PREV, i]
    tail = 0.0 * w_sq
    for k in range(9):
        zi = z0 if k < 3 else (z1 if k < 6 else z2)
        j = k % 3
        zj = z0 if j == 0 else (z1 if j == 1 else z2)
        t = TAIL + 3 * k
        tail = tail + (c[t] + w_sq * c[t + 1] + w_sq * w_sq * c[t + 2]) * zi * zj
    return s[o + S_DD, i] + 2.0 * w_sq * s[o + S_D0, i] + w_sq * w_sq * s[o + S_00, i] + tail


@njit(cache=True, error_model="numpy")
def _statistics(s, o, i, c, omega0):
    """``(m, |w_fit^2 - omega0^2|, se)`` of the running fit against ``omega0`` (running_fit.mismatch_statistics):
    the larger of the unexplained part over n_eff samples and the gauge noise's model (precision.fit_variance
    on these weights, whose ``S_pp`` is this one over alpha). ``max(a, b)`` is Python's: ``b`` where ``b > a``."""
    s_aa, s_ap, s_pp = s[o + S_AA, i], s[o + S_AP, i], s[o + S_PP, i]
    w2 = omega0 * omega0
    big_pp = s_pp / c[ALPHA]
    n = o + NOISE
    sigma_sq = s[n + S_G2, i] / (6.0 * s[o + SAMPLES, i])
    model = sigma_sq * c[N_OVER_C] * c[N_OVER_C] * _energy(s, n, i, c, w2) / (big_pp * big_pp)
    fit = s_ap / s_pp
    unexplained = s_aa - s_ap * fit
    unexplained = 0.0 if unexplained < 0.0 else unexplained
    spread = unexplained / (c[N_EFF] * s_pp)
    spread = model if model > spread else spread
    return fit / w2 - 1.0, abs(fit - w2), math.sqrt(spread)


@njit(cache=True, error_model="numpy")
def _observe(s, i, c, theta_m, gamma, mode):
    _link(s, 0, i, c, theta_m, gamma)
    if mode & TAKE_RECENT:
        _accumulate(s, RECENT, i, c, s[ACCEL, i], s[PHI, i], gamma)
    if mode & TAKE_WINDOW:
        _take(s, WINDOW, i, c, 1.0, s[PHI, i], gamma)
    elif mode & SKIP_WINDOW:
        _skip(s, WINDOW, i, gamma)


# ---- the entry points: one member (a single run, B = 1) and every member of a batch ----

_S = "float64[:, ::1]"
_C = "float64[::1]"
_V = "float64[::1]"


@njit(f"void({_S}, {_C}, float64, float64, int64)", cache=True, error_model="numpy")
def observe(s, c, theta_m, gamma, mode):
    """The estimator's sample (its buffer :data:`ESTIMATOR_ROWS`): the link filter takes ``theta_m`` [rad] and
    ``gamma`` [N m]; ``mode`` bits: the running fit takes it (:data:`TAKE_RECENT`), the window's noise takes it
    (:data:`TAKE_WINDOW`) or only its torque (:data:`SKIP_WINDOW`)."""
    _observe(s, 0, c, theta_m, gamma, mode)


@njit(f"void({_S}, {_C}, {_V}, {_V}, int64)", cache=True, error_model="numpy")
def observe_batch(s, c, theta_m, gamma, mode):
    """:func:`observe` for every member (``theta_m``, ``gamma`` (B,))."""
    for i in range(s.shape[1]):
        _observe(s, i, c, theta_m[i], gamma[i], mode)


@njit(f"void({_S}, int64, {_C}, {_V}, {_V})", cache=True, error_model="numpy")
def link_batch(s, o, c, theta_m, gamma):
    """A link filter at ``o`` takes a sample per member (one run: B = 1)."""
    for i in range(s.shape[1]):
        _link(s, o, i, c, theta_m[i], gamma[i])


@njit(f"void({_S}, int64, {_C}, {_V}, {_V}, {_V})", cache=True, error_model="numpy")
def accumulate_batch(s, o, c, accel, phi, gamma):
    """A running fit at ``o`` takes a sample per member (one run: B = 1)."""
    for i in range(s.shape[1]):
        _accumulate(s, o, i, c, accel[i], phi[i], gamma[i])


@njit(f"void({_S}, int64, {_C}, float64, {_V}, {_V})", cache=True, error_model="numpy")
def take_batch(s, o, c, lam, phi, gamma):
    """A noise model at ``o`` (decay ``lam``) takes a sample of the window per member (one run: B = 1)."""
    for i in range(s.shape[1]):
        _take(s, o, i, c, lam, phi[i], gamma[i])


@njit(f"void({_S}, int64, {_V})", cache=True, error_model="numpy")
def skip_batch(s, o, gamma):
    """A noise model at ``o`` keeps each member's torque (a sample outside a window)."""
    for i in range(s.shape[1]):
        _skip(s, o, i, gamma[i])


@njit(f"UniTuple(float64, 3)({_S}, int64, {_C}, float64)", cache=True, error_model="numpy")
def statistics(s, o, c, omega0):
    """:func:`_statistics` of the one run's running fit at ``o`` against ``omega0`` [rad/s]."""
    return _statistics(s, o, 0, c, omega0)


@njit(f"void({_S}, int64, {_C}, {_V}, float64[:, ::1])", cache=True, error_model="numpy")
def statistics_batch(s, o, c, omega0, out):
    """:func:`_statistics` per member into the rows of ``out`` (3, B)."""
    for i in range(s.shape[1]):
        out[0, i], out[1, i], out[2, i] = _statistics(s, o, i, c, omega0[i])


@njit(f"void({_S}, int64, {_C}, {_V}, {_V})", cache=True, error_model="numpy")
def energy_batch(s, o, c, w_sq, out):
    """:func:`_energy` of the noise model at ``o`` per member (one run: B = 1) into ``out`` (B,)."""
    for i in range(s.shape[1]):
        out[i] = _energy(s, o, i, c, w_sq[i])


def _entry(kernel: Any) -> Any:
    """The compiled code of ``kernel``'s one signature, called without the dispatcher's type resolution
    (0.3 against 0.5-0.6 us a call); with NUMBA_DISABLE_JIT set, the Python function itself."""
    return kernel.overloads[kernel.signatures[0]].entry_point if hasattr(kernel, "overloads") else kernel


observe_compiled = _entry(observe)
statistics_compiled = _entry(statistics)


def constants() -> np.ndarray:
    """A zeroed constants array (:data:`CONSTANTS` floats), to be filled by the block that owns it."""
    return np.zeros(CONSTANTS)
