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
from flexarm_core.identify.residual import FIT_ZETA, filtered_second_derivative, fit_filter_wn


class FitNoise:
    """The window sums of the module docstring, from :class:`~flexarm_core.identify.residual.LinkFilter`'s ``phi``.

    :meth:`take` takes a sample of the window (the filter on ``phi`` and the sums); :meth:`skip` a
    sample outside one (only the torque's history, which the second differences need at a window's
    start); :meth:`reset` starts a new window, the filter at rest. The batch engine takes every sample
    for every member (those not identifying add to stale sums that their next restart zeroes).
    """

    def __init__(self, *, sample_time: float, decay: float = 1.0, like: FitNoise | None = None) -> None:
        #: weight of the past per sample: 1 sums a window (the estimator's), 1 - alpha weighs it as the
        #: residual monitor's running sums do (alpha (1 - alpha)^k): state and sums shrink before each take
        self.decay = decay
        self._sample_time = sample_time
        self._wn_sq: float
        self._two_zeta_wn: float
        self._c: tuple[float, float, float, float, float, float]
        self._tail_terms: list[tuple[int, int, float, float, float]]
        if like is not None and like._sample_time == sample_time:  # the same filter: its tables are values
            self._wn_sq, self._two_zeta_wn, self._c = like._wn_sq, like._two_zeta_wn, like._c
            self._tail_terms = like._tail_terms
        else:
            wn = fit_filter_wn(sample_time)
            self._wn_sq = wn * wn
            self._two_zeta_wn = 2.0 * FIT_ZETA * wn
            coefficients = zoh_coefficients(wn, FIT_ZETA, sample_time)
            self._c = coefficients
            q_dd, q_d0, q_00 = _ring_out(coefficients, wn, sample_time)
            #: (i, j, Q_dd, Q_d0 + Q_d0', Q_00) per element: energy()'s tail as plain floats (floats or arrays)
            self._tail_terms = [
                (i, j, float(q_dd[i, j]), float(q_d0[i, j] + q_d0[j, i]), float(q_00[i, j]))
                for i in range(3)
                for j in range(3)
            ]
        self._coef_w_sq = math.nan  # the w^2 of _coefs (energy(), floats)
        self._coefs: tuple[float, ...] = ()
        self._first = True
        # Any: floats for a single run, (B,) arrays for a batch
        self._y: Any = 0.0  # F phi_w and its rate: the filter's state after the latest sample taken
        self._dy: Any = 0.0
        self._phi_prev: Any = 0.0
        self._g1: Any = 0.0  # the measured torque one and two samples back [N m]
        self._g2: Any = 0.0
        self.reset()

    def reset(self) -> None:
        """Start a new window: the sums zero, and the filter on ``phi`` at rest (it filters the window's ``phi``)."""
        self._y = 0.0 * self._y
        self._dy = 0.0 * self._dy
        self._phi_prev = 0.0 * self._phi_prev
        self.s_dd: Any = 0.0
        self.s_d0: Any = 0.0
        self.s_00: Any = 0.0
        self.s_g2: Any = 0.0

    def reset_members(self, mask: np.ndarray) -> None:
        """:meth:`reset` for the members in ``mask`` of a batch ((B,) arrays once taken)."""
        for name in ("s_dd", "s_d0", "s_00", "s_g2", "_y", "_dy", "_phi_prev"):
            value = getattr(self, name)
            if isinstance(value, np.ndarray):
                value[mask] = 0.0

    def skip(self, gamma: Any) -> None:
        """A sample outside a window: keep the measured torque ``gamma`` [N m] for the second differences."""
        if self._first:
            self._first = False
            self._g1 = gamma
        self._g2, self._g1 = self._g1, gamma

    def take(self, phi: Any, gamma: Any) -> None:
        """A sample of the window: ``phi`` [rad] (LinkFilter's) and the measured torque ``gamma`` [N m]."""
        # their own copies: a batch's caller may reuse its arrays, and reset_members zeroes _phi_prev in place
        # (the estimator's and the residual monitor's FitNoise take the same phi array)
        if gamma.__class__ is not float or phi.__class__ is not float:  # (a float is a value: no copy)
            gamma, phi = 1.0 * gamma, 1.0 * phi
        if self._first:
            self._first = False
            self._g1 = self._g2 = gamma
        lam = self.decay
        # the state and the sums in locals, each stored once (the single run's per-sample cost)
        y, dy, phi_prev = self._y, self._dy, self._phi_prev
        s_dd, s_d0, s_00, s_g2 = self.s_dd, self.s_d0, self.s_00, self.s_g2
        if lam != 1.0:  # the weighted window: phi_k weighed lam^(K-k), so F's state and the sums shrink
            y, dy, phi_prev = lam * y, lam * dy, lam * phi_prev
            lam_sq = lam * lam
            s_dd, s_d0, s_00 = lam_sq * s_dd, lam_sq * s_d0, lam_sq * s_00
            s_g2 = lam * s_g2
        # residual.filtered_second_derivative, inlined
        dd = self._wn_sq * (0.5 * (phi_prev + phi) - y) - self._two_zeta_wn * dy
        d2 = gamma - 2.0 * self._g1 + self._g2
        self.s_dd = s_dd + dd * dd
        self.s_d0 = s_d0 + dd * y
        self.s_00 = s_00 + y * y
        self.s_g2 = s_g2 + d2 * d2
        p00, p01, p10, p11, g0, g1 = self._c  # lowpass.LowPass2.advance, inlined
        self._y = p00 * y + p01 * dy + g0 * phi
        self._dy = p10 * y + p11 * dy + g1 * phi
        self._phi_prev = phi
        self._g2, self._g1 = self._g1, gamma

    def energy(self, w_sq: Any) -> Any:
        """``S_dd + 2 w^2 S_d0 + w^4 S_00`` of the module docstring: the window's sums and its ring-out."""
        z = (self._y, self._dy, self._phi_prev)
        tail = 0.0 * w_sq
        if w_sq.__class__ is float:  # one run: the coefficients kept per w^2 (the omega0 in use, mostly)
            if w_sq != self._coef_w_sq:
                self._coef_w_sq = w_sq
                self._coefs = tuple(qdd + w_sq * qd0 + w_sq * w_sq * q00 for _, _, qdd, qd0, q00 in self._tail_terms)
            # the loop below written out, term by term in its order (i, j over 0..2): the same floats
            k0, k1, k2, k3, k4, k5, k6, k7, k8 = self._coefs
            y, dy, pp = z
            tail = (tail + k0 * y * y + k1 * y * dy + k2 * y * pp + k3 * dy * y + k4 * dy * dy + k5 * dy * pp
                    + k6 * pp * y + k7 * pp * dy + k8 * pp * pp)  # fmt: skip
        else:
            for i, j, qdd, qd0, q00 in self._tail_terms:
                tail = tail + (qdd + w_sq * qd0 + w_sq * w_sq * q00) * z[i] * z[j]
        return self.s_dd + 2.0 * w_sq * self.s_d0 + w_sq * w_sq * self.s_00 + tail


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
    return noise_variance(noise.s_g2, samples) * n_over_c * n_over_c * energy / (s_pp * s_pp)


def relative_sd(variance: Any, w_sq: Any) -> Any:
    """The relative standard deviation of omega0 from ``var(w^2)`` and ``w^2`` (``w^2 > 0``): half that of ``w^2``."""
    return 0.5 * variance**0.5 / w_sq


def precise(variance: Any, w_sq: Any, *, limit: float) -> Any:
    """omega0 is determined to ``limit`` (relative standard deviation) or better; ``limit`` 0 = always.

    ``(sd(w^2) / w^2) / 2 <= limit`` squared, without a root or a division, so floats and arrays round
    alike; False where there is no fit (``w_sq <= 0``) or the variance is NaN (unless ``limit`` is 0).
    """
    return (limit <= 0.0) | ((w_sq > 0.0) & (variance <= 4.0 * limit * limit * w_sq * w_sq))
