"""The watchdog: a backend wrapper that remembers each sample's status, and the trip rule.

A period is *bad* when the backend returned ``ok=False``, raised, or the loop
woke a whole period late (missed deadline; counted only for backends on the wall
clock, i.e. hardware in real-time mode). After
``limit`` consecutive bad periods the loop commands 0 V and faults; one
good period clears the count.
"""

from __future__ import annotations

from flexarm_core.backend import Backend, Measurement


class WatchedBackend:
    """Delegates to ``inner`` and keeps the status of the latest read and the last voltage written."""

    def __init__(self, inner: Backend) -> None:
        self.inner = inner
        self.name = inner.name
        self.last_ok = True
        self.last_voltage = 0.0

    def read(self) -> Measurement:
        meas = self.inner.read()
        self.last_ok = bool(meas.ok)
        return meas

    def write(self, voltage: float) -> None:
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
        return getattr(self.inner, "fault_reason", None)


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
