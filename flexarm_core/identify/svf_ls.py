"""Baseline estimator: recursive least squares on state-variable-filtered signals.

The textbook continuous-time alternative to the algebraic method (METHOD-NOTES,
"a textbook alternative"). The link equation (1) with (4) and the sign of
METHOD-NOTES is ``xi'' = omega0^2 (n/c) Gamma_coup`` with
``xi = theta_m - (n/c) Gamma_coup``. Both sides go through the same
state-variable filter ``F(s) = lambda^2/(s + lambda)^2`` (the 1/(s + lambda)^2 of
the issue, scaled to unit DC gain; the scale cancels in the regression)::

    y   = F s^2 xi = lambda^2 (xi - F xi) - 2 lambda (F xi)'      target, rad/s^2
    phi = (n/c) F Gamma_coup                                        regressor, rad
    y   = omega0^2 phi                                              linear in theta = omega0^2

``theta`` is fitted by scalar recursive least squares with forgetting factor
``mu`` per sample, started from a diffuse prior (so it is the exponentially
weighted least-squares solution sum(mu^k phi y) / sum(mu^k phi^2)). Unlike the
algebraic formula, the filter's initial conditions are not cancelled: the
filters start at rest at the run's first sample and the transient of the
unknown initial velocity decays like ``t e^(-lambda t)``. So they run on every
sample and a re-identification restarts only the regression.

F is discretised exactly for held inputs (:func:`flexarm_core.identify.lowpass.zoh_coefficients`).
``(F xi)''`` jumps at each sample with the held input; the mean of its values
just before and after the sample is used, which is second-order accurate and
matches the half-sample lag of the filtered regressor (the same construction
as :class:`flexarm_core.identify.residual.LinkFilter`).
"""

from __future__ import annotations

import math
from typing import Any, TypeVar

import numpy as np

from flexarm_core.config.params import EstimatorParams
from flexarm_core.identify.estimator import Omega0Estimator
from flexarm_core.identify.lowpass import LowPass2, zoh_coefficients
from flexarm_core.identify.residual import filtered_second_derivative
from flexarm_core.lanes import fmax, reset

P_DIFFUSE = 1e12  # initial covariance [rad^-2]: phi^2 P0 ~ 1e5 even for noise-only phi ~ 3e-4 rad, i.e. no prior

F = TypeVar("F", float, np.ndarray)


def svf_target(xi_prev: F, xi: F, fx_y: F, fx_dy: F, *, lam_sq: float, two_lam: float) -> F:
    """``F s^2 xi`` [rad/s^2] at this sample from the filter state of ``F xi`` before it takes ``xi``.

    Works on floats and on arrays (the batch engine calls it with shape (B,)). F has the double
    pole -lambda: :func:`flexarm_core.identify.residual.filtered_second_derivative` with wn = lambda, zeta = 1.
    """
    return filtered_second_derivative(xi_prev, xi, fx_y, fx_dy, wn_sq=lam_sq, two_zeta_wn=two_lam)


def rls_update(theta: F, P: F, phi: F, y: F, mu: float) -> tuple[F, F]:
    """One scalar RLS step for ``y = theta phi`` with forgetting ``mu``: returns (theta, P).

    ``P <- P / (mu + phi^2 P)`` is the scalar form of ``(P - K phi P)/mu``,
    which cannot lose positivity to rounding.
    """
    den = mu + phi * phi * P
    theta = theta + P * phi / den * (y - phi * theta)
    return theta, P / den


class SVFCandidate:
    """The SVF least-squares candidate omega0^2: one run's (floats) or B members' ((B,) arrays).

    One definition for the single run (:class:`SVFLeastSquaresEstimator`) and the batch engine.
    :meth:`observe` runs the state-variable filters on every sample from the run's first (they start
    at rest there); :meth:`restart` (of a (B,) mask of members) restarts only the regression.
    :meth:`candidate` returns the RLS estimate ``theta`` [rad^2/s^2] with whether it is well
    conditioned: the information ``1/P`` at least ``estimator.conditioning`` times its running peak
    (with forgetting it drops when excitation stops; without, it only grows). Uses
    ``params.svf_lambda`` [rad/s] and ``params.forgetting``.
    """

    def __init__(
        self,
        params: EstimatorParams,
        *,
        n_over_c: float,
        c_over_n: float,
        sample_time: float,
        size: int | None = None,
    ) -> None:
        F = zoh_coefficients(params.svf_lambda, 1.0, sample_time)
        self._lam_sq = params.svf_lambda**2
        self._two_lam = 2.0 * params.svf_lambda
        self._mu = params.forgetting
        self._conditioning = params.conditioning
        self.n_over_c = n_over_c
        zero: Any = 0.0 if size is None else np.zeros(size)
        # The filters run on every sample from the run's first (they start at rest there); a
        # re-identification restarts only the regression. Restarted at rest mid-motion, their
        # transient from the unknown initial velocity biased every re-identification (payload change:
        # 97 % of bench_trust's svf-ls runs ended failed).
        self._fx, self._fg = LowPass2(F, y=zero), LowPass2(F, y=zero)
        self._first = True  # the run's first sample starts the filters at rest (every member's: the same sample)
        self._xi_prev: Any = zero
        self._y: Any = zero  # this sample's filtered target [rad/s^2] and regressor [rad]
        self._phi: Any = zero
        self.theta: Any = zero  # omega0^2 estimate [rad^2/s^2]
        self.P: Any = zero + P_DIFFUSE
        self._peak: Any = zero
        self.numerator: Any = math.nan + zero  # it forms no quotient (Omega0Estimator's docstring)
        self.denominator: Any = self.numerator

    def restart(self, members: Any = True) -> None:
        """Restart the regression (of the ``members``, a (B,) mask); the filters run on."""
        self.theta = reset(self.theta, members, 0.0)
        self.P = reset(self.P, members, P_DIFFUSE)
        self._peak = reset(self._peak, members, 0.0)

    def observe(self, theta_m: Any, gamma: Any) -> None:
        """Take every sample: the filtered target and regressor of this sample, then the filters advance."""
        xi = theta_m - self.n_over_c * gamma
        fx, fg = self._fx, self._fg
        if self._first:
            self._first = False
            fx.y, fg.y, self._xi_prev = xi, gamma, xi
        self._y = svf_target(self._xi_prev, xi, fx.y, fx.dy, lam_sq=self._lam_sq, two_lam=self._two_lam)
        self._phi = self.n_over_c * fg.y
        fx.advance(xi)
        fg.advance(gamma)
        self._xi_prev = xi

    def candidate(self, tau: Any, theta_m: Any, gamma: Any) -> tuple[Any, Any]:
        """One RLS step on this sample's target and regressor; (omega0^2 candidate, well conditioned)."""
        self.theta, self.P = rls_update(self.theta, self.P, self._phi, self._y, self._mu)
        info = 1.0 / self.P
        self._peak = peak = fmax(self._peak, info)
        return self.theta, info >= self._conditioning * peak


class SVFLeastSquaresEstimator(Omega0Estimator):
    """omega0 [rad/s] by RLS on SVF-filtered ``theta_m`` [rad] and ``Gamma_coup`` [N m].

    The candidate is :class:`SVFCandidate`'s; freeze, settle and plausibility are
    :class:`~flexarm_core.identify.estimator.Omega0Estimator`'s, as for the algebraic method.
    """

    candidate_method = SVFCandidate
