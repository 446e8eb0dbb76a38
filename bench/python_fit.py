"""The link filter, the running fit and its noise model in plain Python over floats or (B,) arrays, as they were
before they were compiled (flexarm_core/identify/fit_kernel.py): the independent reference of the compiled blocks' bits
(tests/core/test_fit_kernel.py). Not the product's: it runs the compiled ones.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np

from flexarm_core.identify.lowpass import LowPass2, zoh_coefficients
from flexarm_core.identify.precision import _ring_out
from flexarm_core.identify.residual import FIT_ZETA, fit_filter_wn
from flexarm_core.identify.running_fit import too_little_motion


class PythonLinkFilter:
    """``a = (F xi)''`` [rad/s^2] and ``phi = (n/c) F Gamma_coup`` [rad] of the latest sample.

    Runs on every sample from the first (the filters start at rest at the first
    sample's values), so at a restart of the identification they are settled.
    Works on floats or on (B,) arrays.
    """

    def __init__(self, *, n_over_c: float, sample_time: float) -> None:
        wn = fit_filter_wn(sample_time)
        coefficients = zoh_coefficients(wn, FIT_ZETA, sample_time)
        self.n_over_c = n_over_c
        self._wn_sq = wn**2
        self._two_zeta_wn = 2.0 * FIT_ZETA * wn
        self._c = coefficients
        self._fx = LowPass2(coefficients)
        self._fg = LowPass2(coefficients)
        self._first = True
        # float for a single run, (B,) arrays for a batch: the same operations either way
        self._xi_prev: Any = 0.0
        self.accel: Any = 0.0
        self.phi: Any = 0.0

    def step(self, theta_m: Any, gamma_coup: Any) -> None:
        """Take the sample ``theta_m`` [rad], ``gamma_coup`` [N m]; sets :attr:`accel` and :attr:`phi`."""
        xi = theta_m - self.n_over_c * gamma_coup
        fx, fg = self._fx, self._fg
        if self._first:
            self._first = False
            fx.y, fg.y, self._xi_prev = xi, gamma_coup, xi
        # filtered_second_derivative and LowPass2.advance, inlined (every sample of the single run pays them)
        y, dy = fx.y, fx.dy
        self.accel = self._wn_sq * (0.5 * (self._xi_prev + xi) - y) - self._two_zeta_wn * dy
        self.phi = self.n_over_c * fg.y
        p00, p01, p10, p11, g0, g1 = self._c
        fx.y, fx.dy = p00 * y + p01 * dy + g0 * xi, p10 * y + p11 * dy + g1 * xi
        y, dy = fg.y, fg.dy
        fg.y, fg.dy = p00 * y + p01 * dy + g0 * gamma_coup, p10 * y + p11 * dy + g1 * gamma_coup
        self._xi_prev = xi


class PythonFitNoise:
    """The window sums of the module docstring, from :class:`~flexarm_core.identify.residual.LinkFilter`'s ``phi``.

    :meth:`take` takes a sample of the window (the filter on ``phi`` and the sums); :meth:`skip` a
    sample outside one (only the torque's history, which the second differences need at a window's
    start); :meth:`reset` starts a new window, the filter at rest. The batch engine takes every sample
    for every member (those not identifying add to stale sums that their next restart zeroes).
    """

    def __init__(self, *, sample_time: float, decay: float = 1.0, like: PythonFitNoise | None = None) -> None:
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


def noise_variance(s_g2: Any, samples: Any) -> Any:
    """``sigma^2`` [N^2 m^2] from the sum of squared second differences over ``samples`` (at least 1)."""
    return s_g2 / (6.0 * samples)


def fit_variance(noise: PythonFitNoise, samples: Any, w_sq: Any, s_pp: Any, n_over_c: float) -> Any:
    """``var(w^2)`` [rad^4/s^4] of the module docstring, for the fit ``w_sq`` [rad^2/s^2] (``s_pp > 0``).

    Positional arguments allowed: the residual monitor's running fit calls it on most samples of a run."""
    energy = noise.energy(w_sq)
    return noise_variance(noise.s_g2, samples) * n_over_c * n_over_c * energy / (s_pp * s_pp)


class PythonRunningFit:
    """The running sums ``S_aa``, ``S_ap``, ``S_pp`` (weights ``alpha (1 - alpha)^k``) and the gauge noise's."""

    def __init__(
        self, *, window: float, sample_time: float, n_over_c: float, noise_like: PythonFitNoise | None = None
    ) -> None:
        self.alpha = 1.0 - math.exp(-sample_time / window)
        # Weights alpha (1 - alpha)^k: sum of squares alpha / (2 - alpha) of their sum, i.e. this many samples.
        self.n_eff = (2.0 - self.alpha) / self.alpha
        self.n_over_c = n_over_c
        #: the gauge noise model's sums on the same weights (phi_k weighed (1 - alpha)^(K-k))
        # (``noise_like``: a FitNoise of this sample time whose filter tables it shares, :class:`FitNoise`)
        self.noise = PythonFitNoise(sample_time=sample_time, decay=1.0 - self.alpha, like=noise_like)
        # Any: floats for a single run, (B,) arrays for a batch
        self.samples: Any = 0.0  # sum of (1 - alpha)^k over the samples taken: the noise's sample count
        self.s_aa: Any = 0.0
        self.s_ap: Any = 0.0
        self.s_pp: Any = 0.0

    def members(self, size: int) -> None:
        """Make the state (B,) arrays of zeros, for a batch of ``size`` members (before the first sample)."""
        z = np.zeros(size)
        self.samples, self.s_aa, self.s_ap, self.s_pp = z.copy(), z.copy(), z.copy(), z.copy()
        n = self.noise
        n.s_dd, n.s_d0, n.s_00, n.s_g2 = z.copy(), z.copy(), z.copy(), z.copy()
        n._y, n._dy, n._phi_prev = z.copy(), z.copy(), z.copy()

    def member(self, b: int) -> PythonRunningFit:
        """Member ``b``'s fit of a batch's, as floats (for its failure's words)."""
        one = copy.copy(self)
        sums = (self.samples, self.s_aa, self.s_ap, self.s_pp)
        one.samples, one.s_aa, one.s_ap, one.s_pp = (float(x[b]) for x in sums)
        one.noise = n = copy.copy(self.noise)
        for name in ("s_dd", "s_d0", "s_00", "s_g2", "_y", "_dy", "_phi_prev", "_g1", "_g2"):
            value = getattr(self.noise, name)
            setattr(n, name, float(value[b]) if isinstance(value, np.ndarray) else value)
        return one

    def accumulate(self, accel: Any, phi: Any, gamma: Any) -> None:
        """Take one sample of :class:`~flexarm_core.identify.residual.LinkFilter`'s ``accel`` [rad/s^2], ``phi`` [rad]
        and the measured torque ``gamma`` [N m]."""
        a = self.alpha
        self.s_aa += a * (accel * accel - self.s_aa)
        self.s_ap += a * (accel * phi - self.s_ap)
        self.s_pp += a * (phi * phi - self.s_pp)
        self.noise.take(phi, gamma)
        self.samples = (1.0 - a) * self.samples + 1.0

    def model_variance(self, omega0: Any) -> Any:
        """``var(w_fit^2)`` [rad^4/s^4] that the gauge's measured noise gives the fit if ``omega0`` [rad/s] is
        right (``S_pp > 0``): precision.fit_variance on these weights, whose fit is
        ``sum alpha (1 - alpha)^(K-k) a_k phi_k / S_pp``, so its ``S_pp`` is this one over alpha."""
        # positional: the monitor's judged samples pay it (a keyword call costs 2-3x a positional one)
        return fit_variance(self.noise, self.samples, omega0 * omega0, self.s_pp / self.alpha, self.n_over_c)

    def quiet(self, min_accel: float) -> Any:
        """No judgement possible: too little motion in the window (:func:`too_little_motion`)."""
        return too_little_motion(self.s_ap, self.s_pp, min_accel * min_accel)

    def statistics(self, omega0: Any, sqrt: Any, maximum: Any) -> tuple[Any, Any, Any]:
        """:func:`mismatch_statistics` of the fit against ``omega0`` [rad/s] (where not :meth:`quiet`).

        Positional arguments allowed: the residual monitor calls it on most samples of a run."""
        return mismatch_statistics(self.s_aa, self.s_ap, self.s_pp, omega0, self.n_eff, self.model_variance(omega0),
                                   sqrt, maximum)  # fmt: skip


def mismatch_statistics(
    s_aa: Any, s_ap: Any, s_pp: Any, omega0: Any, n_eff: float, model_variance: Any, sqrt: Any, maximum: Any
) -> tuple[Any, Any, Any]:
    """``(m, |w_fit^2 - omega0^2|, se)``: the relative mismatch of the running fit to ``omega0`` [rad/s],
    the difference [rad^2/s^2] and its standard error (``s_pp > 0``): the larger of the fit's unexplained
    part over ``n_eff`` independent samples and ``model_variance`` (the gauge noise model's, the module
    docstring). Positional arguments allowed (the monitor's judged samples call it)."""
    w2 = omega0 * omega0
    fit = s_ap / s_pp
    unexplained = maximum(s_aa - s_ap * fit, 0.0)
    se = sqrt(maximum(unexplained / (n_eff * s_pp), model_variance))
    return fit / w2 - 1.0, abs(fit - w2), se
