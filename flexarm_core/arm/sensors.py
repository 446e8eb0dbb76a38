"""What the rig measures: the motor encoder and the strain-gauge coupling torque.

The tip is never measured; the controller computes it from these two (eq 30).
"""

from __future__ import annotations

import numpy as np

from flexarm_core.config.params import SensorParams

_NOISE_BLOCK = 4096  # draws per refill: one Generator call per 8 s of samples at 2 ms


class Sensors:
    """Encoder quantisation and additive Gaussian strain-gauge noise.

    Parameters
    ----------
    params : SensorParams
        ``encoder_resolution`` [rad] (0 = exact), ``torque_noise_std`` [N m].
    rng : numpy.random.Generator
        The run's single source of randomness.
    """

    def __init__(self, params: SensorParams, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._noise: list[float] = []
        self._next = 0
        if params.torque_noise_std != 0.0:  # the first block now, not in the first period (0.1 ms: 4096 draws)
            self._refill()

    def _refill(self) -> None:
        """The next :data:`_NOISE_BLOCK` draws (the generator is the sensors' alone: when it draws them does not
        change what it draws)."""
        self._noise = self._rng.standard_normal(_NOISE_BLOCK).tolist()
        self._next = 0

    def encoder(self, theta_m: float) -> float:
        """Motor angle [rad] as the encoder reports it: rounded to the nearest step."""
        q = self.params.encoder_resolution
        return round(theta_m / q) * q if q > 0.0 else theta_m

    def strain_gauge(self, gamma_coup: float) -> float:
        """Coupling torque [N m] plus noise."""
        std = self.params.torque_noise_std
        if std == 0.0:
            return gamma_coup
        if self._next == len(self._noise):
            self._refill()
        n = self._noise[self._next]
        self._next += 1
        return gamma_coup + std * n
