"""Rest-to-rest tip references with four continuous derivatives.

theta_m* (23) needs theta_t*'' and u_c* (36) needs theta_m*'', so the tip
reference must have 4 continuous derivatives. The paper's "eighth order
Bezier" is read as 8 boundary conditions (METHOD-NOTES): the degree-9
polynomial ``P(tau) = 126 tau^5 - 420 tau^6 + 540 tau^7 - 315 tau^8 + 70 tau^9``
whose derivatives 1 to 4 vanish at both ends.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flexarm_core.config.params import TrajectoryParams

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


def _scales(span: float, T: float) -> tuple[float, float, float, float]:
    """``span / T^k`` for k = 1..4, each from the one before (the chain :func:`_scaled` reads)."""
    s1 = span / T
    s2 = s1 / T
    s3 = s2 / T
    return s1, s2, s3, s3 / T


def _scaled(tau: float, base: float, span: float, T: float,
            scales: tuple[float, float, float, float] | None = None) -> tuple[float, float, float, float, float]:
    """P and its derivatives in closed form with u = tau (1 - tau), q = 1 - 2 tau.

    P' = 630 u^4, P'' = 2520 u^3 q, P(3) = 2520 u^2 (3 q^2 - 2 u),
    P(4) = 15120 u q (q^2 - 3 u); about 4x faster than Horner on the
    coefficients (_DERIVS, which the tests check these against). ``scales``: :func:`_scales` of
    ``span``, ``T`` where the caller keeps them (a move's, every period of it).
    """
    u = tau * (1.0 - tau)
    q = 1.0 - 2.0 * tau
    u2 = u * u
    p0 = tau**5 * (126.0 + tau * (-420.0 + tau * (540.0 + tau * (-315.0 + 70.0 * tau))))
    s1, s2, s3, s4 = scales if scales is not None else _scales(span, T)
    return (
        base + span * p0,
        s1 * 630.0 * u2 * u2,
        s2 * 2520.0 * u2 * u * q,
        s3 * 2520.0 * u2 * (3.0 * q * q - 2.0 * u),
        s4 * 15120.0 * u * q * (q * q - 3.0 * u),
    )


class RestToRest:
    """A sequence of rest-to-rest moves of the tip.

    Move ``i`` starts at ``start_time + i (move_time + dwell_time)`` and goes from 0 to ``amplitude``
    (even ``i``) or back to 0 (odd ``i``).
    """

    def __init__(self, params: TrajectoryParams) -> None:
        self.params = params
        self._period = params.move_time + params.dwell_time
        # _scales of a move out (even) and back (odd)
        self._move_scales = (_scales(params.amplitude, params.move_time), _scales(-params.amplitude, params.move_time))
        self._t0 = params.start_time
        self._end = self._t0 + params.moves * self._period - params.dwell_time
        #: the first move whose start :meth:`due` has not yet reported passed (:meth:`go`)
        self.next_move = 0
        self._due_at: float | None = None  # next_move's start less 1e-9 [s] (inf: none left); None: to compute

    @property
    def end_time(self) -> float:
        """Time [s] the last move ends."""
        return self._end

    def move_start(self, i: int) -> float:
        """Start [s] of move ``i``."""
        return self._t0 + i * self._period

    def due(self, t: float) -> int | None:
        """The move that starts at ``t`` [s] (its first sample) and was not started (:meth:`go`) since."""
        start = self._due_at  # every period asks: the start is kept until a move starts
        if start is None:
            i = self.next_move
            start = self._due_at = self.move_start(i) - 1e-9 if i < self.params.moves else math.inf
        return self.next_move if t >= start else None

    def go(self) -> None:
        """The due move starts as scheduled."""
        self.next_move += 1
        self._due_at = None

    def evaluate(self, t: float) -> tuple[float, float, float, float, float]:
        """theta_t* and its derivatives 1..4 at time ``t`` [s]: rad, rad/s, ..., rad/s^4."""
        p = self.params
        since = t - self._t0
        if since <= 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        i = int(since // self._period)
        if i > p.moves - 1:  # min(i, moves - 1), without the builtin's call
            i = p.moves - 1
        tau = (since - i * self._period) / p.move_time
        base = p.amplitude if i % 2 else 0.0
        span = -p.amplitude if i % 2 else p.amplitude
        if tau >= 1.0:
            return base + span, 0.0, 0.0, 0.0, 0.0
        return _scaled(tau, base, span, p.move_time, self._move_scales[i % 2])

    def sample(self, times: np.ndarray) -> np.ndarray:
        """:meth:`evaluate` at ``times`` (n,) [s]: (5, n), bit for bit (the same IEEE operations in the same order,
        elementwise; ``**`` is C's ``pow`` in both). A re-plan samples 63 times: 1.3 us each through
        :meth:`evaluate`, 0.3 us a period of the default run."""
        p = self.params
        since = np.asarray(times, dtype=float) - self._t0
        i = np.minimum(since // self._period, p.moves - 1)  # an integer as a float (exact below 2**53)
        tau = (since - i * self._period) / p.move_time
        back = (i % 2) != 0
        base: Any = 0.0
        span: Any = p.amplitude
        scales: Any = self._move_scales[0]
        if back.any():  # a move back in the grid: each sample its move's base, span and scales
            base, span = np.where(back, p.amplitude, 0.0), np.where(back, -p.amplitude, p.amplitude)
            scales = tuple(np.where(back, b, o) for o, b in zip(*self._move_scales, strict=True))
        rows = np.array(_scaled(tau, base, span, p.move_time, scales))  # (5, n): the arithmetic elementwise
        ended = tau >= 1.0
        if ended.any():
            rows[:, ended] = 0.0
            rows[0, ended] = (base + span + 0.0 * tau)[ended]  # the move's end level
        rows[:, since <= 0.0] = 0.0
        return rows
