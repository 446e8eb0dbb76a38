"""Crafted datagrams at the hardware bridge on 127.0.0.1: truncated, malformed, non-finite,
duplicated, reordered and stale frames are counted and dropped; they never raise, never reach
the controller as a measurement, and so never turn into a voltage command."""

from __future__ import annotations

import math
import socket
import struct
import threading
from collections.abc import Iterator

import numpy as np
import pytest

from flexarm_core import Config
from flexarm_core.arm.backend import Measurement
from server.io.frame_filter import FrameCounters, is_newer, screen
from server.io.protocol import (
    MEASUREMENT,
    CommandFlags,
    MeasurementFrame,
    decode_command,
    encode_measurement,
)
from server.io.rig import RigEmulator
from server.io.udp_bridge import UdpBridge
from tests.server.conftest import wait_for


class FakeRig:
    """A socket on 127.0.0.1 that answers the bridge's sync frame, then sends what the test says."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(5.0)
        self.address: tuple[str, int] = self.sock.getsockname()
        self.peer: tuple[str, int] | None = None
        self._thread = threading.Thread(target=self._answer_sync, daemon=True)
        self._thread.start()

    def _answer_sync(self) -> None:
        data, self.peer = self.sock.recvfrom(64)
        assert CommandFlags.SYNC in CommandFlags(decode_command(data).flags)
        self.sock.sendto(encode_measurement(MeasurementFrame(100, 0.0, 0.0, 10.0, 0)), self.peer)

    def send(self, data: bytes) -> None:
        assert self.peer is not None
        self.sock.sendto(data, self.peer)


@pytest.fixture
def rig_and_bridge() -> Iterator[tuple[FakeRig, UdpBridge]]:
    rig = FakeRig()
    bridge = UdpBridge(rig.address, sync_timeout_s=5.0)
    assert bridge.read().ok  # sample 0: the sync reply
    yield rig, bridge
    bridge.close()
    rig.sock.close()


def frame(seq: int, theta: float = 0.01, stamp: float | None = None) -> bytes:
    return encode_measurement(MeasurementFrame(seq, theta, 1e-3, 10.0 + 0.002 * (seq - 100) if stamp is None
                                               else stamp, 0))


def read_when_counted(bridge: UdpBridge, total: int) -> list[Measurement]:
    """Read until the bridge has screened ``total`` datagrams (poll; loopback delivery is not instant)."""
    out: list[Measurement] = []

    def probe() -> bool:
        out.append(bridge.read())
        c = bridge.counters
        return c.accepted + c.dropped >= total
    wait_for(probe, timeout_s=5, what=f"{total} datagrams at the bridge")
    return out


def test_garbage_is_counted_and_never_becomes_a_measurement(rig_and_bridge: tuple[FakeRig, UdpBridge]) -> None:
    rig, bridge = rig_and_bridge
    good = frame(101, theta=0.02)
    garbage = [
        b"", b"F", good[:20], good[:-1],  # 4 truncated
        good + b"\x00", b"XX" + good[2:], good[:2] + b"\x09" + good[3:],  # size, magic, version
        good[:3] + b"\x02" + good[4:],  # kind 2 (a command) where a measurement belongs
        frame(101, theta=math.nan), frame(101, theta=math.inf), frame(101, stamp=math.nan),  # 8 malformed
        bytes(np.random.default_rng(0).integers(0, 256, MEASUREMENT.size, dtype=np.uint8)),  # noise: malformed
    ]
    for data in garbage:
        rig.send(data)
    reads = read_when_counted(bridge, len(garbage))
    assert all(not m.ok for m in reads) and all(m.theta_m == 0.0 for m in reads)  # last good value, flagged
    assert bridge.counters.as_dict() == {"accepted": 0, "truncated": 4, "malformed": 8, "duplicate": 0,
                                         "stale": 0, "dropped": 12}
    assert "12 bad frames dropped" in (bridge.fault_reason or "")
    rig.send(good)
    meas = read_when_counted(bridge, len(garbage) + 1)[-1]
    assert meas.ok and meas.theta_m == 0.02


def test_duplicated_reordered_and_stale_frames(rig_and_bridge: tuple[FakeRig, UdpBridge]) -> None:
    rig, bridge = rig_and_bridge
    # within one period: 103 arrives, then 102 (reordered), 103 again (duplicate), 100 (replayed sync)
    for data in (frame(103, theta=0.3), frame(102, theta=0.2), frame(103, theta=0.3), frame(100)):
        rig.send(data)
    reads = read_when_counted(bridge, 4)
    assert [m.theta_m for m in reads if m.ok] == [0.3]
    # next periods: a newer seq with a rig clock that went back, a duplicate only, then the next sample
    rig.send(frame(104, stamp=9.0))
    rig.send(frame(103, theta=0.3))
    assert not any(m.ok for m in read_when_counted(bridge, 6))
    rig.send(frame(105, theta=0.5))
    assert read_when_counted(bridge, 7)[-1] == Measurement(pytest.approx(0.010), 0.5, 1e-3, True)
    assert bridge.counters.as_dict() == {"accepted": 2, "truncated": 0, "malformed": 0, "duplicate": 2,
                                         "stale": 3, "dropped": 5}


def test_sequence_wraps_and_screen_never_raises() -> None:
    assert is_newer(0, 2**32 - 1) and not is_newer(2**32 - 1, 0) and not is_newer(5, 5)
    newest = MeasurementFrame(2**32 - 1, 0.0, 0.0, 1.0, 0)
    counters = FrameCounters()
    wrapped = encode_measurement(MeasurementFrame(0, 0.1, 0.0, 1.002, 0))
    assert screen(wrapped, newest, counters) is not None
    rng = np.random.default_rng(1)
    for size in range(0, 80):  # any length, any bytes: None or a frame, never an exception
        for _ in range(20):
            screen(bytes(rng.integers(0, 256, size, dtype=np.uint8)), newest, counters)
    assert counters.accepted + counters.dropped == 1 + 80 * 20


def test_a_noisy_rig_emulator_link_still_drives_the_arm() -> None:
    """The emulator's replies with garbage mixed in (each preceded by a truncated copy and a NaN
    frame, and sent twice): the bridge keeps exactly the real samples."""
    rig = RigEmulator(Config(), address=("127.0.0.1", 0), seed=0)
    plain = rig.handle

    def noisy(data: bytes) -> bytes | None:
        reply = plain(data)
        if reply is None or CommandFlags.SYNC in CommandFlags(decode_command(data).flags):
            return reply
        seq, _theta, gamma, stamp, status = struct.unpack_from("<IdddI", reply, 4)
        nan = encode_measurement(MeasurementFrame(seq, math.nan, gamma, stamp, status))
        for extra in (reply[:17], nan, reply):  # the real reply that follows is then the duplicate
            rig._sock.sendto(extra, peer[0])
        return reply

    peer: list[tuple[str, int]] = []
    rig.handle = noisy  # type: ignore[method-assign]
    thread = threading.Thread(target=rig.serve_forever, daemon=True)
    thread.start()
    bridge = UdpBridge(rig.address, sync_timeout_s=5.0, read_timeout_s=0.05)
    peer.append(bridge._sock.getsockname())
    try:
        assert bridge.read().ok
        periods = 200
        oks = 0
        for _ in range(periods):
            bridge.write(0.5)
            m = bridge.read()
            oks += m.ok
            assert math.isfinite(m.theta_m) and math.isfinite(m.gamma_coup)
        # lock step: one reply per command; a reply overtaken by its own garbage still counts once
        assert bridge.counters.accepted >= periods - 5, bridge.counters  # 5: loopback can be late
        assert bridge.counters.truncated > 0 and bridge.counters.malformed > 0 and bridge.counters.duplicate > 0
        assert oks >= periods - 5
        print(f"\nnoisy emulator: {bridge.counters.as_dict()}")
    finally:
        bridge.close()
        rig.close()
        thread.join(5)
