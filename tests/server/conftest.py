"""A real uvicorn on 127.0.0.1 (random free port) around create_app, and helpers to poll."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import httpx
import pytest
import uvicorn

from server.api.app import create_app
from server.client import RUN_ENDED
from server.lab import LabService
from server.settings import Settings

T = TypeVar("T")


def wait_for(probe: Callable[[], T | None], *, timeout_s: float = 20.0, what: str = "condition") -> T:
    """Poll ``probe`` until it returns something truthy; fail after ``timeout_s`` (a bound, not a wait)."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = probe()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(0.02)


class LiveServer:
    """uvicorn serving ``create_app(settings)`` in a thread, on a socket bound to a free port."""

    def __init__(self, settings: Settings) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.settings = settings.model_copy(update={"port": self.port})
        self.app = create_app(self.settings)
        self.server = uvicorn.Server(uvicorn.Config(self.app, log_level="warning", lifespan="on"))
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.sock]},
                                       daemon=True)
        self.url = f"http://127.0.0.1:{self.port}"
        self.ws_url = f"ws://127.0.0.1:{self.port}"

    def start(self) -> LiveServer:
        self.thread.start()
        wait_for(lambda: self.server.started, timeout_s=60, what="uvicorn to start")
        self.client = httpx.Client(base_url=self.url, timeout=30.0)
        return self

    def stop(self) -> None:
        self.client.close()
        self.server.should_exit = True
        self.thread.join(30)
        self.sock.close()

    @property
    def lab(self) -> LabService:
        """The app's lab, for tests that look behind the API."""
        lab: LabService = self.app.state.lab
        return lab

    def state(self) -> dict[str, Any]:
        response = self.client.get("/api/state")
        response.raise_for_status()
        result: dict[str, Any] = response.json()
        return result

    def settle(self) -> None:
        """Stop a run still going and reset to idle: a test that failed mid-run leaves no run to
        refuse the next test's start (one failure in CI had failed four tests after it)."""
        if self.state()["phase"] == "running":
            self.client.post("/api/run/stop")
        self.client.post("/api/run/reset")

    def wait_run_status(self, run_id: str, statuses: set[str], timeout_s: float = 30) -> dict[str, Any]:
        def probe() -> dict[str, Any] | None:
            record: dict[str, Any] = self.client.get(f"/api/runs/{run_id}").json()
            return record if record.get("status") in statuses else None
        return wait_for(probe, timeout_s=timeout_s, what=f"run {run_id} to be {statuses}")

    def wait_run_end(self, run_id: str, *, stall_s: float = 120.0) -> dict[str, Any]:
        """The record of run ``run_id`` once it has ended (any status of RUN_ENDED), waiting as long as the run
        progresses: fails only when ``stall_s`` pass with none of the loop's phase, its latest sample time,
        its periods, the record's status or its rows changing (a bound on a stall, not on the run: a 2 s
        real-time run passed a 120 s bound on the whole at load 35)."""
        def probe() -> tuple[tuple[object, ...], dict[str, Any]]:
            state = self.state()
            record: dict[str, Any] = self.client.get(f"/api/runs/{run_id}").json()
            timing = state.get("timing") or {}
            return (state["phase"], state.get("t"), timing.get("periods"), record.get("status"),
                    record.get("samples")), record  # fmt: skip

        seen, record = probe()
        since = time.monotonic()
        while record.get("status") not in RUN_ENDED:
            time.sleep(0.05)
            now, record = probe()
            if now != seen:
                seen, since = now, time.monotonic()
            elif time.monotonic() - since > stall_s:
                raise AssertionError(f"run {run_id} made no progress for {stall_s:g} s (phase, t, periods, status,"
                                     f" rows: {seen})")
        return record


def settings_for(data_dir: Path, **overrides: Any) -> Settings:
    return Settings(data_dir=data_dir, dashboard_port=0, **overrides)


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("runs"))).start()
    yield server
    server.stop()
