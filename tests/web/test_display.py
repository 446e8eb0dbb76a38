"""Per-browser display settings (issue 10, finding 8): what one browser sets for "deflection ×"
and "plot window" is that browser's only, and a forged value (NaN, 1e308) never reaches a view.

The browsers here are viser's wire protocol spoken from Python (a websocket with viser's
subprotocol that sends the messages the page sends), so a forged message is exactly what a
hostile page could send."""

from __future__ import annotations

import math
import threading
from collections.abc import Iterator
from typing import Any

import msgspec
import pytest
import viser
from websockets.sync.client import ClientConnection, connect

from web.browser import wait_for
from web.dashboard import DashboardHandle, start_dashboard
from web.display import EXAGGERATION, WINDOW_S, display_value
from web.fake_source import FakeSource


class WireClient:
    """A viser client without a page: announces a camera (viser counts a client as connected
    after its first camera message) and drains what the server sends."""

    def __init__(self, port: int) -> None:
        self.ws: ClientConnection = connect(f"ws://127.0.0.1:{port}/", subprotocols=[f"viser-v{viser.__version__}"],
                                            open_timeout=30, max_size=None)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()
        self.send({"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.0, 0.0, 1.0],
                   "fov": 1.0, "near": 0.01, "far": 100.0, "image_height": 600, "image_width": 800,
                   "look_at": [0.0, 0.0, 0.0], "up_direction": [0.0, 0.0, 1.0]})

    def send(self, message: dict[str, Any]) -> None:
        self.ws.send(msgspec.msgpack.encode(message))

    def set_gui(self, uuid: str, value: Any) -> None:
        self.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}})

    def _drain(self) -> None:
        while not self._stop.is_set():
            try:
                self.ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            except Exception:
                return

    def close(self) -> None:
        self._stop.set()
        self.ws.close()
        self._thread.join(5)


@pytest.fixture
def dashboard() -> Iterator[DashboardHandle]:
    source = FakeSource(speed=1.0, pause_at=1.0)
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    yield handle
    handle.stop()
    source.close()


def _client_ids(handle: DashboardHandle, n: int) -> list[int]:
    wait_for(lambda: len(handle._dashboard.views()) == n, timeout_s=60, what=f"{n} browsers' views")
    return sorted(handle.server.get_clients())


def test_display_value_clips_and_refuses_non_numbers() -> None:
    for bad in (math.nan, math.inf, -math.inf, "x", None):
        assert display_value(bad, EXAGGERATION, last=3.0) == 3.0
    assert display_value(1e308, EXAGGERATION, last=3.0) == EXAGGERATION.high
    assert display_value(-1e308, WINDOW_S, last=10.0) == WINDOW_S.low
    assert display_value(7.5, EXAGGERATION, last=3.0) == 7.5
    with pytest.raises(ValueError, match=r"outside \[1, 20\]"):
        EXAGGERATION.check(math.nan)


def test_one_browser_sets_only_its_own_display(dashboard: DashboardHandle) -> None:
    a, b = WireClient(dashboard.port), WireClient(dashboard.port)
    try:
        first, second = _client_ids(dashboard, 2)
        assert dashboard.display_of(first) == dashboard.display_of(second) == (5.0, 10.0)  # the defaults
        view = dashboard._dashboard.view_of(first)
        deflection, window = view.exaggeration_slider._impl.uuid, view.window_slider._impl.uuid
        sender = a  # connected first: viser numbers clients in connection order
        sender.set_gui(deflection, 12.0)
        sender.set_gui(window, 30.0)
        wait_for(lambda: dashboard.display_of(first) == (12.0, 30.0), timeout_s=30, what="the first browser's display")
        assert dashboard.display_of(second) == (5.0, 10.0)  # the other browser kept its own
        for forged, expected in ((math.nan, (12.0, 30.0)), (1e308, (EXAGGERATION.high, WINDOW_S.high)),
                                 (-1e308, (EXAGGERATION.low, WINDOW_S.low))):
            sender.set_gui(deflection, forged)
            sender.set_gui(window, forged)
            wait_for(lambda e=expected: dashboard.display_of(first) == e, timeout_s=30,  # type: ignore[misc]
                     what=f"{forged} to be replaced by {expected}")
            assert dashboard.display_of(second) == (5.0, 10.0)
            wait_for(lambda e=expected: view.exaggeration_slider.value == e[0], timeout_s=30,  # type: ignore[misc]
                     what="the corrected value written back to the slider")
        assert dashboard.stats.errors == 0
        # each browser's scene is drawn at its own exaggeration
        assert dashboard._dashboard.view_of(first).last_pose[3] == EXAGGERATION.low
        wait_for(lambda: dashboard._dashboard.view_of(second).last_pose[3:] == (5.0,), timeout_s=30,
                 what="the second browser's scene at its own exaggeration")
    finally:
        a.close()
        b.close()


def test_set_display_reaches_every_browser_and_checks_its_values(dashboard: DashboardHandle) -> None:
    a = WireClient(dashboard.port)
    try:
        (only,) = _client_ids(dashboard, 1)
        with pytest.raises(ValueError, match="plot window"):
            dashboard.set_display(window_s=1e308)
        dashboard.set_display(exaggeration=2.0)
        wait_for(lambda: dashboard.display_of(only) == (2.0, 10.0), timeout_s=30, what="set_display applied")
        b = WireClient(dashboard.port)  # a new browser starts from the new default
        try:
            ids = _client_ids(dashboard, 2)
            assert dashboard.display_of(ids[-1]) == (2.0, 10.0)
        finally:
            b.close()
    finally:
        a.close()
