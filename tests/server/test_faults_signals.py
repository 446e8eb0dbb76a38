"""SIGTERM and SIGKILL of a real `flexarm serve` process, and what its records look like after.

SIGTERM must stop the arm at 0 V (the rig's last command: 0 V, amplifier disabled) and close
the live run's record with its summary. SIGKILL must leave every earlier run as it was and the
live one readable up to its last write, losing at most 1 s of samples.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from websockets.sync.client import connect

from flexarm_core import Config
from server.io.protocol import CommandFlags, decode_command
from server.io.rig import RigEmulator
from server.records.store import RunStore
from tests.server.conftest import LiveServer, settings_for, wait_for
from tests.server.serverproc import ServerProcess, gone

TS = 2e-3  # s, the default sample time
#: timing-bound: the rig is a thread of the test process that must answer every 2 ms frame within the
#: watchdog's bound; beside the parallel part's fuzzers it did not, and the run faulted or never
#: produced its samples (seen on this commit and on the one before the fork server alike)
pytestmark = pytest.mark.timing


class RecordingRig(RigEmulator):
    """The rig emulator, remembering the flags of the last command frame it received."""

    last_flags = -1

    def handle(self, data: bytes) -> bytes | None:
        reply = super().handle(data)
        self.last_flags = int(decode_command(data).flags)
        return reply


@pytest.fixture
def rig() -> Iterator[RecordingRig]:
    emulator = RecordingRig(Config(), address=("127.0.0.1", 0))
    thread = threading.Thread(target=emulator.serve_forever, daemon=True)
    thread.start()
    yield emulator
    emulator.close()
    thread.join(5)


def samples_of(server: ServerProcess, run_id: str) -> int:
    n: int = server.client.get(f"/api/runs/{run_id}").json()["samples"]
    return n


@pytest.mark.parametrize("target", ["server", "process-group"])
def test_sigterm_stops_at_zero_volts_and_closes_the_record(tmp_path: Path, rig: RecordingRig, target: str) -> None:
    host, port = rig.address
    # the rig here is a thread of the test process: a generous watchdog, since only shutdown is under test
    server = ServerProcess(tmp_path, FLEXARM_BACKEND="udp", FLEXARM_RIG_ADDRESS=f"{host}:{port}",
                           FLEXARM_WATCHDOG_PERIODS="100")
    try:
        run_id = server.client.post("/api/run/start", json={"duration_s": 600.0}).json()["run_id"]
        wait_for(lambda: samples_of(server, run_id) > 300, what="samples from the rig")
        with connect(f"{server.ws_url}/api/stream", open_timeout=10) as ws:  # an open stream client
            ws.recv(timeout=10)
            if target == "server":
                os.kill(server.pid, signal.SIGTERM)
            else:  # as a service manager or Ctrl-C would: the server and its loop process
                os.killpg(server.pid, signal.SIGTERM)
            # bound: uvicorn's graceful shutdown (5 s for open clients) plus stopping the loop;
            # the status is the conventional "ended by SIGTERM" one, after a clean shutdown
            assert server.proc.wait(timeout=30) == 128 + signal.SIGTERM
        wait_for(lambda: gone(server.loop_pid), timeout_s=10, what="the loop process to exit")
    finally:
        out = server.close()
    assert "stopped by SIGTERM; loop at 0 V, records closed" in out, out
    assert rig.last_voltage == 0.0 and rig.last_flags == int(CommandFlags.NONE)  # 0 V, amplifier off
    record = RunStore(tmp_path).get(run_id)
    assert record["status"] == "stopped", record
    assert record["fault_reason"] in {"server shutdown", "loop process terminated (SIGTERM)"}
    assert record["voltage_at_end"] == 0.0 and record["ended"]
    # closed, not cut: the summary covers every sample the file holds
    assert record["summary"]["samples"] == record["samples"] > 300


def test_sigkill_keeps_earlier_runs_and_loses_under_a_second(tmp_path: Path) -> None:
    server = ServerProcess(tmp_path)
    try:
        earlier = []
        for seed in (1, 2):
            run_id = server.client.post("/api/run/start", json={"mode": "fast", "duration_s": 1.0,
                                                                "seed": seed}).json()["run_id"]
            wait_for(lambda rid=run_id: server.client.get(f"/api/runs/{rid}").json()["status"] == "finished",
                     what="a fast run to finish")
            # and its known-omega0 figures, which the API's replay adds beside the finished record
            wait_for(lambda rid=run_id: (server.client.get(f"/api/runs/{rid}").json()["known_omega0"] or {})
                     .get("status") in ("done", "unavailable"), timeout_s=60, what="the known-omega0 replay")
            earlier.append((server.client.get(f"/api/runs/{run_id}").json(),
                            server.client.get(f"/api/runs/{run_id}/data.csv").text))
        server.client.post("/api/run/reset")
        live_id = server.client.post("/api/run/start", json={"duration_s": 600.0}).json()["run_id"]
        wait_for(lambda: samples_of(server, live_id) > 500, what="a second of samples")
        before = time.monotonic()
        t_last: float = server.client.get("/api/state").json()["t"]  # newest sample's run time, s
        os.kill(server.pid, signal.SIGKILL)
        killed = time.monotonic()
        server.proc.wait(10)
        # the orphaned loop notices within 256 periods (0.5 s), ends the run at 0 V and exits
        wait_for(lambda: gone(server.loop_pid), timeout_s=10, what="the orphaned loop to exit")
    finally:
        server.close()
    live = LiveServer(settings_for(tmp_path)).start()
    try:
        for record, text in earlier:
            now: dict[str, Any] = live.client.get(f"/api/runs/{record['id']}").json()
            assert now == record
            assert live.client.get(f"/api/runs/{record['id']}/data.csv").text == text
        record = live.client.get(f"/api/runs/{live_id}").json()
        assert record["status"] == "interrupted"
        text = live.client.get(f"/api/runs/{live_id}/data.csv").text
        assert len(text.splitlines()) == record["samples"] + 1
        assert not [p for p in (tmp_path / "runs").rglob("*") if p.name.startswith(".")]
    finally:
        live.stop()
    # samples the loop had produced when the kill landed: at least up to t_last, at most that plus
    # the time from asking for it to the kill (one period per sample: this run missed none, and a
    # missed period would only make the bound looser)
    produced_low = round(t_last / TS) + 1
    produced_high = produced_low + int((killed - before) / TS) + 1
    lost_low, lost_high = produced_low - record["samples"], produced_high - record["samples"]
    print(f"\nSIGKILL: {record['samples']} samples kept; lost between {max(lost_low, 0)} and {lost_high} "
          f"({lost_high * TS * 1e3:.0f} ms at most)")
    assert lost_high <= round(1.0 / TS)  # the requirement: at most 1 s of samples lost
