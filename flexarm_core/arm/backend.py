"""The I/O boundary of the control loop: one protocol, many arms.

Every arm the loop can drive — the simulated one here, the UDP hardware bridge
in ``server`` — implements :class:`Backend`: read the sensors for sample k,
then write the voltage held until sample k + 1.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from flexarm_core.arm.plant import ArmPlant
from flexarm_core.arm.sensors import Sensors
from flexarm_core.config.params import Config


class Measurement(NamedTuple):
    """One sample from a backend.

    t [s] since the run started, theta_m [rad] link-side motor angle, gamma_coup
    [N m] motor-side coupling torque, ok False when the backend could not
    produce a valid sample (a fault; the values are then meaningless).
    """

    t: float
    theta_m: float
    gamma_coup: float
    ok: bool = True


_new_tuple = tuple.__new__


@runtime_checkable
class Backend(Protocol):
    """An arm the loop can drive, one sample at a time."""

    name: str

    def read(self) -> Measurement: ...

    def write(self, voltage: float) -> None: ...

    def close(self) -> None: ...

    def truth(self) -> tuple[float, float] | None:
        """True (theta_t [rad], omega0 [rad/s]) where known (simulation), else None."""
        ...

    def set_tip_mass(self, tip_mass: float) -> None:
        """Change the payload [kg]; hardware raises NotImplementedError."""
        ...


class SimulatedArm:
    """The arm of :mod:`flexarm_core.arm.plant` behind its sensors.

    ``read`` samples the sensors at the current time; ``write`` holds the
    voltage (saturated at ``plant.voltage_limit``) for one sample and advances.
    """

    name = "simulated"

    def __init__(self, config: Config, rng: np.random.Generator) -> None:
        self.config = config
        self.plant = ArmPlant(config.plant, sample_time=config.run.sample_time)
        self.sensors = Sensors(config.sensors, rng)
        self._k = 0
        self.voltage_limit = config.plant.voltage_limit

    @property
    def t(self) -> float:
        return self._k * self.plant.sample_time

    def read(self) -> Measurement:
        plant, sensors = self.plant, self.sensors
        x = plant.x
        # tuple.__new__ with every field: the NamedTuple's own __new__ is a Python call, 3x the cost
        return _new_tuple(Measurement, (self._k * plant.sample_time, sensors.encoder(x[0]),
                                        sensors.strain_gauge(plant.coupling_torque), True))  # fmt: skip

    def write(self, voltage: float) -> None:
        limit = self.voltage_limit  # min(max(voltage, -limit), limit), without the builtins' calls
        u = -limit if -limit > voltage else voltage
        u = limit if limit < u else u
        self.plant.step(u)
        self._k += 1

    def close(self) -> None:
        pass

    def truth(self) -> tuple[float, float]:
        return self.plant.x[2], self.plant.omega0

    def set_tip_mass(self, tip_mass: float) -> None:
        self.plant.set_params(dataclasses.replace(self.plant.params, tip_mass=tip_mass))
