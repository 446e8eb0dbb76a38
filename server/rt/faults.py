"""Test-only fault injection: a simulated arm that misbehaves on a schedule.

Reachable only through ``BackendSpec(kind="faults", faults=FaultPlan(...))``, which
:class:`server.settings.Settings` cannot produce (its ``backend`` is ``sim`` or ``udp``):
tests set it on a live :class:`server.lab.LabService`. Nothing in the production command path
constructs it. Sample indices ``k`` count reads from 0 within a run.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from flexarm_core.arm.backend import Measurement, SimulatedArm
from flexarm_core.config.params import Config


@dataclass(frozen=True)
class FaultPlan:
    """What :class:`FaultyArm` does to which samples.

    nan_from : int or None
        From this sample on, every measurement is NaN (a broken sensor or driver).
    silent_from : int or None
        From this sample on, ``ok=False`` with the last values held (a silent backend).
    stall_at : tuple of int
        Samples whose read first sleeps ``stall_s`` [s] (a CPU stall inside the loop process).
    stall_s_at : tuple of (int, float)
        (sample, s) pairs: the stall of those samples of ``stall_at`` is this long instead.
    flat_from, flat_to : int or None
        Samples in ``[flat_from, flat_to)`` read theta_m frozen and gamma_coup = 0: data with no
        information, on which an identification can only fail.
    wall_clock : bool
        Claim to run on the wall clock (as hardware does), so missed deadlines count for the watchdog.
    """

    nan_from: int | None = None
    silent_from: int | None = None
    stall_at: tuple[int, ...] = ()
    stall_s: float = 0.0
    stall_s_at: tuple[tuple[int, float], ...] = ()
    flat_from: int | None = None
    flat_to: int | None = None
    wall_clock: bool = False


class NonFiniteVoltageError(ValueError):
    """The loop handed the backend a voltage that is not a finite number: the guard failed."""


class FaultyArm:
    """:class:`SimulatedArm` behind a :class:`FaultPlan`; refuses (raises on) any non-finite voltage."""

    name = "faulty-sim"

    def __init__(self, config: Config, rng: np.random.Generator, plan: FaultPlan) -> None:
        self.arm = SimulatedArm(config, rng)
        self.plan = plan
        self.wall_clock = plan.wall_clock
        self.fault_reason: str | None = None
        self.k = 0
        self._stalls = frozenset(plan.stall_at)
        self._stall_s = dict(plan.stall_s_at)
        self._last: Measurement | None = None

    def read(self) -> Measurement:
        k, plan = self.k, self.plan
        self.k += 1
        if k in self._stalls:
            time.sleep(self._stall_s.get(k, plan.stall_s))
        meas = self.arm.read()
        if plan.nan_from is not None and k >= plan.nan_from:
            return Measurement(meas.t, math.nan, math.nan, True)
        if plan.silent_from is not None and k >= plan.silent_from and self._last is not None:
            self.fault_reason = "injected silence: no new sample"
            return self._last._replace(ok=False)
        if plan.flat_from is not None and plan.flat_from <= k < (plan.flat_to or k + 1):
            held = self._last.theta_m if self._last is not None else meas.theta_m
            return Measurement(meas.t, held, 0.0, True)
        self._last = meas
        return meas

    def write(self, voltage: float) -> None:
        if not math.isfinite(voltage):
            raise NonFiniteVoltageError(f"non-finite voltage {voltage!r} reached the backend")
        self.arm.write(voltage)

    def close(self) -> None:
        pass  # the simulated arm has no amplifier to disable (a write would advance its plant)

    def truth(self) -> tuple[float, float] | None:
        return self.arm.truth()

    def set_tip_mass(self, tip_mass: float) -> None:
        self.arm.set_tip_mass(tip_mass)
