"""Loss of control over a batch: :class:`flexarm_core.divergence.DivergenceDetector` and ``RunSession._watch``.

The detector's ring, running sums (with the same exact re-summation once per window) and triggers
(:func:`flexarm_core.divergence.triggers`) per member; the responses of ``RunSession._respond`` on a
simulated arm (``auto`` = ``last_good``): a retune to the last omega0 under which control held, the
outer tip feedback off, or 0 V for the rest of the run. Events and the summary's
``loss_of_control`` are the single run's.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flexarm_core.controller import Identification
from flexarm_core.divergence import RECOVERY_FRACTION, Verdict, kept_response, triggers
from flexarm_core.params import DivergenceParams
from flexarm_core.session import GOOD_TENURE_WINDOWS


class BatchDivergence:
    """Per member (B,): ``lost``, ``stopped`` (0 V from the next write on), ``good_omega0`` [rad/s]."""

    def __init__(self, params: DivergenceParams, *, size: int, sample_time: float, omega0: np.ndarray) -> None:
        self.params = params
        self.n = n = max(2, round(params.window / sample_time))
        self.window_s = n * sample_time
        self._half = n // 2
        self._sq = np.zeros((n, size))  # ring slot x member: a slot is one contiguous row
        self._sat = np.zeros((n, size), dtype=bool)
        self._lockstep = True  # every member took every sample so far: one ring slot for all
        self._i = np.zeros(size, dtype=np.intp)
        self._count = np.zeros(size, dtype=np.intp)
        self._sum_sq, self._sum_sq_new = np.zeros(size), np.zeros(size)
        self._n_sat = np.zeros(size, dtype=np.int64)
        self._since_resync = np.zeros(size, dtype=np.intp)
        self._rows = np.arange(size)
        self.lost = np.zeros(size, dtype=bool)
        self.stopped = np.zeros(size, dtype=bool)
        self.good_omega0 = omega0.copy()
        self._omega0_now = omega0.copy()
        self._calm_since = np.zeros(size)
        self.episodes: list[list[dict[str, Any]]] = [[] for _ in range(size)]
        self._tracking = np.zeros(size, dtype=bool)  # trigger 1 held at the last judged sample

    def update(self, tip_error: np.ndarray, saturated: np.ndarray, watch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """DivergenceDetector.update for the ``watch`` members; returns (newly lost, regained) masks."""
        ok = watch & np.isfinite(tip_error)  # a bad read: the backend's watchdog reports it, not this block
        n, half = self.n, self._half
        self._lockstep = self._lockstep and bool(ok.all())
        if self._lockstep:  # the common case, without fancy indexing: the same operations per member
            i, count = int(self._i[0]), int(self._count[0])
            sq = tip_error * tip_error
            old_sq, old_sat = self._sq[i], self._sat[i]
            self._sum_sq += sq - old_sq
            self._sum_sq_new += sq - (self._sq[(i - half) % n] if count >= half else 0.0)
            self._n_sat += saturated.astype(np.int64) - old_sat
            self._sq[i], self._sat[i] = sq, saturated
            self._i.fill((i + 1) % n)
            self._count.fill(min(count + 1, n))
            self._since_resync += 1
            due = self._since_resync >= n if self._since_resync[0] >= n else ()
        else:
            rows, i_b = self._rows[ok], self._i[ok]
            sq = tip_error[ok] * tip_error[ok]
            count_b = self._count[ok]
            old_sq, old_sat = self._sq[i_b, rows], self._sat[i_b, rows]
            mid = (i_b - half) % n
            self._sum_sq[ok] += sq - old_sq
            self._sum_sq_new[ok] += sq - np.where(count_b >= half, self._sq[mid, rows], 0.0)
            sat = saturated[ok]
            self._n_sat[ok] += sat.astype(np.int64) - old_sat
            self._sq[i_b, rows], self._sat[i_b, rows] = sq, sat
            self._i[ok] = (i_b + 1) % n
            self._count[ok] = np.minimum(count_b + 1, n)
            self._since_resync[ok] += 1
            due = ok & (self._since_resync >= n)
        for b in np.flatnonzero(due).tolist():
            self._resync(b)
        none = np.zeros_like(watch)
        if not self.params.enabled:
            return none, none
        full = ok & (self._count >= n)
        if not full.any():
            return none, none
        rms, frac = self.rms, self.saturated_fraction
        tracking, saturation = triggers(rms, frac, self._sum_sq, self._sum_sq_new, n=n, half=self._half,
                                        params=self.params)  # fmt: skip
        verdict = full & (tracking | saturation)
        newly = verdict & ~self.lost
        regained = full & self.lost & ~verdict & (rms < RECOVERY_FRACTION * self.params.max_tip_error)
        self.lost = (self.lost | newly) & ~regained
        self._tracking = tracking
        return newly, regained

    @property
    def rms(self) -> np.ndarray:
        return np.sqrt(np.maximum(self._sum_sq, 0.0) / np.maximum(self._count, 1))

    @property
    def saturated_fraction(self) -> np.ndarray:
        return self._n_sat / np.maximum(self._count, 1)

    def verdict(self, b: int) -> Verdict:
        """The :class:`~flexarm_core.divergence.Verdict` of member ``b`` newly lost at this sample."""
        trigger = "tracking" if self._tracking[b] else "saturation"
        return Verdict(trigger, float(self.rms[b]), float(self.saturated_fraction[b]), self.window_s)

    def _resync(self, b: int) -> None:
        self._since_resync[b] = 0
        n, i, ring = self.n, int(self._i[b]), self._sq[:, b].tolist()
        self._sum_sq[b] = math.fsum(ring)
        self._sum_sq_new[b] = math.fsum(ring[(i - k - 1) % n] for k in range(min(self._half, int(self._count[b]))))
        self._n_sat[b] = int(self._sat[:, b].sum())

    def summary(self, b: int) -> dict[str, Any] | None:
        """``RunSession._loss_summary`` of member ``b``."""
        ev = self.episodes[b]
        return None if not ev else {**ev[0], "episodes": len(ev), "lost_at_end": bool(self.lost[b])}

    def watch(
        self, t: float, tip_error: np.ndarray, saturated: np.ndarray, omega0: np.ndarray,
        events: list[list[dict[str, Any]]], identifications: list[list[Identification]],
    ) -> tuple[list[int], list[int]]:  # fmt: skip
        """``RunSession._watch`` at sample ``t`` [s] for the members not stopped.

        Sets ``omega0[b]`` for a ``last_good`` retune and ``stopped`` for a stop, appends the events;
        returns (members to retune to their new ``omega0``, members whose outer feedback goes off).
        """
        watch = ~self.stopped
        was_lost = self.lost.copy()
        newly, regained = self.update(tip_error, saturated, watch)
        changed = watch & (omega0 != self._omega0_now)
        self._omega0_now[changed] = omega0[changed]
        self._calm_since[changed] = t
        recovered = regained & was_lost & ~newly
        self._calm_since[recovered] = t
        for b in np.flatnonzero(recovered).tolist():
            self.episodes[b][-1]["recovered_t"] = t
            events[b].append({"t": t, "type": "control_recovered"})
        calm = t - self._calm_since >= GOOD_TENURE_WINDOWS * self.window_s
        tenure = watch & ~newly & ~recovered & ~self.lost & calm
        self.good_omega0[tenure] = omega0[tenure]
        retune: list[int] = []
        off: list[int] = []
        for b in np.flatnonzero(newly).tolist():
            text = self._respond(b, t, omega0, events, retune, off, identifications)
            v = self.verdict(b)
            reason = v.reason(self.params)
            self.episodes[b].append({"t": t, "trigger": v.trigger, "reason": reason, "response": text,
                                     "recovered_t": None})  # fmt: skip
            events[b].append({
                "t": t, "type": "loss_of_control", "trigger": v.trigger, "reason": reason, "response": text,
                "tip_error_rms": v.tip_error_rms, "saturated_fraction": v.saturated_fraction,
            })  # fmt: skip
        return retune, off

    def _respond(
        self, b: int, t: float, omega0: np.ndarray, events: list[list[dict[str, Any]]], retune: list[int],
        off: list[int], identifications: list[list[Identification]],
    ) -> str:  # fmt: skip
        """RunSession._respond on a simulated arm, for member ``b``."""
        response = self.params.response
        if response == "auto":
            response = "last_good"  # a simulated arm (RunSession: "stop" on hardware)
        if response == "stop":
            self.stopped[b] = True
            return "stop: 0 V for the rest of the run"
        good, now = float(self.good_omega0[b]), float(omega0[b])
        accepted = [i for i in identifications[b] if i.accepted]
        if response == "last_good" and accepted and accepted[-1].omega0_estimate == now:
            return kept_response(now)  # RunSession._omega0_identified
        if response == "last_good" and good != now:
            omega0[b] = good  # AdaptiveController.set_omega0
            events[b].append({"t": t, "type": "omega0_update", "omega0": good, "reason": "loss_of_control"})
            retune.append(b)
            return f"last_good: retuned to omega0 = {good:.4g} rad/s, the last one under which control held"
        off.append(b)
        text = "conservative: outer tip feedback off (motor-angle control) until the next accepted identification"
        if response == "last_good":
            return f"last_good: omega0 = {now:.4g} rad/s is already in use, so {text}"
        return text
