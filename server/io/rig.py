"""A rig emulator: the core's simulated arm behind the UDP protocol, in its own process.

It steps the plant once per command frame it receives (hardware-in-the-loop in
lock step): command seq k holds its voltage for one sample, the plant advances
by ``run.sample_time`` and the rig answers with the measurement of the new
sample. A ``SYNC`` frame is answered without advancing (``RESET`` first puts the
plant back at rest), so the controller can fetch sample 0. A real rig streams on
its own clock instead; the bridge handles both, since it only keeps the newest frame.
"""

from __future__ import annotations

import contextlib
import socket
import threading

import numpy as np

from flexarm_core.arm.backend import SimulatedArm
from flexarm_core.config.params import Config
from server.io.protocol import (
    CommandFlags,
    FrameError,
    MeasurementFrame,
    decode_command,
    encode_measurement,
)


class RigEmulator:
    """Serves one simulated arm on a UDP port.

    Parameters
    ----------
    config : Config
        Plant, sensor and sample-time parameters of the emulated arm.
    address : tuple[str, int], keyword-only
        Where to bind; port 0 picks a free one (see :attr:`address` after construction).
    seed : int, keyword-only
        Seed of the sensor-noise generator; a ``RESET`` frame restarts it.
    mute_after : int or None, keyword-only
        Stop answering after this many commands (a pulled cable), still logging what arrives.
    """

    def __init__(self, config: Config, *, address: tuple[str, int], seed: int = 0,
                 mute_after: int | None = None) -> None:
        self.config = config
        self.seed = seed
        self.mute_after = mute_after
        self.after_mute: list[tuple[float, int]] = []  # (voltage V, flags) received while mute
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(address)
        self._sock.settimeout(0.2)
        self.address: tuple[str, int] = self._sock.getsockname()
        self.commands_received = 0
        self.last_voltage = 0.0
        self._seq = 0
        self._arm = self._new_arm()
        self._stop = threading.Event()

    def _new_arm(self) -> SimulatedArm:
        return SimulatedArm(self.config, np.random.default_rng(self.seed))

    def _measurement(self) -> bytes:
        meas = self._arm.read()
        self._seq += 1
        return encode_measurement(MeasurementFrame(self._seq, meas.theta_m, meas.gamma_coup, meas.t, 0))

    def handle(self, data: bytes) -> bytes | None:
        """Answer one datagram (a command frame) with a measurement frame, or None if invalid."""
        try:
            command = decode_command(data)
        except FrameError:
            return None
        self.commands_received += 1
        flags = CommandFlags(command.flags)
        if self.mute_after is not None and self.commands_received > self.mute_after:
            self.after_mute.append((command.voltage, int(flags)))
            return None
        if CommandFlags.RESET in flags:
            self._arm = self._new_arm()
        if CommandFlags.SYNC not in flags:
            voltage = command.voltage if CommandFlags.ENABLE in flags else 0.0
            self.last_voltage = voltage
            self._arm.write(voltage)
        return self._measurement()

    def serve_forever(self) -> None:
        """Answer frames until :meth:`stop` is called."""
        while not self._stop.is_set():
            try:
                data, peer = self._sock.recvfrom(64)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    break
                continue
            reply = self.handle(data)
            if reply is not None:
                with contextlib.suppress(OSError):  # the controller went away; serve the next one
                    self._sock.sendto(reply, peer)

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        self.stop()
        self._sock.close()
