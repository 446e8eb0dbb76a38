"""An idle loop idles (issue 10, finding 7): the loop process without a run costs almost no CPU.

Measured as the loop process's own CPU time (utime + stime from /proc/<pid>/stat) over a
window: a resource bound, not a wall-clock one. A busy machine makes the window's wall time
longer for the same work; it cannot make our process burn more CPU while it is blocked.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from server.rt import messages as m
from server.rt.engine import Engine

WINDOW_S = 3.0
# The target is 2 % of a core; 20 wake-ups a second (one heartbeat each 50 ms) measure
# ~0.1-0.5 % here. 5 % leaves room for a loaded 2-core machine (a wake-up costs more when the
# caches are cold) and is still ten times below today's spinning idle loop (~54 % of a core).
IDLE_CPU_BOUND = 0.05
# the bound is for a loaded machine, not for one that also runs another worker's tests
pytestmark = pytest.mark.timing


def cpu_seconds(pid: int) -> float:
    """utime + stime of ``pid`` in s (fields 14 and 15 of /proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_idle_loop_uses_under_the_bound() -> None:
    engine = Engine(m.LoopSpec(), on_rows=lambda serial, rows: None, on_run_ended=lambda ev: None)
    engine.start()
    try:
        pid = engine.pid
        assert pid is not None
        fractions = []
        for _ in range(2):  # two windows: a one-off cost (start-up) cannot pass for the idle cost
            cpu0, wall0 = cpu_seconds(pid), time.monotonic()
            beat = engine.status()["heartbeat"]
            time.sleep(WINDOW_S)  # a measurement window, not a wait for a condition
            fractions.append((cpu_seconds(pid) - cpu0) / (time.monotonic() - wall0))
            assert engine.status()["heartbeat"] > beat  # it is alive and publishing, just not spinning
        print(f"idle loop CPU: {[f'{100 * f:.2f} %' for f in fractions]} of a core")
        assert float(np.min(fractions)) < IDLE_CPU_BOUND, fractions
        assert engine.alive
    finally:
        engine.stop()
