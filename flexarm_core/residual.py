"""Model-fit residual of the link equation, for automatic re-identification.

The link obeys ``xi'' = omega0^2 (n/c) Gamma_coup`` (eq 5 with METHOD-NOTES'
sign) whatever the motor and its friction do. Both sides are passed through
the estimator's low-pass F(s), which makes ``F s^2 xi`` computable from the
filter state without differentiating noise::

    r = (F xi)'' - omega0^2 (n/c) F Gamma_coup

``r`` is compared with the predicted filtered tip acceleration in a running
mean square (time constant ``_TAU``). When the ratio stays above the threshold
for ``residual_time`` while the arm is excited, the omega0 in use no longer
fits: the payload has changed.
"""

from __future__ import annotations

import math

from flexarm_core.lowpass import LowPass2, zoh_coefficients
from flexarm_core.params import EstimatorParams

_TAU = 0.02  # s, averaging time of the mean squares
MIN_ACCEL = (
    2.0  # rad/s^2 RMS of the predicted tip acceleration below which no judgement is made (noise alone gives ~0.2)
)


class ResidualMonitor:
    """Watches ``theta_m`` [rad] and ``Gamma_coup`` [N m] against an omega0 [rad/s]."""

    def __init__(self, params: EstimatorParams, *, stiffness: float, gear_ratio: float, sample_time: float) -> None:
        self.params = params
        self.n_over_c = gear_ratio / stiffness
        self._F = zoh_coefficients(params.filter_wn, params.filter_zeta, sample_time)
        self._wn2 = params.filter_wn**2
        self._2zwn = 2.0 * params.filter_zeta * params.filter_wn
        self._alpha = 1.0 - math.exp(-sample_time / _TAU)
        self._hold = max(1, round(params.residual_time / sample_time))
        self._fx = LowPass2(self._F)
        self._fg = LowPass2(self._F)
        self._xi_prev = math.nan  # NaN: start the filters at rest on the first sample
        self.rearm()

    def rearm(self) -> None:
        """Forget the judgement so far (after an update); the filters keep running."""
        self._primed = 0
        self.ms_residual = 0.0
        self.ms_signal = 0.0
        self.ratio = 0.0
        self._above = 0

    def update(self, theta_m: float, gamma_coup: float, omega0: float, *, judge: bool) -> bool:
        """Take one sample; True when the mismatch has lasted ``residual_time``.

        The filters run on every sample so that they are settled when judging
        starts; ``judge`` False only feeds them.
        """
        xi = theta_m - self.n_over_c * gamma_coup
        fx, fg = self._fx, self._fg
        if math.isnan(self._xi_prev):
            fx.y, fg.y, self._xi_prev = xi, gamma_coup, xi
        # (F xi)'' at this sample, averaged over the jump of the held input from the
        # previous sample to this one: the one-sided value is only first-order
        # accurate in Ts (a 10-40% error at Ts = 2 ms), the average second-order (0.3%).
        accel = self._wn2 * (0.5 * (self._xi_prev + xi) - fx.y) - self._2zwn * fx.dy
        predicted = omega0 * omega0 * self.n_over_c * fg.y
        fx.advance(xi)
        fg.advance(gamma_coup)
        self._xi_prev = xi
        if not judge:
            return False
        if self._primed < self._hold:  # let the mean squares fill before judging
            self._primed += 1
            return False
        a = self._alpha
        r = accel - predicted
        self.ms_residual += a * (r * r - self.ms_residual)
        self.ms_signal += a * (predicted * predicted - self.ms_signal)
        if self.ms_signal < MIN_ACCEL**2:
            self.ratio = 0.0
            self._above = 0
            return False
        self.ratio = math.sqrt(self.ms_residual / self.ms_signal)
        self._above = self._above + 1 if self.ratio > self.params.residual_threshold else 0
        return self._above >= self._hold
