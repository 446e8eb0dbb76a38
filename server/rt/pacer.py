"""Absolute-deadline pacing: sleep most of the period, spin the last bit, count overruns.

Deadlines are ``t0 + k * period`` on the monotonic clock, so the error of one
period never accumulates. ``time.sleep`` on a loaded machine overshoots by up to
milliseconds; sleeping until ``spin_s`` before the deadline and then spinning
holds the wake-up to microseconds. A period woken more than one period late is
*missed*: the pacer skips ahead to the next deadline still in the future (as
ros2_control's manager does) instead of running a burst of catch-up periods.

The spin costs CPU (a 1 ms spin in a 2 ms period is half a core), so it can be made
*adaptive* (``adaptive=True``): the pacer measures how far each sleep overshoots its target
and spins only a high percentile of the recent overshoot plus a margin, capped at ``spin_s``.
It is off by default: measured on a heavily shared VM it saved little CPU and lost the p99
under load (bench/bench_loop_latency.py prints both side by side).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from server.rt.timing import LatenessHistogram

OVERSHOOT_WINDOW = 1000  # sleeps remembered for sizing the spin (2 s at 2 ms)
RESIZE_EVERY = 250  # periods between spin resizes
OVERSHOOT_QUANTILE = 99.9  # of the window: the 2nd-largest overshoot of the last 1000
SPIN_MARGIN_NS = 100_000  # added to the quantile: a sleep may overshoot a little more than seen
MIN_SPIN_NS = 50_000  # never less: the first wake-up after an idle spell overshoots the most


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
    adaptive : bool, keyword-only
        Size the spin from the measured sleep overshoot (see the module docstring), at most
        ``spin_s``; False (default) spins ``spin_s`` every period.
    """

    def __init__(self, period_s: float, *, spin_s: float = 1e-3, adaptive: bool = False) -> None:
        self.period_ns = round(period_s * 1e9)
        self._spin_request_ns = round(spin_s * 1e9)
        self.adaptive = adaptive and spin_s > 0
        self.spin_ns = self._spin_cap()  # start at the cap until overshoot has been measured
        self.run_stats = LatenessHistogram()
        self.total_stats = LatenessHistogram()
        self._overshoot_ns = np.zeros(OVERSHOOT_WINDOW, dtype=np.int64)
        self._sleeps = 0
        self._next_ns = time.perf_counter_ns() + self.period_ns
        self._woke_ns = 0  # the last wake-up (ns); 0 after a re-anchor: no period's work to measure yet
        self._woke_cpu_ns = 0  # this thread's CPU time at that wake-up (ns)

    def _spin_cap(self) -> int:
        return min(self._spin_request_ns, self.period_ns // 2)

    def set_period(self, period_s: float) -> None:
        """Change the period from the next deadline on (between runs)."""
        self.period_ns = round(period_s * 1e9)
        self.spin_ns = min(self.spin_ns, self._spin_cap()) if self.adaptive else self._spin_cap()
        self.reanchor()

    def reanchor(self) -> None:
        """Restart the deadline grid one period from now, e.g. after a deliberate pause."""
        self._next_ns = time.perf_counter_ns() + self.period_ns
        self._woke_ns = 0

    def wait(self) -> Tick:
        """Block until the next deadline, then return how late the wake-up was.

        Called right after a period's work, so its entry time ends that work. The periods that work's
        CPU time alone runs past are the loop's own misses (``TimingFigures.own_missed``); the rest, a
        pause of the CPU during the work included, are the wait's: the machine's.
        """
        deadline = self._next_ns
        now = time.perf_counter_ns()
        work_us, own_missed = 0.0, 0
        if self._woke_ns:
            work_us = (now - self._woke_ns) * 1e-3
            own_end_ns = self._woke_ns + time.thread_time_ns() - self._woke_cpu_ns
            own_missed = max(own_end_ns - deadline, 0) // self.period_ns
        sleep_ns = deadline - now - self.spin_ns
        if sleep_ns > 0:
            time.sleep(sleep_ns * 1e-9)
            now = time.perf_counter_ns()
            if self.adaptive:
                self._account_overshoot(now - (deadline - self.spin_ns))
        else:
            now = time.perf_counter_ns()
        while now < deadline:
            now = time.perf_counter_ns()
        late_ns = now - deadline
        missed = late_ns // self.period_ns
        own_missed = min(own_missed, missed)  # the CPU clock and this one may differ by a tick at a boundary
        self._next_ns = deadline + (missed + 1) * self.period_ns
        lateness_us = late_ns * 1e-3
        self.run_stats.add(lateness_us, missed, own_missed=own_missed, work_us=work_us)
        self.total_stats.add(lateness_us, missed, own_missed=own_missed, work_us=work_us)
        self._woke_ns, self._woke_cpu_ns = now, time.thread_time_ns()
        return Tick(deadline_ns=deadline, lateness_us=lateness_us, missed=missed)

    def _account_overshoot(self, overshoot_ns: int) -> None:
        self._overshoot_ns[self._sleeps % OVERSHOOT_WINDOW] = overshoot_ns
        self._sleeps += 1
        if self._sleeps % RESIZE_EVERY == 0 and self._sleeps >= OVERSHOOT_WINDOW:
            high = float(np.percentile(self._overshoot_ns, OVERSHOOT_QUANTILE))
            self.spin_ns = int(min(max(high + SPIN_MARGIN_NS, MIN_SPIN_NS), self._spin_cap()))


def default_loop_cpu() -> int | None:
    """The CPU the loop keeps when none is configured, on a machine with two or more (job processes then keep
    off it: server.jobs.manager.worker_cpus): the highest-numbered this process may use; None (not pinned) on
    one CPU or without an affinity API.

    Always the same one, even when another server's SCHED_FIFO loop is pinned there
    (:func:`rt_rivals_per_cpu` counts them for the benches): choosing a free CPU instead put two servers' loops
    on both CPUs of a 2-core machine, and a fast-mode run on each left nothing for the API processes and
    the browsers (in the test suite, a loop command unanswered for 5 s and browser waits timing out).
    """
    if not hasattr(os, "sched_getaffinity"):
        return None
    allowed = os.sched_getaffinity(0)
    return max(allowed) if len(allowed) >= 2 else None


def rt_rivals_per_cpu(priority: int) -> dict[int, set[int]]:
    """Per CPU, the threads of other user processes under SCHED_FIFO or SCHED_RR at ``priority`` or above
    that are pinned to it alone (read from /proc and the kernel: empty where that cannot be read). A thread
    free to run on several CPUs goes where there is room, so it is nobody's rival."""
    census: dict[int, set[int]] = {}
    proc = Path("/proc")
    if not proc.is_dir():
        return census
    me = os.getpid()
    for entry in proc.iterdir():
        if not entry.name.isdigit() or int(entry.name) == me:
            continue
        try:
            if not (entry / "cmdline").read_bytes():  # a kernel thread (per-CPU ones sit on every CPU alike)
                continue
            for task in (entry / "task").iterdir():
                tid = int(task.name)
                if (os.sched_getscheduler(tid) in (os.SCHED_FIFO, os.SCHED_RR)
                        and os.sched_getparam(tid).sched_priority >= priority
                        and len(cpus := os.sched_getaffinity(tid)) == 1):
                    census.setdefault(next(iter(cpus)), set()).add(tid)
        except (OSError, ValueError):  # gone meanwhile, or not ours to read
            continue
    return census


def request_realtime(*, priority: int, cpu: int | None, auto_pin: bool = False) -> str:
    """Ask for SCHED_FIFO at ``priority`` (and pin to ``cpu``); return what was granted.

    Falls back to the normal scheduler when the OS refuses (no CAP_SYS_NICE,
    containers, non-Linux); the caller records the returned text with its figures.
    ``auto_pin``: with no ``cpu`` and SCHED_FIFO granted, pin to :func:`default_loop_cpu`
    (a SCHED_OTHER process is better left free to move to whichever CPU is idle).
    """
    granted = []
    if priority > 0 and _lock_memory():
        granted.append("memory locked")
    scheduler = _set_fifo(priority)
    if cpu is None and auto_pin and scheduler.startswith("SCHED_FIFO"):
        cpu = default_loop_cpu()
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {cpu})
            granted.append(f"cpu {cpu}")
        except OSError as exc:
            granted.append(f"cpu pin refused ({exc.strerror})")
    return ", ".join([scheduler, *granted])


def _set_fifo(priority: int) -> str:
    if priority <= 0:
        return "SCHED_OTHER (not requested)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return f"SCHED_FIFO priority {priority}"
    except (OSError, AttributeError) as exc:
        reason = getattr(exc, "strerror", None) or type(exc).__name__
        return f"SCHED_OTHER (SCHED_FIFO refused: {reason})"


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


def run_scheduler(granted: str, *, fast: bool) -> str:
    """What a run ran under: the loop's ``granted`` class, or the ordinary one for a fast run (RealtimeClass)."""
    if fast and granted.startswith(("SCHED_FIFO", "SCHED_RR")):
        return f"SCHED_OTHER (a fast run; the loop's own between runs: {granted})"
    return granted


class RealtimeClass:
    """The loop's real-time class, set aside for a fast-mode run and taken back when it ends.

    A fast run has no deadline and never sleeps: under SCHED_FIFO it would hold its CPU for the whole
    run, and another server's loop pinned there (same priority: no time slices) would not get a
    period in until it ended. At the ordinary class it takes what the CPU has to spare.
    """

    def __init__(self) -> None:
        self._held: tuple[int, os.sched_param] | None = None

    def set_aside(self) -> None:
        if not hasattr(os, "sched_getscheduler") or self._held is not None:
            return
        policy = os.sched_getscheduler(0)
        if policy in (os.SCHED_FIFO, os.SCHED_RR):
            param = os.sched_getparam(0)
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            self._held = (policy, param)

    def take_back(self) -> None:
        if self._held is None:
            return
        policy, param = self._held
        self._held = None
        # granted at start under the same limits: dropping it is always allowed, so is taking it back
        os.sched_setscheduler(0, policy, param)
