"""Re-planning the rest of a move at an omega0 update, and provisional updates from the move's own start.

Before the first identification the controller runs on a guess: its feedforward (23), (36) and outer gains (32) are
wrong, and the tip leaves the reference while the move starts. A retune alone (bumpless or not) leaves the error
built so far to the outer loop's poles (-10 rad/s): most of the cost of not knowing omega0 counted from the request
(bench/RESULTS.md). With ``controller.replan`` the rest of the move is re-planned at each omega0 update of an
adapting loop, from the arm's state, so that the loop with the new omega0 has no error to recover and the tip
rejoins the nominal reference within a join time ``T``:

    theta_t*(t) = nominal(t) + delta(t),   delta the degree-9 polynomial on [t_u, t_u + T] whose
    derivatives 0..4 at t_u are the arm's (below) minus the nominal's and vanish at t_u + T.

The tip is the link's flat output: with omega0 the arm's state is, in tip derivatives, the link (1)
``theta_t'' = omega0^2 (theta_m - theta_t) = omega0^2 (n/c) Gamma_coup`` integrated over the identification's
window from its start t_s, whose tip angle a and speed v are the least-squares line through the measured
tip ``theta_m - (n/c) Gamma_coup`` minus ``omega0^2 (n/c) I2`` over the window:

    theta_t = a + v (t - t_s) + omega0^2 (n/c) I2,   theta_t' = v + omega0^2 (n/c) I1,
    theta_t'' = omega0^2 (n/c) Gamma_coup,   theta_t''' = omega0^2 (theta_m' - theta_t'),
    I1, I2 the single and double integrals of Gamma_coup from t_s;

the fourth derivative is kept as the reference's (a join's in progress), so that u_c* (36) changes only by the new
1/omega0^2. The integrals average the strain gauge's noise and scale with the new omega0^2 (no speed of the tip from
differences); one omega0 holds over the window (the identification's own assumption: a payload change restarts it);
theta_m' is the encoder's difference over :data:`SPEED_SAMPLES` samples. With these, (23) gives ``theta_m* =
theta_m`` at the switch: the outer error is zero, its state ``x`` is set to zero and theta_m_ref continues from the
motor itself (bumpless with the right internal state, not only a continuous output). ``T`` is the shortest of
:data:`JOIN_TIMES` whose feedforward voltage (36) along the re-planned reference stays within
``controller.replan_voltage`` (by bisection: the voltage falls as it lengthens). No re-plan (the retune alone, as
without ``controller.replan``) where even the longest join does not, or where the window's line fit leaves more than
``fit_rms`` (3x the tip's noise from the gauge plus 0.5 mrad): the window does not fit the link with the new omega0
(a payload change inside it).

``controller.provisional_start`` > 0: from that long after a motion began (its last sample at rest), for an
identification open since then (the motion's own first milliseconds as its excitation), every
``controller.provisional_period`` until it ends, the running estimate, where it lies in the plausible band and moves
omega0 by more than :data:`STEP`, retunes the controller provisionally (event ``omega0_provisional``, not an
accepted identification) and re-plans; the accepted update re-plans once more. An update during a rest re-plans too
(the join then ends at the rest level: the ringing the retune would leave to the outer loop).

A provisional retune is not vetted by the acceptance, so two guards (:func:`provisional_ok`): the step must exceed
:data:`SIGNIFICANCE` standard deviations of the window's link fit (its noise measured over the window,
:mod:`flexarm_core.identify.precision`), and the estimate must lie closer to that fit than the omega0 in use (it
never moves the controller away from what the window's data say). At 5x noise, without them, the retunes put the
controller 3-8 % off (up to 80 % on the stiffest arms). And an identification that ends failed after provisional
retunes restarts at once (reason ``provisional``): the omega0 in use is its own unvetted estimate, often close
enough that the residual monitor does not fire, so without the restart the run ended on an omega0 nobody accepted
(16 of 16 runs of the trust cell algebraic, 5x, payload change).

The step per sample is :meth:`ReplanDriver.step` and its state :class:`ReplanWindow`, written once over
``float | ndarray``: :class:`Replanner` drives one run, the batch engine's :mod:`flexarm_core.batch.replan` B
members' lanes; the join at an update is :func:`plan_join`, one member's floats, its search compiled
(:mod:`flexarm_core.control.join_kernel`).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from flexarm_core.events import Event, Omega0Provisional
from flexarm_core.identify.precision import precise
from flexarm_core.lanes import any_of, at, members, put, select

#: join times tried, shortest first [s]
JOIN_TIMES = (0.04, 0.05, 0.06, 0.07, 0.08, 0.1, 0.12, 0.14, 0.17, 0.2, 0.25, 0.3, 0.4, 0.5)
#: the feedforward voltage of a candidate join is checked every this many samples (8 ms at 2 ms: the join's
#: voltage varies over its length, 40 ms at the shortest)
CHECK_EVERY = 4
#: a provisional estimate retunes, and an update re-plans, only where it moves omega0 by more than this fraction:
#: a smaller change leaves less error than the re-plan's own (its derivative estimates carry the noise)
STEP = 0.005
#: a provisional retune moves omega0 by at least this many standard deviations of the window's fit (at 5x
#: noise, retunes on every estimate put the controller 3-8 % off; at 1x the first move's step is tens of them)
SIGNIFICANCE = 2.0
#: the shortest window [s] the line fit of the tip's initial state is made over (25 samples at 2 ms)
MIN_WINDOW = 0.05
#: the motor speed from the encoder's difference over this many samples (10 ms at 2 ms: quantisation 7e-5 rad
#: gives 7 mrad/s, which moves theta_m*' by as much and the feedforward (36) by B/A x that, 2 mV)
SPEED_SAMPLES = 5


def _kernel() -> Any:
    """:mod:`flexarm_core.control.join_kernel` on first use (a ReplanDriver's): numba out of ``flexarm --help``."""
    from flexarm_core.control import join_kernel
    return join_kernel


def powers(length: float) -> list[float]:
    """``length**k`` [s^k] for k = 0..4, CPython's ``pow`` (the join's coefficients scale with them)."""
    return [length**k for k in range(5)]


#: :data:`JOIN_TIMES` and their :func:`powers`, (m,) and (m, 5), as the compiled search takes them
_LENGTHS = np.array(JOIN_TIMES)
_LENGTHS_K = np.array([powers(length) for length in JOIN_TIMES])


class Join:
    """The offset ``delta`` [rad] and its derivatives 1..4 from ``t0`` [s] over ``length`` [s], zero after it.

    ``offsets``: delta's derivatives 0..4 at ``t0`` (rad, rad/s, ..., rad/s^4).
    """

    def __init__(self, t0: float, length: float, offsets: tuple[float, ...]) -> None:
        jk = _kernel()
        self.t0, self.length, self.offsets = t0, length, offsets
        # derivative k in t, ascending powers of s = (t - t0) / length (10 - k coefficients)
        #: (5, 10): row k derivative k's coefficients (its last k zero)
        self.table = table = np.zeros((5, 10))
        jk.coefficients(np.array(offsets, dtype=float), np.array(powers(length)), jk.HINV, jk.FALLING, table)
        self.coefs = [table[k, : 10 - k].tolist() for k in range(5)]
        self._evaluate = jk.evaluate_compiled  # Horner on the table, compiled (a run with a join: every period)

    def evaluate(self, t: float) -> tuple[float, float, float, float, float]:
        s = (t - self.t0) / self.length
        if s >= 1.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        return self._evaluate(self.table, s)


def provisional_ok(est: Any, in_use: Any, band: tuple[Any, Any]) -> Any:
    """Where the running estimate of ``est`` may replace ``in_use`` [rad/s] provisionally: in the plausible
    ``band``, by more than :data:`STEP`, and by more than :data:`SIGNIFICANCE` standard deviations of the window's
    fit (:mod:`flexarm_core.identify.precision`, the measure of the acceptance's ``estimator.max_sd``; without the
    acceptance no noise is measured: the step alone). Floats, or (B,) arrays for a batch's estimator."""
    w = est.estimate
    with np.errstate(invalid="ignore"):
        ok = (w >= band[0]) & (w <= band[1]) & (abs(w - in_use) > STEP * in_use)  # False where NaN
    if not any_of(ok) or not est.params.acceptance:
        return ok
    sum_ap, sum_pp = est.fit.projected()
    variance, w_sq = est._fit_spread(sum_ap, sum_pp)
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = ok & precise(variance, w_sq, limit=select(ok, abs(w - in_use) / (SIGNIFICANCE * w), 1.0))
    # and closer to the window's link fit w^2 = sum_ap / sum_pp than the omega0 in use (supervisor.fits's form)
    return ok & (abs(w * w * sum_pp - sum_ap) < abs(in_use * in_use * sum_pp - sum_ap))


class ReplanWindow:
    """What a re-plan starts from, per sample, for one run (floats) or B members ((B,) arrays, ``size``).

    The integrals of the coupling torque over the identification's window and the sums of the line fit
    (:meth:`initial_state`), the encoder's recent samples, the last sample at rest, the provisional schedule
    and the omega0 the last re-plan was made with. Written once over ``float | ndarray``: a batch member's
    lanes take the same float operations as its single run.
    """

    def __init__(self, config: Any, *, size: int | None = None) -> None:
        plant, ctrl = config.plant, config.controller
        self.h = config.run.sample_time
        self.n_over_c = plant.gear_ratio / plant.stiffness
        self.provisional_start, self.provisional_period = ctrl.provisional_start, ctrl.provisional_period
        zero: Any = 0.0 if size is None else np.zeros(size)
        nan: Any = math.nan if size is None else np.full(size, math.nan)
        self.i1: Any = zero  # [N m s] integral of Gamma_coup since the window's start
        self.i2: Any = zero  # [N m s^2] its integral
        self.g_last: Any = zero
        self.t_start: Any = zero  # [s] the window's start
        self.n: Any = 0 if size is None else np.zeros(size, dtype=np.int64)  # samples in the window
        # sums of the line fit of the measured tip minus k i2 on (1, tau) over the window (initial_state)
        self.sums: list[Any] = [zero] * 10
        self.rest_end: Any = zero  # [s] the last sample at rest (the motion's start)
        self.theta_m: deque[Any] = deque(maxlen=SPEED_SAMPLES + 1)
        self.omega0_last: Any = nan
        self.next_provisional: Any = nan  # [s] the next provisional retune; NaN: armed for the next motion
        #: provisional retunes from the open identification's running estimate (the omega0 in use not vetted)
        self.provisional_in_window: Any = 0 if size is None else np.zeros(size, dtype=np.int64)

    def take(self, t: float, theta_m: Any, gamma: Any, *, new: Any, t_start: Any, at_rest: Any) -> None:
        """Sample ``t`` [s]: the integrals (trapezoidal: exact for a linear Gamma_coup) and sums; ``new``: a window
        starts at this sample (at ``t_start`` [s]; the integrals from it, its counts zero); ``at_rest``."""
        self.theta_m.append(1.0 * theta_m)  # a copy: a batch's caller may reuse its array
        if at_rest is True:  # (one run: no call)
            self.rest_end = t
        elif at_rest is not False:
            self.rest_end = select(at_rest, t, self.rest_end)
        h, g0 = self.h, self.g_last
        i2 = self.i2 + (h * self.i1 + h * h * (2.0 * g0 + gamma) / 6.0)
        i1 = self.i1 + h * (g0 + gamma) / 2.0
        if new is False:  # the window goes on for every member (select(False, a, b) is b: the same floats)
            self.i2, self.i1 = i2, i1
            self.n += 1
        else:
            self.i2, self.i1 = select(new, 0.0, i2), select(new, 0.0, i1)
            self.t_start = select(new, t_start, self.t_start)
            self.n = select(new, 0, self.n) + 1
            self.provisional_in_window = select(new, 0, self.provisional_in_window)
        self.g_last = gamma
        tau, tip = t - self.t_start, theta_m - self.n_over_c * gamma
        i2 = self.i2
        if new is False:  # (written out: the same sums as below, without the tuple and the loop)
            s = self.sums
            self.sums = [s[0] + 1.0, s[1] + tau, s[2] + tau * tau, s[3] + tip, s[4] + tip * tau, s[5] + i2,
                         s[6] + i2 * tau, s[7] + tip * tip, s[8] + tip * i2, s[9] + i2 * i2]  # fmt: skip
        else:
            terms = (1.0, tau, tau * tau, tip, tip * tau, i2, i2 * tau, tip * tip, tip * i2, i2 * i2)
            self.sums = [select(new, 0.0, s) + x for s, x in zip(self.sums, terms, strict=True)]

    def provisional_due(self, t: float, *, open_: Any, at_rest: Any, opened: Any) -> Any:
        """Whether a provisional retune is due at ``t`` [s]: ``open_`` (an adapting loop identifying), in motion,
        ``provisional_start`` after the motion began for an identification ``opened`` [s] since then (the motion's
        own excitation), then every ``provisional_period``."""
        if open_ is False:  # one run not identifying: what the lines below give for it, in fewer calls
            self.next_provisional = math.inf
            return False
        if open_ is True and at_rest.__class__ is bool:  # one run identifying: the same, with no call
            moving = not at_rest
            nxt = self.next_provisional if moving else math.nan
            if moving and nxt != nxt:
                nxt = self.rest_end + self.provisional_start if opened <= self.rest_end + 0.5 * self.h else math.inf
            due = moving and t >= nxt - 1e-9
            self.next_provisional = nxt + self.provisional_period if due else nxt
            return due
        nxt = select(open_, self.next_provisional, math.inf)
        nxt = select(open_ & at_rest, math.nan, nxt)  # armed: the schedule starts with the next motion
        moving = open_ & (at_rest ^ True)
        fresh = moving & (nxt != nxt)
        covered = opened <= self.rest_end + 0.5 * self.h
        nxt = select(fresh, select(covered, self.rest_end + self.provisional_start, math.inf), nxt)
        due = moving & (t >= nxt - 1e-9)
        self.next_provisional = select(due, nxt + self.provisional_period, nxt)
        return due

    def changed(self, omega0: Any) -> Any:
        """Where ``omega0`` [rad/s] moved by more than :data:`STEP` since the last re-plan (or the start)."""
        last = self.omega0_last
        if last.__class__ is float:  # one run: a float comparison with NaN warns of nothing
            moved = (last == last) & (abs(omega0 - last) > STEP * last)
            self.omega0_last = omega0 if moved or last != last else last
            return moved
        with np.errstate(invalid="ignore"):
            moved = (last == last) & (abs(omega0 - last) > STEP * last)
        self.omega0_last = select(moved | (last != last), omega0, last)
        return moved

    def covered(self) -> Any:
        """The window is at least :data:`MIN_WINDOW` long (the line fit of :meth:`initial_state`)."""
        return self.n >= MIN_WINDOW / self.h

    def initial_state(self, k: float, member: int | None = None) -> tuple[float, float, float]:
        """The tip's angle [rad] and speed [rad/s] at the window's start for ``k = omega0^2 n/c``: the least-squares
        line through the measured tip minus ``k i2`` (the link (1) from that state), over the window's samples;
        and the RMS [rad] of what the line leaves (the strain gauge's noise where the model with k holds)."""
        n, st, stt, sa, sat, sj, sjt, saa, saj, sjj = (_at(s, member) for s in self.sums)
        sy, syt = sa - k * sj, sat - k * sjt
        syy = saa - 2.0 * k * saj + k * k * sjj
        det = n * stt - st * st
        a, v = (stt * sy - st * syt) / det, (n * syt - st * sy) / det
        return a, v, math.sqrt(max(0.0, syy - a * sy - v * syt) / n)

    def speed(self, member: int | None = None) -> float:
        """theta_m' [rad/s]: the encoder's difference over the last :data:`SPEED_SAMPLES` samples."""
        samples = self.theta_m
        if len(samples) < 2:
            return 0.0
        return (_at(samples[-1], member) - _at(samples[0], member)) / ((len(samples) - 1) * self.h)


def _at(x: Any, member: int | None) -> float:
    return x if member is None else float(x[member])


def check_grid(t: float, h: float) -> np.ndarray:
    """(n,): the samples [s] from ``t`` a join's voltage is checked at (every :data:`CHECK_EVERY` of the sample
    time ``h`` [s], up to the longest join)."""
    return t + h * CHECK_EVERY * np.arange(round(JOIN_TIMES[-1] / (h * CHECK_EVERY)) + 1)


def plan_join(window: ReplanWindow, member: int | None, *, reference: Any, t: float, omega0: float, gamma: float,
              nominal: tuple[float, ...], d4: float, config: Any,
              nominal_on: np.ndarray | None = None) -> Join | None:  # fmt: skip
    """The join from the arm's state (module docstring) with ``omega0`` [rad/s] at ``t`` [s], or None (the retune
    alone): one member's floats (``member`` of a batch's ``window``, None for one run). ``reference``: the
    member's nominal (:class:`flexarm_core.control.trajectory.RestToRest`), ``nominal`` its derivatives 0..4 at ``t``,
    ``d4`` the fourth derivative of a join in progress (0 without); ``nominal_on``: ``reference.sample`` on
    :func:`check_grid` (contiguous), where the caller shares it between members at ``t`` (None: sampled here)."""
    plant = config.plant
    h, n_over_c, A, B = window.h, window.n_over_c, plant.A, plant.B
    w2 = omega0 * omega0
    iw2 = 1.0 / w2
    k = w2 * n_over_c
    speed = window.speed(member)
    angle0, speed0, rms = window.initial_state(k, member)
    # the largest RMS [rad] the window's line fit may leave: 3x the tip's noise from the gauge, (n/c) x its
    # std, and 0.5 mrad for what the model leaves out (friction, the encoder's step)
    if rms > 3.0 * n_over_c * config.sensors.torque_noise_std + 5e-4:  # the window does not fit this omega0
        return None
    tau = t - _at(window.t_start, member)
    i1, i2 = _at(window.i1, member), _at(window.i2, member)
    tip = (angle0 + speed0 * tau + k * i2, speed0 + k * i1, k * gamma)
    tip3 = w2 * (speed - tip[1])
    # the fourth derivative kept as the reference's (a join's in progress): u_c* (36) then changes only by
    # the new 1/omega0^2, not by the noise an estimate of theta_m'' from the voltage would carry
    arm = (*tip, tip3)
    offsets = (*(a - n for a, n in zip(arm, nominal[:4], strict=True)), d4)
    # the nominal reference once on the longest join's check grid; each candidate on its part of it
    grid = check_grid(t, h)
    if nominal_on is None:
        nominal_on = np.ascontiguousarray(reference.sample(grid))
    # the shortest whose feedforward voltage stays within the limit (bisection, compiled: join_kernel.shortest)
    jk = _kernel()
    i = jk.shortest(np.array(offsets), nominal_on, grid, float(t), iw2, float(A), float(B),
                    float(config.controller.replan_voltage), _LENGTHS, _LENGTHS_K, jk.HINV, jk.FALLING)  # fmt: skip
    if i < 0:  # no join within the voltage (an arm far off its reference): the retune alone
        return None
    return Join(t, JOIN_TIMES[i], offsets)


class JoinSlot:
    """The join in progress of one run, as :class:`flexarm_core.batch.replan.JoinBank` keeps B members': ``active``
    (bool), ``joins`` (member 0 -> its latest :class:`Join`)."""

    def __init__(self) -> None:
        self.active = False
        self.joins: dict[int, Join] = {}

    def put(self, b: int, join: Join) -> None:
        self.active = True
        self.joins[b] = join

    def add(self, nominal: tuple[float, ...], t: float) -> tuple[float, float, float, float, float]:
        """``nominal`` plus the join's offsets at ``t`` [s] (zero past its end, after which it ends)."""
        join = self.joins[0]
        d = join.evaluate(t)
        if t >= join.t0 + join.length:
            self.active = False
        return (nominal[0] + d[0], nominal[1] + d[1], nominal[2] + d[2], nominal[3] + d[3], nominal[4] + d[4])


class ReplanDriver:
    """The re-plan's step per sample (:meth:`step`), one definition for one run (floats, ``size`` None, ``store`` a
    :class:`JoinSlot`) and B members ((B,) arrays, the batch's :class:`flexarm_core.batch.replan.JoinBank`).

    ``configs``: each member's (plant constants, ``controller.replan_voltage``; ``replan``, ``provisional_*`` are
    the first's: common to a batch); ``band``: the plausible omega0 [rad/s] a provisional estimate must lie in
    (floats or (B,) arrays). A subclass says how a member is retuned (:meth:`retune`).
    """

    def __init__(self, configs: Any, band: tuple[Any, Any], store: Any, *, size: int | None) -> None:
        self.configs, self.band, self.store, self.size = configs, band, store, size
        self.enabled = configs[0].controller.replan
        self.window = ReplanWindow(configs[0], size=size)
        _kernel()  # loaded (or compiled) now, not at the first join inside a period
        self.member_joins: list[list[dict[str, float]]] = [[] for _ in configs]  # every re-plan: t, T, omega0, offset

    def retune(self, b: int, t: float, w: float) -> None:
        """Member ``b`` retuned at ``t`` [s] to the omega0 ``w`` [rad/s] (a provisional retune; the event is
        :meth:`step`'s)."""
        raise NotImplementedError

    def step(self, t: float, theta_m: Any, gamma: Any, nominal: tuple[Any, ...], new: Any, t_start: Any, est: Any,
             omega0: Any, adapt: Any, law: Any, events: list[list[Event]],
             reference: Any) -> tuple[Any, ...]:  # fmt: skip
        """The tip reference at ``t`` [s] and its derivatives 1..4, re-planned where the omega0 in use changed.

        ``nominal``: the nominal reference's (floats or (B,)); ``new``: a window starts at this sample, at
        ``t_start`` [s]; ``est`` the estimator after this sample's identification step; ``omega0`` the omega0 in use
        from this sample on (a batch's array retuned in place); ``adapt``; ``law`` the
        :class:`flexarm_core.control.control_law.ControlLaw` whose retune in progress a join applies at once;
        ``events`` per member; ``reference`` the nominal's :class:`flexarm_core.control.trajectory.RestToRest`.
        Positional arguments (every period calls it).
        """
        win, store = self.window, self.store
        _, r1, r2, r3, r4 = nominal
        at_rest = (r1 == 0.0) & (r2 == 0.0) & (r3 == 0.0) & (r4 == 0.0) & (store.active ^ True)
        win.take(t, theta_m, gamma, new=new, t_start=t_start, at_rest=at_rest)
        if win.provisional_start > 0.0:
            due = win.provisional_due(t, open_=est.running & adapt, at_rest=at_rest, opened=win.t_start)
            if due if due.__class__ is bool else due.any():
                for b in members(due & provisional_ok(est, omega0, self.band)):
                    w = at(est.estimate, b)
                    omega0 = put(omega0, b, w)
                    self.retune(b, t, w)
                    events[b].append(Omega0Provisional(t, omega0=w, reason="provisional"))
                    win.provisional_in_window = put(win.provisional_in_window, b, at(win.provisional_in_window, b) + 1)
        changed = win.changed(omega0)
        if self.enabled and (changed if changed.__class__ is bool else changed.any()):
            shared: list[np.ndarray] = []  # the nominal on the check grid, sampled once for the members at t
            for b in members(changed & adapt & win.covered()):
                pending = law.retunes.get(b)
                if pending is None or pending.inner is None:  # (a pole change's retune is not a join's to apply)
                    self._replan(b, t, gamma, nominal, omega0, law, reference, shared)
        active = store.active
        if not (active if active.__class__ is bool else active.any()):
            return nominal
        return store.add(nominal, t)

    def _replan(self, b: int, t: float, gamma: Any, nominal: tuple[Any, ...], omega0: Any, law: Any, reference: Any,
                shared: list[np.ndarray]) -> None:  # fmt: skip
        """Member ``b``'s join from now (:func:`plan_join`), its retune in progress applied at once (the error is
        zero, ``x`` with it); none where :func:`plan_join` finds none."""
        store, w = self.store, at(omega0, b)
        d4 = store.joins[b].evaluate(t)[4] if at(store.active, b) else 0.0
        if not shared:
            shared.append(np.ascontiguousarray(reference.sample(check_grid(t, self.window.h))))
        mine = nominal if self.size is None else tuple(at(x, b) for x in nominal)
        join = plan_join(self.window, None if self.size is None else b, reference=reference, t=t, omega0=w,
                         gamma=at(gamma, b), nominal=mine, d4=d4, config=self.configs[b],
                         nominal_on=shared[0])  # fmt: skip
        if join is None:
            return
        store.put(b, join)
        self.member_joins[b].append({"t": t, "T": join.length, "omega0": w, "offset": join.offsets[0]})
        law.join_now(b)


class Replanner(ReplanDriver):
    """What :class:`flexarm_core.run.controller.AdaptiveController` needs to re-plan: the driver of one run.

    ``config``: the run's (plant constants A, B, c, n, k; ``controller.replan_voltage``, ``provisional_*``);
    ``band``: the plausible omega0 [rad/s] a provisional estimate must lie in (the run plan's).
    """

    def __init__(self, config: Any, *, band: tuple[float, float]) -> None:
        super().__init__([config], band, JoinSlot(), size=None)
        self.config = config
        self._key: tuple[int, float] = (-1, math.nan)  # the identification the window belongs to
        self._ctl: Any = None  # the controller, during a step only

    @property
    def joins(self) -> list[dict[str, float]]:
        """Every re-plan: t, T, omega0, offset."""
        return self.member_joins[0]

    @property
    def provisional_in_window(self) -> int:
        return int(self.window.provisional_in_window)

    def retune(self, b: int, t: float, w: float) -> None:
        self._ctl._retune_omega0(w, t)

    def reference(self, ctl: Any, t: float, theta_m: float, gamma: float) -> tuple[float, ...]:
        """The tip reference at ``t`` [s] and its derivatives 1..4 (:meth:`ReplanDriver.step`).

        ``ctl``: the :class:`flexarm_core.run.controller.AdaptiveController` after this sample's identification
        step (its omega0 is the one to use from this sample on; ``ctl.out.u`` still the last sample's voltage).
        """
        ident = ctl.identifications[-1]
        key = (len(ctl.identifications) - 1, ident.t_start)
        new = key != self._key  # a new window (or the first one restarted on a probe): from this sample on
        self._key, self._ctl = key, ctl
        try:
            return self.step(t, theta_m, gamma, ctl.reference.evaluate(t), new, ident.t_start, ctl.estimator,
                             ctl.omega0, ctl.adapt, ctl.law, ctl.ident.events, ctl.reference)  # fmt: skip
        finally:  # held only for this step's retune: kept, it would make a reference cycle with the controller
            self._ctl = None
