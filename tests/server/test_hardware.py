"""The hardware path over loopback UDP: `flexarm rig`, the bridge, and the watchdog."""

from __future__ import annotations

import math
import os
import re
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from flexarm_core.config.params import Config
from server.io.protocol import (
    CommandFlags,
)
from server.rt.watchdog import HoldLimit
from tests.server.conftest import LiveServer, settings_for, wait_for
from tests.server.lateness import host_could_trip, ring_lateness_us

# 10 periods (20 ms) of no frame from the rig: the backend rule under test, with room for a VM
# scheduling hiccup of the rig
WATCHDOG_PERIODS = 10
HOLD_LIMIT_S = HoldLimit.for_plant(Config().plant).limit_s  # the held-voltage rule's shortest: 9.2 ms (10 V held)
TS = 2e-3  # s, the default sample time
ATTEMPTS = 3  # a fault test's attempts, each repeated only on a host stall the ring confirms
# the rig emulator answers in lock step from another process, and the fault tests count periods
# against a 20 ms watchdog: they run alone (scripts/test.sh), not beside another worker
pytestmark = pytest.mark.timing


def start_rig(*extra: str) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen([sys.executable, "-m", "server.cli", "rig", "--address", "127.0.0.1:0",
                             *extra],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    match = re.search(r"listening on (127\.0\.0\.1:\d+)", line)
    assert match, line
    return proc, match.group(1)


@pytest.fixture
def rig() -> Iterator[tuple[subprocess.Popen[str], str]]:
    proc, address = start_rig()
    yield proc, address
    if proc.poll() is None:
        proc.kill()
    proc.wait(10)


# The functional run below checks the data path, not the watchdog: on these shared VMs the
# whole machine stalls for up to ~100 ms now and then (tests/server/test_soak.py measured a
# 99 ms max lateness), which the held-voltage rule rightly treats as a fault (it is attempted
# again only then). 100 periods (200 ms) of no frame keeps a stalled emulator from ending it.
FUNCTIONAL_WATCHDOG_PERIODS = 100


def udp_server(tmp_path: Path, address: str, *, watchdog_periods: int = WATCHDOG_PERIODS,
               read_timeout_s: float = 5e-4) -> LiveServer:
    return LiveServer(settings_for(tmp_path, backend="udp", rig_address=address,
                                   watchdog_periods=watchdog_periods,
                                   rig_read_timeout_s=read_timeout_s)).start()


def test_run_against_the_rig_emulator(tmp_path: Path, rig: tuple[subprocess.Popen[str], str]) -> None:
    # The emulator answers in lock step from another process. A stall of that process longer
    # than the read wait (5 ms here, the largest allowed) makes the loop reuse a stale sample;
    # a stall of ~20 ms put a gap in the estimator's window in CI, the fit check rightly
    # refused that estimate and the residual monitor re-identified. 2 s leaves room for that
    # second identification: the data path is right if the run ends on the paper's number.
    live = udp_server(tmp_path, rig[1], watchdog_periods=FUNCTIONAL_WATCHDOG_PERIODS, read_timeout_s=5e-3)
    try:
        for _attempt in range(ATTEMPTS):
            run_id = live.client.post("/api/run/start", json={"duration_s": 2.0}).json()["run_id"]
            record = live.wait_run_status(run_id, {"finished", "fault"})
            if record["status"] == "fault" and host_stalled(live, record.get("fault_reason") or ""):
                assert live.client.post("/api/run/reset").status_code == 200
                continue
            break
        assert record["status"] == "finished", record.get("fault_reason")
        summary = record["summary"]
        assert summary["backend"] == "udp-bridge"
        final = summary["omega0_final"]
        assert final is not None, summary["events"]
        assert math.isclose(final, 15.2, rel_tol=0.01), summary["events"]  # paper: 15.2 rad/s
        assert record["samples"] == 1000
        frames = live.state()["input"]["bridge_frames"]
        # every period took one frame from the emulator, none garbage; the counters are published
        # with the timing figures every STATS_EVERY = 50 periods, so the last < 50 may not show yet
        assert frames["accepted"] >= 1000 - 50 and frames["truncated"] == frames["malformed"] == 0, frames
        # the tip mass of a real arm is changed by hand
        live.client.post("/api/run/start", json={"duration_s": 60.0})
        assert live.client.post("/api/run/payload", json={"tip_mass_kg": 0.04}).status_code == 409
        assert live.client.post("/api/run/start", json={"mode": "fast"}).status_code == 409
        live.client.post("/api/run/stop")
    finally:
        live.stop()


def host_stalled(live: LiveServer, reason: str) -> bool:
    """A trip on the held voltage that the ring's lateness can explain: the shared machine stalled the loop."""
    lateness = ring_lateness_us(live.lab)
    return "the last voltage was held" in reason and host_could_trip(lateness, sample_time_s=TS,
                                                                       hold_limit_s=HOLD_LIMIT_S)


def moving_or_ended(live: LiveServer, run_id: str) -> dict[str, Any] | None:
    """The run's record once it has 100 samples or has ended, whichever comes first."""
    record: dict[str, Any] = live.client.get(f"/api/runs/{run_id}").json()
    return record if record["samples"] > 100 or record["status"] != "running" else None


def test_killing_the_rig_faults_within_a_few_periods(tmp_path: Path) -> None:
    # The rule under test is the rig's: a trip on the host's stall (confirmed from the ring) is
    # attempted again, at most 3 times; any other outcome is decided at once.
    for attempt in range(ATTEMPTS):
        proc, address = start_rig()
        live = udp_server(tmp_path / f"attempt{attempt}", address)
        try:
            run_id = live.client.post("/api/run/start", json={"duration_s": 60.0}).json()["run_id"]
            record = wait_for(lambda: moving_or_ended(live, run_id), what="samples from the rig")  # noqa: B023
            if record["status"] != "running":  # before the kill only the host may have stopped it
                assert host_stalled(live, record.get("fault_reason") or ""), record
                continue
            proc.kill()
            state = wait_for(lambda: (s := live.state())["phase"] == "fault" and s, what="fault")  # noqa: B023
            if host_stalled(live, state["fault_reason"]):
                continue
            assert "backend fault" in state["fault_reason"]
            assert state["voltage_written"] == 0.0
            record = live.wait_run_status(run_id, {"fault"})
            assert record["samples"] > 100 and record["summary"] is not None
            assert live.client.post("/api/run/start").status_code == 409  # reset first
            assert live.client.post("/api/run/reset").status_code == 200
            return
        finally:
            live.stop()
            if proc.poll() is None:
                proc.kill()
            proc.wait(10)
    pytest.fail(f"the host stalled the loop past the watchdog in {ATTEMPTS} attempts")


def test_silent_rig_gets_zero_volts_within_a_few_periods(tmp_path: Path) -> None:
    for attempt in range(ATTEMPTS):
        proc, address = start_rig("--mute-after", "200")
        live = udp_server(tmp_path / f"attempt{attempt}", address)
        try:
            run_id = live.client.post("/api/run/start", json={"duration_s": 60.0}).json()["run_id"]
            state = wait_for(lambda: (s := live.state())["phase"] == "fault" and s, what="fault")  # noqa: B023
            stalled = host_stalled(live, state["fault_reason"])
            if not stalled:
                assert "no new measurement frame" in state["fault_reason"]
                assert state["voltage_written"] == 0.0
                record = live.wait_run_status(run_id, {"fault"})
                assert 190 <= record["samples"] <= 200 + WATCHDOG_PERIODS
        finally:
            live.stop()
            proc.send_signal(signal.SIGTERM)
            out, _ = proc.communicate(timeout=10)
        if stalled:
            continue
        match = re.search(r"(\d+) commands while mute; last voltage (\S+) V, flags (\d+)", out)
        assert match, out
        # counted in periods, not seconds: the watchdog limit, then 0 V and the amplifier disabled
        assert int(match.group(1)) <= WATCHDOG_PERIODS + 3
        assert float(match.group(2)) == 0.0 and int(match.group(3)) == int(CommandFlags.NONE)
        return
    pytest.fail(f"the host stalled the loop past the watchdog in {ATTEMPTS} attempts")


def test_killed_server_leaves_a_valid_record(tmp_path: Path) -> None:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    env = {**os.environ, "FLEXARM_DASHBOARD_PORT": "0"}
    proc = subprocess.Popen([sys.executable, "-m", "server.cli", "serve", "--port", str(port),
                             "--data-dir", str(tmp_path)], env=env, stdout=subprocess.DEVNULL)
    try:
        import httpx

        client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10)

        def started() -> str | None:
            try:
                return client.post("/api/run/start", json={"duration_s": 600.0}).json()["run_id"]
            except httpx.TransportError:
                return None

        run_id = wait_for(started, timeout_s=60, what="the server to start a run")
        wait_for(lambda: client.get(f"/api/runs/{run_id}").json()["samples"] > 300, what="samples")
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        client.close()
    finally:
        if proc.poll() is None:
            proc.kill()
    live = LiveServer(settings_for(tmp_path)).start()
    try:
        record = live.client.get(f"/api/runs/{run_id}").json()
        assert record["status"] == "interrupted" and record["samples"] > 300
        text = live.client.get(f"/api/runs/{run_id}/data.csv").text
        assert len(text.splitlines()) == record["samples"] + 1
        assert not [p for p in (tmp_path / "runs").rglob("*") if p.name.startswith(".")]
    finally:
        live.stop()
