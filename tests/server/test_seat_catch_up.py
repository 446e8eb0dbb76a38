"""A seat process the kernel held back catches its seats up on a real server: no period skipped, every
sample in each seat's record, the lag it fell behind reported."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from typing import Any

import pytest

from server.rt.seat_bank import MAX_LAG_S
from tests.server.conftest import LiveServer, settings_for, wait_for

TOKEN = "operator-token-for-catch-up-tests-0123456789"
OPERATOR = {"Authorization": f"Bearer {TOKEN}"}
H = 2e-3  # Settings' default sample time [s]
RUN_S = 3.0  # each seat's run
#: how long the seat process is stopped: 50 ms (25 periods), then 400 ms (200 periods: the
#: catch-up of a pause eight times longer than the lag a seat used to be allowed, 50 ms, before skipping)
PAUSES_S = (0.05, 0.4)


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture(scope="module")
def classroom(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("catch-up"), seats=2, class_seed=3,
                                     operator_token=TOKEN)).start()
    yield server
    server.stop()


def seat_pid(server: LiveServer) -> int:
    link = server.lab.engine._link  # behind the API: the seat process is the engine's
    assert link is not None and link.seats is not None
    pid: int = link.seats.process.pid
    return pid


def stepped_more(server: LiveServer, steps: int) -> None:
    """Wait until the seats have taken ``steps`` more steps (the class's count of seat steps)."""
    def count() -> int:
        return int(server.client.get("/api/class", headers=OPERATOR).json()["loop"]["seat_steps"])
    before = count()
    wait_for(lambda: count() >= before + steps or None, what=f"the seats to take {steps} steps")


def ended_record(server: LiveServer, token: str, run_id: str) -> dict[str, Any]:
    """The seat's run record once it has ended: a seat runs RUN_S of its own time, so it ends at most
    MAX_LAG_S after the clock's RUN_S (the rest of the timeout is for a loaded machine's API)."""
    def probe() -> dict[str, Any] | None:
        got: dict[str, Any] = server.client.get(f"/api/runs/{run_id}", headers=bearer(token)).json()
        return got if got.get("status") != "running" else None
    return wait_for(probe, timeout_s=RUN_S + MAX_LAG_S + 30, what="the seat's run to end")


def test_a_paused_seat_process_catches_up_and_loses_no_sample(classroom: LiveServer) -> None:
    seats = classroom.client.get("/api/class", headers=OPERATOR).json()["seats"]
    runs: dict[str, str] = {}
    for seat in seats:
        started = classroom.client.post("/api/run/start", json={"duration_s": RUN_S}, headers=bearer(seat["token"]))
        assert started.status_code == 200, started.text
        runs[seat["token"]] = started.json()["run_id"]
    pid = seat_pid(classroom)

    for pause_s in PAUSES_S:
        stepped_more(classroom, 50)  # (the pause falls within the runs, not before their first pass)
        os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(pause_s)  # the stimulus: the process held back this long
        finally:
            os.kill(pid, signal.SIGCONT)

    for token, run_id in runs.items():
        done = ended_record(classroom, token, run_id)
        timing = done["timing"]
        assert done["status"] == "finished", done
        # every period of the run stepped and recorded: none skipped for the pauses
        assert done["samples"] == timing["periods"] == round(RUN_S / H)
        assert timing["missed"] == 0
        # the lag reported covers the longer pause, and was caught up in bursts (the late samples)
        assert timing["lag_max_ms"] >= PAUSES_S[-1] * 1e3
        assert timing["late"] >= round(PAUSES_S[-1] / H) - 10  # (those within a pass and a period are not late)
    figures = classroom.client.get("/api/class", headers=OPERATOR).json()["loop"]
    assert figures["missed_periods"] == 0
