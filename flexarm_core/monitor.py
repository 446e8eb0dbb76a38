"""The residual monitor: says when the omega0 in use no longer fits the link equation (a payload change).

It judges the estimator's running fit of the last ``estimator.residual_window``
(:class:`flexarm_core.running_fit.RunningFit`, its standard error included) against the
omega0 in use, and fires when the fit stays off by more than
``estimator.residual_threshold`` and by more than ``estimator.residual_significance``
standard errors, for ``estimator.residual_time``.
"""

from __future__ import annotations

import math
from typing import Any

from flexarm_core.params import EstimatorParams
from flexarm_core.running_fit import RunningFit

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
    """

    def __init__(self, params: EstimatorParams, *, sample_time: float, fit: RunningFit) -> None:
        self.params = params
        self.fit = fit
        self._dwell = max(1, round(params.residual_time / sample_time))
        # Any: floats here, (B,) arrays in the batch engine's BatchResidualMonitor (the same arithmetic)
        self.ratio: Any = math.nan  # the latest sample's judged mismatch, NaN where none (class docstring)
        self.rearm()

    def rearm(self) -> None:
        """Forget the dwell so far (after an identification); the sums keep running."""
        self.mismatch: Any = 0.0  # w_fit^2 / omega0^2 - 1 at the last judged sample
        self.significance: Any = 0.0  # |w_fit^2 - omega0^2| in standard errors
        self._count: Any = 0

    def update(self, omega0: float, *, judge: bool) -> bool:
        """Judge this sample's running fit (already taken) against ``omega0`` [rad/s] where ``judge``;
        True when the mismatch has lasted the dwell."""
        self.ratio = math.nan
        if not judge:
            return False
        p, fit = self.params, self.fit
        if fit.quiet(p.residual_min_accel):
            self._count = 0
            self.mismatch = self.significance = 0.0
            return False
        self.mismatch, diff, se = fit.statistics(omega0, sqrt=math.sqrt, maximum=max)
        self.significance = diff / se if se > 0.0 else math.inf
        self.ratio = self.mismatch
        self._count = dwell_count(
            self._count, self.mismatch, self.significance, threshold=p.residual_threshold,
            significance=p.residual_significance, where=_pick,
        )  # fmt: skip
        return self._count >= self._dwell


def dwell_count(count: Any, mismatch: Any, z: Any, *, threshold: float, significance: float, where: Any) -> Any:
    """The dwell count after one judged sample: +1 while ``|mismatch| > threshold`` and ``z >= significance``
    standard errors, back to 0 once ``|mismatch|`` falls below :data:`RELEASE` ``threshold``, else held."""
    up = (abs(mismatch) > threshold) & (z >= significance)
    release = abs(mismatch) < RELEASE * threshold
    return where(up, count + 1, where(release, 0 * count, count))


def _pick(cond: bool, a: Any, b: Any) -> Any:
    return a if cond else b
