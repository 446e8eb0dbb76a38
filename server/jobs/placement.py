"""Where the loop and the job processes run: CPU sets and scheduling, read from the kernel.

The loop (SCHED_FIFO where permitted) keeps a CPU of its own on a machine with more than one
(:func:`server.rt.pacer.default_loop_cpu`); job processes keep off it (:func:`server.jobs.manager.worker_cpus`)
and run at nice +10 under SCHED_BATCH (:func:`server.jobs.guard.lower_priority`). ``GET /api/state``
reports both as :class:`server.lab.state.Placement` from what the kernel says of the processes, not
from what was asked.
"""

from __future__ import annotations

import contextlib
import os
from typing import Any

from server.jobs.guard import WORKER_NICE
from server.jobs.manager import JobManager, worker_cpus

_POLICIES = {getattr(os, name): name for name in ("SCHED_OTHER", "SCHED_BATCH", "SCHED_IDLE", "SCHED_FIFO", "SCHED_RR")
             if hasattr(os, name)}


def loop_cpus(pid: int | None) -> set[int]:
    """The CPUs the loop process ``pid`` may run on (empty when unknown: no loop, or no affinity API)."""
    if pid is None or not hasattr(os, "sched_getaffinity"):
        return set()
    try:
        return set(os.sched_getaffinity(pid))
    except OSError:  # the loop process has just ended
        return set()


def _policy(pid: int) -> str:
    try:
        policy = os.sched_getscheduler(pid)
        name = _POLICIES.get(policy, str(policy))
        if name in ("SCHED_FIFO", "SCHED_RR"):
            name += f" priority {os.sched_getparam(pid).sched_priority}"
        return name
    except (OSError, AttributeError):
        return "unknown"


def describe(loop_pid: int | None, jobs: JobManager) -> dict[str, Any]:
    """``{"loop": {...}, "workers": {...}}`` for :class:`server.lab.state.Placement`.

    ``workers`` is what a job process gets at its spawn (its CPU set, nice, policy), and
    ``running`` the pids of those running now, each as the kernel reports it."""
    loop = {"pid": loop_pid, "cpus": sorted(loop_cpus(loop_pid)),
            "policy": _policy(loop_pid) if loop_pid is not None else "no loop process"}
    planned = worker_cpus(jobs.avoid_cpus())
    running = []
    for pid in jobs.running_pids():
        with contextlib.suppress(OSError):
            running.append({"pid": pid, "cpus": sorted(os.sched_getaffinity(pid)),
                            "nice": os.getpriority(os.PRIO_PROCESS, pid), "policy": _policy(pid)})
    workers = {"cpus": sorted(planned) if planned is not None else [], "nice": os.nice(0) + WORKER_NICE,
               "policy": "SCHED_BATCH", "running": running}
    return {"loop": loop, "workers": workers}
