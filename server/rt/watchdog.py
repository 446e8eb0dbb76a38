"""The watchdog: a backend wrapper that remembers each sample's status, and the trip rule.

A period is *bad* when the backend returned ``ok=False`` or a non-finite value, raised, or the loop
woke a whole period late (missed deadline; counted only for backends on the wall
clock, i.e. hardware in real-time mode). After
``limit`` consecutive bad periods the loop commands 0 V and faults; one
good period clears the count.

NaN never reaches the controller or the arm: a measurement with a non-finite field is
replaced by the last finite one (held, like a silent backend's) and counted bad, because
one NaN would poison the controller's integrators for good; a non-finite voltage is
never written (0 V instead) and trips the loop at once (:attr:`WatchedBackend.trip`).
"""

from __future__ import annotations

import math

from flexarm_core.backend import Backend, Measurement, SimulatedArm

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
    """Counts consecutive bad periods; :meth:`check` returns a reason once ``limit`` is reached."""

    def __init__(self, limit: int) -> None:
        self.limit = max(1, limit)
        self.bad = 0

    def reset(self) -> None:
        self.bad = 0

    def check(self, *, sample_ok: bool, missed: int, backend_reason: str | None) -> str | None:
        """Account one period; ``missed`` = periods skipped before it (0 on time)."""
        if sample_ok and missed == 0:
            self.bad = 0
            return None
        self.bad += 1 + missed
        if self.bad < self.limit:
            return None
        if not sample_ok:
            return f"backend fault for {self.bad} periods: {backend_reason or 'no valid sample'}"
        return f"loop missed its deadline for {self.bad} periods"
