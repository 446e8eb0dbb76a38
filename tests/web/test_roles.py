"""Roles on the dashboard: every session, a viewer's too, can press the e-stop and the press
says whose it was; every browser sees who else is connected and who holds the controls."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from tests.web.test_display import WireClient
from web.browser import wait_for
from web.dashboard import DashboardHandle, start_dashboard
from web.fake_source import FakeSource
from web.presence import presence_html
from web.safety import SafetyBar

TOKEN = "operator-token-for-tests"


class RecordingSource(FakeSource):
    """A fake source that also keeps every command the page sent."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.sent: list[dict[str, Any]] = []

    def send(self, command: Any) -> None:
        self.sent.append(dict(command))
        super().send(command)


@pytest.fixture
def viewers_dashboard() -> Iterator[tuple[DashboardHandle, RecordingSource]]:
    """An operator token is set: every browser starts as a viewer."""
    source = RecordingSource(speed=1.0)
    handle = start_dashboard(source, host="127.0.0.1", port=0, check_token=lambda t: t == TOKEN)
    yield handle, source
    handle.stop()
    source.close()


def _bars(handle: DashboardHandle, n: int) -> dict[int, SafetyBar]:
    wait_for(lambda: len(handle._dashboard._safety) >= n, timeout_s=30, what=f"{n} browsers' pages built")
    return dict(handle._dashboard._safety)


def test_a_viewer_presses_the_estop_and_the_press_says_whose(
        viewers_dashboard: tuple[DashboardHandle, RecordingSource]) -> None:
    handle, source = viewers_dashboard
    a, b = WireClient(handle.port), WireClient(handle.port)
    try:
        bars = _bars(handle, 2)
        first, second = sorted(bars)
        bar = bars[second]
        assert not bar.operator
        wait_for(lambda: not bar.estop.disabled, timeout_s=30, what="the viewer's e-stop enabled")
        b.send({"type": "GuiUpdateMessage", "uuid": bar.estop._impl.uuid, "updates": {"value": True}})
        wait_for(lambda: source.snapshot()["phase"] == "fault", timeout_s=30, what="the viewer's e-stop to fault")
        estops = [c for c in source.sent if c["type"] == "estop"]
        assert estops == [{"type": "estop", "by": f"browser {second} (viewer)"}]
        assert handle._dashboard.estops[-1].client_id == second and handle._dashboard.estops[-1].role == "viewer"
        # the banner every browser sees names the press
        wait_for(lambda: f"pressed on the dashboard by browser {second} (viewer)" in bars[first].banner.content,
                 timeout_s=30, what="the banner naming whose press it was")
    finally:
        a.close()
        b.close()


def test_every_browser_sees_who_is_connected_and_who_holds_the_controls(
        viewers_dashboard: tuple[DashboardHandle, RecordingSource]) -> None:
    handle, _source = viewers_dashboard
    a, b = WireClient(handle.port), WireClient(handle.port)
    try:
        first, second = sorted(_bars(handle, 2))
        presence = handle._dashboard._presence
        wait_for(lambda: presence[first].content == presence_html(((first, False), (second, False)), you=first),
                 timeout_s=30, what="the first browser's sessions line")
        line = presence[first].content
        assert "2 sessions connected" in line and "controls held by: nobody" in line
        assert f"browser {first} (you)" in presence[first].content and f"browser {second}" in presence[first].content
        handle.set_operator(True, client_id=first)  # what an unlock with the token does
        wait_for(lambda: f"controls held by: browser {first}" in presence[second].content, timeout_s=30,
                 what="the second browser told who holds the controls")
        assert f"watching: browser {second} (you)" in presence[second].content
    finally:
        a.close()
        b.close()
    wait_for(lambda: not handle._dashboard._presence, timeout_s=30, what="both browsers gone")
