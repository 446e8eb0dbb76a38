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
from typing import Any, ClassVar, Protocol

import numpy as np

from flexarm_core.config.params import EstimatorParams
from flexarm_core.identify import judge
from flexarm_core.identify.acceptance import (
    Verdict,
    excitation_rms,
    excited,
)
from flexarm_core.identify.lowpass import LowPass2, zoh_coefficients
from flexarm_core.identify.precision import FitNoise
from flexarm_core.identify.residual import LinkFilter, LinkFit, as_lane
from flexarm_core.identify.running_fit import RunningFit, contradicts, recent_words
from flexarm_core.lanes import any_of, fmax, quotient, reset, select


class EstimatorStatus(StrEnum):
    NOT_READY = "not_ready"  # too early, or the candidate is ill-conditioned / implausible
    READY = "ready"  # a plausible running estimate exists
    FROZEN = "frozen"  # identification accepted; the value is latched
    FAILED = "failed"  # identification refused (see ``failure``); the controller keeps its omega0


class CandidateMethod(Protocol):
    """An identification method's candidate: one definition over floats (one run) or (B,) arrays (a batch).

    ``numerator`` and ``denominator``: the quotient ``omega0^2 = numerator / denominator`` of the latest
    candidate (NaN for a method that forms none, :class:`Omega0Estimator`).
    """

    numerator: Any
    denominator: Any

    def __init__(self, params: EstimatorParams, *, n_over_c: float, c_over_n: float, sample_time: float,
                 size: int | None = None) -> None: ...  # fmt: skip

    def restart(self, members: Any = True) -> None:
        """Forget the window's state (of the ``members``, a (B,) mask)."""

    def observe(self, theta_m: Any, gamma: Any) -> None:
        """Take every sample [rad, N m], identifying or not (filters that must not restart)."""

    def candidate(self, tau: Any, theta_m: Any, gamma: Any) -> tuple[Any, Any]:
        """Take the sample at ``tau`` [s] since the restart; (omega0^2 [rad^2/s^2], well conditioned)."""
        ...


class Omega0Estimator:
    """What every omega0 identification method shares: restart, the link fit, and judging by the supervisor.

    One definition for one run (``size`` None: floats, ``status`` an :class:`EstimatorStatus`, ``verdict``
    a :class:`~flexarm_core.identify.acceptance.Verdict`, ``running`` a bool) and for the batch engine's B members
    (``size`` B: (B,) arrays, ``status`` the index of the member's status in :data:`STATUSES`, ``verdict``
    the Verdict's int; members restart apart, ``restart(..., members=mask)``).

    ``numerator`` and ``denominator`` are the method's quotient ``omega0^2 = numerator / denominator``
    at the latest sample while it identifies, NaN between identifications and for a method that
    forms no such quotient (svf-ls: its RLS estimate is the weighted ``sum phi y / sum phi^2``,
    whose sums it does not keep apart; NaN there rather than a number in other units).

    A method is a :class:`CandidateMethod` (``candidate_method``, written once for one run and a
    batch): ``restart`` forgets its own state, ``observe`` takes every sample, and ``candidate``
    takes one sample of the window and returns the raw candidate omega0^2 [rad^2/s^2] with a flag
    saying whether the method considers it well conditioned. This class turns candidates into ``estimate``,
    ``status`` and ``settled_at``, and ends the identification with the
    :func:`flexarm_core.identify.acceptance.verdict` on the candidate (:mod:`flexarm_core.identify.judge`'s steps), the
    same way for every method: ``frozen`` (accepted, ``frozen_value``) or ``failed`` (``failure``, or
    :meth:`reason` of a member, says why).

    Parameters
    ----------
    params : EstimatorParams
        Delta, settle and acceptance settings (and the method's own).
    stiffness, gear_ratio : float
        c [N m] and n, assumed known (Sec. II-A).
    sample_time : float
        Ts [s].
    band : (float, float)
        The plausible omega0 [rad/s], :func:`flexarm_core.identify.acceptance.omega0_band` of the plant.
    size : int or None
        B members of a batch, or None for one run.
    """

    candidate_method: ClassVar[type[CandidateMethod]]

    def __init__(
        self,
        params: EstimatorParams,
        *,
        stiffness: float,
        gear_ratio: float,
        sample_time: float,
        band: tuple[float, float],
        size: int | None = None,
    ) -> None:
        self.params = params
        self.c_over_n = stiffness / gear_ratio
        self.n_over_c = gear_ratio / stiffness
        self.h = sample_time
        self.band = band
        self.size = size
        self.method = self.candidate_method(params, n_over_c=self.n_over_c, c_over_n=self.c_over_n,
                                            sample_time=sample_time, size=size)  # fmt: skip
        self._observes = getattr(self.method, "observes", True)  # False: its observe() is a no-op
        self._settle = judge.SettleRing(max(2, round(params.settle_window / sample_time)), size,
                                        tolerance=params.settle_tolerance)  # fmt: skip
        self._limits = judge.limits(params, band=band, sample_time=sample_time)  # fixed for the run
        # The link equation filtered by F, on every sample (also between identifications): the
        # acceptance's fit and the excitation come from it, and the residual monitor reads it.
        # The three blocks below keep their state in one buffer, which one compiled call per sample updates
        # (fit_kernel.observe: a call costs more than their arithmetic).
        from flexarm_core.identify import fit_kernel as fk

        batch = size is not None
        self._state = state = np.zeros((size or 1, fk.ESTIMATOR_FIELDS))
        self.link = LinkFilter(n_over_c=self.n_over_c, sample_time=sample_time, state=(state, 0, batch))
        self.fit = LinkFit(sample_time=sample_time)  # its sums over the identification window
        # the fit's spread from the measured noise (precision.py)
        self.noise = FitNoise(sample_time=sample_time, state=(state, fk.WINDOW, batch))
        # the link fit over the last residual_window, every sample: what the residual monitor judges, and
        # the acceptance's check that the latest data do not contradict a candidate (running_fit.py)
        self.recent = RunningFit(window=params.residual_window, sample_time=sample_time, n_over_c=self.n_over_c,
                                 noise_like=self.noise, state=(state, fk.RECENT, batch))  # fmt: skip
        self._constants = self.recent._c  # F's, n/c and the running fit's: all the sample's update reads
        self._observe = fk.observe_batch if batch else fk.observe_compiled
        # only the monitor (auto_reidentify) and the acceptance (acceptance) read the running fit; the precision
        # gate and its failure's words (the acceptance's) the window's noise; estimator.* is fixed for a run
        recent = fk.TAKE_RECENT if params.auto_reidentify or params.acceptance else 0
        self._modes = (
            recent | (fk.SKIP_WINDOW if params.acceptance else 0),
            recent | (fk.TAKE_WINDOW if params.acceptance else 0),
        )  # (not identifying, identifying)
        self._nan: Any = math.nan
        self._status: Any = STATUSES  # the status values of this lane type (floats: the enum; arrays: indices)
        self._verdict: Any = _one_verdict  # decide's code as a Verdict (one run) or the codes as they are
        if size is not None:
            self._nan, self._status, self._verdict = np.full(size, math.nan), range(len(STATUSES)), _codes
            self.fit.members(size)
        nan = self._nan
        # the state of every member, restarted below (Any: floats for one run, (B,) arrays for a batch)
        self.t_start: Any = 0.0 if size is None else np.zeros(size)
        self.omega0_in_use: Any = nan
        self.status: Any = self._status[0] if size is None else np.zeros(size, dtype=np.int8)
        self.running: Any = True if size is None else np.ones(size, dtype=bool)  # not_ready or ready
        self.estimate: Any = nan  # running omega0 estimate (NaN while not ready)
        self.frozen_value: Any = nan
        self.t_frozen: Any = nan
        self.settled_at: Any = nan  # [s since the restart]
        self.samples: Any = 0 if size is None else np.zeros(size, dtype=np.int64)  # samples since the restart
        self.verdict: Any = Verdict.CONTINUE if size is None else np.zeros(size, dtype=np.int8)
        self.numerator: Any = nan  # this sample's quotient (class docstring)
        self.denominator: Any = nan
        self._ended_value: Any = nan  # the candidate judged at the latest end (for its reason)
        self.restart(0.0)

    def restart(self, t: float, *, omega0_in_use: Any = math.nan, members: Any = True) -> None:
        """Start a new identification at time ``t`` [s] (of the ``members``, a (B,) mask); everything before
        is forgotten. ``omega0_in_use`` [rad/s] is the controller's, named in a failure's reason (NaN: none)."""
        self.t_start = reset(self.t_start, members, t)
        self.omega0_in_use = reset(self.omega0_in_use, members, omega0_in_use)
        self.status = reset(self.status, members, self._status[0])
        self.running = reset(self.running, members, True)
        for name in ("estimate", "frozen_value", "t_frozen", "settled_at"):
            setattr(self, name, reset(getattr(self, name), members, math.nan))
        self._settle.restart(members)
        self.samples = reset(self.samples, members, 0)
        self.fit.restart(members)
        if members is True:
            self.noise.reset()
        else:
            self.noise.reset_members(members)
        self.verdict = reset(self.verdict, members, self._verdict(Verdict.CONTINUE))
        self.failure: str | None = None  # why the last identification failed (one run; a member's: reason)
        self.method.restart(members)

    @property
    def accepted(self) -> Any:
        """Where the latest identification ended accepted (status frozen): a bool, or a (B,) mask."""
        return self.status == self._status[2]

    @property
    def excitation(self) -> float:
        """RMS [N m] over the window so far of the coupling torque low-passed by F(s), less the filter's memory."""
        return float(excitation_rms(max(self.fit.projected()[1], 0.0), self.samples, c_over_n=self.c_over_n))

    def update(self, t: float, theta_m: Any, gamma_coup: Any) -> Any:
        """Take the sample at time ``t`` (every sample, identifying or not); True (the members' mask) on the
        sample it ends."""
        running = self.running
        identifying = running if running.__class__ is bool else running.any()  # (no call on one run's bool)
        # the link filter, the running fit and the window's noise (or its torque history) take the sample
        if self.size is None:
            self._observe(self._state, self._constants, theta_m, gamma_coup, self._modes[identifying])
        else:
            state = self._state
            self._observe(state, self._constants, as_lane(theta_m, state), as_lane(gamma_coup, state),
                          self._modes[bool(identifying)])  # fmt: skip
        method = self.method
        if self._observes:
            method.observe(theta_m, gamma_coup)
        if not identifying:
            self.numerator = self.denominator = self._nan
            return running
        tau = t - self.t_start
        self.samples = self.samples + running  # members not identifying add to stale sums a restart zeroes
        link = self.link
        self.fit.add(link.accel, link.phi)
        omega0_sq, conditioned = method.candidate(tau, theta_m, gamma_coup)
        self.numerator, self.denominator = method.numerator, method.denominator
        return self._judge(tau, omega0_sq, conditioned, running)

    def _judge(self, tau: Any, omega0_sq: Any, conditioned: Any, running: Any) -> Any:
        """:mod:`flexarm_core.identify.judge`'s steps on this sample's candidates; True (a mask) where it ends."""
        p = self.params
        checks = p.acceptance  # false: the paper's quotient at Delta as it is (acceptance_off)
        value, good, may_accept, final = judge.screen(omega0_sq, conditioned, tau, self._limits, checks)
        good = running & good
        if good.__class__ is bool:  # one run, identifying: no mask
            self.estimate, self.status = (value, self._status[1]) if good else (math.nan, self._status[0])
        else:
            self.estimate = select(good, value, select(running, math.nan, self.estimate))
            self.status = select(good, self._status[1], select(running, self._status[0], self.status))
        bad = running ^ good  # identifying, not admitted
        steady = self._settle.push(value, good, bad, running)
        if not checks:
            steady = good
        fresh = steady & (self.settled_at != self.settled_at)  # steady, not settled before (NaN)
        if fresh if fresh.__class__ is bool else fresh.any():
            self.settled_at = select(fresh & self._excited(self.fit.projected()[1]), tau, self.settled_at)
        due = running & (final | (may_accept & steady))
        if not (due if due.__class__ is bool else due.any()):
            return due
        sum_ap, sum_pp = self.fit.projected()
        variance, w_sq = self._fit_spread(sum_ap, sum_pp)
        contradicted, doubted = self._contradicted(value) if checks else (False, False)
        code = self._verdict(judge.decide(
            params=p, final=final, may_accept=may_accept, good=good, steady=steady, value=value, sum_ap=sum_ap,
            sum_pp=sum_pp, variance=variance, w_sq=w_sq, excited=checks and self._excited(sum_pp),
            contradicted=contradicted, doubted=doubted,
        ))  # fmt: skip
        ended = due & (code != Verdict.CONTINUE)
        if any_of(ended):
            self._end(ended, self.t_start + tau, code, value)
        return ended

    def _fit_spread(self, ap: Any, pp: Any) -> tuple[Any, Any]:
        """:func:`~flexarm_core.identify.judge.fit_spread` of the window so far from its projected sums
        ``ap``, ``pp``."""
        return judge.fit_spread(self.noise, samples=self.samples, sum_ap=ap, sum_pp=pp, n_over_c=self.n_over_c)

    def _contradicted(self, value: Any) -> tuple[Any, Any]:
        """Whether the last residual_window's data contradict and doubt the candidate ``value`` [rad/s]
        (running_fit.contradicts)."""
        p = self.params
        judged = self.recent.quiet(p.residual_min_accel) ^ True
        if not any_of(judged):  # nothing to judge (and floats must not divide by 0)
            return judged, judged
        with np.errstate(divide="ignore", invalid="ignore"):  # members without motion: not judged
            return contradicts(self.recent, value, min_accel=p.residual_min_accel, threshold=p.residual_threshold,
                               significance=p.residual_significance, tolerance=p.fit_tolerance,
                               hold=p.hold_significance)  # fmt: skip

    def _excited(self, sum_pp: Any) -> Any:
        """The window's projected ``sum phi^2`` [rad^2] shows the excitation ``min_excitation`` asks for."""
        return excited(sum_pp, self.samples, c_over_n=self.c_over_n, threshold=self.params.min_excitation)

    def close(self, t: float, code: Verdict, members: Any = True) -> Any:
        """End an open identification (of the ``members``) at ``t`` [s] as failed for ``code`` (RUN_ENDED,
        RESTARTED); no-op where closed. Returns where it ended (a bool or a mask)."""
        open_ = self.running & members
        if any_of(open_):
            self._end(open_, t, self._verdict(code), self._nan)
        return open_

    def _end(self, ended: Any, t: Any, code: Any, value: Any) -> None:
        """The identification of the ``ended`` members ends at ``t`` [s] with ``code`` on the candidate ``value``."""
        accept = ended & (code == Verdict.ACCEPT)
        s = self._status
        self.t_frozen = select(ended, t, self.t_frozen)
        self.running = select(ended, False, self.running)
        self.verdict = select(ended, code, self.verdict)
        self.frozen_value = select(accept, value, self.frozen_value)
        self.estimate = select(accept, value, select(ended, math.nan, self.estimate))  # a failure shows no value
        self.status = select(accept, s[2], select(ended, s[3], self.status))
        self._ended_value = select(ended, value, self._ended_value)
        if self.size is None and not accept:
            self.failure = self.reason()

    def reason(self, member: int | None = None) -> str:
        """The reason of the failed identification that just ended (of ``member``, for a batch), in words."""
        p = self.params
        sums = self.fit.projected()
        spread = self._fit_spread(*sums)

        def one(x: Any) -> Any:
            return x if member is None else x[member].item()

        (ap, pp), (variance, w_sq) = (one(x) for x in sums), (one(x) for x in spread)
        value = one(self._ended_value)
        recent = self.recent if member is None else self.recent.member(member)
        return judge.failure_reason(
            Verdict(int(one(self.verdict))), params=p, value=value, band=self.band, sum_ap=ap, sum_pp=pp,
            samples=one(self.samples), c_over_n=self.c_over_n, variance=variance, w_sq=w_sq,
            in_use=one(self.omega0_in_use), recent=recent_words(recent, value, window=p.residual_window),
        )  # fmt: skip


STATUSES = tuple(EstimatorStatus)  # a batch's ``status`` is the index into this


def _one_verdict(code: Any) -> Verdict:
    return Verdict(int(code))


def _codes(code: Any) -> Any:
    return code


class AlgebraicCandidate:
    """The algebraic method's candidate omega0^2 of eqs (11)-(16): one run's (floats) or B members' ((B,) arrays).

    One definition for the single run (:class:`AlgebraicEstimator`) and the batch engine
    (:mod:`flexarm_core.batch.identify`). Ports, per sample of an open identification:
    :meth:`candidate` takes ``tau`` [s] since the restart, ``theta_m`` [rad] and ``gamma`` [N m]
    and returns (omega0^2 [rad^2/s^2], well conditioned): ``(c/n) n_f / d_f``, NaN where
    ``d_f`` is 0, well conditioned while ``|d_f|`` is at least ``estimator.conditioning`` times its
    running peak (away from the zero crossings where the quotient spikes, METHOD-NOTES).
    :attr:`numerator` [N m s^2] and :attr:`denominator` [N m s^4] are that quotient's parts.
    :meth:`restart` forgets the integrals and filters (of a (B,) mask of members); :meth:`observe`
    does nothing: the formula cancels all initial conditions, so nothing runs between identifications.
    """

    observes = False  # observe() does nothing: the estimator skips the call (a single run's per-sample cost)

    def __init__(
        self,
        params: EstimatorParams,
        *,
        n_over_c: float,
        c_over_n: float,
        sample_time: float,
        size: int | None = None,
    ) -> None:
        self._F = zoh_coefficients(params.filter_wn, params.filter_zeta, sample_time)
        self._conditioning = params.conditioning
        self.n_over_c, self.c_over_n = n_over_c, c_over_n
        zero: Any = 0.0 if size is None else np.zeros(size)
        self._fn, self._fd = LowPass2(self._F, y=zero), LowPass2(self._F, y=zero)
        self._tp = self._xp = self._gp = self._i1 = self._ixi = self._i2 = self._j1 = self._j2 = zero
        self._peak: Any = zero
        self._live: Any = zero  # 0 at the first sample since a restart (no integration step), then 1
        self.numerator: Any = math.nan + zero
        self.denominator: Any = math.nan + zero
        self.restart()

    def restart(self, members: Any = True) -> None:
        """Forget everything (of the ``members``, a (B,) mask): the next sample is the first of a window."""
        for name in ("_tp", "_xp", "_gp", "_i1", "_ixi", "_i2", "_j1", "_j2", "_peak", "_live"):
            setattr(self, name, reset(getattr(self, name), members, 0.0))
        for f in (self._fn, self._fd):
            f.y, f.dy = reset(f.y, members, 0.0), reset(f.dy, members, 0.0)

    def observe(self, theta_m: Any, gamma: Any) -> None:
        """Nothing runs between identifications (the formula cancels initial conditions)."""

    def candidate(self, tau: Any, theta_m: Any, gamma: Any) -> tuple[Any, Any]:
        """Take the sample at ``tau`` [s] since the restart; return (omega0^2 candidate, well conditioned)."""
        xi = theta_m - self.n_over_c * gamma
        tp, xp = self._tp, self._xp
        dt2 = 0.5 * (tau - tp) * self._live  # trapezoids; 0 at a window's first sample (the sums stay 0)
        ixi_prev, j1_prev = self._ixi, self._j1
        self._i1 = i1 = self._i1 + dt2 * (tp * xp + tau * xi)
        self._ixi = ixi = ixi_prev + dt2 * (xp + xi)
        self._i2 = i2 = self._i2 + dt2 * (ixi_prev + ixi)
        self._j1 = j1 = j1_prev + dt2 * (tp * tp * self._gp + tau * tau * gamma)
        self._j2 = d_e = self._j2 + dt2 * (j1_prev + j1)
        self._tp, self._xp, self._gp, self._live = tau, xi, gamma, 1.0
        n_e = tau * tau * xi - 4.0 * i1 + 2.0 * i2
        # Filter outputs at this sample, then advance the filters with this sample held.
        fn, fd = self._fn, self._fd
        n_f, d_f = fn.y, fd.y
        fn.advance(n_e)
        fd.advance(d_e)
        size = abs(d_f)
        self._peak = peak = fmax(self._peak, size)
        # the quotient's parts, in the order the candidate was always computed ((c/n) n_f, then / d_f)
        num = self.numerator = self.c_over_n * n_f
        self.denominator = d_f
        w2 = num / d_f if d_f.__class__ is float and d_f != 0.0 else quotient(num, d_f)  # no call on one run's
        return w2, (d_f != 0.0) & (size >= self._conditioning * peak)


class AlgebraicEstimator(Omega0Estimator):
    """Estimate omega0 [rad/s] from samples of theta_m [rad] and Gamma_coup [N m] by eqs (11)-(16).

    The candidate is :class:`AlgebraicCandidate`'s; the judging :class:`Omega0Estimator`'s.
    """

    candidate_method = AlgebraicCandidate
