"""The omega0 estimators over a batch: candidates of both methods and the shared judging, numpy over B.

Each class mirrors its scalar counterpart operation for operation
(:class:`flexarm_core.estimator.AlgebraicEstimator`,
:class:`flexarm_core.svf_ls.SVFLeastSquaresEstimator`, and
:class:`flexarm_core.estimator.Omega0Estimator` for the judging, which calls
the same :mod:`flexarm_core.supervisor` functions on arrays). Members restart
apart (``restart(mask, t)``: a re-identification), so every state is per
member, ``tau = t - t_start`` too. The batch tests check the equality with
:func:`flexarm_core.simulate` bit for bit.
"""

from __future__ import annotations

import numpy as np

from flexarm_core import judge
from flexarm_core.lowpass import zoh_coefficients
from flexarm_core.params import EstimatorParams
from flexarm_core.precision import FitNoise
from flexarm_core.residual import LinkFilter, LinkFit
from flexarm_core.running_fit import RunningFit, contradicts, recent_words
from flexarm_core.supervisor import (
    Verdict,
    excited,
)
from flexarm_core.svf_ls import P_DIFFUSE, rls_update, svf_target

NOT_READY, READY, FROZEN, FAILED = 0, 1, 2, 3  # EstimatorStatus as small ints
STATUS_NAMES = ("not_ready", "ready", "frozen", "failed")

Coeffs = tuple[float, float, float, float, float, float]


def _lowpass(c: Coeffs, y: np.ndarray, dy: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``LowPass2.advance`` over the batch: new (y, dy) after holding ``u`` one sample."""
    p00, p01, p10, p11, g0, g1 = c
    return p00 * y + p01 * dy + g0 * u, p10 * y + p11 * dy + g1 * u


class BatchAlgebraic:
    """Candidate omega0^2 of eqs (11)-(16) for B members (see AlgebraicEstimator._candidate)."""

    def __init__(self, params: EstimatorParams, *, size: int, n_over_c: float, c_over_n: float, h: float) -> None:
        self._F = zoh_coefficients(params.filter_wn, params.filter_zeta, h)
        self._conditioning = params.conditioning
        self.n_over_c, self.c_over_n = n_over_c, c_over_n
        z = np.zeros(size)
        self._tp, self._xp, self._gp = z.copy(), z.copy(), z.copy()
        self._i1, self._ixi, self._i2, self._j1, self._j2 = z.copy(), z.copy(), z.copy(), z.copy(), z.copy()
        self._fn, self._fnd, self._fd, self._fdd = z.copy(), z.copy(), z.copy(), z.copy()
        self._peak = z.copy()
        self._first = np.ones(size, dtype=bool)
        # Omega0Estimator.numerator/denominator of the last candidate (B,); valid for the members identifying
        self.numerator, self.denominator = np.full(size, np.nan), np.full(size, np.nan)

    def restart(self, mask: np.ndarray) -> None:
        """AlgebraicEstimator._reset for the members in ``mask``."""
        for a in (self._tp, self._xp, self._gp, self._i1, self._ixi, self._i2, self._j1, self._j2,
                  self._fn, self._fnd, self._fd, self._fdd, self._peak):  # fmt: skip
            a[mask] = 0.0
        self._first |= mask

    def observe(self, theta_m: np.ndarray, gamma: np.ndarray) -> None:
        """AlgebraicEstimator has no state between identifications (its formula cancels initial conditions)."""

    def candidate(self, tau: np.ndarray, theta_m: np.ndarray, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Take the sample at ``tau`` [s] since each member's restart (B,); (omega0^2, well conditioned)."""
        xi = theta_m - self.n_over_c * gamma
        tp, xp, gp = self._tp, self._xp, self._gp
        dt2 = 0.5 * (tau - tp)
        ixi_prev, j1_prev = self._ixi, self._j1
        i1 = self._i1 + dt2 * (tp * xp + tau * xi)
        ixi = self._ixi + dt2 * (xp + xi)
        i2 = self._i2 + dt2 * (ixi_prev + ixi)
        j1 = self._j1 + dt2 * (tp * tp * gp + tau * tau * gamma)
        j2 = self._j2 + dt2 * (j1_prev + j1)
        first = self._first
        if first.any():  # a member's first sample since its restart: no integration step (the sums stay 0)
            i1, ixi, i2 = np.where(first, self._i1, i1), np.where(first, self._ixi, ixi), np.where(first, self._i2, i2)
            j1, j2 = np.where(first, self._j1, j1), np.where(first, self._j2, j2)
            first[:] = False
        self._i1, self._ixi, self._i2, self._j1, self._j2 = i1, ixi, i2, j1, j2
        self._tp, self._xp, self._gp = tau, xi, gamma
        n_e = tau * tau * xi - 4.0 * self._i1 + 2.0 * self._i2
        d_e = self._j2
        n_f, d_f = self._fn, self._fd
        self._fn, self._fnd = _lowpass(self._F, self._fn, self._fnd, n_e)
        self._fd, self._fdd = _lowpass(self._F, self._fd, self._fdd, d_e)
        self._peak = peak = np.maximum(self._peak, np.abs(d_f))
        nonzero = d_f != 0.0
        self.numerator, self.denominator = self.c_over_n * n_f, d_f
        with np.errstate(divide="ignore", invalid="ignore"):
            w2 = np.where(nonzero, self.numerator / d_f, np.nan)
        return w2, nonzero & (np.abs(d_f) >= self._conditioning * peak)


class BatchSVF:
    """Candidate omega0^2 of the SVF least-squares baseline for B members (see SVFLeastSquaresEstimator)."""

    def __init__(self, params: EstimatorParams, *, size: int, n_over_c: float, c_over_n: float, h: float) -> None:
        self._F = zoh_coefficients(params.svf_lambda, 1.0, h)
        self._lam_sq = params.svf_lambda**2
        self._two_lam = 2.0 * params.svf_lambda
        self._mu = params.forgetting
        self._conditioning = params.conditioning
        self.n_over_c = n_over_c
        z = np.zeros(size)
        self._fx, self._fxd, self._fg, self._fgd, self._xi_prev = z.copy(), z.copy(), z.copy(), z.copy(), z.copy()
        self.theta = z.copy()
        self.P = np.full(size, P_DIFFUSE)
        self._peak = z.copy()
        self._first = np.ones(size, dtype=bool)
        self._y, self._phi = z.copy(), z.copy()
        self.numerator = self.denominator = np.full(size, np.nan)  # SVFLeastSquaresEstimator forms no quotient

    def restart(self, mask: np.ndarray) -> None:
        """SVFLeastSquaresEstimator._reset for the members in ``mask``: the regression only."""
        for a in (self.theta, self._peak):
            a[mask] = 0.0
        self.P[mask] = P_DIFFUSE

    def observe(self, theta_m: np.ndarray, gamma: np.ndarray) -> None:
        """SVFLeastSquaresEstimator._observe: the filters take every sample of every member."""
        xi = theta_m - self.n_over_c * gamma
        first = self._first
        if first.any():  # start the filters at rest at the run's first sample
            self._fx, self._fg = np.where(first, xi, self._fx), np.where(first, gamma, self._fg)
            self._xi_prev = np.where(first, xi, self._xi_prev)
            first[:] = False
        self._y = svf_target(self._xi_prev, xi, self._fx, self._fxd, lam_sq=self._lam_sq, two_lam=self._two_lam)
        self._phi = self.n_over_c * self._fg
        self._fx, self._fxd = _lowpass(self._F, self._fx, self._fxd, xi)
        self._fg, self._fgd = _lowpass(self._F, self._fg, self._fgd, gamma)
        self._xi_prev = xi

    def candidate(self, tau: np.ndarray, theta_m: np.ndarray, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.theta, self.P = rls_update(self.theta, self.P, self._phi, self._y, self._mu)
        info = 1.0 / self.P
        self._peak = np.maximum(self._peak, info)
        return self.theta, info >= self._conditioning * self._peak


class BatchJudge:
    """Omega0Estimator's judging over B members, by the same supervisor functions.

    Arrays (B,): ``status`` (NOT_READY..FAILED), ``verdict`` (:class:`~flexarm_core.supervisor.Verdict`
    codes), ``estimate`` [rad/s], ``frozen_value``, ``t_start``, ``t_frozen`` [s], ``settled_at`` [s since
    the restart] (NaN where not applicable), ``samples`` since the restart, ``omega0_in_use`` [rad/s].
    The link filter runs on every sample for everyone (:meth:`link_step`), as Omega0Estimator.update's.
    """

    def __init__(
        self,
        params: EstimatorParams,
        *,
        size: int,
        h: float,
        band: tuple[float, float],
        n_over_c: float,
        c_over_n: float,
    ) -> None:
        self.p = params
        self.h = h
        self.band = band
        self.c_over_n = c_over_n
        self.window = max(2, round(params.settle_window / h))
        nan = np.full(size, np.nan)
        self.status = np.full(size, NOT_READY, dtype=np.int8)
        self.verdict = np.full(size, Verdict.CONTINUE, dtype=np.int8)
        self.estimate, self.frozen_value = nan.copy(), nan.copy()
        self.t_frozen, self.settled_at = nan.copy(), nan.copy()
        self.t_start = np.zeros(size)
        self.omega0_in_use = nan.copy()
        self.link = LinkFilter(n_over_c=n_over_c, sample_time=h)
        self.fit = LinkFit(sample_time=h)
        z = np.zeros(size)
        self.fit.u1, self.fit.u2 = z + 1.0, z.copy()  # per member: windows start apart
        self.fit.s11, self.fit.s12, self.fit.s22 = z.copy(), z.copy(), z.copy()
        self.fit.sap, self.fit.spp, self.fit.sp1, self.fit.sp2 = z.copy(), z.copy(), z.copy(), z.copy()
        self.fit.sa1, self.fit.sa2 = z.copy(), z.copy()
        self.noise = FitNoise(sample_time=h)
        self.noise.s_dd, self.noise.s_d0, self.noise.s_00, self.noise.s_g2 = z.copy(), z.copy(), z.copy(), z.copy()
        self.n_over_c = n_over_c
        # Omega0Estimator.recent: the link fit over the last residual_window, every sample (monitor, acceptance)
        self.recent = RunningFit(window=params.residual_window, sample_time=h, n_over_c=n_over_c)
        self.recent.members(size)
        self.samples = np.zeros(size, dtype=np.int64)
        self._settle = judge.SettleRing(self.window, size)

    @property
    def running(self) -> np.ndarray:
        return self.status <= READY

    def restart(self, mask: np.ndarray, t: float, omega0_in_use: np.ndarray) -> None:
        """Omega0Estimator.restart at ``t`` [s] for the members in ``mask``."""
        self.t_start[mask] = t
        self.omega0_in_use[mask] = omega0_in_use[mask]
        self.status[mask] = NOT_READY
        self.verdict[mask] = Verdict.CONTINUE
        for a in (self.estimate, self.frozen_value, self.t_frozen, self.settled_at):
            a[mask] = np.nan
        self.samples[mask] = 0
        self._settle.restart(mask)
        f = self.fit
        f.u1[mask], f.u2[mask] = 1.0, 0.0
        for a in (f.s11, f.s12, f.s22, f.sap, f.spp, f.sp1, f.sp2, f.sa1, f.sa2):
            a[mask] = 0.0
        self.noise.reset_members(mask)

    def link_step(self, theta_m: np.ndarray, gamma: np.ndarray) -> None:
        """The link filter's sample (every member, every sample) and the window sums (stale for members
        not identifying; a restart zeroes them)."""
        self.link.step(theta_m, gamma)
        self.recent.accumulate(self.link.accel, self.link.phi, gamma)
        self.fit.add(self.link.accel, self.link.phi)
        self.noise.take(self.link.phi, gamma)

    def judge(self, t: float, omega0_sq: np.ndarray, conditioned: np.ndarray, running: np.ndarray) -> np.ndarray:
        """Judge this sample's candidates for the ``running`` members; return the mask of those that ended."""
        p = self.p
        tau = t - self.t_start
        self.samples += running
        sum_ap, sum_pp = self.fit.projected_each()
        checks = p.acceptance  # false: the paper's quotient at Delta as it is (supervisor.acceptance_off_band)
        value = judge.candidate(omega0_sq, conditioned, checks=checks)
        good = running & judge.admitted(value, tau, params=p, band=self.band, sample_time=self.h)
        bad = running & ~good
        self.estimate = np.where(good, value, np.where(bad, np.nan, self.estimate))
        self.status = np.where(good, READY, np.where(bad, NOT_READY, self.status)).astype(np.int8)
        self._settle.push(value, good, bad)
        steady = self._settle.steady(running, tolerance=p.settle_tolerance) if checks else good.copy()
        energetic = excited(sum_pp, self.samples, c_over_n=self.c_over_n, threshold=p.min_excitation)
        self.settled_at = np.where(steady & energetic & np.isnan(self.settled_at), tau, self.settled_at)
        may_accept, final = judge.gates(tau, params=p, sample_time=self.h)
        due = running & (final | (steady & may_accept))
        if not due.any():
            return due
        variance, w_sq = self.fit_spread(sum_ap, sum_pp)
        with np.errstate(divide="ignore", invalid="ignore"):  # members without motion or candidate: not judged
            contradicted = checks and contradicts(self.recent, value, min_accel=p.residual_min_accel,
                                                  threshold=p.residual_threshold, significance=p.residual_significance,
                                                  sqrt=np.sqrt, maximum=np.maximum)  # fmt: skip
            code = judge.decide(params=p, final=final, may_accept=may_accept, good=good, steady=steady, value=value,
                                sum_ap=sum_ap, sum_pp=sum_pp, variance=variance, w_sq=w_sq, excited=energetic,
                                contradicted=contradicted)  # fmt: skip
        ended = due & (code != Verdict.CONTINUE)
        accept = ended & (code == Verdict.ACCEPT)
        self._end(ended, accept, self.t_start + tau, code, value)
        return ended

    def fit_spread(self, sum_ap: np.ndarray, sum_pp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:func:`flexarm_core.judge.fit_spread` per member: (NaN, 0) where there is no fit."""
        return judge.fit_spread(self.noise, samples=self.samples, sum_ap=sum_ap, sum_pp=sum_pp,
                                n_over_c=self.n_over_c)  # fmt: skip

    def close(self, t: float, code: Verdict, mask: np.ndarray | None = None) -> np.ndarray:
        """Omega0Estimator.close for the members still running (of ``mask``, default all); returns their mask."""
        open_ = self.running if mask is None else self.running & mask
        self._end(open_, np.zeros_like(open_), t, np.full(open_.shape, code, dtype=np.int8), self.estimate)
        return open_

    def failure(self, b: int) -> str:
        """Omega0Estimator._end's reason for member ``b``'s failed identification (just ended)."""
        p = self.p
        sums = self.fit.projected_each()
        ap, pp = (float(v[b]) for v in sums)
        variance, w_sq = (float(v[b]) for v in self.fit_spread(*sums))
        value = float(self._ended_value[b])
        return judge.failure_reason(
            Verdict(int(self.verdict[b])), params=p, value=value, band=self.band, sum_ap=ap, sum_pp=pp,
            samples=int(self.samples[b]), c_over_n=self.c_over_n, variance=variance, w_sq=w_sq,
            in_use=float(self.omega0_in_use[b]),
            recent=recent_words(self.recent.member(b), value, window=p.residual_window),
        )  # fmt: skip

    def _end(self, ended: np.ndarray, accept: np.ndarray, t: float | np.ndarray, code: np.ndarray,
             value: np.ndarray) -> None:  # fmt: skip
        self.t_frozen = np.where(ended, t, self.t_frozen)
        self.verdict = np.where(ended, code, self.verdict).astype(np.int8)
        self.frozen_value = np.where(accept, value, self.frozen_value)
        self._ended_value = value  # the candidate judged (for the failure's reason)
        self.estimate = np.where(accept, value, np.where(ended, np.nan, self.estimate))
        self.status = np.where(accept, FROZEN, np.where(ended, FAILED, self.status)).astype(np.int8)


BATCH_ESTIMATORS: dict[str, type[BatchAlgebraic] | type[BatchSVF]] = {"algebraic": BatchAlgebraic, "svf-ls": BatchSVF}
