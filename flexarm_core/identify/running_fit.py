"""The link fit over the recent past, with its standard error: what the data of the last ~0.05 s say omega0 is.

Exponentially weighted sums (time constant ``estimator.residual_window``) of the link
equation's two sides (:class:`flexarm_core.identify.residual.LinkFilter`: ``a = omega0^2 phi``)
give the running fit ``w_fit^2 = S_ap / S_pp``. The estimator keeps one on every sample
(:attr:`flexarm_core.identify.estimator.Omega0Estimator.recent`, next to its link filter) and two rules read it:

- the residual monitor (:mod:`flexarm_core.identify.monitor`): the omega0 in use no longer fits;
- the acceptance (:func:`contradicts`): a candidate that the last window's data contradict (the
  arm changed during the identification window) is not accepted.

Its standard error is the larger of two estimates of the running fit's spread:

- the fit's unexplained residual, as if its samples were independent: it sees every
  error source (the encoder's rounding, what the model leaves out), but not that the
  errors are correlated over many samples;
- the strain gauge's noise through the link equation (:mod:`flexarm_core.identify.precision`,
  the model of the identification's precision gate, on these weights), with the noise
  measured from the data: it accounts for that correlation.

On stiff arms the gauge's noise enters the fit as ``omega0^2 phi``'s noise, low-passed by
F and correlated over ~0.1 s, twice the window: the first estimate alone came out 5x too
small at 72 rad/s (2x noise: the right omega0 looked more than 5 standard errors off in
30 % of the judged samples, and the monitor fired on it: the 'misfires' of
bench/RESULTS.md's Trust table). The second is within 5 % of a Monte Carlo (median) from
5.7 to 72 rad/s (tests/core/test_monitor_noise.py).

The per-sample update and the statistics are compiled (:mod:`flexarm_core.identify.fit_kernel`): one
definition for a single run (floats) and the batch engine's members ((B,) arrays, :meth:`RunningFit.members`).
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np

from flexarm_core.identify.precision import FitNoise
from flexarm_core.identify.residual import as_lane


class RunningFit:
    """The running sums ``S_aa``, ``S_ap``, ``S_pp`` (weights ``alpha (1 - alpha)^k``) and the gauge noise's.

    The state lives in a buffer (B, fields) that :mod:`flexarm_core.identify.fit_kernel`'s compiled code updates: its
    own, or ``state`` ``(buffer, offset, batch)`` shared with the estimator's other blocks (read as floats
    for one run, as (B,) arrays for a batch).
    """

    def __init__(
        self, *, window: float, sample_time: float, n_over_c: float, noise_like: FitNoise | None = None,
        state: tuple[np.ndarray, int, bool] | None = None,
    ) -> None:  # fmt: skip
        from flexarm_core.identify import fit_kernel as fk

        self._fk = fk
        self.alpha = 1.0 - math.exp(-sample_time / window)
        # Weights alpha (1 - alpha)^k: sum of squares alpha / (2 - alpha) of their sum, i.e. this many samples.
        self.n_eff = (2.0 - self.alpha) / self.alpha
        self.n_over_c = n_over_c
        s, o, batch = state or (np.zeros((1, fk.FIT_FIELDS)), 0, False)
        #: the gauge noise model's sums on the same weights (phi_k weighed (1 - alpha)^(K-k))
        # (``noise_like``: a FitNoise of this sample time whose filter tables it shares, :class:`FitNoise`)
        self.noise = FitNoise(sample_time=sample_time, decay=1.0 - self.alpha, like=noise_like,
                              state=(s, o + fk.NOISE, batch))  # fmt: skip
        c = self._c = self.noise._c.copy()  # F's, and this fit's own constants
        c[fk.N_OVER_C], c[fk.ALPHA], c[fk.DECAY], c[fk.N_EFF] = n_over_c, self.alpha, self.noise.decay, self.n_eff
        self._bind(s, o, batch)

    def _bind(self, s: np.ndarray, o: int, batch: bool) -> None:
        self._s, self._o, self._batch = s, o, batch
        self._get: Any = s.T.__getitem__ if batch else s.item
        self.noise._bind(s, o + self._fk.NOISE, batch)

    # (the fields fit_kernel.SAMPLES.. of the state: tests/core/test_fit_kernel.py checks them)
    samples = property(lambda self: self._get(self._o), doc="sum of (1 - alpha)^k over the samples taken")
    s_aa = property(lambda self: self._get(self._o + 1), doc="[rad^2/s^4]")
    s_ap = property(lambda self: self._get(self._o + 2), doc="[rad^2/s^2]")
    s_pp = property(lambda self: self._get(self._o + 3), doc="[rad^2]")

    def members(self, size: int) -> None:
        """Make the state (B,) arrays, for a batch of ``size`` members (before the first sample)."""
        s = np.repeat(self._s[:, self._o : self._o + self._fk.FIT_FIELDS], size, axis=0)
        self._bind(np.ascontiguousarray(s), 0, True)

    def member(self, b: int) -> RunningFit:
        """Member ``b``'s fit of a batch's, as floats (for its failure's words)."""
        one = copy.copy(self)
        one.noise = copy.copy(self.noise)
        one._bind(self._s[b : b + 1, self._o : self._o + self._fk.FIT_FIELDS].copy(), 0, False)
        return one

    def accumulate(self, accel: Any, phi: Any, gamma: Any) -> None:
        """Take one sample of :class:`~flexarm_core.identify.residual.LinkFilter`'s ``accel`` [rad/s^2], ``phi`` [rad]
        and the measured torque ``gamma`` [N m] (the estimator's own takes it in fit_kernel.observe)."""
        s = self._s
        self._fk.accumulate_batch(s, self._o, self._c, as_lane(accel, s), as_lane(phi, s), as_lane(gamma, s))

    def quiet(self, min_accel: float) -> Any:
        """No judgement possible: too little motion in the window (:func:`too_little_motion`)."""
        return too_little_motion(self.s_ap, self.s_pp, min_accel * min_accel)

    def statistics(self, omega0: Any) -> tuple[Any, Any, Any]:
        """``(m, |w_fit^2 - omega0^2|, se)`` of the fit against ``omega0`` [rad/s] (where not :meth:`quiet`): the
        relative mismatch ``w_fit^2 / omega0^2 - 1``, the difference [rad^2/s^2] and its standard error, the
        larger of the fit's unexplained part over ``n_eff`` independent samples and the gauge noise model's
        (the module docstring; fit_kernel._statistics). Floats for one run, (B,) arrays for a batch (members
        without motion give inf or NaN)."""
        s = self._s
        if not self._batch:
            return self._fk.statistics_compiled(s, self._o, self._c, omega0)
        out = np.empty((3, s.shape[0]))
        self._fk.statistics_batch(s, self._o, self._c, as_lane(omega0, s), out)
        return out[0], out[1], out[2]


# The rules in functions of floats or (B,) arrays (arithmetic, comparisons, ``&``/``|``), so that the single
# run and the batch engine run the same operations.


def too_little_motion(s_ap: Any, s_pp: Any, min_accel_sq: float) -> Any:
    """No judgement: the energy of the measured tip acceleration that phi explains, ``s_ap^2 / s_pp``
    [rad^2/s^4], is below ``min_accel_sq`` (what the tip really did, whatever the omega0 in use, whose
    own prediction can be tiny when it is far off)."""
    return (s_pp <= 0.0) | (s_ap * s_ap < min_accel_sq * s_pp)


def off(mismatch: Any, diff: Any, se: Any, *, threshold: float, significance: float) -> Any:
    """The fit is off ``omega0``: ``|mismatch| > threshold`` and ``diff`` at least ``significance`` ``se``
    (without a division, so floats and arrays round alike; ``se`` 0 with ``diff`` > 0 is off)."""
    return (abs(mismatch) > threshold) & (diff >= significance * se)


def contradicts(
    fit: RunningFit, omega0: Any, *, min_accel: float, threshold: float, significance: float, tolerance: float = 0.0,
    hold: float = 0.0,
) -> tuple[Any, Any]:  # fmt: skip
    """(contradicted, doubted): the recent data contradict ``omega0`` [rad/s], a candidate (there was motion to
    judge, and the running fit is :func:`off` it by the residual monitor's own ``threshold`` and
    ``significance``), and they doubt it (off it by the acceptance's ``tolerance``, ``estimator.fit_tolerance``,
    at ``hold`` standard errors, ``estimator.hold_significance``; False with either 0). Both False where
    ``omega0`` is NaN or not positive (no candidate: other rules refuse it). (B,) arrays (under
    ``np.errstate``: members without motion divide by 0), or floats where the fit is not
    :meth:`RunningFit.quiet` (the single run's
    :meth:`~flexarm_core.identify.estimator.Omega0Estimator._contradicted` asks that first).

    The fit sees a change of the arm ~0.15 s after it (F's memory and the window): 20-46 ms after a payload
    change the monitor's test missed it at 3.2-4.7 standard errors in bench_trust, so a candidate it only
    doubts is held (the window goes on) until the data tell; one accepted sooner after a change is the arm's
    before it, and only the monitor, after the acceptance, sees it.
    """
    m, diff, se = fit.statistics(omega0)
    judged = np.logical_not(fit.quiet(min_accel)) & (omega0 > 0.0)
    bad = judged & off(m, diff, se, threshold=threshold, significance=significance)
    if tolerance <= 0.0 or hold <= 0.0:
        return bad, judged & False
    return bad, judged & off(m, diff, se, threshold=tolerance, significance=hold)


def recent_words(fit: RunningFit, omega0: float, *, window: float) -> str:
    """What the last ``window`` [s] of data say against ``omega0`` [rad/s] (floats), for a failure's reason."""
    if fit.s_pp <= 0.0 or fit.s_ap <= 0.0 or not omega0 > 0.0:
        return f"the last {window:g} s of data do not fit it"
    m, diff, se = fit.statistics(omega0)
    z = diff / se if se > 0.0 else math.inf
    return (
        f"a fit of the link equation over the last {window:g} s gives {math.sqrt(fit.s_ap / fit.s_pp):.4g} rad/s"
        f" ({m:+.1%} in omega0^2, {z:.3g} standard errors)"
    )
