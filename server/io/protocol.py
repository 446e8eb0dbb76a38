"""The flexarm hardware-bridge wire format (UDP, little-endian; see docs/hardware-protocol.md).

Every datagram starts with an 8-byte header ``magic 'FX' | version u8 | kind u8 | seq u32``.

- measurement (rig -> controller, kind 1): header, ``theta_m f64`` (rad, link side),
  ``gamma_coup f64`` (N m, motor side), ``timestamp f64`` (s, rig clock),
  ``status u32`` (0 = ok, else :class:`RigStatus` bits). 36 bytes.
- command (controller -> rig, kind 2): header, ``voltage f64`` (V),
  ``flags u32`` (:class:`CommandFlags`). 20 bytes.
"""

from __future__ import annotations

import enum
import struct
from typing import NamedTuple

MAGIC = b"FX"
VERSION = 1
KIND_MEASUREMENT = 1
KIND_COMMAND = 2

#: a rig must drop to 0 V (amplifier off) when no command frame has come for this long, in s
#: (docs/hardware-protocol.md); the controller faults before that (server.rt.watchdog.HoldLimit)
RIG_WATCHDOG_TIMEOUT_S = 0.05

HEADER = struct.Struct("<2sBBI")
MEASUREMENT = struct.Struct("<2sBBIdddI")
COMMAND = struct.Struct("<2sBBIdI")


class RigStatus(enum.IntFlag):
    """Fault bits a rig reports in a measurement frame."""

    OK = 0
    SENSOR_FAULT = 1
    AMPLIFIER_FAULT = 2
    ESTOP_PRESSED = 4


class CommandFlags(enum.IntFlag):
    """Bits of a command frame."""

    NONE = 0
    ENABLE = 1  # amplifier enabled; without it the rig must output 0 V
    SYNC = 2  # reply with the current measurement without advancing (first frame of a run)
    RESET = 4  # rig emulator: restart the plant from rest before replying


class MeasurementFrame(NamedTuple):
    seq: int
    theta_m: float
    gamma_coup: float
    timestamp: float
    status: int


class CommandFrame(NamedTuple):
    seq: int
    voltage: float
    flags: int


class FrameError(ValueError):
    """A datagram that is not a valid frame of the expected kind."""


def encode_measurement(frame: MeasurementFrame) -> bytes:
    return MEASUREMENT.pack(MAGIC, VERSION, KIND_MEASUREMENT, frame.seq & 0xFFFFFFFF,
                           frame.theta_m, frame.gamma_coup, frame.timestamp, frame.status)


def encode_command(frame: CommandFrame) -> bytes:
    return COMMAND.pack(MAGIC, VERSION, KIND_COMMAND, frame.seq & 0xFFFFFFFF,
                        frame.voltage, frame.flags)


def _check_header(data: bytes, kind: int, size: int) -> None:
    if len(data) != size:
        raise FrameError(f"expected {size} bytes for kind {kind}, got {len(data)}")
    magic, version, got_kind, _ = HEADER.unpack_from(data)
    if magic != MAGIC or version != VERSION:
        raise FrameError(f"bad magic/version {magic!r}/{version}, expected {MAGIC!r}/{VERSION}")
    if got_kind != kind:
        raise FrameError(f"expected frame kind {kind}, got {got_kind}")


def decode_measurement(data: bytes) -> MeasurementFrame:
    _check_header(data, KIND_MEASUREMENT, MEASUREMENT.size)
    _, _, _, seq, theta_m, gamma, stamp, status = MEASUREMENT.unpack(data)
    return MeasurementFrame(seq, theta_m, gamma, stamp, status)


def decode_command(data: bytes) -> CommandFrame:
    _check_header(data, KIND_COMMAND, COMMAND.size)
    _, _, _, seq, voltage, flags = COMMAND.unpack(data)
    return CommandFrame(seq, voltage, flags)


def parse_address(text: str, *, default_port: int = 9870) -> tuple[str, int]:
    """``"127.0.0.1:9870"`` -> ``("127.0.0.1", 9870)``; a bare host gets ``default_port``."""
    host, sep, port = text.rpartition(":")
    if not sep:
        return text, default_port
    try:
        return host, int(port)
    except ValueError:
        raise ValueError(f"rig address {text!r}: port must be a number, e.g. 127.0.0.1:9870") from None
