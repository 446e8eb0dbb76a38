"""The dashboard's gate under the telemetry cap: viser websockets past stream_max_total get a 429."""

from __future__ import annotations

import pytest

from server import dashboard
from server.api.origin import AccessPolicy
from server.dashboard import PENDING_S, ClientCap, dashboard_gate
from web.gate import HandshakeRequest

HEADERS = {"host": ["127.0.0.1:8080"], "upgrade": ["websocket"]}  # a script: no Origin, so no session needed
SOCKET = HandshakeRequest(path="/", query="", headers=HEADERS, websocket=True)
PAGE = HandshakeRequest(path="/assets/app.js", query="", headers={"host": ["127.0.0.1:8080"]}, websocket=False)


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> Clock:
    fake = Clock()
    monkeypatch.setattr(dashboard.time, "monotonic", fake)
    return fake


def test_a_burst_of_handshakes_stops_at_the_cap_naming_it(clock: Clock) -> None:
    gate = dashboard_gate(AccessPolicy(bind_host="127.0.0.1", session_token="s" * 24), ClientCap(2))
    assert gate(SOCKET) is None and gate(SOCKET) is None  # neither registered with viser yet
    refused = gate(SOCKET)
    assert refused is not None and refused.status == 429
    assert b"stream_max_total=2" in refused.body and ("Retry-After", "1") in refused.headers
    assert gate(PAGE) is None  # the page and its assets are no stream


def test_registered_clients_count_and_a_closed_one_frees_its_place(clock: Clock) -> None:
    cap = ClientCap(2)
    gate = dashboard_gate(AccessPolicy(bind_host="127.0.0.1", session_token="s" * 24), cap)
    listed = 0
    cap.clients = lambda: listed
    assert gate(SOCKET) is None and gate(SOCKET) is None
    listed = 2  # viser lists both now
    clock.now += PENDING_S + 0.01
    refused = gate(SOCKET)
    assert refused is not None and b"2 dashboard clients open" in refused.body
    listed = 1  # one closed
    assert gate(SOCKET) is None
