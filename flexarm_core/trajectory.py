"""Rest-to-rest tip references with four continuous derivatives.

theta_m* (23) needs theta_t*'' and u_c* (36) needs theta_m*'', so the tip
reference must have 4 continuous derivatives. The paper's "eighth order
Bezier" is read as 8 boundary conditions (METHOD-NOTES): the degree-9
polynomial ``P(tau) = 126 tau^5 - 420 tau^6 + 540 tau^7 - 315 tau^8 + 70 tau^9``
whose derivatives 1 to 4 vanish at both ends.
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


class RestToRest:
    """A sequence of rest-to-rest moves of the tip.

    Move ``i`` starts at ``start_time + i (move_time + dwell_time)`` and goes
    from 0 to ``amplitude`` (even ``i``) or back to 0 (odd ``i``).
    """

    def __init__(self, params: TrajectoryParams) -> None:
        self.params = params
        self._period = params.move_time + params.dwell_time
        self._end = params.start_time + params.moves * self._period - params.dwell_time

    @property
    def end_time(self) -> float:
        """Time [s] the last move ends."""
        return self._end

    def evaluate(self, t: float) -> tuple[float, float, float, float, float]:
        """theta_t* and its derivatives 1..4 at time ``t`` [s]: rad, rad/s, ..., rad/s^4."""
        p = self.params
        since = t - p.start_time
        if since <= 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        i = min(int(since // self._period), p.moves - 1)
        tau = (since - i * self._period) / p.move_time
        base = p.amplitude if i % 2 else 0.0
        span = -p.amplitude if i % 2 else p.amplitude
        if tau >= 1.0:
            return base + span, 0.0, 0.0, 0.0, 0.0
        T = p.move_time
        return (
            base + span * _horner(_DERIVS[0], tau),
            span * _horner(_DERIVS[1], tau) / T,
            span * _horner(_DERIVS[2], tau) / T**2,
            span * _horner(_DERIVS[3], tau) / T**3,
            span * _horner(_DERIVS[4], tau) / T**4,
        )

    def sample(self, times: np.ndarray) -> np.ndarray:
        """Vectorised :meth:`evaluate`: (5, n) for ``times`` (n,)."""
        return np.array([self.evaluate(float(t)) for t in times]).T
