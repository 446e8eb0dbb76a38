"""The loop's CPU: always the highest it may use; other servers' real-time loops are counted, not avoided."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from server.rt.pacer import default_loop_cpu, rt_rivals_per_cpu

linux_affinity = pytest.mark.skipif(not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2,
                                    reason="needs an affinity API and two CPUs")


@linux_affinity
def test_the_loop_keeps_the_highest_cpu() -> None:
    assert default_loop_cpu() == max(os.sched_getaffinity(0))


@linux_affinity
def test_a_pinned_fifo_process_is_counted_as_a_rival_of_its_cpu() -> None:
    cpu = min(os.sched_getaffinity(0))
    code = ("import os, sys, time\n"
            f"os.sched_setaffinity(0, {{{cpu}}})\n"
            "try:\n    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))\n"
            "except OSError:\n    print('refused', flush=True); sys.exit(0)\n"
            "print('ready', flush=True)\nsys.stdin.read()\n")  # sleeps in read until the test closes stdin
    child = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None
        answer = child.stdout.readline().strip()
        if answer == "refused":
            pytest.skip("SCHED_FIFO is not permitted here")
        assert answer == "ready"
        census = rt_rivals_per_cpu(50)
        assert child.pid in census.get(cpu, set())
        assert all(child.pid not in tids for other, tids in census.items() if other != cpu)
        assert child.pid not in rt_rivals_per_cpu(51).get(cpu, set())  # below our priority: no rival
    finally:
        assert child.stdin is not None
        child.stdin.close()
        deadline = time.monotonic() + 10
        while child.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)  # polling the child's exit
        if child.poll() is None:
            child.kill()
        child.wait()
