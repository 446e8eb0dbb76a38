"""Loss-of-control detector: a sliding window over the measured tip error and the saturation flag.

Issue 9, finding 5: with ``plant.tip_mass = 0.001`` and the initial guess
9 rad/s the discrete loop is unstable (max |z| = 1.08) until the first
identification; the tip error reaches 1.7-2.2 rad and the amplifier saturates
for most of a second, and nothing said so. This block says so.

Inputs, one call per control period (:attr:`DivergenceDetector.step`):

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
fixed for a run) and the sample step compiled with numba (:mod:`flexarm_core.supervise.loss_kernel`: the ring,
the triggers and the tenure of the omega0 in use), whose state is a small float64 array per run;
the single run calls it through :class:`DivergenceDetector`, the batch engine over its members
(:mod:`flexarm_core.batch.divergence`). :func:`respond` decides what the loop does on a loss and
:func:`loss_records` writes its records; the single run applies the decision to its controller,
the batch engine to its arrays.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from enum import IntEnum
from types import ModuleType
from typing import Any

import numpy as np

from flexarm_core.config.params import DivergenceParams
from flexarm_core.events import LossOfControl as LossOfControlEvent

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
    #: the kernel's plan (:mod:`flexarm_core.supervise.loss_kernel`, float64 (PLAN_SIZE,)); derived from
    #: ``params``, so a
    #: mid-run change of them (dataclasses.replace) derives it anew
    values: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        p = self.params
        values = np.array([self.n, self.half, float(p.enabled), p.max_tip_error, p.max_saturated_fraction,
                           self.tenure_s])  # fmt: skip
        object.__setattr__(self, "values", values)  # frozen: set once, as the constructor would

    @classmethod
    def of(cls, params: DivergenceParams, *, sample_time: float) -> DivergencePlan:
        """The window holds ``max(2, round(window / Ts))`` samples of period ``sample_time`` Ts [s]."""
        n = max(2, round(params.window / sample_time))
        return cls(params, n, n // 2, n * sample_time, GOOD_TENURE_WINDOWS * (n * sample_time))

    def states(self, omega0: Any) -> np.ndarray:
        """An empty window for one run (``omega0`` a float: (L,)) or a batch (``omega0`` (B,): (B, L)) [rad/s]."""
        k = kernel()
        shape = (k.HEAD + 2 * self.n,) if np.ndim(omega0) == 0 else (len(omega0), k.HEAD + 2 * self.n)
        s = np.zeros(shape)
        s[..., k.OMEGA0_NOW] = s[..., k.GOOD] = omega0
        return s

    def verdict(self, state: np.ndarray) -> LossOfControl:
        """The :class:`LossOfControl` of a run's ``state`` at the sample control was lost."""
        k = kernel()
        trigger = "tracking" if state[k.TRACKING] else "saturation"
        return LossOfControl(trigger, float(state[k.RMS]), float(state[k.FRACTION]), self.window_s)


def kernel() -> ModuleType:
    """:mod:`flexarm_core.supervise.loss_kernel`, imported on first use: numba stays out of ``flexarm --help``."""
    from flexarm_core.supervise import loss_kernel

    return loss_kernel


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
) -> tuple[dict[str, Any], LossOfControlEvent]:
    """(the episode for the summary's ``loss_of_control``, the ``loss_of_control`` event) of a loss at ``t`` [s]."""
    reason = verdict.reason(params)
    episode = {"t": t, "trigger": verdict.trigger, "reason": reason, "response": text, "recovered_t": None}
    event = LossOfControlEvent(t, trigger=verdict.trigger, reason=reason, response=text,
                               tip_error_rms=verdict.tip_error_rms, saturated_fraction=verdict.saturated_fraction)
    return episode, event


def omega0_identified(identifications: list[Any], omega0: float) -> bool:
    """Whether ``omega0`` [rad/s] in use is the estimate of the last accepted of ``identifications``."""
    accepted = [i for i in identifications if i.accepted]
    return bool(accepted) and accepted[-1].omega0_estimate == omega0


def loss_summary(episodes: list[dict[str, Any]], *, lost_at_end: bool) -> dict[str, Any] | None:
    """The summary's ``loss_of_control``: the first episode, how many, and whether control was lost at the end."""
    return None if not episodes else {**episodes[0], "episodes": len(episodes), "lost_at_end": bool(lost_at_end)}


class DivergenceDetector:
    """One run's detector: the plan and state of the block; O(1) per sample.

    ``params`` (``window`` is read once: the ring has a fixed length); ``sample_time`` Ts [s].
    :attr:`step` is the compiled sample step (:func:`flexarm_core.supervise.loss_kernel.step`), called as
    ``step(det.plan.values, det.state, t, tip_error, saturated, omega0)`` -> NOTHING | LOST_NOW | REGAINED.
    """

    def __init__(self, params: DivergenceParams, *, sample_time: float, omega0: float = math.nan) -> None:
        self.plan = DivergencePlan.of(params, sample_time=sample_time)
        self.state = self.plan.states(omega0)
        self.n, self.window_s = self.plan.n, self.plan.window_s
        k = kernel()
        self.step = k.step_compiled
        self.lost_now = k.LOST_NOW
        self._k = k

    @property
    def params(self) -> DivergenceParams:
        return self.plan.params

    @params.setter
    def params(self, params: DivergenceParams) -> None:  # a mid-run change: the window stays
        self.plan = dataclasses.replace(self.plan, params=params)

    @property
    def lost(self) -> bool:
        return bool(self.state[self._k.LOST])

    @property
    def episodes(self) -> int:
        return int(self.state[self._k.EPISODES])

    @property
    def good_omega0(self) -> float:
        """The last omega0 [rad/s] under which control held for GOOD_TENURE_WINDOWS windows."""
        return float(self.state[self._k.GOOD])

    @property
    def rms(self) -> float:
        """RMS tip error over the window [rad] (over the samples seen, before the window is full)."""
        return float(self.state[self._k.RMS])

    @property
    def saturated_fraction(self) -> float:
        return float(self.state[self._k.FRACTION])

    @property
    def full(self) -> bool:
        return bool(self.state[self._k.COUNT] >= self.n)

    def update(self, tip_error: float, *, saturated: bool, t: float = 0.0) -> LossOfControl | None:
        """Take one sample at ``t`` [s]; return a LossOfControl when control is newly lost, else None."""
        code = self.step(self.plan.values, self.state, t, tip_error, saturated, self.state[self._k.OMEGA0_NOW])
        return self.plan.verdict(self.state) if code == self.lost_now else None


def kept_response(omega0: float) -> str:
    """The ``last_good`` response when the omega0 in use is the last accepted identification's estimate.

    That omega0 passed the supervisor's fit test on the run's own data, so the loss is not a wrong
    omega0: a heavy payload saturates the amplifier in a move even under the true omega0 (and the
    loop that knows it tracks through that). Going back to an omega0 with less evidence, or dropping
    the tip feedback, made such runs lose control again and again (bench_trust's 1 kg end).
    """
    return (f"last_good: omega0 = {omega0:.4g} rad/s in use was identified from this run's data, "
            "so the controller is kept")
