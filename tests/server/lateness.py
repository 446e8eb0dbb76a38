"""The loop's own lateness, read from its ring, and whether a host stall could explain a held-voltage trip.

A shared VM can stall the whole machine for 20 ms and more; the watchdog then rightly faults on the
held voltage (server.rt.watchdog). Tests about another fault (an injected storm, a killed or silent
rig) repeat an attempt only when the ring shows a stall long enough to have reached the limit.
"""

from __future__ import annotations

import numpy as np

from server.lab import LabService
from server.rt.shared import RING_INDEX


def ring_lateness_us(lab: LabService) -> np.ndarray:
    """Per-sample lateness [µs] of the newest run, from the loop's ring (not part of the record)."""
    blocks = lab.engine.blocks
    newest = blocks.latest_row()
    assert newest is not None
    rows = blocks.rows_since(0)[0]
    rows = rows[rows[:, RING_INDEX["serial"]] == newest[RING_INDEX["serial"]]]
    lateness: np.ndarray = rows[:, RING_INDEX["lateness_us"]]
    return lateness


def host_could_trip(lateness_us: np.ndarray, *, sample_time_s: float, hold_limit_s: float) -> bool:
    """Whether the run's own wake-up lateness could have held a voltage past ``hold_limit_s``.

    Recomputed from the ring, independently of :class:`server.rt.watchdog.Watchdog` (which times the
    writes themselves). A stall before a wake-up holds the last voltage one period plus that wake-up's
    lateness; a stall inside a step (between its wake-up and its write) shows only as the next
    wake-up's lateness, up to one period less than the stall: so the hold is at most the largest
    lateness plus two periods.
    """
    return bool(lateness_us.size) and float(lateness_us.max()) * 1e-6 + 2 * sample_time_s > hold_limit_s
