"""The e-stop's own path to the loop (shared memory), and the loop's rule for an API that stopped answering."""

from __future__ import annotations

import os
import re
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.server.conftest import LiveServer, settings_for, wait_for
from tests.server.serverproc import ServerProcess


@pytest.fixture
def server(tmp_path: Path) -> Iterator[LiveServer]:
    live = LiveServer(settings_for(tmp_path)).start()
    yield live
    live.stop()


def test_an_estop_reaches_the_loop_while_the_command_path_and_the_pump_are_stuck(
        server: LiveServer, monkeypatch: pytest.MonkeyPatch) -> None:
    run_id = server.client.post("/api/run/start", json={"duration_s": 60.0}).json()["run_id"]
    wait_for(lambda: (server.state().get("t") or 0.0) > 0.1, what="the run to advance")
    stuck, release = threading.Event(), threading.Event()
    original = server.lab.recorder.append

    def hold(serial: int, rows: np.ndarray) -> None:  # the pump stalls in the recorder (a disk that hangs)
        stuck.set()
        release.wait(30)
        original(serial, rows)

    def no_answer(*_: Any, **__: Any) -> Any:  # a command path that never answers
        release.wait(30)
        raise AssertionError("the e-stop went through the command queue")

    monkeypatch.setattr(server.lab.recorder, "append", hold)
    monkeypatch.setattr(server.lab.engine, "request", no_answer)
    try:
        stuck.wait(5)
        answer = server.client.post("/api/run/estop")
        assert answer.status_code == 200, answer.text
        body = answer.json()
        # the loop's own answer, through the status block: 0 V written, fault latched
        assert body["backend_driven"] is True and body["state"]["voltage_written"] == 0.0
        assert body["state"]["phase"] == "fault" and 0.0 <= body["time_to_zero_s"] < 2.0
    finally:
        release.set()
    record = server.wait_run_status(run_id, {"fault"})
    assert record["voltage_at_end"] == 0.0 and "emergency stop" in record["fault_reason"]


def test_the_dashboards_estop_is_answered_by_the_loop(server: LiveServer) -> None:
    server.client.post("/api/run/start", json={"duration_s": 60.0})
    wait_for(lambda: (server.state().get("t") or 0.0) > 0.1, what="the run to advance")
    answers: list[Any] = []
    assert server.lab.supervisor.estop_nowait(answers.append)
    result = wait_for(lambda: answers and answers[0], what="the loop's answer")
    assert result.driven and result.time_to_zero_s is not None and result.time_to_zero_s >= 0
    assert server.state()["voltage_written"] == 0.0 and server.state()["phase"] == "fault"
    server.client.post("/api/run/reset")


@pytest.mark.timing  # the loop faults within the silence limit's window of a frozen server (wall clock)
def test_a_run_stops_when_the_server_stops_answering(tmp_path: Path) -> None:
    proc = ServerProcess(tmp_path, FLEXARM_API_SILENCE_S="0.5")
    try:
        run_id = proc.client.post("/api/run/start", json={"duration_s": 60.0}).json()["run_id"]
        wait_for(lambda: (proc.client.get("/api/state").json().get("t") or 0.0) > 0.1, what="the run to advance")
        os.kill(proc.pid, signal.SIGSTOP)  # the whole server frozen, its loop process not
        try:
            time.sleep(1.5)  # the stall itself (3x the limit), not a wait for something to happen
        finally:
            os.kill(proc.pid, signal.SIGCONT)

        def ended() -> dict[str, Any] | None:
            record: dict[str, Any] = proc.client.get(f"/api/runs/{run_id}").json()
            return record if record["status"] != "running" else None
        record = wait_for(ended, what="the run's record to close")
        assert record["status"] == "fault" and "the API did not answer" in record["fault_reason"], record
        assert record["voltage_at_end"] == 0.0
        # the loop faulted during the stall, when the last beat was the limit old (0.5 s and a period
        # or so), not after it: once the server runs again its beats resume within 50 ms
        silent_s = float(re.search(r"did not answer for ([0-9.]+) s", record["fault_reason"]).group(1))  # type: ignore[union-attr]
        assert 0.5 <= silent_s < 1.5, record["fault_reason"]
    finally:
        proc.close()
