"""The watchdog: a backend wrapper that remembers each sample's status, and the trip rules.

Two rules, each about what could go wrong at the arm (docs/watchdog.md has the numbers):

- **Held voltage** (backends on the wall clock, i.e. hardware in real-time mode): the wrapper
  times every write, so each period knows how long the previous voltage was held. A hold past
  :attr:`HoldLimit.limit_s` faults the loop at once: past ``arm_s`` the arm could have moved
  :data:`SAFE_MOTOR_DEVIATION_RAD` off its path (the worst case at the voltage limit, from the
  plant's own model: :func:`safe_hold_s`), past ``rig_s`` the rig's own watchdog would have
  dropped the amplifier (:data:`server.io.protocol.RIG_WATCHDOG_TIMEOUT_S`). A hold longer than a
  period and a half that stays under the limit is a *late* period: counted and reported
  (:attr:`Watchdog.late_periods`, :attr:`Watchdog.worst_hold_s`), never a fault.
- **Backend faults**: a period whose read returned ``ok=False`` or a non-finite value, or raised,
  is bad; after ``limit`` consecutive bad periods the loop commands 0 V and faults; one good
  period clears the count.

This replaces a count of missed deadlines (5 periods that woke a whole period late), which
tripped on a 10 ms host stall the arm cannot feel and said nothing about what the arm can.

NaN never reaches the controller or the arm: a measurement with a non-finite field is
replaced by the last finite one (held, like a silent backend's) and counted bad, because
one NaN would poison the controller's integrators for good; a non-finite voltage is
never written (0 V instead) and trips the loop at once (:attr:`WatchedBackend.trip`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from scipy.optimize import brentq

from flexarm_core.backend import Backend, Measurement, SimulatedArm
from flexarm_core.params import PlantParams
from flexarm_core.plant import discretize, system_matrix
from server.io.protocol import RIG_WATCHDOG_TIMEOUT_S

#: how far the motor angle (link side) may move off the controller's path while a voltage is held
#: and nobody corrects it, in rad: 2.9 deg, 25 mm at the tip of the default 0.5 m link. For holds
#: this short the tip barely moves (docs/watchdog.md), so it is also the link's added deflection.
SAFE_MOTOR_DEVIATION_RAD = 0.05
#: a hold longer than this many periods is a late period (counted, reported), below the limit no fault
LATE_HOLD_PERIODS = 1.5


def safe_hold_s(plant: PlantParams, *, deviation_rad: float = SAFE_MOTOR_DEVIATION_RAD) -> float:
    """How long a held voltage is safe for ``plant``, in s: the worst case at the voltage limit.

    While the loop is stalled the amplifier holds the last voltage; the controller might have
    wanted the opposite limit, and Coulomb friction may act either way, so the motor's drive
    (eq 2, link side) is off by at most ``d = 2 (A U + f_c)`` rad/s^2. The returned time is the
    first at which that drive moves the motor angle ``deviation_rad`` off its path, from the
    linear deviation dynamics ``x' = M x + e2 d`` (viscous friction, coupling and the link at the
    plant's omega0; exact, by the matrix exponential ``discretize``).
    Without the coupling, ``d/B (t - (1 - e^(-B t))/B) = deviation_rad`` (the closed form the tests check).
    """
    A = plant.A
    coulomb = plant.coulomb_torque / (plant.gear_ratio * plant.motor_inertia)  # rad/s^2, link side
    drive = 2.0 * (A * plant.voltage_limit + coulomb)
    M = system_matrix(plant, plant.omega0)

    def shortfall(t: float) -> float:
        return float(discretize(M, t)[1][0]) * drive - deviation_rad

    upper = 1e-3
    while shortfall(upper) < 0.0:  # at least as fast as the free motor: a bound within a few doublings
        upper *= 2.0
    return float(brentq(shortfall, 0.0, upper, xtol=1e-9))


@dataclass(frozen=True)
class HoldLimit:
    """How long the last voltage may be held before the loop faults: ``min(arm_s, rig_s)``, in s."""

    arm_s: float  # the arm could move SAFE_MOTOR_DEVIATION_RAD off its path (safe_hold_s)
    rig_s: float  # the rig's own watchdog drops the amplifier (RIG_WATCHDOG_TIMEOUT_S)

    @classmethod
    def for_plant(cls, plant: PlantParams) -> HoldLimit:
        return cls(arm_s=safe_hold_s(plant), rig_s=RIG_WATCHDOG_TIMEOUT_S)

    @property
    def limit_s(self) -> float:
        return min(self.arm_s, self.rig_s)

    def reason(self, hold_s: float) -> str:
        which = (f"the arm could have moved {SAFE_MOTOR_DEVIATION_RAD:g} rad off its path at the voltage limit"
                 f" in {self.arm_s * 1e3:.1f} ms" if self.arm_s <= self.rig_s
                 else f"the rig's watchdog drops the amplifier after {self.rig_s * 1e3:.0f} ms")
        return (f"loop stalled: the last voltage was held {hold_s * 1e3:.1f} ms, over the safe hold of"
                f" {self.limit_s * 1e3:.1f} ms ({which})")

NON_FINITE = "non-finite measurement (NaN/inf) from the backend; last finite sample held"


class WatchedBackend:
    """Delegates to ``inner`` and keeps the status of the latest read and the last voltage written."""

    def __init__(self, inner: Backend) -> None:
        self.inner = inner
        self.name = inner.name
        self.last_ok = True
        self.last_voltage = 0.0
        # a late period matters physically only on the wall clock (hardware); the simulated arm
        # advances one sample per step. A backend may say so itself (``wall_clock`` attribute).
        self.wall_clock = bool(getattr(inner, "wall_clock", not isinstance(inner, SimulatedArm)))
        self.non_finite_reads = 0
        #: how long the voltage before the latest write was held, s (None before a run's second write)
        self.last_hold_s: float | None = None
        self._write_ns: int | None = None
        #: set when the loop computed a non-finite voltage (0 V was written instead); the loop faults
        self.trip: str | None = None
        self._reason: str | None = None
        self._held = Measurement(0.0, 0.0, 0.0, False)

    def read(self) -> Measurement:
        meas = self.inner.read()
        if not (math.isfinite(meas.t) and math.isfinite(meas.theta_m) and math.isfinite(meas.gamma_coup)):
            self.non_finite_reads += 1
            self.last_ok, self._reason = False, NON_FINITE
            return self._held
        self._held = meas._replace(ok=False)
        self.last_ok, self._reason = bool(meas.ok), None
        return meas

    def write(self, voltage: float) -> None:
        if not math.isfinite(voltage):
            self.trip = f"non-finite voltage ({voltage!r}) computed; 0 V written instead"
            voltage = 0.0
        self.last_voltage = voltage
        now = time.perf_counter_ns()
        self.last_hold_s = None if self._write_ns is None else (now - self._write_ns) * 1e-9
        self._write_ns = now
        self.inner.write(voltage)

    def close(self) -> None:
        self.inner.close()

    def truth(self) -> tuple[float, float] | None:
        return self.inner.truth()

    def set_tip_mass(self, tip_mass: float) -> None:
        self.inner.set_tip_mass(tip_mass)

    @property
    def fault_reason(self) -> str | None:
        return self._reason or getattr(self.inner, "fault_reason", None)



class Watchdog:
    """The trip rules of the module docstring: :meth:`check` returns a reason once one is met.

    ``limit``: consecutive bad backend periods before a fault. ``hold``: the held-voltage limit of
    the run (:meth:`HoldLimit.for_plant` of its plant), set by the loop at each start.
    """

    def __init__(self, limit: int, hold: HoldLimit | None = None) -> None:
        self.limit = max(1, limit)
        self.hold = hold
        self.bad = 0
        self.late_periods = 0
        self.worst_hold_s = 0.0

    def reset(self, hold: HoldLimit | None = None) -> None:
        """A new run: clear the counts; ``hold`` is its held-voltage limit."""
        self.hold = hold
        self.bad = 0
        self.late_periods = 0
        self.worst_hold_s = 0.0

    def check(self, *, sample_ok: bool, hold_s: float | None, sample_time_s: float,
              backend_reason: str | None) -> str | None:
        """Account one period. ``hold_s``: how long the previous voltage was held, s (None off the
        wall clock, or at a run's first write); ``sample_time_s``: the period, s."""
        if hold_s is not None:
            self.worst_hold_s = max(self.worst_hold_s, hold_s)
            if hold_s > LATE_HOLD_PERIODS * sample_time_s:
                self.late_periods += 1
            if self.hold is not None and hold_s > self.hold.limit_s:
                return self.hold.reason(hold_s)
        if sample_ok:
            self.bad = 0
            return None
        self.bad += 1
        if self.bad < self.limit:
            return None
        return f"backend fault for {self.bad} periods: {backend_reason or 'no valid sample'}"

    def figures(self) -> dict[str, float | int | None]:
        """The run's late periods and worst hold (ms), and its held-voltage limit (ms), for its record."""
        return {"late_periods": self.late_periods, "worst_hold_ms": self.worst_hold_s * 1e3,
                "hold_limit_ms": self.hold.limit_s * 1e3 if self.hold is not None else None}
