"""The identification probe sized to the noise floor (issue 13).

A probe of fixed amplitude gives the estimator a fixed excitation; at twice the
strain-gauge noise its excitation-to-noise ratio halves, and 39 of 240 first
identifications on the 0.02 rad probe failed (the estimate did not settle within
``estimator.settle_tolerance`` by the freeze, or its quotient was ill-conditioned
there). With ``trajectory.probe_per_noise`` > 0 the arm first rests for
``trajectory.probe_listen`` and the probe's amplitude is set to

    a = clip(probe_per_noise * sigma, probe_amplitude, probe_amplitude_max)

with sigma [N m] the strain gauge's noise measured in that rest from the
differences of successive samples, ``sigma^2 = sum (G_k - G_{k-1})^2 / (2 (N - 1))``:
white noise of std sigma has differences of variance 2 sigma^2, while the slow
motion the closed loop makes at rest (its response to the noise through the tip
estimate (30) and to the encoder's steps) hardly changes over one period. The
plain std of the samples is not the noise: over 0.1 s of rest at 1e-5 N m it
measured 1.1e-5 to 2.0e-5 N m from seed to seed (the loop's slow motion, a few
independent values in the window). The probe's excitation-to-noise ratio is
then the same whatever the noise.

:func:`noise_std` and :func:`sized_amplitude` take floats or per-run arrays alike,
but only single runs use them: the batch engine refuses a sized probe
(:func:`flexarm_core.batch.loop.check_batch`), its members share one reference.
"""

from __future__ import annotations

import math
from typing import Any

from flexarm_core.config.params import TrajectoryParams
from flexarm_core.control.trajectory import probe_start


def sizes_to_noise(params: TrajectoryParams) -> bool:
    """Whether the probe's amplitude follows the noise measured while listening."""
    return params.probe_amplitude != 0.0 and params.probe_per_noise > 0.0


def noise_std(sum_d2: Any, differences: int) -> Any:
    """The noise std [N m] from the sum ``sum_d2`` [N^2 m^2] of ``differences`` squared successive differences.

    Floats or (B,) arrays alike; an offset of the strain gauge cancels in the differences.
    """
    return (sum_d2 / (2 * differences)) ** 0.5


def sized_amplitude(std: Any, params: TrajectoryParams) -> Any:
    """The probe's amplitude [rad] for the noise std [N m]: the module docstring's clip (floats or arrays)."""
    a = params.probe_per_noise * std
    lo, hi = params.probe_amplitude, params.probe_amplitude_max
    return (a < lo) * lo + (a > hi) * hi + ((a >= lo) & (a <= hi)) * a


class ProbeSizer:
    """Measures the noise while listening and sizes the probe at its start, for one run.

    :meth:`step` takes every sample's measured coupling torque; it returns the amplitude
    [rad] on the sample the probe starts (once), None otherwise.
    """

    def __init__(self, params: TrajectoryParams) -> None:
        self.params = params
        self._t_probe = probe_start(params)
        self._from = params.start_time
        self.count = 0  # samples taken while listening
        self._last = 0.0
        self._d2 = 0.0
        self.std = math.nan  # [N m], once measured
        self.amplitude = math.nan  # [rad], once sized
        self.done = False

    def step(self, t: float, gamma_coup: float) -> float | None:
        """Take the sample at ``t`` [s]; the probe's amplitude [rad] on the sample it starts, else None."""
        if self.done:
            return None
        if t < self._t_probe - 1e-9:
            if t >= self._from - 1e-9:
                if self.count:
                    d = gamma_coup - self._last
                    self._d2 += d * d
                self._last = gamma_coup
                self.count += 1
            return None
        self.done = True
        self.std = float(noise_std(self._d2, self.count - 1))
        self.amplitude = float(sized_amplitude(self.std, self.params))
        return self.amplitude
