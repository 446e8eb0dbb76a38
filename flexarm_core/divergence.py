"""Loss-of-control detector: a sliding window over the measured tip error and the saturation flag.

Issue 9, finding 5: with ``plant.tip_mass = 0.001`` and the initial guess
9 rad/s the discrete loop is unstable (max |z| = 1.08) until the first
identification; the tip error reaches 1.7-2.2 rad and the amplifier saturates
for most of a second, and nothing said so. This block says so.

Inputs, one call per control period (:meth:`DivergenceDetector.update`):

- ``tip_error`` [rad]: ``theta_t - theta_t*`` with ``theta_t`` from the
  sensors by eq (30), never the simulator's truth, so the same test runs on
  hardware;
- ``saturated``: the amplifier clipped this sample.

Output: a :class:`Verdict` when control is lost (once per episode) and the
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
:class:`flexarm_core.params.DivergenceParams`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from flexarm_core.params import DivergenceParams

#: trigger 2's error floor as a fraction of ``max_tip_error``: below it a growing error is noise or chatter
SATURATION_ERROR_FLOOR = 0.1
#: control is regained when the window RMS falls below this fraction of ``max_tip_error``
RECOVERY_FRACTION = 0.5


@dataclass(frozen=True)
class Verdict:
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


class DivergenceDetector:
    """Sliding-window detector; O(1) per sample (running sums over a ring of ``n`` samples).

    Parameters
    ----------
    params : DivergenceParams
        Bounds and window (``window`` is read once: the ring has a fixed length).
    sample_time : float
        Control period Ts [s]; the window holds ``max(2, round(window / Ts))`` samples.
    """

    def __init__(self, params: DivergenceParams, *, sample_time: float) -> None:
        self.params = params
        self.sample_time = sample_time
        self.n = max(2, round(params.window / sample_time))
        self.window_s = self.n * sample_time
        self._half = self.n // 2  # the newer half holds the last ``_half`` samples
        self._sq = [0.0] * self.n  # e^2 ring
        self._sat = [False] * self.n
        self._i = 0  # next slot to write
        self._count = 0  # samples seen, saturating at n
        self._sum_sq = 0.0
        self._sum_sq_new = 0.0
        self._n_sat = 0
        self._since_resync = 0
        self.lost = False
        self.episodes = 0

    @property
    def full(self) -> bool:
        return self._count >= self.n

    def update(self, tip_error: float, *, saturated: bool) -> Verdict | None:
        """Take one sample; return a Verdict when control is newly lost, else None."""
        if not math.isfinite(tip_error):  # a bad read: the backend's watchdog reports it, not this block
            return None
        n, i = self.n, self._i
        sq = tip_error * tip_error
        old_sq, old_sat = self._sq[i], self._sat[i]
        mid = (i - self._half) % n  # the sample leaving the newer half for the older one
        self._sum_sq += sq - old_sq
        self._sum_sq_new += sq - (self._sq[mid] if self._count >= self._half else 0.0)
        self._n_sat += int(saturated) - int(old_sat)
        self._sq[i], self._sat[i] = sq, saturated
        self._i = (i + 1) % n
        self._count = min(self._count + 1, n)
        self._since_resync += 1
        if self._since_resync >= n:  # running sums drift by rounding; recompute once per window
            self._resync()
        if not self.params.enabled or not self.full:
            return None
        verdict = self._judge()
        if not self.lost and verdict is not None:
            self.lost = True
            self.episodes += 1
            return verdict
        if self.lost and verdict is None and self.rms < RECOVERY_FRACTION * self.params.max_tip_error:
            self.lost = False
        return None

    @property
    def rms(self) -> float:
        """RMS tip error over the window [rad] (over the samples seen, before the window is full)."""
        return math.sqrt(max(self._sum_sq, 0.0) / max(self._count, 1))

    @property
    def saturated_fraction(self) -> float:
        return self._n_sat / max(self._count, 1)

    def _judge(self) -> Verdict | None:
        rms, sat = self.rms, self.saturated_fraction
        tracking, saturation = triggers(rms, sat, self._sum_sq, self._sum_sq_new, n=self.n, half=self._half,
                                        params=self.params)  # fmt: skip
        if tracking:
            return Verdict("tracking", rms, sat, self.window_s)
        if saturation:
            return Verdict("saturation", rms, sat, self.window_s)
        return None

    def _resync(self) -> None:
        self._since_resync = 0
        n, i = self.n, self._i
        self._sum_sq = math.fsum(self._sq)
        self._sum_sq_new = math.fsum(self._sq[(i - k - 1) % n] for k in range(min(self._half, self._count)))
        self._n_sat = sum(self._sat)


def triggers(
    rms: Any, saturated: Any, sum_sq: Any, sum_sq_new: Any, *, n: int, half: int, params: DivergenceParams
) -> tuple[Any, Any]:
    """(tracking, saturation): the module docstring's triggers 1 and 2 on a full window's figures.

    ``rms`` [rad], ``saturated`` (fraction), ``sum_sq`` and ``sum_sq_new`` [rad^2] over the window and
    its newer ``half`` of ``n`` samples. Floats or (B,) arrays (the batch engine's); where both hold,
    tracking is the one reported.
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
