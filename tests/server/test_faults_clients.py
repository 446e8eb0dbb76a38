"""Misbehaving clients: a stream client that never reads, and clients that vanish mid-message.

Neither may stall the loop, the API or the other stream clients. The server is a real
uvicorn on 127.0.0.1 in this process, so its side of each connection can be inspected.
"""

from __future__ import annotations

import base64
import itertools
import json
import os
import socket
import struct
import threading
import time
from collections.abc import Iterator

import psutil
import pytest
from websockets.sync.client import connect

from tests.server.conftest import LiveServer, settings_for, wait_for

# A stream message must never wait for another client. A server blocked on the stuck client
# would starve the others for its whole send timeout (2 s); 1 s is half of that and far above
# the scheduling noise of a shared machine (tens of ms).
MAX_GAP_S = 1.0
ROUNDS = 20  # of each kind of mid-message disconnect


class Watcher:
    """A well-behaved 50 Hz stream client in a thread, recording the arrival time of each message."""

    def __init__(self, ws_url: str) -> None:
        self.arrivals: list[float] = []
        self.errors: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(ws_url,), daemon=True)
        self._thread.start()

    def _run(self, ws_url: str) -> None:
        try:
            with connect(f"{ws_url}/api/stream?rate_hz=50", open_timeout=10) as ws:
                while not self._stop.is_set():
                    json.loads(ws.recv(timeout=5))
                    self.arrivals.append(time.monotonic())
        except Exception as exc:  # reported by the test, not swallowed
            self.errors.append(repr(exc))

    def max_gap_s(self) -> float:
        a = self.arrivals
        return max((b - x for x, b in itertools.pairwise(a)), default=float("inf"))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(10)


def ws_handshake(port: int, path: str, *, rcvbuf: int | None = None) -> socket.socket:
    """A raw socket through the WebSocket upgrade, so the test decides what is read and sent."""
    sock = socket.socket()
    if rcvbuf is not None:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    sock.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall((f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                  f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:
        chunk = sock.recv(1)  # byte by byte: not one byte of a message past the headers
        assert chunk, "connection closed during the handshake"
        head += chunk
    assert head.startswith(b"HTTP/1.1 101"), head
    return sock


def reset(sock: socket.socket) -> None:
    """Close with an RST (SO_LINGER 0), as a crashed client or a pulled cable would."""
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    sock.close()


def server_side_open(port: int, peer_port: int) -> bool:
    """Whether this process (the server) still holds its end of the connection from ``peer_port``."""
    return any(c.laddr and c.raddr and c.laddr.port == port and c.raddr.port == peer_port
               for c in psutil.Process().net_connections(kind="tcp"))


@pytest.fixture
def running(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LiveServer, Watcher]]:
    live = LiveServer(settings_for(tmp_path_factory.mktemp("clients"))).start()
    run_id = live.client.post("/api/run/start", json={"duration_s": 120.0}).json()["run_id"]
    watcher = Watcher(live.ws_url)
    wait_for(lambda: len(watcher.arrivals) > 5 or watcher.errors, what="the watcher's first messages")
    yield live, watcher
    watcher.stop()
    live.client.post("/api/run/stop")
    live.wait_run_status(run_id, {"stopped"})
    live.stop()


def test_a_stream_client_that_never_reads_stalls_nobody(running: tuple[LiveServer, Watcher]) -> None:
    live, watcher = running
    periods_before = live.state()["timing"]["total_periods"]
    stuck = ws_handshake(live.port, "/api/stream?rate_hz=500", rcvbuf=4096)
    try:
        # 250 messages at 50 Hz: 5 s, past the server's 2 s send timeout for the stuck client
        seen = len(watcher.arrivals)
        wait_for(lambda: len(watcher.arrivals) > seen + 250 or watcher.errors, timeout_s=60,
                 what="the watcher to be served while the stuck client is connected")
        state = live.state()
    finally:
        stuck.close()
    assert state["phase"] == "running" and state["timing"]["total_periods"] > periods_before
    assert not watcher.errors and watcher.max_gap_s() < MAX_GAP_S, watcher.max_gap_s()
    assert live.client.get("/api/health").json()["loop_alive"]
    print(f"\nstuck client connected 5 s; watcher max gap {watcher.max_gap_s() * 1e3:.0f} ms, "
          f"loop missed {state['timing']['missed']} of {state['timing']['periods']} periods")


def test_a_stream_client_that_never_reads_is_dropped(running: tuple[LiveServer, Watcher]) -> None:
    live, _ = running
    stuck = ws_handshake(live.port, "/api/stream?rate_hz=500", rcvbuf=4096)
    peer = stuck.getsockname()[1]
    try:
        # the buffers fill, the send times out (2 s), the server must let go; 20 s bounds it
        wait_for(lambda: not server_side_open(live.port, peer), timeout_s=20, what="the stuck client to be dropped")
    finally:
        stuck.close()


def test_clients_vanishing_mid_message_change_nothing(running: tuple[LiveServer, Watcher]) -> None:
    live, watcher = running
    for _ in range(ROUNDS):
        # a frame header announcing 1000 masked bytes, then 10 of them, then gone
        sock = ws_handshake(live.port, "/api/stream")
        sock.sendall(bytes([0x81, 0x80 | 126]) + struct.pack("!H", 1000) + os.urandom(4) + b"x" * 10)
        reset(sock)
        # a client that takes part of a message, then resets while the server is sending
        sock = ws_handshake(live.port, "/api/stream?rate_hz=500")
        assert sock.recv(7)
        reset(sock)
        # an HTTP body cut short
        sock = socket.create_connection(("127.0.0.1", live.port))
        sock.sendall(b"PATCH /api/params HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                     b"Content-Length: 1000\r\n\r\n{\"plant\": {")
        reset(sock)
    health = live.client.get("/api/health").json()
    assert health["status"] == "ok" and health["loop_alive"]
    state = live.state()
    assert state["phase"] == "running"
    assert live.client.get("/api/params").json() == live.app.state.lab.params()  # nothing half-applied
    wait_for(lambda: watcher.arrivals[-1] > time.monotonic() - MAX_GAP_S, what="the watcher to be served")
    assert not watcher.errors and watcher.max_gap_s() < MAX_GAP_S, watcher.max_gap_s()
    print(f"\n{3 * ROUNDS} mid-message disconnects; watcher max gap {watcher.max_gap_s() * 1e3:.0f} ms, "
          f"loop missed {state['timing']['missed']} of {state['timing']['periods']} periods")
