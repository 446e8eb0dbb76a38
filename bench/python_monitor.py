"""The residual monitor in Python floats and arrays: ``flexarm_core.identify.monitor`` as it was before its rule was
compiled (flexarm_core/identify/monitor_kernel.py), kept as the named alternative of bench/bench_supervision_kernels.py
and as an independent reference of the compiled rule's bits (tests/core/test_monitor_kernel.py).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flexarm_core.config.params import EstimatorParams
from flexarm_core.identify.monitor import RELEASE
from flexarm_core.identify.running_fit import RunningFit, too_little_motion
from flexarm_core.lanes import any_of, select


class PythonResidualMonitor:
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

    The state is floats for one run and (B,) arrays for a batch (``size``): the same rule, written
    once over both (:mod:`flexarm_core.lanes`), judges one run or every member of a batch.
    """

    def __init__(
        self, params: EstimatorParams, *, sample_time: float, fit: RunningFit, size: int | None = None
    ) -> None:
        self.params = params
        self.fit = fit
        self._dwell = max(1, round(params.residual_time / sample_time))
        self._nan: Any = math.nan if size is None else np.full(size, math.nan)
        self.ratio: Any = self._nan  # the latest sample's judged mismatch, NaN where none (class docstring)
        self.mismatch: Any = 0.0 if size is None else np.zeros(size)  # w_fit^2 / omega0^2 - 1, last judged
        self.significance: Any = 0.0 if size is None else np.zeros(size)  # |w_fit^2 - omega0^2| in std errors
        self._count: Any = 0 if size is None else np.zeros(size, dtype=np.int64)

    def rearm(self, members: Any = True) -> None:
        """Forget the dwell so far (after an identification) of ``members`` (all, or a (B,) mask); the sums keep
        running."""
        if members is True:  # all: what select(True, ...) gives, without its calls
            self.mismatch = self.significance = 0.0
            self._count = 0
            return
        self.mismatch = select(members, 0.0, self.mismatch)
        self.significance = select(members, 0.0, self.significance)
        self._count = select(members, 0, self._count)

    def update(self, omega0: Any, judge: Any) -> Any:
        """Judge this sample's running fit (already taken) against ``omega0`` [rad/s] where ``judge`` (a bool, or
        a (B,) mask); True (per member) when the mismatch has lasted the dwell. Positional arguments allowed
        (every period of a run calls it: a keyword call costs 2-3x a positional one)."""
        self.ratio = self._nan
        if judge is False or (judge is not True and not any_of(judge)):  # (one run: no call)
            return judge
        p, fit = self.params, self.fit
        accel = p.residual_min_accel
        idle = too_little_motion(fit.s_ap, fit.s_pp, accel * accel)  # fit.quiet(accel), a call fewer
        quiet, on = judge & idle, judge & (idle ^ True)
        if quiet is not False:
            self.rearm(quiet)
        if on is False or (on is not True and not any_of(on)):
            return on
        if on.__class__ is bool:
            m, diff, se = fit.statistics(omega0)
        else:
            with np.errstate(divide="ignore", invalid="ignore"):  # members without motion (s_pp 0) are not used
                m, diff, se = fit.statistics(omega0)
        positive = se > 0.0
        z = diff / se if positive is True else select(positive, diff / select(positive, se, 1.0), math.inf)
        # one run: the float branch of select without its type test (a judged sample of a run calls it twice)
        count = dwell_count(self._count, m, z, p.residual_threshold, p.residual_significance,
                            _pick if on is True and z.__class__ is float else select)  # fmt: skip
        if on is True:  # every member judged (one run: no call)
            self.mismatch, self.significance, self.ratio, self._count = m, z, m, count
        else:
            self.mismatch, self.significance = select(on, m, self.mismatch), select(on, z, self.significance)
            self.ratio, self._count = select(on, m, self._nan), select(on, count, self._count)
        return on & (self._count >= self._dwell)


def _pick(cond: bool, a: Any, b: Any) -> Any:
    """:func:`flexarm_core.lanes.select` on a bool ``cond``: ``a`` if it holds, else ``b``."""
    return a if cond else b


def dwell_count(count: Any, mismatch: Any, z: Any, threshold: float, significance: float, where: Any) -> Any:
    """The dwell count after one judged sample: +1 while ``|mismatch| > threshold`` and ``z >= significance``
    standard errors, back to 0 once ``|mismatch|`` falls below :data:`RELEASE` ``threshold``, else held
    (positional: every judged sample calls it)."""
    size = abs(mismatch)
    up = (size > threshold) & (z >= significance)
    release = size < RELEASE * threshold
    return where(up, count + 1, where(release, 0 * count, count))
