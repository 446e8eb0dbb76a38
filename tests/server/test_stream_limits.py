"""WS /api/stream: rates within [1, 500] Hz, a disconnect noticed at once, memory flat over reconnects."""

from __future__ import annotations

import contextlib
import gc
import inspect
import json
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from server.api.routers import stream as stream_module
from tests.server.conftest import LiveServer, settings_for, wait_for
from tests.server.serverproc import ServerProcess, rss_kib


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(Path(tmp_path_factory.mktemp("stream")))).start()
    yield server
    server.stop()


def live_handlers() -> int:
    """Stream handlers still running in this process (coroutines of the endpoint not yet done)."""
    code = stream_module.stream.__code__
    return sum(1 for o in gc.get_objects()
               if inspect.iscoroutine(o) and o.cr_code is code and o.cr_frame is not None)


@pytest.mark.parametrize("raw", ["0.0001", "1e-300", "0", "-5", "0.5", "500.5", "1e308", "nan", "inf", "fast"])
def test_rates_out_of_range_are_refused_naming_the_range(live: LiveServer, raw: str) -> None:
    with connect(f"{live.ws_url}/api/stream?rate_hz={raw}", open_timeout=10) as ws, \
            pytest.raises(ConnectionClosed) as closed:
        ws.recv(timeout=5)
    assert closed.value.rcvd is not None
    assert closed.value.rcvd.code == 1008, closed.value
    assert "rate_hz must be in [1, 500] Hz" in closed.value.rcvd.reason and raw in closed.value.rcvd.reason
    wait_for(lambda: live_handlers() == 0, timeout_s=5, what="the refused handler to end")


@pytest.mark.timing  # a bound on the wall clock (1 s): not beside another worker's load
@pytest.mark.parametrize("rate", ["1", "500"])
def test_disconnect_is_noticed_within_a_second(live: LiveServer, rate: str) -> None:
    assert live_handlers() == 0
    with connect(f"{live.ws_url}/api/stream?rate_hz={rate}") as ws:
        assert json.loads(ws.recv(timeout=10))["type"] == "telemetry"
        assert live_handlers() == 1
    closed_at = time.monotonic()
    # 1 s: the bound. The handler waits on the client's close, so it ends within
    # milliseconds; one that only notices at its next send would take a whole period (1 s at 1 Hz).
    wait_for(lambda: live_handlers() == 0, timeout_s=1.0, what="the handler to notice the disconnect")
    assert time.monotonic() - closed_at < 1.0


def test_edge_rates_are_served(live: LiveServer) -> None:
    for rate in ("1", "500", "1.0e2"):
        with connect(f"{live.ws_url}/api/stream?rate_hz={rate}") as ws:
            assert json.loads(ws.recv(timeout=10))["seq"] == 1


CYCLES = 1000  # open/close cycles measured (2,000 before: the bound below catches the old leak at 1,000)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_server_memory_is_flat_over_open_close_cycles(tmp_path: Path) -> None:
    server = ServerProcess(tmp_path)
    try:
        def cycle(i: int) -> None:
            # the reproduction (a rate that sleeps for hours) alternating with a served rate
            raw = "0.0001" if i % 2 else "1"
            # the refused rate closes at once
            with connect(f"{server.ws_url}/api/stream?rate_hz={raw}", open_timeout=10) as ws, \
                    contextlib.suppress(ConnectionClosed):
                ws.recv(timeout=5)

        for i in range(200):  # warm-up: imports, allocator arenas, first-use caches
            cycle(i)
        before = rss_kib(server.pid)
        for i in range(CYCLES):
            cycle(i)
        after = rss_kib(server.pid)
        # 16 MiB: the old leak was ~74 KB per connection (248 -> 616 MB over 5,000), i.e. ~72 MB
        # over these 1,000 (4.5x the bound; any leak of 16 KiB or more per connection fails);
        # what remains is allocator noise, a few MB at most, whatever the count.
        growth_mib = (after - before) / 1024
        assert growth_mib < 16, f"server RSS grew {growth_mib:.1f} MiB over {CYCLES:,} open/close cycles"
    finally:
        server.close()
