"""The residual monitor over a batch: :class:`flexarm_core.monitor.ResidualMonitor` with (B,) state.

It judges the batch judge's running fit (:class:`flexarm_core.running_fit.RunningFit` with (B,)
arrays) by the single run's own rule (:meth:`~flexarm_core.running_fit.RunningFit.statistics`,
:func:`~flexarm_core.monitor.dwell_count`), called on arrays; only the per-member guards become masks.
"""

from __future__ import annotations

import numpy as np

from flexarm_core.monitor import ResidualMonitor, dwell_count
from flexarm_core.params import EstimatorParams
from flexarm_core.running_fit import RunningFit


class BatchResidualMonitor(ResidualMonitor):
    """``mismatch``, ``significance`` (B,) of the last judged sample; ``fired`` per :meth:`update` call."""

    def __init__(self, params: EstimatorParams, *, size: int, sample_time: float, fit: RunningFit) -> None:
        super().__init__(params, sample_time=sample_time, fit=fit)
        z = np.zeros(size)
        self.mismatch, self.significance = z.copy(), z.copy()
        self.ratio = np.full(size, np.nan)  # ResidualMonitor.ratio per member
        self._count = np.zeros(size, dtype=np.int64)

    def rearm_members(self, mask: np.ndarray) -> None:
        """:meth:`ResidualMonitor.rearm` for the members in ``mask``."""
        self.mismatch[mask] = 0.0
        self.significance[mask] = 0.0
        self._count[mask] = 0

    def update_members(self, omega0: np.ndarray, *, judge: np.ndarray) -> np.ndarray:
        """:meth:`ResidualMonitor.update` for every member (``judge`` (B,)); returns the mask of those that fire."""
        self.ratio = np.full(judge.shape, np.nan)
        if not judge.any():
            return judge
        p, fit = self.params, self.fit
        idle = fit.quiet(p.residual_min_accel)
        quiet = judge & idle
        self._count[quiet] = 0
        self.mismatch[quiet] = 0.0
        self.significance[quiet] = 0.0
        on = np.flatnonzero(judge & ~idle)
        if not on.size:
            return np.zeros_like(judge)
        with np.errstate(divide="ignore", invalid="ignore"):  # members without motion (s_pp 0) are not used
            m_all, diff_all, se_all = fit.statistics(omega0, sqrt=np.sqrt, maximum=np.maximum)
        m, diff, se = m_all[on], diff_all[on], se_all[on]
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
