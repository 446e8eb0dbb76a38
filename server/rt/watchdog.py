"""The watchdog: a backend wrapper that remembers each sample's status, and the trip rules.

Two rules, each about what could go wrong at the arm (docs/watchdog.md has the numbers):

- **Held voltage** (backends on the wall clock, i.e. hardware in real-time mode): the wrapper
  times every write, so each period knows how long the previous voltage was held, and which.
  A hold past :meth:`HoldLimit.limit_for` that voltage faults the loop at once: past ``arm_s`` the
  arm could have moved :data:`SAFE_MOTOR_DEVIATION_RAD` off its path (the worst case with that
  voltage held, from the plant's own model: :func:`safe_hold_s`), past ``rig_s`` the rig's own watchdog would have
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
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm
from scipy.optimize import brentq

from flexarm_core.arm.backend import Backend, Measurement, SimulatedArm
from flexarm_core.arm.plant import system_matrix
from flexarm_core.config.params import PlantParams
from server.io.protocol import RIG_WATCHDOG_TIMEOUT_S

#: how far the motor angle (link side) may move off the controller's path while a voltage is held
#: and nobody corrects it, in rad: 2.9 deg, 25 mm at the tip of the default 0.5 m link. For holds
#: this short the tip barely moves (docs/watchdog.md), so it is also the link's added deflection.
SAFE_MOTOR_DEVIATION_RAD = 0.05
#: a hold longer than this many periods is a late period (counted, reported), below the limit no fault
LATE_HOLD_PERIODS = 1.5


#: the longest safe hold searched for, in s: far past the rig's watchdog, which bounds every limit; an
#: arm that a held voltage cannot move the deviation by then is safe for this long
LONGEST_HOLD_S = 1.0
#: eigenvectors worse conditioned than this (a repeated eigenvalue: no viscous friction puts the motor's
#: pole on the rigid mode's 0) make the eigen form inexact: the response is then the matrix exponential's
EIGEN_CONDITION_MAX = 1e8


#: held voltages the safe hold is tabulated at, as fractions of the voltage limit (0, 0.1, ..., 1)
HOLD_TABLE_POINTS = 11


def safe_hold_s(plant: PlantParams, *, held_voltage: float | None = None,
                deviation_rad: float = SAFE_MOTOR_DEVIATION_RAD) -> float:
    """How long a held voltage is safe for ``plant``, in s (``held_voltage`` None: the worst, the limit).

    While the loop is stalled the amplifier holds the last voltage ``u``; the controller might have
    wanted the opposite limit ``-U``, and Coulomb friction may act either way, so the motor's drive
    (eq 2, link side) is off by at most ``d = A (|u| + U) + 2 f_c`` rad/s^2 (``2 (A U + f_c)`` at the
    limit). The returned time is the first at which that drive moves the motor angle
    ``deviation_rad`` off its path, from the linear deviation dynamics ``x' = M x + e2 d`` (viscous
    friction, coupling and the link at the plant's omega0; exact, by the matrix exponential
    ``discretize``). Without the coupling, ``d/B (t - (1 - e^(-B t))/B) = deviation_rad`` (the closed
    form the tests check).
    """
    A, U = plant.A, plant.voltage_limit
    held = U if held_voltage is None else min(abs(held_voltage), U)  # the amplifier saturates at U
    coulomb = plant.coulomb_torque / (plant.gear_ratio * plant.motor_inertia)  # rad/s^2, link side
    drive = A * (held + U) + 2.0 * coulomb
    return _first_time(unit_drive_response(plant), deviation_rad / drive)


def unit_drive_response(plant: PlantParams) -> Callable[[float], float]:
    """``t -> (int_0^t e^(M s) ds e2)[0]``: the motor angle's response to a unit drive step (rad per
    rad/s^2, increasing from 0 at t = 0), M the plant's (:func:`flexarm_core.arm.plant.system_matrix`).

    By the eigenvalues of M (distinct: the rigid mode at 0, the motor's pole, the link's pair), so an
    evaluation costs microseconds, not a matrix exponential; the tests check it against ``discretize``."""
    M = system_matrix(plant, plant.omega0)
    lam, V = np.linalg.eig(M)
    if not np.isfinite(V).all() or np.linalg.cond(V) > EIGEN_CONDITION_MAX:
        augmented = np.zeros((5, 5))  # [[M, e2], [0, 0]]: expm(t .)[0, 4] is the integral's row 0
        augmented[:4, :4], augmented[1, 4] = M, 1.0
        return lambda t: float(expm(augmented * t)[0, 4])
    weights = V[0, :] * np.linalg.solve(V, np.array([0.0, 1.0, 0.0, 0.0]))  # row 0 of V diag(.) V^-1 e2

    def response(t: float) -> float:
        lt = lam * t
        small = np.abs(lt) < 1e-6
        phi = np.where(small, t * (1.0 + lt / 2.0), (np.exp(lt) - 1.0) / np.where(small, 1.0, lam))
        return float(np.real(weights @ phi))

    return response


def _first_time(response: Callable[[float], float], level: float) -> float:
    """The first t at which ``response`` reaches ``level``, in s; :data:`LONGEST_HOLD_S` if not by then."""
    upper = 1e-3
    while response(upper) < level:  # at least as fast as the free motor: a few doublings
        if upper >= LONGEST_HOLD_S:
            return LONGEST_HOLD_S
        upper = min(2.0 * upper, LONGEST_HOLD_S)
    return float(brentq(lambda t: response(t) - level, 0.0, upper, xtol=1e-9))


@dataclass(frozen=True)
class HoldLimit:
    """How long the last voltage may be held before the loop faults, in s: the arm's safe hold for the
    voltage held (tabulated, :func:`safe_hold_s`), and never longer than the rig's watchdog ``rig_s``."""

    voltage_limit: float  # V, the amplifier's U
    arm_s_table: tuple[float, ...]  # safe_hold_s at |u| = U k / (n - 1), k = 0 .. n - 1 (decreasing)
    rig_s: float  # the rig's own watchdog drops the amplifier (RIG_WATCHDOG_TIMEOUT_S)

    @classmethod
    def for_plant(cls, plant: PlantParams) -> HoldLimit:
        """A few ms (11 root finds): the loop computes it at a start, before the run's first deadline."""
        U, n = plant.voltage_limit, HOLD_TABLE_POINTS
        response = unit_drive_response(plant)
        coulomb = plant.coulomb_torque / (plant.gear_ratio * plant.motor_inertia)
        table = tuple(_first_time(response, SAFE_MOTOR_DEVIATION_RAD / (plant.A * (U * k / (n - 1) + U) + 2 * coulomb))
                      for k in range(n))  # safe_hold_s at each point, M's eigenvalues found once
        return cls(voltage_limit=U, arm_s_table=table, rig_s=RIG_WATCHDOG_TIMEOUT_S)

    @property
    def arm_s(self) -> float:
        """The arm's safe hold at the voltage limit (the shortest)."""
        return self.arm_s_table[-1]

    @property
    def limit_s(self) -> float:
        """The shortest limit: a hold under it never faults, whatever the voltage."""
        return min(self.arm_s, self.rig_s)

    def arm_s_for(self, held_voltage: float) -> float:
        """The table's safe hold at the first point at or above ``|held_voltage|`` (a shorter hold: safe side)."""
        n = len(self.arm_s_table)
        k = math.ceil(min(abs(held_voltage), self.voltage_limit) / self.voltage_limit * (n - 1) - 1e-9)
        return self.arm_s_table[max(0, min(k, n - 1))]

    def limit_for(self, held_voltage: float) -> float:
        return min(self.arm_s_for(held_voltage), self.rig_s)

    def reason(self, hold_s: float, held_voltage: float) -> str:
        arm_s = self.arm_s_for(held_voltage)
        which = (f"with {held_voltage:+.2f} V held the arm could have moved {SAFE_MOTOR_DEVIATION_RAD:g} rad off"
                 f" its path in {arm_s * 1e3:.1f} ms" if arm_s <= self.rig_s
                 else f"the rig's watchdog drops the amplifier after {self.rig_s * 1e3:.0f} ms")
        return (f"loop stalled: the last voltage was held {hold_s * 1e3:.1f} ms, over the safe hold of"
                f" {self.limit_for(held_voltage) * 1e3:.1f} ms ({which})")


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
        #: how long the voltage before the latest write was held, s (None before a run's second write),
        #: and that voltage, V
        self.last_hold_s: float | None = None
        self.held_voltage = 0.0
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
        self.held_voltage, self.last_voltage = self.last_voltage, voltage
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
              backend_reason: str | None, held_voltage: float = math.inf) -> str | None:
        """Account one period. ``hold_s``: how long the previous voltage was held, s (None off the
        wall clock, or at a run's first write), ``held_voltage`` that voltage, V (default: the worst,
        the limit); ``sample_time_s``: the period, s."""
        if hold_s is not None:
            self.worst_hold_s = max(self.worst_hold_s, hold_s)
            if hold_s > LATE_HOLD_PERIODS * sample_time_s:
                self.late_periods += 1
            if self.hold is not None and hold_s > self.hold.limit_s and hold_s > self.hold.limit_for(held_voltage):
                return self.hold.reason(hold_s, held_voltage)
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
