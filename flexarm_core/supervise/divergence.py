"""Loss-of-control detector: a sliding window over the measured tip error and the saturation flag.

Issue 9, finding 5: with ``plant.tip_mass = 0.001`` and the initial guess
9 rad/s the discrete loop is unstable (max |z| = 1.08) until the first
identification; the tip error reaches 1.7-2.2 rad and the amplifier saturates
for most of a second, and nothing said so. This block says so.

Inputs, one call per control period (:func:`step`):

- ``tip_error`` [rad]: ``theta_t - theta_t*`` with ``theta_t`` from the
  sensors by eq (30), never the simulator's truth, so the same test runs on
  hardware;
- ``saturated``: the amplifier clipped this sample.

Output: a :class:`LossOfControl` when control is lost (once per episode) and the
detector's ``lost`` state. Control is *lost* over the last ``window`` seconds
when either

1. ``tracking``: the RMS tip error exceeds ``max_tip_error``; or
2. ``saturation``: the amplifier saturated in at least
   ``max_saturated_fraction`` of the samples, the tip error grew over the
   window (RMS of the newer half above the older half) and is not small (RMS
   above ``max_tip_error / 10``). Saturation alone is not divergence: at rest
   the inner loop chatters at the limit on noise (tip mass 1 kg: 30 % of the
   samples saturated with a 1 mrad tip error), and a large move works its
   error off while saturated; saturation with a *growing* error is the
   signature of an unstable loop fighting the limit.

Control counts as regained (hysteresis, so one episode gives one event) when
a whole window has an RMS tip error below half the bound and trigger 2 does
not hold. The default bounds, with their evidence, are at the fields of
:class:`flexarm_core.config.params.DivergenceParams`.

The block is one definition for every path: :class:`DivergencePlan` (the bounds and the window,
fixed for a run), :class:`LossState` (what the detector remembers) and :func:`step` (the ring,
the triggers and the tenure of the omega0 in use), written over floats (one run: the ring a list,
the slot an int) and over (B,) arrays (the batch engine: the ring (n, B), one slot for all members
while every member takes every sample). :func:`respond` decides what the loop does on a loss and
:func:`loss_records` writes its records; the single run applies the decision to its controller,
the batch engine to its arrays.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np

from flexarm_core.config.params import DivergenceParams
from flexarm_core.lanes import select

#: trigger 2's error floor as a fraction of ``max_tip_error``: below it a growing error is noise or chatter
SATURATION_ERROR_FLOOR = 0.1
#: control is regained when the window RMS falls below this fraction of ``max_tip_error``
RECOVERY_FRACTION = 0.5
# A full window whose sum of e^2 is below this fraction of n max_tip_error^2 has an RMS below half the
# bound: trigger 1 cannot hold, whatever the rounding of the root (_judge's shortcut for one run)
_CALM = 0.25
# An omega0 counts as good after this many detector windows in use under control (1 s at the default
# 0.2 s): a loop made unstable by a retune is caught 0.3-0.35 s after it (issue 9 finding 5; the wrong-
# retune test in tests/core/test_divergence.py), so a bad omega0 never gets to count as good.
GOOD_TENURE_WINDOWS = 5


@dataclass(frozen=True)
class LossOfControl:
    """Why control was declared lost: ``trigger`` (tracking | saturation), the window's figures."""

    trigger: str
    tip_error_rms: float  # rad, over the window
    saturated_fraction: float  # of the window's samples
    window_s: float

    def reason(self, params: DivergenceParams) -> str:
        """A sentence for a user."""
        if self.trigger == "tracking":
            return (
                f"tip error (from the sensors) {self.tip_error_rms:.3g} rad RMS over the last {self.window_s:g} s,"
                f" above divergence.max_tip_error = {params.max_tip_error:g} rad"
            )
        return (
            f"amplifier saturated in {100 * self.saturated_fraction:.0f} % of the last {self.window_s:g} s"
            f" (divergence.max_saturated_fraction = {params.max_saturated_fraction:g}) while the tip error grew"
            f" to {self.tip_error_rms:.3g} rad RMS"
        )


@dataclass(frozen=True)
class DivergencePlan:
    """``params`` (may change mid-run, the window may not), the ring's ``n`` samples, ``window_s`` [s]."""

    params: DivergenceParams
    n: int
    half: int  # the newer half holds the last ``half`` samples
    window_s: float
    tenure_s: float  # s under control before the omega0 in use counts as good (GOOD_TENURE_WINDOWS windows)
    #: _CALM max_tip_error^2 [rad^2]: a full window's sum of e^2 below this times its samples is calm (_judge);
    #: derived from ``params``, so a mid-run change of them (dataclasses.replace) derives it anew
    calm_sq: float = field(init=False)

    def __post_init__(self) -> None:
        bound = self.params.max_tip_error
        object.__setattr__(self, "calm_sq", _CALM * bound * bound)  # frozen: set once, as the constructor would

    @classmethod
    def of(cls, params: DivergenceParams, *, sample_time: float) -> DivergencePlan:
        """The window holds ``max(2, round(window / Ts))`` samples of period ``sample_time`` Ts [s]."""
        n = max(2, round(params.window / sample_time))
        return cls(params, n, n // 2, n * sample_time, GOOD_TENURE_WINDOWS * (n * sample_time))


@dataclass(slots=True)
class LossState:
    """What the detector remembers: floats for one run, (B,) arrays for a batch.

    ``sq``/``sat`` the ring of e^2 [rad^2] and saturation flags (a list of n, or (n, B)); ``i`` the
    next slot and ``count`` the samples seen (saturating at n), ints while every member took every
    sample, else (B,) arrays with ``cols`` = arange(B); running sums over the window and its newer
    half; ``lost``, ``episodes``; ``tracking``, trigger 1 at the last judged sample; the omega0 in
    use ``omega0_now`` [rad/s] since ``calm_since`` [s] and ``good_omega0``, the last one under
    which control held for :data:`GOOD_TENURE_WINDOWS` windows.
    """

    sq: Any
    sat: Any
    good_omega0: Any
    omega0_now: Any
    i: Any = 0
    count: Any = 0
    since_resync: Any = 0
    sum_sq: Any = 0.0
    sum_sq_new: Any = 0.0
    n_sat: Any = 0
    lost: Any = False
    episodes: Any = 0
    tracking: Any = False
    calm_since: Any = 0.0
    cols: Any = field(default=None)

    @classmethod
    def new(cls, plan: DivergencePlan, omega0: Any) -> LossState:
        """An empty window for one run (``omega0`` a float) or for a batch (``omega0`` a (B,) array) [rad/s]."""
        n = plan.n
        if not isinstance(omega0, np.ndarray):
            return cls([0.0] * n, [False] * n, omega0, omega0)
        b = omega0.shape[0]
        zeros = np.zeros(b)
        return cls(np.zeros((n, b)), np.zeros((n, b), dtype=bool), omega0.copy(), omega0.copy(),
                   sum_sq=zeros, sum_sq_new=zeros.copy(), n_sat=np.zeros(b, dtype=np.int64),
                   lost=np.zeros(b, dtype=bool), episodes=np.zeros(b, dtype=np.int64),
                   tracking=np.zeros(b, dtype=bool), calm_since=zeros.copy())  # fmt: skip

    def rms(self) -> Any:
        """RMS tip error over the window [rad] (over the samples seen, before the window is full)."""
        sum_sq, count = self.sum_sq, self.count
        if sum_sq.__class__ is float:  # max(sum_sq, 0.0) / max(count, 1), without the builtin's call
            return math.sqrt((0.0 if sum_sq < 0.0 else sum_sq) / (1 if count < 1 else count))
        return np.sqrt(np.maximum(sum_sq, 0.0) / np.maximum(count, 1))

    def saturated_fraction(self) -> Any:
        count = self.count
        return self.n_sat / ((1 if count < 1 else count) if count.__class__ is int else np.maximum(count, 1))

    def verdict(self, plan: DivergencePlan, b: int | None = None) -> LossOfControl:
        """The :class:`LossOfControl` at this sample (of member ``b`` of a batch)."""
        rms, frac, tracking = self.rms(), self.saturated_fraction(), self.tracking
        if b is not None:
            rms, frac, tracking = float(rms[b]), float(frac[b]), bool(tracking[b])
        return LossOfControl("tracking" if tracking else "saturation", rms, frac, plan.window_s)


def step(
    plan: DivergencePlan, s: LossState, t: float, tip_error: Any, saturated: Any, omega0: Any, active: Any = True
) -> tuple[Any, Any]:
    """Take the sample at ``t`` [s]; returns (newly lost, recovered), bools or (B,) masks.

    Positional arguments allowed (the single run calls it every period: a keyword call costs more).

    ``tip_error`` [rad] and ``saturated`` of this sample, ``omega0`` [rad/s] in use (its tenure);
    ``active``: the members that take it (a non-finite tip error is a bad read, which the backend's
    watchdog reports, and is skipped). Written with operators that floats and arrays share (``x ^
    True`` is "not x"; a bool adds as 0 or 1) so that one run pays no numpy call.
    """
    newly, recovered = _judge(plan, s, tip_error, saturated, active)
    changed = active & (omega0 != s.omega0_now)
    if changed is not False:
        s.omega0_now = select(changed, omega0, s.omega0_now)
    restart = recovered | changed  # the omega0 in use starts its tenure now
    if restart is not False:
        s.calm_since = select(restart, t, s.calm_since)
    tenure = active & (t - s.calm_since >= plan.tenure_s) & ((newly | recovered | s.lost) ^ True)
    if tenure is True:  # one run, under control: no call
        s.good_omega0 = omega0
    elif tenure is not False:
        s.good_omega0 = select(tenure, omega0, s.good_omega0)
    return newly, recovered


def _judge(plan: DivergencePlan, s: LossState, tip_error: Any, saturated: Any, active: Any) -> tuple[Any, Any]:
    """The ring and the triggers of :func:`step`: (newly lost, regained)."""
    ok = active & (abs(tip_error) < math.inf)
    if ok.__class__ is not bool:
        if ok.all():
            ok = True
        elif s.cols is None:  # from now on each member has its own slot
            size = ok.shape[0]
            s.cols = np.arange(size)
            s.i, s.count, s.since_resync = (np.full(size, v, dtype=np.intp) for v in (s.i, s.count, s.since_resync))
    elif not ok:
        return False, False
    n, half, i, cols, count = plan.n, plan.half, s.i, s.cols, s.count
    sq = tip_error * tip_error
    ring_sq, ring_sat = s.sq, s.sat
    mid = (i - half) % n  # the sample leaving the newer half for the older one (0.0 while the ring fills)
    if cols is None:
        old_sq, old_sat, leaving = ring_sq[i], ring_sat[i], ring_sq[mid]
    else:
        old_sq, old_sat, leaving = ring_sq[i, cols], ring_sat[i, cols], ring_sq[mid, cols]
    sum_sq, sum_sq_new = s.sum_sq + (sq - old_sq), s.sum_sq_new + (sq - leaving)
    n_sat = s.n_sat + saturated - old_sat
    if ok is True:
        s.sum_sq, s.sum_sq_new, s.n_sat = sum_sq, sum_sq_new, n_sat
        if cols is None:
            ring_sq[i], ring_sat[i] = sq, saturated
        else:
            ring_sq[i, cols], ring_sat[i, cols] = sq, saturated
    else:
        s.sum_sq, s.sum_sq_new = np.where(ok, sum_sq, s.sum_sq), np.where(ok, sum_sq_new, s.sum_sq_new)
        s.n_sat = np.where(ok, n_sat, s.n_sat)
        ring_sq[i, cols], ring_sat[i, cols] = np.where(ok, sq, old_sq), np.where(ok, saturated, old_sat)
    count = count + (ok & (count < n))
    s.i, s.count = (i + ok) % n, count
    s.since_resync = since = s.since_resync + ok
    due = since >= n  # running sums drift by rounding; recompute once per window
    if due is not False:
        _resync(plan, s, due)
    p = plan.params
    if not p.enabled:
        return False, False
    full = ok & (count >= n)
    if not (full if full.__class__ is bool else full.any()):
        return False, False
    if s.lost is False and s.sum_sq < plan.calm_sq * count \
            and s.n_sat / count < p.max_saturated_fraction:  # fmt: skip
        # one run under control, its window far from both triggers: the RMS is below half the bound
        # (the margin dwarfs the rounding) and the saturated fraction below its bound, so neither fires
        s.tracking = False
        return False, False
    rms = s.rms()
    tracking, saturation = triggers(rms, s.saturated_fraction(), s.sum_sq, s.sum_sq_new, n, half, p)
    verdict = full & (tracking | saturation)
    lost = s.lost
    newly = verdict & (lost ^ True)
    regained = full & lost & (verdict ^ True) & (rms < RECOVERY_FRACTION * p.max_tip_error)
    if newly is not False or regained is not False:  # (one run under control: nothing changes)
        s.lost = (lost | newly) & (regained ^ True)
        s.episodes = s.episodes + newly
    s.tracking = tracking
    return newly, regained


class Response(IntEnum):
    """What the loop does on a loss of control (:func:`respond`)."""

    KEEP = 0  # the omega0 in use was identified from this run's data
    RETUNE = 1  # to the last omega0 under which control held
    FEEDBACK_OFF = 2  # outer tip feedback off (motor-angle control)
    STOP = 3  # 0 V for the rest of the run


def respond(
    params: DivergenceParams, *, hardware: bool, identified: bool, good: float, now: float
) -> tuple[Response, str]:
    """The response to a loss under ``divergence.response``, and what was done in words (omega0 [rad/s]).

    ``identified``: the omega0 in use ``now`` is the estimate of the last accepted identification;
    ``good``: the last omega0 under which control held. ``auto`` is stop on hardware, last_good in simulation.
    """
    response = params.response
    if response == "auto":
        response = "stop" if hardware else "last_good"
    if response == "stop":
        return Response.STOP, "stop: 0 V for the rest of the run"
    if response == "last_good" and identified:
        return Response.KEEP, kept_response(now)
    if response == "last_good" and good != now:
        text = f"last_good: retuned to omega0 = {good:.4g} rad/s, the last one under which control held"
        return Response.RETUNE, text
    # Outer tip feedback off: theta_m_r = theta_m* (23). The inner loop needs only A and B (known), and
    # the link driven by the motor angle is a passive oscillator, so this holds for any true omega0.
    # The next accepted identification restores the full outer loop.
    text = "conservative: outer tip feedback off (motor-angle control) until the next accepted identification"
    if response == "last_good":
        return Response.FEEDBACK_OFF, f"last_good: omega0 = {now:.4g} rad/s is already in use, so {text}"
    return Response.FEEDBACK_OFF, text


def loss_records(
    t: float, verdict: LossOfControl, params: DivergenceParams, text: str
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the episode for the summary's ``loss_of_control``, the ``loss_of_control`` event) of a loss at ``t`` [s]."""
    reason = verdict.reason(params)
    episode = {"t": t, "trigger": verdict.trigger, "reason": reason, "response": text, "recovered_t": None}
    event = {"t": t, "type": "loss_of_control", "trigger": verdict.trigger, "reason": reason, "response": text,
             "tip_error_rms": verdict.tip_error_rms, "saturated_fraction": verdict.saturated_fraction}  # fmt: skip
    return episode, event


def omega0_identified(identifications: list[Any], omega0: float) -> bool:
    """Whether ``omega0`` [rad/s] in use is the estimate of the last accepted of ``identifications``."""
    accepted = [i for i in identifications if i.accepted]
    return bool(accepted) and accepted[-1].omega0_estimate == omega0


def loss_summary(episodes: list[dict[str, Any]], *, lost_at_end: bool) -> dict[str, Any] | None:
    """The summary's ``loss_of_control``: the first episode, how many, and whether control was lost at the end."""
    return None if not episodes else {**episodes[0], "episodes": len(episodes), "lost_at_end": bool(lost_at_end)}


class DivergenceDetector:
    """One run's detector: the plan and state of the block on floats; O(1) per sample.

    ``params`` (``window`` is read once: the ring has a fixed length); ``sample_time`` Ts [s].
    """

    def __init__(self, params: DivergenceParams, *, sample_time: float, omega0: float = math.nan) -> None:
        self.plan = DivergencePlan.of(params, sample_time=sample_time)
        self.state = LossState.new(self.plan, omega0)
        self.n, self.window_s = self.plan.n, self.plan.window_s

    @property
    def params(self) -> DivergenceParams:
        return self.plan.params

    @params.setter
    def params(self, params: DivergenceParams) -> None:  # a mid-run change: the window stays
        self.plan = dataclasses.replace(self.plan, params=params)

    @property
    def lost(self) -> bool:
        return bool(self.state.lost)

    @property
    def episodes(self) -> int:
        return int(self.state.episodes)

    @property
    def rms(self) -> float:
        """RMS tip error over the window [rad] (over the samples seen, before the window is full)."""
        return float(self.state.rms())

    @property
    def saturated_fraction(self) -> float:
        return float(self.state.saturated_fraction())

    @property
    def full(self) -> bool:
        return bool(self.state.count >= self.n)

    def update(self, tip_error: float, *, saturated: bool) -> LossOfControl | None:
        """Take one sample; return a LossOfControl when control is newly lost, else None."""
        newly, _ = _judge(self.plan, self.state, tip_error, saturated, True)
        return self.state.verdict(self.plan) if newly else None


def triggers(
    rms: Any, saturated: Any, sum_sq: Any, sum_sq_new: Any, n: int, half: int, params: DivergenceParams
) -> tuple[Any, Any]:
    """(tracking, saturation): the module docstring's triggers 1 and 2 on a full window's figures.

    ``rms`` [rad], ``saturated`` (fraction), ``sum_sq`` and ``sum_sq_new`` [rad^2] over the window and
    its newer ``half`` of ``n`` samples. Floats or (B,) arrays; where both hold, tracking is the one reported.
    """
    p = params
    tracking = rms > p.max_tip_error
    grows = sum_sq_new / half > (sum_sq - sum_sq_new) / (n - half)
    saturation = (saturated >= p.max_saturated_fraction) & (rms > SATURATION_ERROR_FLOOR * p.max_tip_error) & grows
    return tracking, saturation


def kept_response(omega0: float) -> str:
    """The ``last_good`` response when the omega0 in use is the last accepted identification's estimate.

    That omega0 passed the supervisor's fit test on the run's own data, so the loss is not a wrong
    omega0: a heavy payload saturates the amplifier in a move even under the true omega0 (and the
    loop that knows it tracks through that). Going back to an omega0 with less evidence, or dropping
    the tip feedback, made such runs lose control again and again (bench_trust's 1 kg end).
    """
    return (f"last_good: omega0 = {omega0:.4g} rad/s in use was identified from this run's data, "
            "so the controller is kept")


def _resync(plan: DivergencePlan, s: LossState, due: Any) -> None:
    """Re-sum the window exactly (math.fsum) for the members ``due``: a bool (all) or a (B,) mask."""
    n, half = plan.n, plan.half
    if not isinstance(s.sum_sq, np.ndarray):  # one run: the ring is a list
        s.since_resync = 0
        s.sum_sq, s.sum_sq_new, s.n_sat = _exact_sums(s.sq, s.sat, s.i, s.count, n=n, half=half)
        return
    members = range(s.sum_sq.shape[0]) if not isinstance(due, np.ndarray) else np.flatnonzero(due).tolist()
    if isinstance(s.since_resync, np.ndarray):
        s.since_resync[due] = 0
    else:
        s.since_resync = 0
    for b in members:
        i, count = (s.i, s.count) if s.cols is None else (int(s.i[b]), int(s.count[b]))
        s.sum_sq[b], s.sum_sq_new[b], s.n_sat[b] = _exact_sums(s.sq[:, b].tolist(), s.sat[:, b].tolist(), i, count,
                                                               n=n, half=half)  # fmt: skip


def _exact_sums(sq: list[float], sat: list[bool], i: int, count: int, *, n: int, half: int) -> tuple[float, float, int]:
    """(sum e^2, sum e^2 over the newer half, saturated samples) of one member's ring, next slot ``i``."""
    newer = math.fsum(sq[(i - k - 1) % n] for k in range(min(half, count)))
    return math.fsum(sq), newer, sum(sat)
