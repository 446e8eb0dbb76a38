"""The omega0 estimators over a batch: candidates of both methods and the shared judging, numpy over B.

Each class mirrors its scalar counterpart operation for operation
(:class:`flexarm_core.estimator.AlgebraicEstimator`,
:class:`flexarm_core.svf_ls.SVFLeastSquaresEstimator`, and
:class:`flexarm_core.estimator.Omega0Estimator` for the judging, which calls
the same :mod:`flexarm_core.supervisor` functions on arrays), for members
that all start identifying at t = 0 and are never restarted (the batch loop
has no residual monitor). The batch tests check the equality with
:func:`flexarm_core.simulate` bit for bit.
"""

from __future__ import annotations

import numpy as np

from flexarm_core.lowpass import zoh_coefficients
from flexarm_core.params import EstimatorParams
from flexarm_core.residual import LinkFilter, LinkFit
from flexarm_core.supervisor import Verdict, excited, fits, plausible, settled, verdict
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
        self._first = True
        self._tp = 0.0
        self._xp, self._gp = z.copy(), z.copy()
        self._i1, self._ixi, self._i2, self._j1, self._j2 = z.copy(), z.copy(), z.copy(), z.copy(), z.copy()
        self._fn, self._fnd, self._fd, self._fdd = z.copy(), z.copy(), z.copy(), z.copy()
        self._peak = z.copy()

    def candidate(self, tau: float, theta_m: np.ndarray, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xi = theta_m - self.n_over_c * gamma
        if self._first:
            self._first = False
        else:
            tp, xp, gp = self._tp, self._xp, self._gp
            dt2 = 0.5 * (tau - tp)
            ixi_prev, j1_prev = self._ixi, self._j1
            self._i1 = self._i1 + dt2 * (tp * xp + tau * xi)
            self._ixi = self._ixi + dt2 * (xp + xi)
            self._i2 = self._i2 + dt2 * (ixi_prev + self._ixi)
            self._j1 = self._j1 + dt2 * (tp * tp * gp + tau * tau * gamma)
            self._j2 = self._j2 + dt2 * (j1_prev + self._j1)
        self._tp, self._xp, self._gp = tau, xi, gamma
        n_e = tau * tau * xi - 4.0 * self._i1 + 2.0 * self._i2
        d_e = self._j2
        n_f, d_f = self._fn, self._fd
        self._fn, self._fnd = _lowpass(self._F, self._fn, self._fnd, n_e)
        self._fd, self._fdd = _lowpass(self._F, self._fd, self._fdd, d_e)
        self._peak = peak = np.maximum(self._peak, np.abs(d_f))
        nonzero = d_f != 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            w2 = np.where(nonzero, self.c_over_n * n_f / d_f, np.nan)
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
        self._first = True
        self._fx, self._fxd, self._fg, self._fgd, self._xi_prev = z.copy(), z.copy(), z.copy(), z.copy(), z.copy()
        self.theta = z.copy()
        self.P = np.full(size, P_DIFFUSE)
        self._peak = z.copy()

    def candidate(self, tau: float, theta_m: np.ndarray, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xi = theta_m - self.n_over_c * gamma
        if self._first:
            self._first = False
            self._fx, self._fg, self._xi_prev = xi, gamma, xi
        y = svf_target(self._xi_prev, xi, self._fx, self._fxd, lam_sq=self._lam_sq, two_lam=self._two_lam)
        phi = self.n_over_c * self._fg
        self._fx, self._fxd = _lowpass(self._F, self._fx, self._fxd, xi)
        self._fg, self._fgd = _lowpass(self._F, self._fg, self._fgd, gamma)
        self._xi_prev = xi
        self.theta, self.P = rls_update(self.theta, self.P, phi, y, self._mu)
        info = 1.0 / self.P
        self._peak = np.maximum(self._peak, info)
        return self.theta, info >= self._conditioning * self._peak


class BatchJudge:
    """Omega0Estimator's judging over B members that all started at t = 0, by the same supervisor functions.

    Arrays (B,): ``status`` (NOT_READY..FAILED), ``verdict`` (:class:`~flexarm_core.supervisor.Verdict`
    codes), ``estimate`` [rad/s], ``frozen_value``, ``t_frozen`` [s], ``settled_at`` [s] (NaN where
    not applicable).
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
        self.link = LinkFilter(n_over_c=n_over_c, sample_time=h)
        self.fit = LinkFit(sample_time=h)
        self.samples = 0  # samples since t = 0: the same for every member still running
        self._ring = np.zeros((size, self.window))
        self._count = np.zeros(size, dtype=np.intp)
        self._pos = np.zeros(size, dtype=np.intp)

    @property
    def running(self) -> np.ndarray:
        return self.status <= READY

    def judge(
        self,
        tau: float,
        theta_m: np.ndarray,
        gamma: np.ndarray,
        omega0_sq: np.ndarray,
        conditioned: np.ndarray,
        running: np.ndarray,
    ) -> np.ndarray:
        """Judge this sample's candidates for the ``running`` members; return the mask of those that ended."""
        p = self.p
        link = self.link
        link.step(theta_m, gamma)  # Omega0Estimator.update: the link fit's sums
        self.samples += 1
        self.fit.add(link.accel, link.phi)  # members that ended keep adding; their sums are never read again
        sum_ap, sum_pp = self.fit.projected()
        ok = conditioned & (omega0_sq > 0.0)
        value = np.full(omega0_sq.shape, np.nan)
        value[ok] = np.sqrt(omega0_sq[ok])
        lo, hi = self.band
        with np.errstate(invalid="ignore"):
            in_band = plausible(value, lo, hi)  # False for NaN
        good = running & in_band if tau >= p.min_time else np.zeros_like(running)
        bad = running & ~good
        self.estimate = np.where(good, value, np.where(bad, np.nan, self.estimate))
        self.status = np.where(good, READY, np.where(bad, NOT_READY, self.status)).astype(np.int8)
        g = np.flatnonzero(good)
        self._ring[g, self._pos[g]] = value[g]
        self._pos[g] = (self._pos[g] + 1) % self.window
        self._count[g] = np.minimum(self._count[g] + 1, self.window)
        self._count[bad] = 0
        steady = np.zeros_like(running)
        full = np.flatnonzero(running & (self._count >= self.window))
        if full.size:
            r = self._ring[full]
            steady[full] = settled(r.min(axis=1), r.max(axis=1), tolerance=p.settle_tolerance)
        energetic = excited(sum_pp, self.samples, c_over_n=self.c_over_n, threshold=p.min_excitation)
        self.settled_at = np.where(steady & energetic & np.isnan(self.settled_at), tau, self.settled_at)
        final = tau >= p.delta - 1e-9 * self.h
        if not (final or (p.early_update and steady.any())):
            return np.zeros_like(running)
        with np.errstate(invalid="ignore"):
            fit = fits(value, sum_ap, sum_pp, tolerance=p.fit_tolerance)
        code = verdict(
            final=final, early_update=p.early_update, excited=energetic, plausible=good, settled=steady, fits=fit
        )
        ended = running & (code != Verdict.CONTINUE)
        accept = ended & (code == Verdict.ACCEPT)
        self._end(ended, accept, 0.0 + tau, code, value)
        return ended

    def close(self, t: float, code: Verdict) -> np.ndarray:
        """Omega0Estimator.close for every member still running (the run ended); returns their mask."""
        open_ = self.running
        self._end(open_, np.zeros_like(open_), t, np.full(open_.shape, code, dtype=np.int8), self.estimate)
        return open_

    def _end(self, ended: np.ndarray, accept: np.ndarray, t: float, code: np.ndarray, value: np.ndarray) -> None:
        self.t_frozen = np.where(ended, t, self.t_frozen)
        self.verdict = np.where(ended, code, self.verdict).astype(np.int8)
        self.frozen_value = np.where(accept, value, self.frozen_value)
        self.estimate = np.where(accept, value, np.where(ended, np.nan, self.estimate))
        self.status = np.where(accept, FROZEN, np.where(ended, FAILED, self.status)).astype(np.int8)


BATCH_ESTIMATORS: dict[str, type[BatchAlgebraic] | type[BatchSVF]] = {"algebraic": BatchAlgebraic, "svf-ls": BatchSVF}
