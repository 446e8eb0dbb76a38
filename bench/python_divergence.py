"""The loss-of-control detector's sample step in Python floats and arrays: ``flexarm_core.supervise.divergence`` as it
was before the step was compiled (flexarm_core/supervise/loss_kernel.py), kept as the named alternative of
bench/bench_supervision_kernels.py and as an independent reference of the compiled step's bits
(tests/core/test_loss_kernel.py). Written once over ``float | ndarray`` (one run: the ring a list).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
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

    def verdict(self, plan: DivergencePlan, b: int | None = None) -> tuple[bool, float, float]:
        """(tracking, RMS [rad], saturated fraction) at this sample (of member ``b`` of a batch)."""
        rms, frac, tracking = self.rms(), self.saturated_fraction(), self.tracking
        if b is not None:
            rms, frac, tracking = float(rms[b]), float(frac[b]), bool(tracking[b])
        return bool(tracking), float(rms), float(frac)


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
