"""On-line estimators of the link's natural frequency: the shared base, and the algebraic method (eqs 10-16).

With ``xi = theta_m - (n/c) Gamma_coup`` (the tip angle, eq 4) and ``t`` the
time since the estimator was (re)started, (10) reads::

    n_e = t^2 xi - 4 int_0^t s xi(s) ds + 2 int_0^t int_0^s xi        (11)
    d_e = int_0^t int_0^s l^2 Gamma_coup(l) dl ds
    omega0^2 = (c/n) F n_e / F d_e                                     (13)-(16)

(METHOD-NOTES: (16) needs the factor c/n of (12); (15)'s last line is z8.)
The quotient's parts are exposed per sample as :attr:`Omega0Estimator.numerator`
``(c/n) F n_e`` [N m s^2] (c [N m/rad] times rad s^2) and
:attr:`Omega0Estimator.denominator` ``F d_e`` [N m s^4], so that
``omega0^2 = numerator / denominator`` [1/s^2] is the candidate bit for bit.
The formula cancels all initial conditions, so a restart at any instant
needs no knowledge of the state. The integrals are trapezoidal on the
samples; F(s) = wn^2/(s^2 + 2 zeta wn s + wn^2) is applied to both by exact
zero-order-hold discretisation, so the quotient's invariance to F is exact.
"""

from __future__ import annotations

import math
from enum import StrEnum

from flexarm_core import judge
from flexarm_core.lowpass import LowPass2, zoh_coefficients
from flexarm_core.params import EstimatorParams
from flexarm_core.precision import FitNoise
from flexarm_core.residual import LinkFilter, LinkFit
from flexarm_core.running_fit import RunningFit, contradicts, recent_words
from flexarm_core.supervisor import (
    Verdict,
    excitation_rms,
    excited,
)


class EstimatorStatus(StrEnum):
    NOT_READY = "not_ready"  # too early, or the candidate is ill-conditioned / implausible
    READY = "ready"  # a plausible running estimate exists
    FROZEN = "frozen"  # identification accepted; the value is latched
    FAILED = "failed"  # identification refused (see ``failure``); the controller keeps its omega0


class Omega0Estimator:
    """What every omega0 identification method shares: restart, the link fit, and judging by the supervisor.

    ``numerator`` and ``denominator`` are the method's quotient ``omega0^2 = numerator / denominator``
    at the latest sample while it identifies, NaN between identifications and for a method that
    forms no such quotient (svf-ls: its RLS estimate is the weighted ``sum phi y / sum phi^2``,
    whose sums it does not keep apart; NaN there rather than a number in other units).

    A method implements :meth:`_reset` (forget its own state) and
    :meth:`_candidate`, which takes one sample and returns the raw candidate
    omega0^2 [rad^2/s^2] with a flag saying whether the method considers it
    well conditioned. This class turns candidates into ``estimate``,
    ``status`` and ``settled_at``, and ends the identification with the
    :func:`flexarm_core.supervisor.verdict` on the candidate, the same way for
    every method: ``frozen`` (accepted, ``frozen_value``) or ``failed``
    (``failure`` says why).

    Parameters
    ----------
    params : EstimatorParams
        Delta, settle and acceptance settings (and the method's own).
    stiffness, gear_ratio : float
        c [N m] and n, assumed known (Sec. II-A).
    sample_time : float
        Ts [s].
    band : (float, float)
        The plausible omega0 [rad/s], :func:`flexarm_core.supervisor.omega0_band` of the plant.
    """

    def __init__(
        self,
        params: EstimatorParams,
        *,
        stiffness: float,
        gear_ratio: float,
        sample_time: float,
        band: tuple[float, float],
    ) -> None:
        self.params = params
        self.c_over_n = stiffness / gear_ratio
        self.n_over_c = gear_ratio / stiffness
        self.h = sample_time
        self.band = band
        self._settle = judge.SettleRing(max(2, round(params.settle_window / sample_time)))
        # The link equation filtered by F, on every sample (also between identifications): the
        # acceptance's fit and the excitation come from it, and the residual monitor reads it.
        self.numerator = self.denominator = math.nan  # this sample's quotient (class docstring)
        self.link = LinkFilter(n_over_c=self.n_over_c, sample_time=sample_time)
        self.fit = LinkFit(sample_time=sample_time)  # its sums over the identification window
        self.noise = FitNoise(sample_time=sample_time)  # the fit's spread from the measured noise (precision.py)
        # the link fit over the last residual_window, every sample: what the residual monitor judges, and
        # the acceptance's check that the latest data do not contradict a candidate (running_fit.py)
        self.recent = RunningFit(window=params.residual_window, sample_time=sample_time, n_over_c=self.n_over_c,
                                 noise_like=self.noise)  # fmt: skip
        # only the monitor (auto_reidentify) and the acceptance (acceptance) read it; estimator.* is fixed for a run
        self._recent_read = params.auto_reidentify or params.acceptance
        self._noise_read = params.acceptance  # the precision gate and its failure's words: the acceptance's
        # a method without its own _observe skips the call (the single run's per-sample cost)
        self._observes = type(self)._observe is not Omega0Estimator._observe
        self.restart(0.0)

    def restart(self, t: float, *, omega0_in_use: float = math.nan) -> None:
        """Start a new identification at time ``t`` [s]; everything before is forgotten.

        ``omega0_in_use`` [rad/s] is the controller's, named in a failure's reason (NaN: none).
        """
        self.t_start = t
        self.omega0_in_use = omega0_in_use
        self.status = EstimatorStatus.NOT_READY
        self.running = True  # identifying (not_ready or ready); False once frozen or failed
        self.estimate = math.nan  # running omega0 estimate (NaN while not ready)
        self.frozen_value = math.nan
        self.t_frozen = math.nan
        self.settled_at = math.nan
        self._settle.restart()
        self.samples = 0  # samples taken since the restart
        self.fit.reset()
        self.noise.reset()
        self.verdict = Verdict.CONTINUE
        self.failure: str | None = None  # why the last identification failed
        self._reset()

    def _reset(self) -> None:
        raise NotImplementedError

    def _observe(self, theta_m: float, gamma_coup: float) -> None:
        """Take every sample, identifying or not (a method's filters that must not restart); default none."""

    def _candidate(self, tau: float, theta_m: float, gamma_coup: float) -> tuple[float, bool]:
        """Take the sample at ``tau`` [s] since the restart; return (omega0^2 candidate, well conditioned)."""
        raise NotImplementedError

    @property
    def excitation(self) -> float:
        """RMS [N m] over the window so far of the coupling torque low-passed by F(s), less the filter's memory."""
        return float(excitation_rms(max(self.fit.projected()[1], 0.0), self.samples, c_over_n=self.c_over_n))

    def update(self, t: float, theta_m: float, gamma_coup: float) -> bool:
        """Take the sample at time ``t`` (every sample, identifying or not); True on the sample it ends."""
        link = self.link
        link.step(theta_m, gamma_coup)
        if self._recent_read:
            self.recent.accumulate(link.accel, link.phi, gamma_coup)
        if self._observes:
            self._observe(theta_m, gamma_coup)
        self.numerator = self.denominator = math.nan  # a method's _candidate sets them
        if not self.running:
            if self._noise_read:
                self.noise.skip(gamma_coup)
            return False
        tau = t - self.t_start
        self.samples += 1
        self.fit.add(link.accel, link.phi)
        if self._noise_read:
            self.noise.take(link.phi, gamma_coup)
        omega0_sq, conditioned = self._candidate(tau, theta_m, gamma_coup)
        return self._judge(tau, omega0_sq, conditioned)

    def _judge(self, tau: float, omega0_sq: float, conditioned: bool) -> bool:
        """:mod:`flexarm_core.judge`'s steps on this sample's candidate; True when the identification ends."""
        p, h = self.params, self.h
        checks = p.acceptance  # false: the paper's quotient at Delta as it is (acceptance_off)
        value = judge.candidate(omega0_sq, conditioned, checks=checks)
        good = bool(judge.admitted(value, tau, params=p, band=self.band, sample_time=h))
        if good:
            self.estimate = value
            self.status = EstimatorStatus.READY
        else:
            self.estimate = math.nan
            self.status = EstimatorStatus.NOT_READY
        self._settle.push(value, good, not good)
        steady = self._settle.steady(True, tolerance=p.settle_tolerance) if checks else good
        if steady and math.isnan(self.settled_at) and self._excited():
            self.settled_at = tau
        may_accept, final = judge.gates(tau, params=p, sample_time=h)
        if not (final or (may_accept and steady)):
            return False
        sum_ap, sum_pp = self.fit.projected()
        variance, w_sq = self._fit_spread(sum_ap, sum_pp)
        code = Verdict(int(judge.decide(
            params=p, final=final, may_accept=may_accept, good=good, steady=steady, value=value, sum_ap=sum_ap,
            sum_pp=sum_pp, variance=variance, w_sq=w_sq, excited=checks and self._excited(),
            contradicted=checks and self._contradicted(value),
        )))  # fmt: skip
        if code is Verdict.CONTINUE:
            return False
        self._end(self.t_start + tau, code, value)
        return True

    def _fit_spread(self, ap: float, pp: float) -> tuple[float, float]:
        """:func:`flexarm_core.judge.fit_spread` of the window so far from its projected sums ``ap``, ``pp``."""
        return judge.fit_spread(self.noise, samples=self.samples, sum_ap=ap, sum_pp=pp, n_over_c=self.n_over_c)

    def _contradicted(self, value: float) -> bool:
        """The last residual_window's data contradict the candidate ``value`` [rad/s] (running_fit.contradicts)."""
        p = self.params
        if self.recent.quiet(p.residual_min_accel):  # nothing to judge (and floats must not divide by 0)
            return False
        return bool(contradicts(self.recent, value, min_accel=p.residual_min_accel, threshold=p.residual_threshold,
                                significance=p.residual_significance, sqrt=math.sqrt, maximum=max))  # fmt: skip

    def _excited(self) -> bool:
        p = self.params
        pp = self.fit.projected()[1]
        return bool(excited(pp, self.samples, c_over_n=self.c_over_n, threshold=p.min_excitation))

    def close(self, t: float, code: Verdict) -> None:
        """End an open identification at ``t`` [s] as failed for ``code`` (RUN_ENDED, RESTARTED); no-op if closed."""
        if self.running:
            self._end(t, code, math.nan)

    def _end(self, t: float, code: Verdict, value: float) -> None:
        self.t_frozen = t
        self.running = False
        self.verdict = code
        if code is Verdict.ACCEPT:
            self.frozen_value = self.estimate = value
            self.status = EstimatorStatus.FROZEN
            return
        p = self.params
        ap, pp = self.fit.projected()
        variance, w_sq = self._fit_spread(ap, pp)
        self.failure = judge.failure_reason(
            code, params=p, value=value, band=self.band, sum_ap=ap, sum_pp=pp, samples=self.samples,
            c_over_n=self.c_over_n, variance=variance, w_sq=w_sq, in_use=self.omega0_in_use,
            recent=recent_words(self.recent, value, window=p.residual_window),
        )  # fmt: skip
        self.estimate = math.nan  # a failed identification shows no value
        self.status = EstimatorStatus.FAILED


class AlgebraicEstimator(Omega0Estimator):
    """Estimate omega0 [rad/s] from samples of theta_m [rad] and Gamma_coup [N m] by eqs (11)-(16).

    The candidate is ``(c/n) n_f / d_f``; it is well conditioned while
    ``|d_f|`` is at least ``estimator.conditioning`` times its running peak (away from
    the zero crossings where the quotient spikes, METHOD-NOTES).
    """

    def __init__(
        self,
        params: EstimatorParams,
        *,
        stiffness: float,
        gear_ratio: float,
        sample_time: float,
        band: tuple[float, float],
    ) -> None:
        self._F = zoh_coefficients(params.filter_wn, params.filter_zeta, sample_time)
        super().__init__(params, stiffness=stiffness, gear_ratio=gear_ratio, sample_time=sample_time, band=band)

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
        size = abs(self.d_f)
        peak = size if size > self._peak_d else self._peak_d  # max(self._peak_d, size), without the call
        self._peak_d = peak
        # the quotient's parts, in the order the candidate was always computed ((c/n) n_f, then / d_f)
        self.numerator, self.denominator = self.c_over_n * self.n_f, self.d_f
        if self.d_f == 0.0:
            return math.nan, False
        return self.numerator / self.d_f, abs(self.d_f) >= self.params.conditioning * peak
