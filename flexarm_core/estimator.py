"""On-line estimators of the link's natural frequency: the shared judging, and the algebraic method (eqs 10-16).

With ``xi = theta_m - (n/c) Gamma_coup`` (the tip angle, eq 4) and ``t`` the
time since the estimator was (re)started, (10) reads::

    n_e = t^2 xi - 4 int_0^t s xi(s) ds + 2 int_0^t int_0^s xi        (11)
    d_e = int_0^t int_0^s l^2 Gamma_coup(l) dl ds
    omega0^2 = (c/n) F n_e / F d_e                                     (13)-(16)

(METHOD-NOTES: (16) needs the factor c/n of (12); (15)'s last line is z8.)
The formula cancels all initial conditions, so a restart at any instant
needs no knowledge of the state. The integrals are trapezoidal on the
samples; F(s) = wn^2/(s^2 + 2 zeta wn s + wn^2) is applied to both by exact
zero-order-hold discretisation, so the quotient's invariance to F is exact.
"""

from __future__ import annotations

import math
from collections import deque
from enum import StrEnum

from flexarm_core.lowpass import LowPass2, zoh_coefficients
from flexarm_core.params import EstimatorParams

CONDITIONING = 0.1  # |d_f| below this fraction of its running peak: near a zero crossing


class EstimatorStatus(StrEnum):
    NOT_READY = "not_ready"  # too early, or the quotient is ill-conditioned / implausible
    READY = "ready"  # a plausible running estimate exists
    FROZEN = "frozen"  # identification done; the value is latched
    FAILED = "failed"  # Delta reached without a plausible estimate; the controller keeps its omega0


class Omega0Estimator:
    """What every omega0 identification method shares: restart, plausibility, settle and freeze-at-Delta.

    A method implements :meth:`_reset` (forget its own state) and
    :meth:`_candidate`, which takes one sample and returns the raw candidate
    omega0^2 [rad^2/s^2] with a flag saying whether the method considers it
    well conditioned. This class turns candidates into ``estimate``,
    ``status``, ``settled_at`` and the frozen value, the same way for every
    method.

    Parameters
    ----------
    params : EstimatorParams
        Delta, settle and plausibility settings (and the method's own).
    stiffness, gear_ratio : float
        c [N m] and n, assumed known (Sec. II-A).
    sample_time : float
        Ts [s].
    """

    def __init__(self, params: EstimatorParams, *, stiffness: float, gear_ratio: float, sample_time: float) -> None:
        self.params = params
        self.c_over_n = stiffness / gear_ratio
        self.n_over_c = gear_ratio / stiffness
        self.h = sample_time
        self._window = max(2, round(params.settle_window / sample_time))
        self._excitation_filter = zoh_coefficients(params.filter_wn, params.filter_zeta, sample_time)
        self.restart(0.0)

    def restart(self, t: float) -> None:
        """Start a new identification at time ``t`` [s]; everything before is forgotten."""
        self.t_start = t
        self.status = EstimatorStatus.NOT_READY
        self.running = True  # identifying (not_ready or ready); False once frozen or failed
        self.estimate = math.nan  # running omega0 estimate (NaN while not ready)
        self.frozen_value = math.nan
        self.t_frozen = math.nan
        self.settled_at = math.nan
        self.last_good = math.nan
        self._recent: deque[float] = deque(maxlen=self._window)
        self._excitation = LowPass2(self._excitation_filter)
        self.peak_excitation = 0.0  # largest |F Gamma_coup| [N m] since the restart
        self.failure: str | None = None  # why the last identification failed
        self._reset()

    def _reset(self) -> None:
        raise NotImplementedError

    def _candidate(self, tau: float, theta_m: float, gamma_coup: float) -> tuple[float, bool]:
        """Take the sample at ``tau`` [s] since the restart; return (omega0^2 candidate, well conditioned)."""
        raise NotImplementedError

    def update(self, t: float, theta_m: float, gamma_coup: float) -> bool:
        """Take the sample at time ``t``; return True on the sample the estimate freezes."""
        if not self.running:
            return False
        tau = t - self.t_start
        self._excitation.advance(gamma_coup)
        excitation = abs(self._excitation.y)
        if excitation > self.peak_excitation:
            self.peak_excitation = excitation
        omega0_sq, conditioned = self._candidate(tau, theta_m, gamma_coup)
        return self._judge(tau, omega0_sq, conditioned)

    def _judge(self, tau: float, omega0_sq: float, conditioned: bool) -> bool:
        p = self.params
        value = math.nan
        if conditioned and omega0_sq > 0.0:
            value = math.sqrt(omega0_sq)
        good = tau >= p.min_time and p.omega0_min <= value <= p.omega0_max  # False for NaN
        if good:
            self.estimate = value
            self.last_good = value
            self.status = EstimatorStatus.READY
            self._recent.append(value)
        else:
            self.estimate = math.nan
            self.status = EstimatorStatus.NOT_READY
            self._recent.clear()
        settled = self._settled() and self.peak_excitation >= p.min_excitation
        if settled and math.isnan(self.settled_at):
            self.settled_at = tau
        if (p.early_update and settled) or tau >= p.delta - 1e-9 * self.h:
            self._freeze(tau)
            return True
        return False

    def _settled(self) -> bool:
        r = self._recent
        if len(r) < self._window:
            return False
        lo, hi = min(r), max(r)
        return (hi - lo) <= self.params.settle_tolerance * 0.5 * (hi + lo)

    def _freeze(self, tau: float) -> None:
        value = self.estimate if not math.isnan(self.estimate) else self.last_good
        self.t_frozen = self.t_start + tau
        self.running = False
        self.estimate = math.nan  # a failed identification shows no value; a frozen one its own
        if self.peak_excitation < self.params.min_excitation:
            self.failure = (
                f"insufficient excitation: filtered coupling torque peaked at {self.peak_excitation:.3g} N m,"
                f" below estimator.min_excitation = {self.params.min_excitation:g} N m (did the arm move?)"
            )
            self.status = EstimatorStatus.FAILED
            return
        if math.isnan(value):
            self.failure = "no plausible estimate by Delta"
            self.status = EstimatorStatus.FAILED
            return
        self.frozen_value = value
        self.estimate = value
        self.status = EstimatorStatus.FROZEN


class AlgebraicEstimator(Omega0Estimator):
    """Estimate omega0 [rad/s] from samples of theta_m [rad] and Gamma_coup [N m] by eqs (11)-(16).

    The candidate is ``(c/n) n_f / d_f``; it is well conditioned while
    ``|d_f|`` is at least ``CONDITIONING`` times its running peak (away from
    the zero crossings where the quotient spikes, METHOD-NOTES).
    """

    def __init__(self, params: EstimatorParams, *, stiffness: float, gear_ratio: float, sample_time: float) -> None:
        self._F = zoh_coefficients(params.filter_wn, params.filter_zeta, sample_time)
        super().__init__(params, stiffness=stiffness, gear_ratio=gear_ratio, sample_time=sample_time)

    def _reset(self) -> None:
        self.n_f = self.d_f = 0.0
        self._first = True
        self._prev: tuple[float, float, float] = (0.0, 0.0, 0.0)  # tau, xi, gamma
        self._i1 = self._ixi = self._i2 = self._j1 = self._j2 = 0.0
        self._fn = LowPass2(self._F)
        self._fd = LowPass2(self._F)
        self._peak_d = 0.0

    def _candidate(self, tau: float, theta_m: float, gamma_coup: float) -> tuple[float, bool]:
        xi = theta_m - self.n_over_c * gamma_coup
        if self._first:
            self._first = False
        else:
            tp, xp, gp = self._prev
            dt2 = 0.5 * (tau - tp)
            ixi_prev, j1_prev = self._ixi, self._j1
            self._i1 += dt2 * (tp * xp + tau * xi)
            self._ixi += dt2 * (xp + xi)
            self._i2 += dt2 * (ixi_prev + self._ixi)
            self._j1 += dt2 * (tp * tp * gp + tau * tau * gamma_coup)
            self._j2 += dt2 * (j1_prev + self._j1)
        self._prev = (tau, xi, gamma_coup)
        n_e = tau * tau * xi - 4.0 * self._i1 + 2.0 * self._i2
        d_e = self._j2
        # Filter outputs at this sample, then advance the filters with this sample held.
        self.n_f, self.d_f = self._fn.y, self._fd.y
        self._fn.advance(n_e)
        self._fd.advance(d_e)
        peak = max(self._peak_d, abs(self.d_f))
        self._peak_d = peak
        if self.d_f == 0.0:
            return math.nan, False
        return self.c_over_n * self.n_f / self.d_f, abs(self.d_f) >= CONDITIONING * peak
