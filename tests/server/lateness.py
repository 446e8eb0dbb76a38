"""The loop's own lateness, read from its ring, and the watchdog's rule applied to it independently.

A shared VM can stall the whole machine for 20 ms and more; by its rule the watchdog then rightly
trips on the loop's missed deadlines. Tests about another fault (an injected storm, a killed or
silent rig) repeat an attempt only when the ring shows that the host's stall reached the limit.
"""

from __future__ import annotations

import numpy as np

from server.lab import Lab
from server.rt.shared import RING_INDEX


def ring_lateness_us(lab: Lab) -> np.ndarray:
    """Per-sample lateness [µs] of the newest run, from the loop's ring (not part of the record)."""
    blocks = lab.engine.blocks
    newest = blocks.latest_row()
    assert newest is not None
    rows = blocks.rows_since(0)[0]
    rows = rows[rows[:, RING_INDEX["serial"]] == newest[RING_INDEX["serial"]]]
    lateness: np.ndarray = rows[:, RING_INDEX["lateness_us"]]
    return lateness


def host_tripped(lateness_us: np.ndarray, *, sample_time_s: float, limit: int) -> bool:
    """Whether the run's own lateness, counted by the watchdog's rule, reached ``limit`` at some sample.

    Recomputed from the ring, independently of :class:`server.rt.watchdog.Watchdog`: each late
    sample counts itself plus the whole periods it skipped; one on-time sample clears the count.
    """
    bad = 0
    for late in lateness_us:
        missed = int(late // (sample_time_s * 1e6))
        bad = 0 if missed == 0 else bad + 1 + missed
        if bad >= limit:
            return True
    return False
