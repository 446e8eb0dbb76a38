"""The omega0 estimators over a batch: candidates of both methods and the shared judging, numpy over B.

Each class mirrors its scalar counterpart operation for operation
(:class:`flexarm_core.estimator.AlgebraicEstimator`,
:class:`flexarm_core.svf_ls.SVFLeastSquaresEstimator`, and
:class:`flexarm_core.estimator.Omega0Estimator` for the judging), for members
that all start identifying at t = 0 and are never restarted (the batch loop
has no residual monitor). The batch tests check the equality with
:func:`flexarm_core.simulate` bit for bit.
"""

from __future__ import annotations

import numpy as np

from flexarm_core.estimator import CONDITIONING
from flexarm_core.lowpass import zoh_coefficients
from flexarm_core.params import EstimatorParams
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
        return w2, nonzero & (np.abs(d_f) >= CONDITIONING * peak)


class BatchSVF:
    """Candidate omega0^2 of the SVF least-squares baseline for B members (see SVFLeastSquaresEstimator)."""

    def __init__(self, params: EstimatorParams, *, size: int, n_over_c: float, c_over_n: float, h: float) -> None:
        self._F = zoh_coefficients(params.svf_lambda, 1.0, h)
        self._lam_sq = params.svf_lambda**2
        self._two_lam = 2.0 * params.svf_lambda
        self._mu = params.forgetting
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
        return self.theta, info >= CONDITIONING * self._peak


class BatchJudge:
    """Omega0Estimator._judge/_settled/_freeze over B members that all started at t = 0.

    Arrays (B,): ``status`` (NOT_READY..FAILED), ``estimate`` [rad/s], ``last_good``,
    ``frozen_value``, ``t_frozen`` [s], ``settled_at`` [s] (NaN where not applicable).
    """

    def __init__(self, params: EstimatorParams, *, size: int, h: float) -> None:
        self.p = params
        self.h = h
        self.window = max(2, round(params.settle_window / h))
        nan = np.full(size, np.nan)
        self.status = np.full(size, NOT_READY, dtype=np.int8)
        self.estimate, self.last_good, self.frozen_value = nan.copy(), nan.copy(), nan.copy()
        self.t_frozen, self.settled_at = nan.copy(), nan.copy()
        self._exc_c = zoh_coefficients(params.filter_wn, params.filter_zeta, h)
        self._exc_y, self._exc_dy = np.zeros(size), np.zeros(size)
        self.peak_excitation = np.zeros(size)
        self._ring = np.zeros((size, self.window))
        self._count = np.zeros(size, dtype=np.intp)
        self._pos = np.zeros(size, dtype=np.intp)

    @property
    def running(self) -> np.ndarray:
        return self.status <= READY

    def judge(
        self, tau: float, omega0_sq: np.ndarray, conditioned: np.ndarray, running: np.ndarray, gamma: np.ndarray
    ) -> np.ndarray:
        """Judge this sample's candidates for the ``running`` members; return the mask of those that froze."""
        p = self.p
        y, dy = _lowpass(self._exc_c, self._exc_y, self._exc_dy, gamma)  # Omega0Estimator.update's excitation
        self._exc_y, self._exc_dy = np.where(running, y, self._exc_y), np.where(running, dy, self._exc_dy)
        excitation = np.abs(self._exc_y)
        self.peak_excitation = np.where(running & (excitation > self.peak_excitation), excitation, self.peak_excitation)
        excited = self.peak_excitation >= p.min_excitation
        ok = conditioned & (omega0_sq > 0.0)
        value = np.full(omega0_sq.shape, np.nan)
        value[ok] = np.sqrt(omega0_sq[ok])
        with np.errstate(invalid="ignore"):
            plausible = (p.omega0_min <= value) & (value <= p.omega0_max)  # False for NaN
        good = running & plausible if tau >= p.min_time else np.zeros_like(running)
        bad = running & ~good
        self.estimate = np.where(good, value, np.where(bad, np.nan, self.estimate))
        self.last_good = np.where(good, value, self.last_good)
        self.status = np.where(good, READY, np.where(bad, NOT_READY, self.status)).astype(np.int8)
        g = np.flatnonzero(good)
        self._ring[g, self._pos[g]] = value[g]
        self._pos[g] = (self._pos[g] + 1) % self.window
        self._count[g] = np.minimum(self._count[g] + 1, self.window)
        self._count[bad] = 0
        settled = np.zeros_like(running)
        full = np.flatnonzero(running & (self._count >= self.window))
        if full.size:
            r = self._ring[full]
            lo, hi = r.min(axis=1), r.max(axis=1)
            settled[full] = (hi - lo) <= p.settle_tolerance * 0.5 * (hi + lo)
        settled &= excited
        self.settled_at = np.where(settled & np.isnan(self.settled_at), tau, self.settled_at)
        if tau >= p.delta - 1e-9 * self.h:
            freeze = running.copy()
        elif p.early_update:
            freeze = settled
        else:
            return np.zeros_like(running)
        value = np.where(np.isnan(self.estimate), self.last_good, self.estimate)
        self.t_frozen = np.where(freeze, 0.0 + tau, self.t_frozen)
        failed = freeze & (np.isnan(value) | ~excited)
        frozen = freeze & ~failed
        self.frozen_value = np.where(frozen, value, self.frozen_value)
        self.estimate = np.where(frozen, value, np.where(failed, np.nan, self.estimate))
        self.status = np.where(frozen, FROZEN, np.where(failed, FAILED, self.status)).astype(np.int8)
        return freeze


BATCH_ESTIMATORS: dict[str, type[BatchAlgebraic] | type[BatchSVF]] = {"algebraic": BatchAlgebraic, "svf-ls": BatchSVF}
