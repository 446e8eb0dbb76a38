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

Floats for a single run, (B,) arrays for the batch engine (:meth:`RunningFit.members`):
the same operations.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np

from flexarm_core.identify.precision import FitNoise, fit_variance


class RunningFit:
    """The running sums ``S_aa``, ``S_ap``, ``S_pp`` (weights ``alpha (1 - alpha)^k``) and the gauge noise's."""

    def __init__(
        self, *, window: float, sample_time: float, n_over_c: float, noise_like: FitNoise | None = None
    ) -> None:
        self.alpha = 1.0 - math.exp(-sample_time / window)
        # Weights alpha (1 - alpha)^k: sum of squares alpha / (2 - alpha) of their sum, i.e. this many samples.
        self.n_eff = (2.0 - self.alpha) / self.alpha
        self.n_over_c = n_over_c
        #: the gauge noise model's sums on the same weights (phi_k weighed (1 - alpha)^(K-k))
        # (``noise_like``: a FitNoise of this sample time whose filter tables it shares, :class:`FitNoise`)
        self.noise = FitNoise(sample_time=sample_time, decay=1.0 - self.alpha, like=noise_like)
        # Any: floats for a single run, (B,) arrays for a batch
        self.samples: Any = 0.0  # sum of (1 - alpha)^k over the samples taken: the noise's sample count
        self.s_aa: Any = 0.0
        self.s_ap: Any = 0.0
        self.s_pp: Any = 0.0

    def members(self, size: int) -> None:
        """Make the state (B,) arrays of zeros, for a batch of ``size`` members (before the first sample)."""
        z = np.zeros(size)
        self.samples, self.s_aa, self.s_ap, self.s_pp = z.copy(), z.copy(), z.copy(), z.copy()
        n = self.noise
        n.s_dd, n.s_d0, n.s_00, n.s_g2 = z.copy(), z.copy(), z.copy(), z.copy()
        n._y, n._dy, n._phi_prev = z.copy(), z.copy(), z.copy()

    def member(self, b: int) -> RunningFit:
        """Member ``b``'s fit of a batch's, as floats (for its failure's words)."""
        one = copy.copy(self)
        sums = (self.samples, self.s_aa, self.s_ap, self.s_pp)
        one.samples, one.s_aa, one.s_ap, one.s_pp = (float(x[b]) for x in sums)
        one.noise = n = copy.copy(self.noise)
        for name in ("s_dd", "s_d0", "s_00", "s_g2", "_y", "_dy", "_phi_prev", "_g1", "_g2"):
            value = getattr(self.noise, name)
            setattr(n, name, float(value[b]) if isinstance(value, np.ndarray) else value)
        return one

    def accumulate(self, accel: Any, phi: Any, gamma: Any) -> None:
        """Take one sample of :class:`~flexarm_core.identify.residual.LinkFilter`'s ``accel`` [rad/s^2], ``phi`` [rad]
        and the measured torque ``gamma`` [N m]."""
        a = self.alpha
        self.s_aa += a * (accel * accel - self.s_aa)
        self.s_ap += a * (accel * phi - self.s_ap)
        self.s_pp += a * (phi * phi - self.s_pp)
        self.noise.take(phi, gamma)
        self.samples = (1.0 - a) * self.samples + 1.0

    def model_variance(self, omega0: Any) -> Any:
        """``var(w_fit^2)`` [rad^4/s^4] that the gauge's measured noise gives the fit if ``omega0`` [rad/s] is
        right (``S_pp > 0``): precision.fit_variance on these weights, whose fit is
        ``sum alpha (1 - alpha)^(K-k) a_k phi_k / S_pp``, so its ``S_pp`` is this one over alpha."""
        # positional: the monitor's judged samples pay it (a keyword call costs 2-3x a positional one)
        return fit_variance(self.noise, self.samples, omega0 * omega0, self.s_pp / self.alpha, self.n_over_c)

    def quiet(self, min_accel: float) -> Any:
        """No judgement possible: too little motion in the window (:func:`too_little_motion`)."""
        return too_little_motion(self.s_ap, self.s_pp, min_accel * min_accel)

    def statistics(self, omega0: Any, sqrt: Any, maximum: Any) -> tuple[Any, Any, Any]:
        """:func:`mismatch_statistics` of the fit against ``omega0`` [rad/s] (where not :meth:`quiet`).

        Positional arguments allowed: the residual monitor calls it on most samples of a run."""
        return mismatch_statistics(self.s_aa, self.s_ap, self.s_pp, omega0, self.n_eff, self.model_variance(omega0),
                                   sqrt, maximum)  # fmt: skip


# The rules in functions of floats or (B,) arrays (arithmetic, comparisons, ``&``/``|`` and the injected
# sqrt/maximum), so that the single run and the batch engine run the same operations.


def too_little_motion(s_ap: Any, s_pp: Any, min_accel_sq: float) -> Any:
    """No judgement: the energy of the measured tip acceleration that phi explains, ``s_ap^2 / s_pp``
    [rad^2/s^4], is below ``min_accel_sq`` (what the tip really did, whatever the omega0 in use, whose
    own prediction can be tiny when it is far off)."""
    return (s_pp <= 0.0) | (s_ap * s_ap < min_accel_sq * s_pp)


def mismatch_statistics(
    s_aa: Any, s_ap: Any, s_pp: Any, omega0: Any, n_eff: float, model_variance: Any, sqrt: Any, maximum: Any
) -> tuple[Any, Any, Any]:
    """``(m, |w_fit^2 - omega0^2|, se)``: the relative mismatch of the running fit to ``omega0`` [rad/s],
    the difference [rad^2/s^2] and its standard error (``s_pp > 0``): the larger of the fit's unexplained
    part over ``n_eff`` independent samples and ``model_variance`` (the gauge noise model's, the module
    docstring). Positional arguments allowed (the monitor's judged samples call it)."""
    w2 = omega0 * omega0
    fit = s_ap / s_pp
    unexplained = maximum(s_aa - s_ap * fit, 0.0)
    se = sqrt(maximum(unexplained / (n_eff * s_pp), model_variance))
    return fit / w2 - 1.0, abs(fit - w2), se


def off(mismatch: Any, diff: Any, se: Any, *, threshold: float, significance: float) -> Any:
    """The fit is off ``omega0``: ``|mismatch| > threshold`` and ``diff`` at least ``significance`` ``se``
    (without a division, so floats and arrays round alike; ``se`` 0 with ``diff`` > 0 is off)."""
    return (abs(mismatch) > threshold) & (diff >= significance * se)


def contradicts(
    fit: RunningFit, omega0: Any, *, min_accel: float, threshold: float, significance: float, sqrt: Any, maximum: Any
) -> Any:
    """The recent data contradict ``omega0`` [rad/s], a candidate: there was motion to judge, and the running
    fit is :func:`off` it by the residual monitor's own threshold and significance. False where ``omega0`` is
    NaN or not positive (no candidate: other rules refuse it). (B,) arrays (under ``np.errstate``: members
    without motion divide by 0), or floats where the fit is not :meth:`RunningFit.quiet` (the single run's
    :meth:`~flexarm_core.identify.estimator.Omega0Estimator._contradicted` asks that first).

    The fit sees a change of the arm ~0.15 s after it (F's memory and the window): an estimate accepted
    sooner after a payload change is the arm's before it, and only the monitor, after the acceptance, sees it.
    """
    m, diff, se = fit.statistics(omega0, sqrt=sqrt, maximum=maximum)
    bad = off(m, diff, se, threshold=threshold, significance=significance)
    return np.logical_not(fit.quiet(min_accel)) & bad & (omega0 > 0.0)


def recent_words(fit: RunningFit, omega0: float, *, window: float) -> str:
    """What the last ``window`` [s] of data say against ``omega0`` [rad/s] (floats), for a failure's reason."""
    if fit.s_pp <= 0.0 or fit.s_ap <= 0.0 or not omega0 > 0.0:
        return f"the last {window:g} s of data do not fit it"
    m, diff, se = fit.statistics(omega0, sqrt=math.sqrt, maximum=max)
    z = diff / se if se > 0.0 else math.inf
    return (
        f"a fit of the link equation over the last {window:g} s gives {math.sqrt(fit.s_ap / fit.s_pp):.4g} rad/s"
        f" ({m:+.1%} in omega0^2, {z:.3g} standard errors)"
    )
