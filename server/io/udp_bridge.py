"""The hardware bridge: a :class:`flexarm_core.arm.backend.Backend` that talks UDP to a rig.

Each period the loop calls :meth:`UdpBridge.read`, which drains the socket
without blocking and keeps the newest measurement frame, then
:meth:`UdpBridge.write`, which sends one command frame. Faults are returned as
a status, never raised into the loop: a period with no new frame, a frame with
fault bits set, or a refused socket (rig gone) gives ``Measurement.ok = False``
and sets :attr:`UdpBridge.fault_reason`; the loop's watchdog decides what to do.
Truncated, malformed, duplicated, reordered and stale frames are dropped and counted in
:attr:`UdpBridge.counters` (:mod:`server.io.frame_filter`); a period in which only such
frames arrived reads as "no new frame", so garbage never reaches the controller.
"""

from __future__ import annotations

import math
import select
import socket
import time

from flexarm_core.arm.backend import Measurement
from server.io.frame_filter import FrameCounters, screen
from server.io.protocol import (
    CommandFlags,
    CommandFrame,
    FrameError,
    MeasurementFrame,
    RigStatus,
    decode_measurement,
    encode_command,
)


class RigUnavailableError(ConnectionError):
    """The rig did not answer the sync frame at the start of a run."""


class UdpBridge:
    """Backend for a rig speaking the flexarm UDP protocol (docs/hardware-protocol.md).

    Parameters
    ----------
    address : tuple[str, int]
        The rig's (host, port).
    sync_timeout_s : float, keyword-only
        How long to wait for the rig's reply to the sync frame, in s.
    read_timeout_s : float, keyword-only
        When no new frame is there at read time, wait this long for one (a DAQ read
        with a timeout), in s; keep it well under the sample time. 0 = never wait.
    """

    name = "udp-bridge"

    def __init__(self, address: tuple[str, int], *, sync_timeout_s: float = 1.0,
                 read_timeout_s: float = 0.0) -> None:
        self.address = address
        self.read_timeout_s = read_timeout_s
        self.fault_reason: str | None = None
        self.frames_received = 0
        self.counters = FrameCounters()
        self.last_voltage = 0.0
        self._seq = 0
        self._last: MeasurementFrame | None = None
        self._unread = False
        self._send_error: str | None = None
        self._t0 = 0.0
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.connect(address)
        self._sync(sync_timeout_s)
        self._sock.setblocking(False)

    def _send(self, voltage: float, flags: CommandFlags) -> None:
        self._seq += 1
        try:
            self._sock.send(encode_command(CommandFrame(self._seq, voltage, int(flags))))
        except OSError as exc:  # ECONNREFUSED: the rig's port is closed
            self._send_error = f"cannot send to rig at {self._where()}: {exc.strerror or exc}"

    def _where(self) -> str:
        return f"{self.address[0]}:{self.address[1]}"

    def _sync(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            self._send(0.0, CommandFlags.SYNC | CommandFlags.RESET)
            self._sock.settimeout(max(min(0.1, deadline - time.monotonic()), 1e-3))
            try:
                frame = decode_measurement(self._sock.recv(64))
                if not math.isfinite(frame.theta_m + frame.gamma_coup + frame.timestamp):
                    self.counters.malformed += 1  # garbage as sample 0: wait for a real reply
                    raise FrameError("non-finite value in the rig's sync reply")
                break
            except (TimeoutError, ConnectionRefusedError, FrameError):
                if time.monotonic() >= deadline:
                    self._sock.close()
                    raise RigUnavailableError(
                        f"no reply from a rig at {self._where()} within {timeout_s:g} s"
                        " (start one with `flexarm rig`)"
                    ) from None
        self._last = frame
        self._t0 = frame.timestamp
        self._unread = True  # the sync reply is sample 0: the first read returns it
        self.fault_reason = None

    def read(self) -> Measurement:
        """The newest frame received since the last call; ``ok=False`` if none or faulty."""
        newest: MeasurementFrame | None = None
        socket_error: str | None = self._send_error
        self._send_error = None
        while True:
            try:
                data = self._sock.recv(64)
            except BlockingIOError:
                break
            except OSError as exc:
                socket_error = f"rig at {self._where()} unreachable: {exc.strerror or exc}"
                break
            last = self._last
            assert last is not None
            frame = screen(data, newest or last, self.counters)
            if frame is not None:
                newest = frame
        last = self._last
        assert last is not None
        if newest is None and self._unread:  # sample 0: the answer to the sync frame
            self._unread = False
            return Measurement(0.0, last.theta_m, last.gamma_coup, last.status == RigStatus.OK)
        self._unread = False
        if newest is None and socket_error is None and self.read_timeout_s > 0:
            ready, _, _ = select.select([self._sock], [], [], self.read_timeout_s)
            if ready:
                return self.read()
        if newest is None:
            dropped = f" ({self.counters.dropped} bad frames dropped so far)" if self.counters.dropped else ""
            self.fault_reason = socket_error or f"no new measurement frame from the rig this period{dropped}"
            return Measurement(last.timestamp - self._t0, last.theta_m, last.gamma_coup, False)
        self._last = newest
        self.frames_received += 1
        if newest.status != RigStatus.OK:
            self.fault_reason = f"rig reports {RigStatus(newest.status)!r}"
            return Measurement(newest.timestamp - self._t0, newest.theta_m, newest.gamma_coup, False)
        self.fault_reason = None
        return Measurement(newest.timestamp - self._t0, newest.theta_m, newest.gamma_coup, True)

    def write(self, voltage: float) -> None:
        self.last_voltage = voltage
        self._send(voltage, CommandFlags.ENABLE)

    def close(self) -> None:
        """Command 0 V with the amplifier disabled, then close the socket."""
        self.last_voltage = 0.0
        self._send(0.0, CommandFlags.NONE)
        self._sock.close()

    def truth(self) -> None:
        return None

    def set_tip_mass(self, tip_mass: float) -> None:
        raise NotImplementedError(
            "the payload of a real arm changes by hand; mount it, then POST /api/run/reidentify"
        )
