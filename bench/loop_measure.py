"""What bench_loop_latency.py measures a loop with: a process's CPU, the machine's load, and the floor
(the bare pacer in a SCHED_FIFO process, no control work)."""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import time
from pathlib import Path
from typing import Any

from server.rt.pacer import Pacer, rt_rivals_per_cpu


# ---- CPU ---------------------------------------------------------------------------------------
def cpu_seconds(pid: int) -> float:
    """utime + stime of ``pid`` in s (fields 14 and 15 of /proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class CpuWindow:
    """CPU of ``pid`` over a ``with`` block, as a percentage of one core."""

    def __init__(self, pid: int) -> None:
        self.pid = pid

    def __enter__(self) -> CpuWindow:
        self.cpu0, self.wall0 = cpu_seconds(self.pid), time.monotonic()
        return self

    def __exit__(self, *exc: object) -> None:
        self.percent = 100 * (cpu_seconds(self.pid) - self.cpu0) / (time.monotonic() - self.wall0)


def machine_load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.1f} (1 min), {five:.1f} (5 min) on {os.cpu_count()} CPUs"


# ---- the floor ------------------------------------------------------------------------------
def _floor_main(seconds: float, sample_time: float, spin_s: float, out: Any, cpu: int | None = None) -> None:
    from server.rt.pacer import request_realtime

    request_realtime(priority=50, cpu=cpu)
    pacer = Pacer(sample_time, spin_s=spin_s, adaptive=False)
    end = time.monotonic() + seconds
    cpu0, wall0 = time.process_time(), time.monotonic()
    while time.monotonic() < end:
        pacer.wait()
    figures = pacer.run_stats.figures().as_dict()
    figures["cpu_percent"] = 100 * (time.process_time() - cpu0) / (time.monotonic() - wall0)
    out.put(figures)


def floor_loop(seconds: float, sample_time: float, *, spin_s: float, cpu: int | None = None) -> dict[str, Any]:
    """The machine's floor: the bare pacer (fixed spin), no control work, in a SCHED_FIFO process
    (pinned to ``cpu`` if given)."""
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    proc = ctx.Process(target=_floor_main, args=(seconds, sample_time, spin_s, out, cpu))
    proc.start()
    figures: dict[str, Any] = out.get(timeout=seconds + 60)
    proc.join(10)
    return figures


# ---- what else may run on the loop's CPU ------------------------------------------------------
def rt_rivals(cpu: int, *, exclude: set[int], priority: int = 50) -> int:
    """Threads of other user processes under SCHED_FIFO/RR at ``priority`` or above pinned to ``cpu``
    (:func:`server.rt.pacer.rt_rivals_per_cpu`), the processes ``exclude`` left out: none of them waits for
    a loop at that priority, so each one's work delays its wake-ups. On the shared machine these are
    other sessions' loops."""
    mine: set[int] = set()
    for pid in exclude:
        with contextlib.suppress(OSError):
            mine |= {int(task.name) for task in Path(f"/proc/{pid}/task").iterdir()}
    return len(rt_rivals_per_cpu(priority).get(cpu, set()) - mine)
