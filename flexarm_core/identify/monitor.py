"""The residual monitor: says when the omega0 in use no longer fits the link equation (a payload change).

It judges the estimator's running fit of the last ``estimator.residual_window``
(:class:`flexarm_core.identify.running_fit.RunningFit`, its standard error included) against the
omega0 in use, and fires when the fit stays off by more than
``estimator.residual_threshold`` and by more than ``estimator.residual_significance``
standard errors, for ``estimator.residual_time``.
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import numpy as np

from flexarm_core.config.params import EstimatorParams
from flexarm_core.events import ResidualMismatch
from flexarm_core.identify.running_fit import RunningFit, too_little_motion

# Hysteresis: the dwell count restarts only when the mismatch falls below this fraction of
# estimator.residual_threshold; between the two it holds (noise around the threshold neither
# fires nor wipes a real mismatch's count).
RELEASE = 0.5


class ResidualMonitor:
    """Says when the omega0 in use no longer fits the link equation (a payload change).

    A mismatch ``m = w_fit^2 / omega0^2 - 1`` of ``fit`` (the estimator's running fit, which takes
    every sample whether the monitor judges or not, so it stays valid across an update) counts when
    the window carried energy (the RMS of the measured tip acceleration that ``phi`` explains,
    ``sqrt(S_ap^2 / S_pp)``, at least ``residual_min_accel``), ``|m|`` exceeds
    ``residual_threshold`` and the difference is at least ``residual_significance`` standard
    errors; it fires once that held for ``residual_time`` (the dwell), with :data:`RELEASE`
    hysteresis.

    ``ratio`` [1] is the mismatch ``m`` of the latest sample where the monitor judged (with
    energy in the window), NaN where it did not (identifying, too little motion): what the
    dwell counts, for the plots and the record.

    The rule is compiled (:mod:`flexarm_core.identify.monitor_kernel`), its state a float64 array per run
    (:attr:`state`; (B, 3) for a batch of ``size``): the same code judges one run or every member of a
    batch, on the running fit's statistics (:mod:`flexarm_core.identify.running_fit`).
    """

    def __init__(
        self, params: EstimatorParams, *, sample_time: float, fit: RunningFit, size: int | None = None
    ) -> None:
        k = kernel()
        self.params = params
        self.fit = fit
        self._min_accel_sq = params.residual_min_accel * params.residual_min_accel
        dwell = max(1, round(params.residual_time / sample_time))
        self._plan = np.array([params.residual_threshold, params.residual_significance, float(dwell), RELEASE])
        self._batch = size is not None
        self.state = np.zeros(k.STATE_SIZE if size is None else (size, k.STATE_SIZE))
        # one run: the state is rearmed (all zero), so the kernel's rearm on a quiet sample would change
        # nothing: its call (0.35-0.45 us, half the samples of a default run are quiet) is skipped
        self._rearmed = True
        self._judge = k.judge_compiled
        self._judge_batch = k.judge_batch
        self._k = k
        # the latest sample's judged mismatch, NaN where none (class docstring)
        self.ratio: Any = math.nan if size is None else np.full(size, math.nan)
        if size is not None:
            self._fired = np.zeros(size, dtype=bool)
            self._zeros = np.zeros(size)

    @property
    def mismatch(self) -> Any:
        """``w_fit^2 / omega0^2 - 1`` at the last judged sample (0 after a rearm) [1]; (B,) for a batch."""
        return self.state[..., self._k.MISMATCH] if self._batch else float(self.state[self._k.MISMATCH])

    @property
    def significance(self) -> Any:
        """``|w_fit^2 - omega0^2|`` in standard errors at the last judged sample (0 after a rearm); (B,)."""
        return self.state[..., self._k.Z] if self._batch else float(self.state[self._k.Z])

    def rearm(self, members: Any = True) -> None:
        """Forget the dwell so far (after an identification) of ``members`` (all, or a (B,) mask); the sums keep
        running."""
        self.state[members] = 0.0
        self._rearmed = True  # (read by one run only)

    def update(self, omega0: Any, judge: Any) -> Any:
        """Judge this sample's running fit (already taken) against ``omega0`` [rad/s] where ``judge`` (a bool, or
        a (B,) mask); True (per member) when the mismatch has lasted the dwell. Positional arguments allowed
        (every period of a run calls it: a keyword call costs 2-3x a positional one)."""
        if self._batch:
            return self._update_batch(omega0, judge)
        if not judge:
            self.ratio = math.nan
            return False
        fit = self.fit
        if too_little_motion(fit.s_ap, fit.s_pp, self._min_accel_sq):  # fit.quiet(accel), a call fewer
            self.ratio = math.nan
            if not self._rearmed:
                self._rearmed = True
                self._judge(self._plan, self.state, True, 0.0, 0.0, 0.0)
            return False
        m, diff, se = fit.statistics(omega0)
        self.ratio = m
        self._rearmed = False
        return self._judge(self._plan, self.state, False, m, diff, se)

    def _update_batch(self, omega0: np.ndarray, judge: np.ndarray) -> np.ndarray:
        fired, ratio = self._fired, self.ratio
        if not judge.any():
            ratio.fill(math.nan)
            fired.fill(False)
            return fired
        fit = self.fit
        quiet = too_little_motion(fit.s_ap, fit.s_pp, self._min_accel_sq)
        m = diff = se = self._zeros
        if (judge & ~quiet).any():
            with np.errstate(divide="ignore", invalid="ignore"):  # members without motion (s_pp 0) are not used
                m, diff, se = fit.statistics(omega0)
        self._judge_batch(self._plan, self.state, judge, quiet, m, diff, se, ratio, fired)
        return fired


def kernel() -> ModuleType:
    """:mod:`flexarm_core.identify.monitor_kernel`, imported on first use: numba stays out of ``flexarm --help``."""
    from flexarm_core.identify import monitor_kernel

    return monitor_kernel


def mismatch_event(t: float, mismatch: float, significance: float) -> ResidualMismatch:
    """The ``residual_mismatch`` event of the monitor firing at ``t`` [s]."""
    return ResidualMismatch(t, ratio=mismatch, significance=significance)
