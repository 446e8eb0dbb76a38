"""The residual monitor over a batch: :class:`flexarm_core.residual.ResidualMonitor` with (B,) state.

The sums, their constants and the rule (:func:`~flexarm_core.residual.too_little_motion`,
:func:`~flexarm_core.residual.mismatch_statistics`, :func:`~flexarm_core.residual.dwell_count`)
are the single run's own, called on arrays; only the per-member guards become masks.
"""

from __future__ import annotations

import numpy as np

from flexarm_core.params import EstimatorParams
from flexarm_core.residual import ResidualMonitor, dwell_count, mismatch_statistics, too_little_motion


class BatchResidualMonitor(ResidualMonitor):
    """``mismatch``, ``significance`` (B,) of the last judged sample; ``fired`` per :meth:`update` call."""

    def __init__(self, params: EstimatorParams, *, size: int, sample_time: float) -> None:
        super().__init__(params, sample_time=sample_time)
        z = np.zeros(size)
        self.s_aa, self.s_ap, self.s_pp = z.copy(), z.copy(), z.copy()
        self.mismatch, self.significance = z.copy(), z.copy()
        self.ratio = np.full(size, np.nan)  # ResidualMonitor.ratio per member
        self._count = np.zeros(size, dtype=np.int64)

    def rearm_members(self, mask: np.ndarray) -> None:
        """:meth:`ResidualMonitor.rearm` for the members in ``mask``."""
        self.mismatch[mask] = 0.0
        self.significance[mask] = 0.0
        self._count[mask] = 0

    def update_members(
        self, accel: np.ndarray, phi: np.ndarray, omega0: np.ndarray, *, judge: np.ndarray
    ) -> np.ndarray:
        """:meth:`ResidualMonitor.update` for every member (``judge`` (B,)); returns the mask of those that fire."""
        self.accumulate(accel, phi)
        self.ratio = np.full(judge.shape, np.nan)
        if not judge.any():
            return judge
        p = self.params
        idle = too_little_motion(self.s_ap, self.s_pp, min_accel_sq=self._min_accel_sq)
        quiet = judge & idle
        self._count[quiet] = 0
        self.mismatch[quiet] = 0.0
        self.significance[quiet] = 0.0
        on = np.flatnonzero(judge & ~idle)
        if not on.size:
            return np.zeros_like(judge)
        m, diff, se = mismatch_statistics(
            self.s_aa[on], self.s_ap[on], self.s_pp[on], omega0[on], n_eff=self._n_eff, sqrt=np.sqrt,
            maximum=np.maximum,
        )  # fmt: skip
        with np.errstate(divide="ignore"):
            z = np.where(se > 0.0, diff / np.where(se > 0.0, se, 1.0), np.inf)
        self.mismatch[on], self.significance[on] = m, z
        self.ratio[on] = m
        self._count[on] = dwell_count(
            self._count[on], m, z, threshold=p.residual_threshold, significance=p.residual_significance,
            where=np.where,
        )  # fmt: skip
        fired = np.zeros_like(judge)
        fired[on] = self._count[on] >= self._dwell
        return fired
