"""Issue 11 finding 6, "disabled sliders draw their handle at 0", without a page.

A Mantine slider draws its handle at ``(value - min) / (max - min)`` of its track: every slider a
browser gets must have ``min < max`` (0/0 is NaN %, which the browser draws at the left end) and
its value inside, idle and while a run goes on (when the controls that do not apply are
disabled). The page side (Mantine hides a disabled slider's thumb; web/slider_style.py shows it
again) is checked in headless Chromium in tests/web/test_method_signals_browser.py.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest
import viser

from tests.web.test_display import WireClient
from web.browser import wait_for
from web.dashboard import DashboardHandle, start_dashboard
from web.fake_source import FakeSource


@pytest.fixture
def dashboard() -> Iterator[tuple[DashboardHandle, FakeSource]]:
    source = FakeSource(speed=1.0)
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    yield handle, source
    handle.stop()
    source.close()


def _sliders(handle: DashboardHandle) -> list[viser.GuiSliderHandle[float]]:
    clients = list(handle._dashboard.server.get_clients().values())
    assert len(clients) == 1
    return [h for h in clients[0].gui._gui_input_handle_from_uuid.values() if isinstance(h, viser.GuiSliderHandle)]


def _check(sliders: list[viser.GuiSliderHandle[float]]) -> None:
    for s in sliders:
        assert s.min < s.max, f"{s.label}: min {s.min} == max {s.max}: the handle is drawn at the left end"
        assert s.min <= s.value <= s.max, f"{s.label}: {s.value} outside [{s.min}, {s.max}]"
        fraction = (s.value - s.min) / (s.max - s.min)
        assert math.isfinite(fraction)


def test_every_slider_has_a_span_and_its_value_in_it_idle_and_running(
    dashboard: tuple[DashboardHandle, FakeSource],
) -> None:
    handle, source = dashboard
    client = WireClient(handle.port)
    try:
        wait_for(lambda: len(handle._dashboard.views()) == 1, timeout_s=30, what="the view")
        sliders = _sliders(handle)
        assert len(sliders) >= 10  # parameters, run setup, display, scroll-back, replay seek
        _check(sliders)  # idle: no run, the scroll-back slider has nothing to scroll
        source.send({"type": "start", "scenario": "paper-exp1", "mode": "realtime",
                     "params": {"run": {"duration": 30.0}}})
        wait_for(lambda: source.snapshot()["phase"] == "running", timeout_s=30, what="the run")
        disabled = lambda: [s for s in _sliders(handle) if s.disabled]  # noqa: E731
        wait_for(lambda: len(disabled()) >= 3, timeout_s=30, what="the controls of the next run disabled")
        _check(_sliders(handle))
        source.send({"type": "stop"})
    finally:
        client.close()

