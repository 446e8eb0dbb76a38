"""GET /api/state says when the next move is held for an identification (trajectory.hold_probe, issue 13)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.server.conftest import LiveServer, settings_for, wait_for
from web.panel import status_html


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(Path(tmp_path_factory.mktemp("runs")))).start()
    try:
        yield server
    finally:
        server.stop()


def test_the_state_gives_the_held_moves_start_while_it_is_held_and_none_after(live: LiveServer) -> None:
    # payload-change holds its first move 1.5 s (0.5 s probe + 1 s rest) while the first identification runs
    run_id = live.client.post("/api/run/start", json={"scenario": "payload-change", "mode": "realtime",
                                                      "duration_s": 2.5}).json()["run_id"]  # fmt: skip
    try:
        held = wait_for(lambda: (s := live.state()).get("move_held_until") is not None and s, timeout_s=30,
                        what="the held first move in the state")  # fmt: skip
        assert held["move_held_until"] == pytest.approx(1.5) and held["t"] < 1.5
        after = wait_for(lambda: (s := live.state()).get("t", 0.0) > 1.6 and s, timeout_s=30, what="the move")
        assert after["move_held_until"] is None  # the move has started
    finally:
        live.client.post("/api/run/stop")
        live.wait_run_status(run_id, {"stopped", "finished"})


def test_the_status_line_says_the_move_is_held() -> None:
    base = {"phase": "running", "t": 0.4, "timing": {"p50_us": 1.0, "p99_us": 2.0, "max_us": 3.0, "missed": 0},
            "fault_reason": None, "estimator_status": "ready", "backend": "simulated", "run": None,
            "mode": "realtime", "scenario": "payload-change", "run_id": "r"}  # fmt: skip
    assert "next move held until 1.50 s run time" in status_html({**base, "move_held_until": 1.5})  # type: ignore[typeddict-item]
    assert "held" not in status_html({**base, "move_held_until": None})  # type: ignore[typeddict-item]
    assert "held" not in status_html(base)  # type: ignore[arg-type]
