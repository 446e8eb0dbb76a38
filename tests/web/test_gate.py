"""web/gate.py: the check in front of viser's HTTP + websocket server runs before viser's
own handler, and the dashboard refuses to start rather than serve unchecked."""

from __future__ import annotations

import socket
from typing import Any

import httpx
import pytest
import viser
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

import web.gate
from web.dashboard import start_dashboard
from web.fake_source import FakeSource
from web.gate import GateAnswer, HandshakeRequest


def test_the_gate_answers_before_viser_and_sees_the_handshake() -> None:
    seen: list[HandshakeRequest] = []

    def gate(request: HandshakeRequest) -> GateAnswer | None:
        seen.append(request)
        if "let-me-in" in request.query:
            return None
        return GateAnswer(status=403, body=b"refused by the gate")

    source = FakeSource()
    handle = start_dashboard(source, host="127.0.0.1", port=0, gate=gate)
    try:
        url = f"127.0.0.1:{handle.port}"
        page = httpx.get(f"http://{url}/")
        assert page.status_code == 403 and page.text == "refused by the gate"
        assert httpx.get(f"http://{url}/?let-me-in=1").status_code == 200  # viser's own page
        with pytest.raises(InvalidStatus) as refused:
            connect(f"ws://{url}/", subprotocols=[f"viser-v{viser.__version__}"], origin="http://evil.example",
                    open_timeout=30)
        assert refused.value.response.status_code == 403
        assert not handle.server.get_clients()
        with connect(f"ws://{url}/?let-me-in=1", subprotocols=[f"viser-v{viser.__version__}"], open_timeout=30):
            pass
        ws = [r for r in seen if r.websocket]
        assert ws[0].headers["origin"] == ["http://evil.example"] and ws[0].path == "/"
        assert not seen[0].websocket and seen[0].headers["host"] == [url]
    finally:
        handle.stop()
        source.close()


def _port_is_free(port: int) -> bool:
    with socket.socket() as probe:
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


@pytest.mark.parametrize("breakage", ["version", "closure"])
def test_an_ungateable_viser_is_never_served(monkeypatch: pytest.MonkeyPatch, breakage: str) -> None:
    if breakage == "version":
        monkeypatch.setattr(viser, "__version__", "9.0.0")
    else:  # viser no longer serves through the closure the gate wraps
        monkeypatch.setattr(web.gate, "_VISER_CLOSURE", "NoSuchServer._background_worker.<locals>.")
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    source = FakeSource()
    try:
        let_through: Any = lambda request: None  # noqa: E731
        with pytest.raises(RuntimeError, match="refusing to serve the dashboard"):
            start_dashboard(source, host="127.0.0.1", port=port, gate=let_through)
    finally:
        source.close()
    assert _port_is_free(port)  # nothing left listening unchecked
