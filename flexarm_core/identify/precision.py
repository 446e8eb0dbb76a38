"""How precisely an identification window's data determine omega0: the link fit's spread from the measured noise.

The window's least-squares fit of the link equation, ``w^2 = sum a phi / sum phi^2``
(:class:`flexarm_core.identify.residual.LinkFit`), is off by ``sum e phi / sum phi^2``, where
``e`` is what the strain gauge's noise ``v`` [N m] puts into ``a = w^2 phi``. Both
sides carry it: ``a = (F xi)''`` with ``xi = theta_m - (n/c) Gamma``, and
``phi = (n/c) F Gamma``, so ``e = -(n/c) (s^2 + w^2) F v``. For white noise of
variance ``sigma^2`` per sample, ``sum e phi`` has the variance ``sigma^2`` times the
energy of the window's ``phi`` passed through that filter (Parseval)::

    var(w^2) = sigma^2 (n/c)^2 (S_dd + 2 w^2 S_d0 + w^4 S_00) / S_pp^2

with ``psi = F phi_w``, ``phi_w`` the window's ``phi`` (zero before and after it),
``S_dd = sum (psi'')^2``, ``S_d0 = sum psi'' psi``, ``S_00 = sum psi^2`` over the window
*and the filter's ring-out after it* (the free response from the filter's state at the
judged sample: a quadratic form of that state whose matrices :class:`FitNoise`
precomputes), and ``S_pp = sum phi^2`` (the fit's, modes projected out). The edges matter
when ``phi`` rings at ``w`` itself (the rest after a move): ``(s^2 + w^2)`` annihilates the
window's inside, and without the edges the spread came out 13x too small there
(tests/core/test_precision.py checks both cases against a Monte Carlo). Left out: the
projection of the window's start modes from ``phi`` in the numerator (2-17 % below the
exact first-order spread), and ``phi``'s own noise, which the sums take in as signal (up to
40 % above the Monte Carlo for a slow, small ``phi``: on the safe side).

``sigma`` is measured over the same window from the second differences of the measured
torque: ``E (G_k - 2 G_(k-1) + G_(k-2))^2 = 6 sigma^2`` for white noise, while the arm's
own motion, slow against the sample rate, adds ``(omega Ts)^4`` of its amplitude (at
80 rad/s and 2 ms, 3e-5 of it). The relative standard deviation of omega0 is half that
of ``w^2`` (:func:`relative_sd`).

Why it matters: the settle rule sees whether the estimate has stopped moving, not whether
the data pin it down. On the stiffest arms (the smallest deflection for the same noise) at
2x the default noise, estimates settled (within 0.2 % over 50 ms) and agreeing with the
fit within 1 % were still 2-4 % off the truth; this spread was 1.3-2.7 % for those windows,
below 1.34 % for 95 % of the right ones (bench/RESULTS.md, Trust). Not modelled: the
encoder's quantisation (``theta_m`` enters ``a`` only) and a gauge whose noise is not white
(a low-passed gauge makes the second differences underestimate ``sigma``).

Floats for a single run, (B,) arrays for the batch engine: the same operations.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flexarm_core.identify.lowpass import zoh_coefficients
from flexarm_core.identify.residual import FIT_ZETA, as_lane, filtered_second_derivative, fit_filter_wn
from flexarm_core.lanes import quotient


class FitNoise:
    """The window sums of the module docstring, from :class:`~flexarm_core.identify.residual.LinkFilter`'s ``phi``.

    :meth:`take` takes a sample of the window (the filter on ``phi`` and the sums); :meth:`skip` a
    sample outside one (only the torque's history, which the second differences need at a window's
    start); :meth:`reset` starts a new window, the filter at rest. The batch engine takes every sample
    for every member (those not identifying add to stale sums that their next restart zeroes).

    The state lives in a buffer (B, fields) (:mod:`flexarm_core.identify.fit_kernel`, whose compiled code updates it):
    its own, or ``state`` ``(buffer, offset, batch)`` shared with the other blocks of an estimator. The sums
    read as floats for one run and as (B,) arrays for a batch (:meth:`members`, or a batch's buffer of B rows).
    """

    def __init__(self, *, sample_time: float, decay: float = 1.0, like: FitNoise | None = None,
                 state: tuple[np.ndarray, int, bool] | None = None) -> None:  # fmt: skip
        from flexarm_core.identify import fit_kernel as fk

        self._fk = fk
        #: weight of the past per sample: 1 sums a window (the estimator's), 1 - alpha weighs it as the
        #: residual monitor's running sums do (alpha (1 - alpha)^k): state and sums shrink before each take
        self.decay = decay
        self._sample_time = sample_time
        #: F and its ring-out (fit_kernel's constants): computed once per filter, shared with ``like``'s
        self._c: np.ndarray = (
            like._c if like is not None and like._sample_time == sample_time else noise_constants(sample_time)
        )
        self._bind(*(state or (np.zeros((1, fk.NOISE_FIELDS)), 0, False)))
        self._s[:, self._o + fk.N_FIRST] = 1.0

    def _bind(self, s: np.ndarray, o: int, batch: bool) -> None:
        """Keep the state in fields ``o``.. of ``s`` (B, fields): read as floats for one run (B = 1), else as (B,)
        columns."""
        self._s, self._o, self._batch = s, o, batch
        self._get: Any = s.T.__getitem__ if batch else s.item

    def members(self, size: int) -> None:
        """A batch of ``size`` members, each at this one's state (before its first sample)."""
        s = np.repeat(self._s[:, self._o : self._o + self._fk.NOISE_FIELDS], size, axis=0)
        self._bind(np.ascontiguousarray(s), 0, True)

    # (the fields fit_kernel.S_DD.. of the state: tests/core/test_fit_kernel.py checks them)
    s_dd = property(lambda self: self._get(self._o + 6), doc="sum (psi'')^2 [rad^2/s^4]")
    s_d0 = property(lambda self: self._get(self._o + 7), doc="sum psi'' psi [rad^2/s^2]")
    s_00 = property(lambda self: self._get(self._o + 8), doc="sum psi^2 [rad^2]")
    s_g2 = property(lambda self: self._get(self._o + 9), doc="sum of squared second differences of Gamma [N^2 m^2]")

    def _fields(self, first: int, last: int) -> np.ndarray:
        return self._s[:, self._o + first : self._o + last]

    def reset(self) -> None:
        """Start a new window: the sums zero, and the filter on ``phi`` at rest (it filters the window's ``phi``)."""
        fk = self._fk
        state = self._fields(fk.Y, fk.PHI_PREV + 1)
        state *= 0.0  # as 0.0 * the old value (a sign or a NaN kept, as before)
        self._fields(fk.S_DD, fk.S_G2 + 1)[:] = 0.0

    def reset_members(self, mask: np.ndarray) -> None:
        """:meth:`reset` for the members in ``mask`` of a batch."""
        fk = self._fk
        self._fields(fk.Y, fk.PHI_PREV + 1)[mask] = 0.0
        self._fields(fk.S_DD, fk.S_G2 + 1)[mask] = 0.0

    def skip(self, gamma: Any) -> None:
        """A sample outside a window: keep the measured torque ``gamma`` [N m] for the second differences."""
        self._fk.skip_batch(self._s, self._o, as_lane(gamma, self._s))

    def take(self, phi: Any, gamma: Any) -> None:
        """A sample of the window: ``phi`` [rad] (LinkFilter's) and the measured torque ``gamma`` [N m]."""
        s = self._s
        self._fk.take_batch(s, self._o, self._c, self.decay, as_lane(phi, s), as_lane(gamma, s))

    def energy(self, w_sq: Any) -> Any:
        """``S_dd + 2 w^2 S_d0 + w^4 S_00`` of the module docstring: the window's sums and its ring-out."""
        s = self._s
        out = np.empty(s.shape[0])
        self._fk.energy_batch(s, self._o, self._c, as_lane(w_sq, s), out)
        return out if self._batch else float(out[0])


def noise_constants(sample_time: float) -> np.ndarray:
    """:mod:`flexarm_core.identify.fit_kernel`'s constants of the fit's filter F at ``sample_time`` [s] and its ring-out
    (the rest zero: the running fit's own are its to set)."""
    from flexarm_core.identify import fit_kernel as fk

    c = fk.constants()
    wn = fit_filter_wn(sample_time)
    coefficients = zoh_coefficients(wn, FIT_ZETA, sample_time)
    c[fk.WN_SQ], c[fk.TWO_ZETA_WN] = wn * wn, 2.0 * FIT_ZETA * wn
    c[fk.P00 : fk.G1 + 1] = coefficients
    q_dd, q_d0, q_00 = _ring_out(coefficients, wn, sample_time)
    # (Q_dd, Q_d0 + Q_d0', Q_00) per element (i, j), i over the rows: the tail of energy()
    c[fk.TAIL :] = [v for i in range(3) for j in range(3)
                    for v in (float(q_dd[i, j]), float(q_d0[i, j] + q_d0[j, i]), float(q_00[i, j]))]  # fmt: skip
    return c


def _ring_out(
    coefficients: tuple[float, float, float, float, float, float], wn: float, sample_time: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """FitNoise's ring-out matrices, once per filter (0.2-0.4 ms at 1-2 ms samples; an estimator builds two).

    With no more input, ``psi''`` and ``psi`` of the following samples are linear in the state
    ``(y, dy, phi_prev)``: rows ``D``, ``P`` of the free response from each unit state, until it
    has decayed (12 time constants of F, below 1e-12 of its start); ``Q_dd = D D'``,
    ``Q_d0 = D P'``, ``Q_00 = P P'``. The arithmetic is :func:`filtered_second_derivative`'s with the
    input 0, written out over plain floats (the same values, several times faster than calling it).
    """
    p00, p01, p10, p11, _, _ = coefficients
    steps = math.ceil(12.0 * 2.0 / (wn * sample_time)) + 10
    wn_sq, two_zeta_wn = wn * wn, 2.0 * FIT_ZETA * wn
    d, p = np.zeros((3, steps)), np.zeros((3, steps))
    for unit in range(2):  # from y = 1 and from dy = 1 (phi_prev = 0 throughout)
        y, dy = (1.0, 0.0) if unit == 0 else (0.0, 1.0)
        d_row, p_row = [0.0] * steps, [0.0] * steps
        for k in range(steps):
            d_row[k] = wn_sq * (0.5 * (0.0 + 0.0) - y) - two_zeta_wn * dy
            p_row[k] = y
            y, dy = p00 * y + p01 * dy, p10 * y + p11 * dy
        d[unit], p[unit] = d_row, p_row
    # from phi_prev = 1: only the first sample's psi'' (the state is 0 after it, and stays 0)
    d[2, 0] = filtered_second_derivative(1.0, 0.0, 0.0, 0.0, wn_sq=wn_sq, two_zeta_wn=two_zeta_wn)
    return d @ d.T, d @ p.T, p @ p.T


def noise_variance(s_g2: Any, samples: Any) -> Any:
    """``sigma^2`` [N^2 m^2] from the sum of squared second differences over ``samples`` (at least 1)."""
    return s_g2 / (6.0 * samples)


def fit_variance(noise: FitNoise, samples: Any, w_sq: Any, s_pp: Any, n_over_c: float) -> Any:
    """``var(w^2)`` [rad^4/s^4] of the module docstring, for the fit ``w_sq`` [rad^2/s^2] (``s_pp > 0``).

    Positional arguments allowed: the residual monitor's running fit calls it on most samples of a run."""
    energy = noise.energy(w_sq)
    # NaN where s_pp^2 underflows to 0 (s_pp ~ 1e-254 on a window that barely moved): no precision, not a crash
    return quotient(noise_variance(noise.s_g2, samples) * n_over_c * n_over_c * energy, s_pp * s_pp)


def relative_sd(variance: Any, w_sq: Any) -> Any:
    """The relative standard deviation of omega0 from ``var(w^2)`` and ``w^2`` (``w^2 > 0``): half that of ``w^2``."""
    return 0.5 * variance**0.5 / w_sq


def precise(variance: Any, w_sq: Any, *, limit: float) -> Any:
    """omega0 is determined to ``limit`` (relative standard deviation) or better; ``limit`` 0 = always.

    ``(sd(w^2) / w^2) / 2 <= limit`` squared, without a root or a division, so floats and arrays round
    alike; False where there is no fit (``w_sq <= 0``) or the variance is NaN (unless ``limit`` is 0).
    """
    return (limit <= 0.0) | ((w_sq > 0.0) & (variance <= 4.0 * limit * limit * w_sq * w_sq))
