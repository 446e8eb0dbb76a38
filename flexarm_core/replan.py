"""Re-planning the rest of a move at an omega0 update, and provisional updates from the move's own start.

Before the first identification the controller runs on a guess: its feedforward (23), (36) and outer gains
(32) are wrong, and the tip leaves the reference while the move starts. A retune alone (bumpless or not) leaves
the error built so far to the outer loop's poles (-10 rad/s): most of the cost of not knowing omega0
counted from the request (bench/RESULTS.md). With ``controller.replan`` the rest of the move is re-planned at
each omega0 update of an adapting loop, from the arm's state, so that the loop with the new
omega0 has no error to recover and the tip rejoins the nominal reference within a join time ``T``:

    theta_t*(t) = nominal(t) + delta(t),   delta the degree-9 polynomial on [t_u, t_u + T] whose
    derivatives 0..4 at t_u are the arm's (below) minus the nominal's and vanish at t_u + T.

The tip is the link's flat output: with omega0 the arm's state is, in tip derivatives, the link (1)
``theta_t'' = omega0^2 (theta_m - theta_t) = omega0^2 (n/c) Gamma_coup`` integrated over the identification's
window from its start t_s, whose tip angle a and speed v are the least-squares line through the measured
tip ``theta_m - (n/c) Gamma_coup`` minus ``omega0^2 (n/c) I2`` over the window:

    theta_t = a + v (t - t_s) + omega0^2 (n/c) I2,   theta_t' = v + omega0^2 (n/c) I1,
    theta_t'' = omega0^2 (n/c) Gamma_coup,   theta_t''' = omega0^2 (theta_m' - theta_t'),
    I1, I2 the single and double integrals of Gamma_coup from t_s;

the fourth derivative is kept as the reference's (a join's in progress), so that u_c* (36) changes only by
the new 1/omega0^2. The integrals average the strain gauge's noise and scale with the new omega0^2 (no
speed of the tip from differences); one omega0 holds over the window (the identification's own assumption:
a payload change restarts it); theta_m' is the encoder's difference over :data:`SPEED_SAMPLES` samples. With
these, (23) gives ``theta_m* = theta_m`` at the switch: the outer error is zero, its state ``x`` is set to
zero and theta_m_ref continues from the motor itself (bumpless with the right internal state, not only a
continuous output). ``T`` is the shortest of :data:`JOIN_TIMES` whose feedforward voltage (36) along the
re-planned reference stays within ``controller.replan_voltage`` (by bisection: the voltage falls as it
lengthens). No re-plan (the retune alone, as without ``controller.replan``) where even the longest join
does not, or where the window's line fit leaves more than ``fit_rms`` (3x the tip's noise from the gauge
plus 0.5 mrad): the window does not fit the link with the new omega0 (a payload change inside it).

``controller.provisional_start`` > 0: from that long after a motion began (its last sample at rest), for an
identification open since then (the motion's own first milliseconds as its excitation), every
``controller.provisional_period`` until it ends, the running estimate, where it lies in the plausible band and
moves omega0 by more than :data:`STEP`, retunes the controller provisionally (event ``omega0_provisional``, not
an accepted identification) and re-plans; the accepted update re-plans once more. An update during a rest
re-plans too (the join then ends at the rest level: the ringing the retune would leave to the outer loop).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

#: join times tried, shortest first [s]
JOIN_TIMES = (0.04, 0.05, 0.06, 0.07, 0.08, 0.1, 0.12, 0.14, 0.17, 0.2, 0.25, 0.3, 0.4, 0.5)
#: the feedforward voltage of a candidate join is checked every this many samples (8 ms at 2 ms: the join's
#: voltage varies over its length, 40 ms at the shortest)
CHECK_EVERY = 4
#: a provisional estimate retunes, and an update re-plans, only where it moves omega0 by more than this fraction:
#: a smaller change leaves less error than the re-plan's own (its derivative estimates carry the noise)
STEP = 0.005
#: the shortest window [s] the line fit of the tip's initial state is made over (25 samples at 2 ms)
MIN_WINDOW = 0.05
#: the motor speed from the encoder's difference over this many samples (10 ms at 2 ms: quantisation 7e-5 rad
#: gives 7 mrad/s, which moves theta_m*' by as much and the feedforward (36) by B/A x that, 2 mV)
SPEED_SAMPLES = 5


def _hermite_inverse() -> np.ndarray:
    """(10, 10): coefficients (ascending powers of s) of the polynomial on [0, 1] from its derivatives 0..4 at
    s = 0 then at s = 1."""
    m = np.zeros((10, 10))
    for k in range(5):
        for j in range(k, 10):
            m[5 + k, j] = math.factorial(j) / math.factorial(j - k)
        m[k, k] = math.factorial(k)
    return np.linalg.inv(m)


_HINV = _hermite_inverse()


#: (5, 10): FALLING[k, j] = (j + k)! / j!, the factor of s^j in the k-th derivative of s^(j + k)
FALLING = np.array([[math.factorial(j + k) / math.factorial(j) for j in range(10)] for k in range(5)])


class Join:
    """The offset ``delta`` [rad] and its derivatives 1..4 from ``t0`` [s] over ``length`` [s], zero after it.

    ``offsets``: delta's derivatives 0..4 at ``t0`` (rad, rad/s, ..., rad/s^4).
    """

    def __init__(self, t0: float, length: float, offsets: tuple[float, ...]) -> None:
        self.t0, self.length = t0, length
        scaled = np.array([offsets[k] * length**k for k in range(5)] + [0.0] * 5)
        coefs = _HINV @ scaled  # ascending powers of s = (t - t0) / length
        # derivative k in t, ascending powers of s: coefs[j + k] (j + k)!/j! / length^k for j = 0..9-k
        self._coefs = [
            [float(c) for c in coefs[k:] * FALLING[k, : 10 - k] / length**k] for k in range(5)
        ]  # fmt: skip

    def _horner(self, k: int, s: Any) -> Any:
        acc = 0.0 * s
        for c in reversed(self._coefs[k]):
            acc = acc * s + c
        return acc

    def on(self, times: np.ndarray) -> np.ndarray:
        """(5, n): delta and its derivatives 1..4 at ``times`` (n,) [s] within the join."""
        s = (times - self.t0) / self.length
        return np.array([self._horner(k, s) for k in range(5)])

    def evaluate(self, t: float) -> tuple[float, float, float, float, float]:
        s = (t - self.t0) / self.length
        if s >= 1.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        return self._horner(0, s), self._horner(1, s), self._horner(2, s), self._horner(3, s), self._horner(4, s)


def feedforward_voltage(r: Any, *, iw2: float, A: float, B: float) -> Any:
    """u_c* [V] of (36) with (23) for the tip reference ``r`` (derivatives 0..4, floats or (5, n) arrays) and
    1/omega0^2 ``iw2`` [s^2]."""
    return (iw2 * r[4] + r[2]) / A + B / A * (iw2 * r[3] + r[1])


class Replanner:
    """What :class:`flexarm_core.controller.AdaptiveController` needs to re-plan: the integrals of the coupling
    torque since the last rest, the encoder's recent samples, and the join in progress.

    Parameters
    ----------
    config : Config
        The run's (plant constants A, B, c, n, k; ``controller.replan_voltage``, ``provisional_*``).
    band : (float, float)
        The plausible omega0 [rad/s] a provisional estimate must lie in (the run plan's).
    """

    def __init__(self, config: Any, *, band: tuple[float, float]) -> None:
        plant, ctrl = config.plant, config.controller
        self.h = config.run.sample_time
        self.n_over_c = plant.gear_ratio / plant.stiffness
        self.A, self.B, self.inv_k = plant.A, plant.B, 1.0 / plant.torque_constant
        self.enabled, self.voltage = ctrl.replan, ctrl.replan_voltage
        # the largest RMS [rad] the window's line fit may leave: 3x the tip's noise from the gauge, (n/c) x its
        # std, and 0.5 mrad for what the model leaves out (friction, the encoder's step)
        self.fit_rms = 3.0 * self.n_over_c * config.sensors.torque_noise_std + 5e-4
        self.provisional_start, self.provisional_period = ctrl.provisional_start, ctrl.provisional_period
        self.band = band
        self.i1 = 0.0  # [N m s] integral of Gamma_coup since the identification's start
        self.i2 = 0.0  # [N m s^2] its integral
        self._g_last = 0.0
        self._window: tuple[int, float] = (-1, math.nan)  # the identification the integrals belong to
        self._t_start = 0.0  # [s] its start
        # sums of the line fit of the measured tip minus k i2 on (1, tau) over the window (_initial_state)
        self._sums = np.zeros(10)
        self._at_rest = True
        self._rest_end = 0.0  # [s] the last sample at rest (the motion's start)
        self._theta_m: deque[float] = deque(maxlen=SPEED_SAMPLES + 1)
        self._omega0_last = math.nan
        self._next_provisional = math.nan  # [s] the next provisional retune; NaN: armed for the next motion
        self._n = 0  # samples in the window
        self.join: Join | None = None
        self.joins: list[dict[str, float]] = []  # every re-plan: t, T, omega0, offset (the run summary's)

    def reference(self, ctl: Any, t: float, theta_m: float, gamma: float) -> tuple[float, float, float, float, float]:
        """The tip reference at ``t`` [s] and its derivatives 1..4, re-planned where ``ctl``'s omega0 changed.

        ``ctl``: the :class:`flexarm_core.controller.AdaptiveController` after this sample's identification
        step (its omega0 is the one to use from this sample on; ``ctl.out.u`` still the last sample's voltage).
        """
        nominal = ctl.reference.evaluate(t)
        self._integrate(ctl, t, theta_m, gamma, nominal)
        self._provisional(ctl, t)
        w, last = ctl.omega0, self._omega0_last
        changed = not math.isnan(last) and abs(w - last) > STEP * last
        if changed or math.isnan(last):
            self._omega0_last = w  # the omega0 the last re-plan (or the start) was made with
        pending = ctl._retune
        if (self.enabled and changed and self._covered(ctl) and (pending is None or pending.inner is None)):
            self._replan(ctl, t, theta_m, gamma, nominal)
        if self.join is None:
            return nominal
        d = self.join.evaluate(t)
        if t >= self.join.t0 + self.join.length:
            self.join = None
        return (nominal[0] + d[0], nominal[1] + d[1], nominal[2] + d[2], nominal[3] + d[3], nominal[4] + d[4])

    def _covered(self, ctl: Any) -> bool:
        """Whether a re-plan may start from the integrals: the omega0 in use identified (or running) over their
        window, which is at least :data:`MIN_WINDOW` long (the line fit of :meth:`_initial_state`); a loop that
        does not adapt (the known-omega0 shadow retuned by hand) keeps its reference."""
        return ctl.adapt and self._window[0] == len(ctl.identifications) - 1 and self._n >= MIN_WINDOW / self.h

    def _integrate(self, ctl: Any, t: float, theta_m: float, gamma: float, nominal: tuple[float, ...]) -> None:
        """The integrals of Gamma_coup since the identification's start (trapezoidal: exact for a linear
        Gamma_coup), the sums of the line fit, and whether the reference rests."""
        self._theta_m.append(theta_m)
        rest = nominal[1] == 0.0 and nominal[2] == 0.0 and nominal[3] == 0.0 and nominal[4] == 0.0
        self._at_rest = rest and self.join is None
        if self._at_rest:
            self._rest_end = t
        ident = ctl.identifications[-1]
        key = (len(ctl.identifications) - 1, ident.t_start)
        if key != self._window:  # a new window (or the first one restarted on a probe): from this sample on
            self._window, self._t_start, self.i1, self.i2, self._n = key, ident.t_start, 0.0, 0.0, 0
            self._sums[:] = 0.0
        else:
            h, g0 = self.h, self._g_last
            self.i2 += h * self.i1 + h * h * (2.0 * g0 + gamma) / 6.0
            self.i1 += h * (g0 + gamma) / 2.0
        self._g_last = gamma
        tau, tip = t - self._t_start, theta_m - self.n_over_c * gamma
        i2 = self.i2
        self._sums += (1.0, tau, tau * tau, tip, tip * tau, i2, i2 * tau, tip * tip, tip * i2, i2 * i2)
        self._n += 1

    def _initial_state(self, k: float) -> tuple[float, float, float]:
        """The tip's angle [rad] and speed [rad/s] at the window's start for ``k = omega0^2 n/c``: the least-squares
        line through the measured tip minus ``k i2`` (the link (1) from that state), over the window's samples;
        and the RMS [rad] of what the line leaves (the strain gauge's noise where the model with k holds)."""
        n, st, stt, sa, sat, sj, sjt, saa, saj, sjj = self._sums
        sy, syt = sa - k * sj, sat - k * sjt
        syy = saa - 2.0 * k * saj + k * k * sjj
        det = n * stt - st * st
        a, v = (stt * sy - st * syt) / det, (n * syt - st * sy) / det
        return a, v, math.sqrt(max(0.0, syy - a * sy - v * syt) / n)

    def _provisional(self, ctl: Any, t: float) -> None:
        """The running estimate as a provisional retune, from ``provisional_start`` after the motion began (its
        last sample at rest) for an identification open since then (the motion's own excitation)."""
        if self.provisional_start <= 0.0:
            return
        est = ctl.estimator
        if not est.running or not ctl.adapt:
            self._next_provisional = math.inf
            return
        if self._at_rest:
            self._next_provisional = math.nan  # armed: the schedule starts with the next motion
            return
        if math.isnan(self._next_provisional):
            covered = ctl.identifications[-1].t_start <= self._rest_end + 0.5 * self.h
            self._next_provisional = self._rest_end + self.provisional_start if covered else math.inf
        if t < self._next_provisional - 1e-9:
            return
        self._next_provisional += self.provisional_period
        w = est.estimate
        if not (math.isfinite(w) and self.band[0] <= w <= self.band[1]):
            return
        if abs(w - ctl.omega0) <= STEP * ctl.omega0:
            return
        ctl.set_omega0(w, t=t, reason="provisional")
        ctl.events[-1]["type"] = "omega0_provisional"

    def _replan(self, ctl: Any, t: float, theta_m: float, gamma: float, nominal: tuple[float, ...]) -> None:
        """Join from the arm's state (module docstring) with the new omega0; the outer loop retuned at once."""
        w2 = ctl.omega0 * ctl.omega0
        iw2 = 1.0 / w2
        k = w2 * self.n_over_c
        samples = self._theta_m
        speed = (samples[-1] - samples[0]) / ((len(samples) - 1) * self.h) if len(samples) > 1 else 0.0
        angle0, speed0, rms = self._initial_state(k)
        if rms > self.fit_rms:  # the window does not fit the link with this omega0 (a change inside it)
            return
        tau = t - self._t_start
        tip = (angle0 + speed0 * tau + k * self.i2, speed0 + k * self.i1, k * gamma)
        tip3 = w2 * (speed - tip[1])
        # the fourth derivative kept as the reference's (a join's in progress): u_c* (36) then changes only by
        # the new 1/omega0^2, not by the noise an estimate of theta_m'' from the voltage would carry
        d4 = self.join.evaluate(t)[4] if self.join is not None else 0.0
        arm = (*tip, tip3)
        offsets = (*(a - n for a, n in zip(arm, nominal[:4], strict=True)), d4)
        # the nominal reference once on the longest join's check grid; each candidate on its part of it
        grid = t + self.h * CHECK_EVERY * np.arange(round(JOIN_TIMES[-1] / (self.h * CHECK_EVERY)) + 1)
        nominal_on = ctl.reference.sample(grid)
        def fits(length: float) -> Join | None:
            join = Join(t, length, offsets)
            inside = grid <= t + length + 1e-12
            r = nominal_on[:, inside] + join.on(grid[inside])
            peak = np.max(np.abs(feedforward_voltage(r, iw2=iw2, A=self.A, B=self.B)))
            return join if peak <= self.voltage else None

        # bisection for the shortest that fits (the voltage falls as the join lengthens)
        lo, hi = 0, len(JOIN_TIMES) - 1
        longest = fits(JOIN_TIMES[hi])
        if longest is None:  # no join within the voltage (an arm far off its reference): the retune alone
            return
        join = longest
        while lo < hi:
            mid = (lo + hi) // 2
            trial = fits(JOIN_TIMES[mid])
            if trial is not None:
                hi, join = mid, trial
            else:
                lo = mid + 1
        length = JOIN_TIMES[hi]
        assert join is not None
        self.join = join
        self.joins.append({"t": t, "T": length, "omega0": ctl.omega0, "offset": offsets[0]})
        pending = ctl._retune
        if pending is not None:  # the omega0 update's retune, applied now: the error is zero, x with it
            o = ctl.outer
            o.set_gains(o.gains, pending.outer)
            ctl._inv_w2 = pending.iw2
            ctl._retune = None
        ctl.outer.x = 0.0
