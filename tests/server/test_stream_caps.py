"""WS /api/stream under its caps, and the e-stop during a stream flood (a real uvicorn on 127.0.0.1)."""

from __future__ import annotations

import contextlib
import json
import secrets
from collections.abc import Iterator
from pathlib import Path

import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import ClientConnection, connect

from tests.server.conftest import LiveServer, settings_for, wait_for

TOKEN = secrets.token_urlsafe(24)
PER_CREDENTIAL, TOTAL, TOTAL_RATE_HZ = 2, 3, 600.0


@pytest.fixture(scope="module")
def capped(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(
        Path(tmp_path_factory.mktemp("caps")), operator_token=TOKEN, stream_max_per_credential=PER_CREDENTIAL,
        stream_max_total=TOTAL, stream_max_total_rate_hz=TOTAL_RATE_HZ)).start()
    yield server
    server.stop()


def open_stream(server: LiveServer, rate_hz: float, *, token: str | None = None) -> ClientConnection:
    headers = {"Authorization": f"Bearer {token}"} if token else None
    return connect(f"{server.ws_url}/api/stream?rate_hz={rate_hz:g}", additional_headers=headers, open_timeout=10)


def served(ws: ClientConnection) -> bool:
    return bool(json.loads(ws.recv(timeout=10))["type"] == "telemetry")


def refusal(server: LiveServer, rate_hz: float, *, token: str | None = None) -> tuple[int, str]:
    """The HTTP status and body of a stream refused before the upgrade."""
    with pytest.raises(InvalidStatus) as refused:
        open_stream(server, rate_hz, token=token).close()
    response = refused.value.response
    assert response.headers.get("Retry-After") == "1"
    return response.status_code, response.body.decode()


def hub_streams(server: LiveServer) -> int:
    return len(server.app.state.telemetry.subscriptions)


def test_a_stream_over_the_per_credential_cap_is_refused_naming_it(capped: LiveServer) -> None:
    with contextlib.ExitStack() as open_:
        for _ in range(PER_CREDENTIAL):
            assert served(open_.enter_context(open_stream(capped, 1)))
        code, reason = refusal(capped, 1)
        assert code == 429
        assert f"stream_max_per_credential={PER_CREDENTIAL}" in reason and f"{PER_CREDENTIAL} streams open" in reason
    wait_for(lambda: hub_streams(capped) == 0, timeout_s=5, what="the streams to be released")
    with open_stream(capped, 1) as again:  # a closed stream frees its place
        assert served(again)


def test_the_total_cap_counts_every_credential(capped: LiveServer) -> None:
    with contextlib.ExitStack() as open_:
        for _ in range(PER_CREDENTIAL):  # token-less, from this machine: one credential
            assert served(open_.enter_context(open_stream(capped, 1)))
        assert served(open_.enter_context(open_stream(capped, 1, token=TOKEN)))  # the operator: another
        code, reason = refusal(capped, 1, token=TOKEN)
        assert code == 429 and f"stream_max_total={TOTAL}" in reason
    wait_for(lambda: hub_streams(capped) == 0, timeout_s=5, what="the streams to be released")


def test_a_wrong_token_is_no_credential_of_its_own(capped: LiveServer) -> None:
    with contextlib.ExitStack() as open_:
        for _ in range(PER_CREDENTIAL):
            assert served(open_.enter_context(open_stream(capped, 1)))
        # a wrong token counts as this machine's token-less reads
        code, reason = refusal(capped, 1, token="x" * 24)
        assert code == 429 and "stream_max_per_credential" in reason
    wait_for(lambda: hub_streams(capped) == 0, timeout_s=5, what="the streams to be released")


def test_the_summed_rate_cap_refuses_the_stream_that_would_exceed_it(capped: LiveServer) -> None:
    with open_stream(capped, 500) as fast:
        assert served(fast)
        code, reason = refusal(capped, 200)
        assert code == 429
        assert "500 msg/s taken" in reason and f"stream_max_total_rate_hz={TOTAL_RATE_HZ:g}" in reason
        with open_stream(capped, 100) as fits:  # 600 of 600: still within the cap
            assert served(fits)
    wait_for(lambda: hub_streams(capped) == 0, timeout_s=5, what="the streams to be released")


def test_streams_share_one_encoded_frame(capped: LiveServer) -> None:
    hub = capped.app.state.telemetry
    with open_stream(capped, 100) as a, open_stream(capped, 100, token=TOKEN) as b:
        before = hub.frames_encoded
        got = [json.loads(ws.recv(timeout=10)) for _ in range(50) for ws in (a, b)]
        encoded = hub.frames_encoded - before
    assert all(m["type"] == "telemetry" for m in got)
    # 100 messages at one rate from one producer: about 50 frames, one per tick, not one per message
    # (the bound 75 leaves room for a tick each stream's first frame took on its own)
    assert encoded <= 75, f"{encoded} frames encoded for 100 messages"
    wait_for(lambda: hub_streams(capped) == 0, timeout_s=5, what="the streams to be released")


def test_an_estop_during_a_stream_flood_writes_zero_volts(capped: LiveServer) -> None:
    auth = {"Authorization": f"Bearer {TOKEN}"}
    started = capped.client.post("/api/run/start", json={"duration_s": 60.0}, headers=auth)
    assert started.status_code == 200, started.text
    run_id = started.json()["run_id"]
    with contextlib.ExitStack() as open_:
        flood, refused = [], 0
        for i in range(12):  # 500 + 50 Hz served (the credential's two), the other ten refused
            try:
                flood.append(open_.enter_context(open_stream(capped, 500 if i == 0 else 50)))
            except InvalidStatus:
                refused += 1
        assert len(flood) == PER_CREDENTIAL and refused == 12 - PER_CREDENTIAL
        wait_for(lambda: (capped.state().get("t") or 0.0) > 0.2, what="the run to advance")
        assert capped.state()["voltage_written"] != 0.0  # the controller drives the arm before the stop
        answer = capped.client.post("/api/run/estop", headers=auth)
        assert answer.status_code == 200, answer.text
        body = answer.json()
        assert body["backend_driven"] is True and body["state"]["voltage_written"] == 0.0
        assert body["state"]["phase"] == "fault" and body["time_to_zero_s"] >= 0.0
        assert served(flood[0])  # the stream that was admitted is still served
    record = capped.wait_run_status(run_id, {"fault"})
    assert record["voltage_at_end"] == 0.0 and "emergency stop" in record["fault_reason"]
    assert capped.state()["voltage_written"] == 0.0
    capped.client.post("/api/run/reset", headers=auth)
