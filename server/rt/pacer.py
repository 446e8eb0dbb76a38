"""Absolute-deadline pacing: sleep most of the period, spin the last bit, count overruns.

Deadlines are ``t0 + k * period`` on the monotonic clock, so the error of one
period never accumulates. ``time.sleep`` on a loaded machine overshoots by up to
milliseconds; sleeping until ``spin_s`` before the deadline and then spinning
holds the wake-up to microseconds. A period woken more than one period late is
*missed*: the pacer skips ahead to the next deadline still in the future (as
ros2_control's manager does) instead of running a burst of catch-up periods.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import time
from dataclasses import dataclass

from server.rt.timing import LatenessHistogram


@dataclass(frozen=True)
class Tick:
    """One wake-up: the deadline it served (ns, monotonic), its lateness (µs), periods skipped."""

    deadline_ns: int
    lateness_us: float
    missed: int


class Pacer:
    """Wakes at ``t0 + k * period_s`` (absolute), measuring its own lateness.

    Parameters
    ----------
    period_s : float
        Control period in s (0.5e-3 .. 10e-3 in practice).
    spin_s : float, keyword-only
        How long before each deadline to stop sleeping and spin, in s; 0 = plain sleep.
        Capped at half the period, so the loop never holds its core (and a SCHED_FIFO
        loop never meets the kernel's real-time throttling). On the VMs this was measured
        on, sleep overshoots by more than 300 us often enough to make the p99 ~700 us with a
        300 us spin; with 1 ms the p99 is ~10 us (bench/bench_loop_latency.py).
    """

    def __init__(self, period_s: float, *, spin_s: float = 1e-3) -> None:
        self.period_ns = round(period_s * 1e9)
        self._spin_request_ns = round(spin_s * 1e9)
        self.spin_ns = min(self._spin_request_ns, self.period_ns // 2)
        self.run_stats = LatenessHistogram()
        self.total_stats = LatenessHistogram()
        self._next_ns = time.perf_counter_ns() + self.period_ns

    def set_period(self, period_s: float) -> None:
        """Change the period from the next deadline on (between runs)."""
        self.period_ns = round(period_s * 1e9)
        self.spin_ns = min(self._spin_request_ns, self.period_ns // 2)
        self.reanchor()

    def reanchor(self) -> None:
        """Restart the deadline grid one period from now, e.g. after a deliberate pause."""
        self._next_ns = time.perf_counter_ns() + self.period_ns

    def wait(self) -> Tick:
        """Block until the next deadline, then return how late the wake-up was."""
        deadline = self._next_ns
        now = time.perf_counter_ns()
        sleep_ns = deadline - now - self.spin_ns
        if sleep_ns > 0:
            time.sleep(sleep_ns * 1e-9)
        now = time.perf_counter_ns()
        while now < deadline:
            now = time.perf_counter_ns()
        late_ns = now - deadline
        missed = late_ns // self.period_ns
        self._next_ns = deadline + (missed + 1) * self.period_ns
        lateness_us = late_ns * 1e-3
        self.run_stats.add(lateness_us, missed)
        self.total_stats.add(lateness_us, missed)
        return Tick(deadline_ns=deadline, lateness_us=lateness_us, missed=missed)


def request_realtime(*, priority: int, cpu: int | None) -> str:
    """Ask for SCHED_FIFO at ``priority`` (and pin to ``cpu``); return what was granted.

    Falls back to the normal scheduler when the OS refuses (no CAP_SYS_NICE,
    containers, non-Linux); the caller records the returned text with its figures.
    """
    granted = []
    if priority > 0 and _lock_memory():
        granted.append("memory locked")
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {cpu})
            granted.append(f"cpu {cpu}")
        except OSError as exc:
            granted.append(f"cpu pin refused ({exc.strerror})")
    if priority <= 0:
        return ", ".join(["SCHED_OTHER (not requested)", *granted])
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return ", ".join([f"SCHED_FIFO priority {priority}", *granted])
    except (OSError, AttributeError) as exc:
        reason = getattr(exc, "strerror", None) or type(exc).__name__
        return ", ".join([f"SCHED_OTHER (SCHED_FIFO refused: {reason})", *granted])


def _lock_memory() -> bool:
    """mlockall(MCL_CURRENT | MCL_FUTURE): no page fault ever stalls a period. False if refused."""
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        return int(libc.mlockall(1 | 2)) == 0
    except (OSError, AttributeError):
        return False
