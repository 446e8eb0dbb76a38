"""The rig's health between two slots: frames arriving, and the encoder at rest at 0 V.

:func:`probe_rest` runs in the reset gap, when no run drives the rig (the loop's bridge is
closed: it sent 0 V with the amplifier disabled). It sends the rig a command frame of 0 V with
the amplifier disabled (flags 0, docs/hardware-protocol.md) every sample time, which also keeps
the rig's own watchdog fed, and reads the measurement frames that come back: the rig is healthy
when frames arrive for at least half the frames sent and the motor angle has stayed within
:data:`REST_SPAN_QUANTA` encoder steps for :data:`REST_WINDOW_S`. The lock-step emulator advances
its plant on each frame (at 0 V, so a moving arm comes to rest as a real one would); a rig that
streams on its own clock answers all the same.
"""

from __future__ import annotations

import contextlib
import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass

from server.io.protocol import CommandFlags, CommandFrame, FrameError, decode_measurement, encode_command

#: how long the motor angle must stay still to count as at rest [s]: three times the motor's viscous
#: time constant at 0 V (1/B = 66 ms for the paper's motor), so a motor still coasting is seen moving
REST_WINDOW_S = 0.2
#: readings the window needs to judge rest: one every 10 ms, a tenth of the 2 ms rate (the probe's thread
#: is paced by sleeps, slower on a loaded host; a coasting motor moves many encoder steps in 10 ms)
REST_MIN_READINGS = 20
#: at rest: the motor angle spans at most this many encoder steps over the window (a still arm at a
#: code boundary flickers one step; one more for a rig's electrical noise)
REST_SPAN_QUANTA = 2
#: the longest a gap waits for the arm to come to rest [s] before the rig fails its check
REST_MAX_S = 3.0


@dataclass(frozen=True)
class RigHealth:
    """One health check: ``ok``, or ``reason`` why not; the frames it sent and got, the motor angle's
    span over the last window [rad] and how long the arm took to come to rest [s]."""

    ok: bool
    reason: str
    sent: int
    received: int
    span_rad: float | None
    rest_after_s: float | None

    def as_dict(self) -> dict[str, object]:
        return {"ok": self.ok, "reason": self.reason or None, "frames_sent": self.sent,
                "frames_received": self.received, "theta_m_span_rad": self.span_rad,
                "rest_after_s": self.rest_after_s}


def probe_rest(address: tuple[str, int], *, sample_time_s: float, quantum_rad: float,
               max_s: float = REST_MAX_S, window_s: float = REST_WINDOW_S,
               clock: Callable[[], float] = time.monotonic) -> RigHealth:
    """Hold the rig at 0 V (amplifier disabled) until its motor angle is at rest, at most ``max_s``."""
    where = f"{address[0]}:{address[1]}"
    tolerance = max(REST_SPAN_QUANTA * quantum_rad, 1e-9)
    samples: list[tuple[float, float]] = []  # (clock s, theta_m rad)
    sent = seq = 0
    start = clock()
    problem = ""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.connect(address)
        sock.setblocking(False)
        while True:
            now = clock()
            seq += 1
            try:
                sock.send(encode_command(CommandFrame(seq, 0.0, int(CommandFlags.NONE))))
                sent += 1
            except OSError as exc:
                problem = f"cannot send to the rig at {where}: {exc.strerror or exc}"
            time.sleep(sample_time_s)
            while True:
                try:
                    frame = decode_measurement(sock.recv(64))
                except (BlockingIOError, FrameError):
                    break
                except OSError as exc:  # ECONNREFUSED: nothing listens there
                    problem = f"the rig at {where} is unreachable: {exc.strerror or exc}"
                    break
                if math.isfinite(frame.theta_m) and frame.status == 0:
                    samples.append((clock(), frame.theta_m))
            recent = [theta for t, theta in samples if t >= clock() - window_s]
            settled = (now - start >= window_s and len(recent) >= REST_MIN_READINGS
                       and max(recent) - min(recent) <= tolerance)
            if settled or now - start >= max_s:
                break
    finally:
        with contextlib.suppress(OSError):
            sock.close()
    recent = [theta for t, theta in samples if t >= clock() - window_s]
    span = max(recent) - min(recent) if recent else None
    elapsed = clock() - start
    if not samples:
        reason = problem or f"no frames from the rig at {where} in {elapsed:.1f} s"
        return RigHealth(False, reason, sent, 0, None, None)
    if len(samples) < 0.5 * sent:
        return RigHealth(False, f"the rig at {where} answered {len(samples)} of {sent} frames", sent,
                         len(samples), span, None)
    if span is None or span > tolerance:
        moved = "no frame" if span is None else f"{span:.2g} rad"
        return RigHealth(False, f"the encoder did not come to rest within {max_s:g} s at 0 V ({moved} over the "
                                f"last {window_s:g} s; at rest is within {tolerance:.2g} rad)",
                         sent, len(samples), span, None)
    return RigHealth(True, "", sent, len(samples), span, elapsed)
