"""Rest-to-rest tip references with four continuous derivatives.

theta_m* (23) needs theta_t*'' and u_c* (36) needs theta_m*'', so the tip
reference must have 4 continuous derivatives. The paper's "eighth order
Bezier" is read as 8 boundary conditions (METHOD-NOTES): the degree-9
polynomial ``P(tau) = 126 tau^5 - 420 tau^6 + 540 tau^7 - 315 tau^8 + 70 tau^9``
whose derivatives 1 to 4 vanish at both ends.

An optional identification probe (``trajectory.probe_amplitude`` > 0, issue 13)
comes before the moves: out by the amplitude and back, each half the same
polynomial over ``probe_time / 2``, then ``probe_rest`` at rest; the moves
start after it (:func:`first_move_start`). The estimator identifies omega0 on
the probe, so the first move runs tuned to it. With ``trajectory.probe_listen``
the probe starts that much later; :mod:`flexarm_core.probe` may size its
amplitude to the noise measured in that rest (:attr:`RestToRest.probe_amplitude`,
set before the probe starts).
"""

from __future__ import annotations

import numpy as np

from flexarm_core.params import TrajectoryParams

# Coefficients highest power first, P and its first four derivatives in tau.
_P = np.array([70.0, -315.0, 540.0, -420.0, 126.0, 0.0, 0.0, 0.0, 0.0, 0.0])
_DERIVS: tuple[tuple[float, ...], ...] = tuple(
    tuple(float(c) for c in np.polyder(_P, k)) if k else tuple(float(c) for c in _P) for k in range(5)
)


def _horner(coeffs: tuple[float, ...], x: float) -> float:
    acc = 0.0
    for c in coeffs:
        acc = acc * x + c
    return acc


def _scaled(tau: float, base: float, span: float, T: float) -> tuple[float, float, float, float, float]:
    """P and its derivatives in closed form with u = tau (1 - tau), q = 1 - 2 tau.

    P' = 630 u^4, P'' = 2520 u^3 q, P(3) = 2520 u^2 (3 q^2 - 2 u),
    P(4) = 15120 u q (q^2 - 3 u); about 4x faster than Horner on the
    coefficients (_DERIVS, which the tests check these against).
    """
    u = tau * (1.0 - tau)
    q = 1.0 - 2.0 * tau
    u2 = u * u
    p0 = tau**5 * (126.0 + tau * (-420.0 + tau * (540.0 + tau * (-315.0 + 70.0 * tau))))
    s1 = span / T
    s2 = s1 / T
    s3 = s2 / T
    return (
        base + span * p0,
        s1 * 630.0 * u2 * u2,
        s2 * 2520.0 * u2 * u * q,
        s3 * 2520.0 * u2 * (3.0 * q * q - 2.0 * u),
        s3 / T * 15120.0 * u * q * (q * q - 3.0 * u),
    )


def probe_start(params: TrajectoryParams) -> float:
    """Time [s] the probe's out-and-back starts: after ``start_time`` and the listening rest ``probe_listen``."""
    return params.start_time + params.probe_listen


def probe_end(params: TrajectoryParams) -> float:
    """Time [s] the probe's out-and-back ends (``start_time`` when there is no probe)."""
    if params.probe_amplitude == 0.0:
        return params.start_time
    return probe_start(params) + params.probe_time


def first_move_start(params: TrajectoryParams) -> float:
    """Time [s] the first move starts: ``start_time``, or after the probe and its rest."""
    return probe_end(params) + (params.probe_rest if params.probe_amplitude != 0.0 else 0.0)


class RestToRest:
    """A sequence of rest-to-rest moves of the tip.

    Move ``i`` starts at ``first_move_start + i (move_time + dwell_time)`` and goes
    from 0 to ``amplitude`` (even ``i``) or back to 0 (odd ``i``); before it, the
    probe if any.
    """

    def __init__(self, params: TrajectoryParams) -> None:
        self.params = params
        self._period = params.move_time + params.dwell_time
        self._t0 = first_move_start(params)
        self._probe_end = probe_end(params)
        self._probe_start = probe_start(params)
        #: [rad] the probe's amplitude; the controller sets it from the noise before the probe (probe.py)
        self.probe_amplitude = params.probe_amplitude
        self._end = self._t0 + params.moves * self._period - params.dwell_time

    @property
    def end_time(self) -> float:
        """Time [s] the last move ends."""
        return self._end

    def evaluate(self, t: float) -> tuple[float, float, float, float, float]:
        """theta_t* and its derivatives 1..4 at time ``t`` [s]: rad, rad/s, ..., rad/s^4."""
        p = self.params
        since = t - self._t0
        if since <= 0.0:
            if self._probe_start < t < self._probe_end:
                half = 0.5 * p.probe_time
                tau = (t - self._probe_start) / half
                a = self.probe_amplitude
                return _scaled(tau, 0.0, a, half) if tau < 1.0 else _scaled(tau - 1.0, a, -a, half)
            return 0.0, 0.0, 0.0, 0.0, 0.0
        i = min(int(since // self._period), p.moves - 1)
        tau = (since - i * self._period) / p.move_time
        base = p.amplitude if i % 2 else 0.0
        span = -p.amplitude if i % 2 else p.amplitude
        if tau >= 1.0:
            return base + span, 0.0, 0.0, 0.0, 0.0
        return _scaled(tau, base, span, p.move_time)

    def sample(self, times: np.ndarray) -> np.ndarray:
        """Vectorised :meth:`evaluate`: (5, n) for ``times`` (n,)."""
        return np.array([self.evaluate(float(t)) for t in times]).T
