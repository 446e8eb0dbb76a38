"""Screening of incoming measurement frames: what the bridge keeps, and counts of what it drops.

A datagram is *truncated* (shorter than a measurement frame), *malformed* (wrong size, magic,
version or kind, or a non-finite value), a *duplicate* (the same seq as the newest kept), or
*stale* (an older seq, or a newer seq whose rig timestamp does not advance: a reordered or
replayed frame). None of these reaches the controller; only a frame that advances both the
sequence number and the rig clock does.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from server.io.protocol import MEASUREMENT, FrameError, MeasurementFrame, decode_measurement

#: seq is u32 and wraps: a frame is newer if it is at most half the range ahead (RFC 1982 serial arithmetic)
_HALF_SEQ = 1 << 31


@dataclass
class FrameCounters:
    """Datagrams seen by the bridge since it was made, by what became of them."""

    accepted: int = 0
    truncated: int = 0
    malformed: int = 0
    duplicate: int = 0
    stale: int = 0

    @property
    def dropped(self) -> int:
        return self.truncated + self.malformed + self.duplicate + self.stale

    def as_dict(self) -> dict[str, int]:
        return {**asdict(self), "dropped": self.dropped}


def is_newer(seq: int, than: int) -> bool:
    """``seq`` follows ``than`` in u32 serial-number order (so 0 follows 2**32 - 1)."""
    return 0 < (seq - than) % (1 << 32) < _HALF_SEQ


def screen(data: bytes, newest: MeasurementFrame, counters: FrameCounters) -> MeasurementFrame | None:
    """The frame in ``data`` if it is valid and newer than ``newest``; else None, counted.

    Raises nothing: a rig (or anyone spoofing it) cannot make the bridge throw.
    """
    if len(data) < MEASUREMENT.size:
        counters.truncated += 1
        return None
    try:
        frame = decode_measurement(data)
    except FrameError:
        counters.malformed += 1
        return None
    if not all(math.isfinite(x) for x in (frame.theta_m, frame.gamma_coup, frame.timestamp)):
        counters.malformed += 1
        return None
    if frame.seq == newest.seq:
        counters.duplicate += 1
        return None
    if not is_newer(frame.seq, newest.seq) or frame.timestamp <= newest.timestamp:
        counters.stale += 1
        return None
    counters.accepted += 1
    return frame
