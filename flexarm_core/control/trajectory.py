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
the probe starts that much later; :mod:`flexarm_core.control.probe` may size its
amplitude to the noise measured in that rest (:attr:`RestToRest.probe_amplitude`,
set before the probe starts).

A move may also be *held* (``trajectory.hold_probe`` > 0, :meth:`RestToRest.hold`):
when the controller reaches a move's start with omega0 not identified (an
identification still open, say after a payload change), the reference stays at
its rest level and makes an out-and-back probe of ``hold_probe`` toward the move
over ``probe_time``, rests ``probe_rest``, and only then starts the move; a move
due less than ``probe_rest`` after a retune waits at rest for the rest of it
(the retune's transient decays first). Every later move shifts by the same
:attr:`Hold.length`. The holds so far are
:attr:`RestToRest.holds`: the run summary's move windows
(:func:`flexarm_core.run.summary.moves_of`) and the known-omega0 shadow
(:mod:`flexarm_core.run.known_shadow`) follow them.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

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


@dataclass(frozen=True)
class Hold:
    """Move ``move`` held at ``t`` [s] for ``length`` [s]: a probe of ``amplitude`` [rad] (signed) from ``base``."""

    move: int
    t: float
    length: float
    base: float
    amplitude: float

    def as_dict(self) -> dict[str, float]:
        return {"move": self.move, "t": self.t, "length": self.length, "base": self.base, "amplitude": self.amplitude}


class RestToRest:
    """A sequence of rest-to-rest moves of the tip.

    Move ``i`` starts at ``first_move_start + i (move_time + dwell_time)``, later by
    the lengths of the holds of it and of earlier moves, and goes from 0 to
    ``amplitude`` (even ``i``) or back to 0 (odd ``i``); before it, the probe if any.
    """

    def __init__(self, params: TrajectoryParams) -> None:
        self.params = params
        self._period = params.move_time + params.dwell_time
        # _scales of a move out (even) and back (odd)
        self._move_scales = (_scales(params.amplitude, params.move_time), _scales(-params.amplitude, params.move_time))
        self._t0 = first_move_start(params)
        self._probe_end = probe_end(params)
        self._probe_start = probe_start(params)
        #: [rad] the probe's amplitude; the controller sets it from the noise before the probe (probe.py)
        self.probe_amplitude = params.probe_amplitude
        self._end = self._t0 + params.moves * self._period - params.dwell_time
        self.holds: list[Hold] = []  # in time order, none overlapping (insert)
        # for the per-sample lookups, O(log holds): the holds' starts and moves, and their lengths' running sums
        # (_cum[k] = the first k lengths, added in order: the same float as summing them in a loop)
        self._starts: list[float] = []
        self._moves: list[int] = []
        self._cum: list[float] = [0.0]
        #: the first move whose start :meth:`due` has not yet reported passed (:meth:`go`)
        self.next_move = 0
        self._due_at: float | None = None  # next_move's start less 1e-9 [s] (inf: none left); None: to compute

    @property
    def end_time(self) -> float:
        """Time [s] the last move ends."""
        return self._end + self._cum[-1]

    def move_start(self, i: int) -> float:
        """Start [s] of move ``i`` with the holds so far."""
        return self._t0 + i * self._period + self._cum[bisect.bisect_right(self._moves, i)]

    def due(self, t: float) -> int | None:
        """The move that starts at ``t`` [s] (its first sample) and was neither started (:meth:`go`) nor held since."""
        start = self._due_at  # every period asks: the start is kept until a move starts or is held
        if start is None:
            i = self.next_move
            start = self._due_at = self.move_start(i) - 1e-9 if i < self.params.moves else math.inf
        return self.next_move if t >= start else None

    def go(self) -> None:
        """The due move starts as scheduled."""
        self.next_move += 1
        self._due_at = None

    def hold(self, t: float, amplitude: float, length: float | None = None) -> Hold:
        """Hold the due move at ``t`` [s] (its start, at rest): a probe of ``amplitude`` [rad] toward the move over
        ``probe_time``, ``probe_rest`` at rest, then the move; later moves shift by as much. With ``amplitude`` 0,
        a rest of ``length`` [s] (default ``probe_time + probe_rest``)."""
        p = self.params
        i = self.next_move
        toward = p.amplitude if i % 2 == 0 else -p.amplitude
        base = p.amplitude if i % 2 else 0.0
        length = p.probe_time + p.probe_rest if length is None else length
        h = Hold(i, t, length, base, float(np.copysign(amplitude, toward)) if amplitude else 0.0)
        self.insert(h)
        return h

    def hold_at(self, t: float) -> Hold | None:
        """The hold in progress at ``t`` [s] (probe or rest), or None."""
        k = bisect.bisect_right(self._starts, t) - 1
        return self.holds[k] if k >= 0 and t < self._starts[k] + self.holds[k].length else None

    def insert(self, hold: Hold) -> None:
        """Add ``hold`` as made by :meth:`hold` (a replay of a run's hold, the known-omega0 shadow); holds come in
        time order, each after the last one's end (a move is held at its start, after any earlier hold)."""
        if self.holds and (hold.t < self._starts[-1] + self.holds[-1].length - 1e-9 or hold.move < self._moves[-1]):
            raise ValueError(f"hold {hold} starts before the end of the last one, {self.holds[-1]}")
        self.holds.append(hold)
        self._starts.append(hold.t)
        self._moves.append(hold.move)
        self._cum.append(self._cum[-1] + hold.length)
        self._due_at = None

    def evaluate(self, t: float) -> tuple[float, float, float, float, float]:
        """theta_t* and its derivatives 1..4 at time ``t`` [s]: rad, rad/s, ..., rad/s^4."""
        if self.holds:
            k = bisect.bisect_right(self._starts, t) - 1  # the last hold started by t (hold_at)
            if k >= 0:
                h = self.holds[k]
                if t < h.t + h.length:
                    return self._held(h, t - h.t)
                t -= self._cum[k + 1]  # holds 0..k have all ended
        p = self.params
        since = t - self._t0
        if since <= 0.0:
            if self._probe_start < t < self._probe_end:
                half = 0.5 * p.probe_time
                tau = (t - self._probe_start) / half
                a = self.probe_amplitude
                return _scaled(tau, 0.0, a, half) if tau < 1.0 else _scaled(tau - 1.0, a, -a, half)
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

    def _held(self, h: Hold, since: float) -> tuple[float, float, float, float, float]:
        half = 0.5 * self.params.probe_time
        if since >= 2.0 * half or h.amplitude == 0.0:
            return h.base, 0.0, 0.0, 0.0, 0.0
        tau = since / half
        a = h.amplitude
        return _scaled(tau, h.base, a, half) if tau < 1.0 else _scaled(tau - 1.0, h.base + a, -a, half)

    def sample(self, times: np.ndarray) -> np.ndarray:
        """Vectorised :meth:`evaluate`: (5, n) for ``times`` (n,)."""
        return np.array([self.evaluate(float(t)) for t in times]).T
