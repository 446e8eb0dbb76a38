"""The dashboard in headless Chromium: connect, find the scene and plots, Start, watch it
change, a second browser sees the same run, a screenshot for the record."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from web.browser import (
    COUNT_PLOT_UPDATES_JS,
    chromium,
    chromium_available,
    chromium_context,
    wait_for,
)
from web.dashboard import DashboardHandle, start_dashboard
from web.fake_source import FakeSource
from web.safety import ESTOP_LABEL

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not chromium_available(), reason="needs /usr/bin/chromium and playwright"),
]
ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"
PLOTS_READY_JS = ("() => !!(window.__viserTestpoints && window.__viserTestpoints.uplots"
                  " && Object.keys(window.__viserTestpoints.uplots).length >= 3)")
#: the newest drawn sample's time over the plots; 0 for the idle plots' empty window (its 2 ends only)
PLOT_X_MAX_JS = ("() => Math.max(...Object.values(window.__viserTestpoints.uplots)"
                 ".map(p => { const x = p.chart.data[0]; return x.length > 2 ? x[x.length - 1] : 0; }))")
BUTTONS = ("Start", "Stop", "Reset", ESTOP_LABEL, "Change payload now", "Re-identify")
TIMEOUT_MS = 60_000  # page load in software WebGL on 2 cores takes ~10 s; generous


@pytest.fixture
def dashboard() -> Iterator[tuple[DashboardHandle, FakeSource]]:
    # Runs are held at 1.2 s of run time (still "running"): the browsers are slow to load
    # here, and a held run makes "both browsers show the same state" exact.
    source = FakeSource(speed=1.0, pause_at=1.2)
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    yield handle, source
    handle.stop()
    source.close()


def open_dashboard(context: Any, port: int, *, on_frame: Any = None) -> Any:
    page = context.new_page()
    if on_frame is not None:  # viser's websocket lives in a worker; Playwright still sees it
        page.on("websocket", lambda ws: ws.on("framereceived", lambda payload: on_frame(len(payload))))
    page.goto(f"http://127.0.0.1:{port}/")
    page.wait_for_function(PLOTS_READY_JS, timeout=TIMEOUT_MS)
    page.get_by_role("button", name=ESTOP_LABEL, exact=True).wait_for(timeout=TIMEOUT_MS)
    return page


def phase_text(page: Any) -> str:
    return str(page.locator("[data-testid=phase]").inner_text())


def omega0_text(page: Any) -> str:
    return str(page.locator("[data-testid=omega0-estimate]").inner_text())


def test_dashboard_in_two_browsers(dashboard: tuple[DashboardHandle, FakeSource], shared_chromium: Any) -> None:
    handle, source = dashboard
    with chromium(browser=shared_chromium) as browsers:
        page = open_dashboard(browsers.new_context(), handle.port)
        wait_for(lambda: len(handle.server.get_clients()) == 1, timeout_s=30, what="one viser client")
        # The scene: the rig's objects exist on the server and the 3D canvas in the page.
        scene = handle.scene
        assert {scene.beam.name, scene.tip.name, scene.ghost.name, scene.hub.name} == {
            "/rig/arm/beam", "/rig/arm/tip", "/rig/reference_tip", "/rig/hub"}
        assert page.locator("canvas").count() >= 1
        assert page.locator(".uplot-container").count() >= 3  # Figs 4, 5/6, 7
        for label in BUTTONS:
            assert page.get_by_role("button", name=label, exact=True).count() == 1, label
        assert "IDLE" in phase_text(page) and omega0_text(page) == "—"
        x_before = page.evaluate(PLOT_X_MAX_JS)

        page.get_by_role("button", name="Start", exact=True).click()
        page.wait_for_function("() => document.querySelector('[data-testid=phase]').innerText.includes('RUNNING')",
                               timeout=TIMEOUT_MS)
        # The estimate appears after the estimator's min_time (0.1 s) and the plots fill.
        page.wait_for_function("() => /\\d/.test(document.querySelector('[data-testid=omega0-estimate]').innerText)",
                               timeout=TIMEOUT_MS)
        page.wait_for_function(f"() => ({PLOT_X_MAX_JS})() > 0.3", timeout=TIMEOUT_MS)
        assert page.evaluate(PLOT_X_MAX_JS) > x_before
        assert page.get_by_role("button", name="Start", exact=True).is_disabled()
        assert page.get_by_role("button", name="Stop", exact=True).is_enabled()

        if True:  # the second browser: another context, its own cookies, storage and renderer process
            other = open_dashboard(browsers.new_context(), handle.port)
            wait_for(lambda: len(handle.server.get_clients()) == 2, timeout_s=30, what="two viser clients")
            wait_for(lambda: source.snapshot()["t"] >= 1.195, timeout_s=30, what="the run to reach 1.2 s")
            snap = source.snapshot()
            expected = f"{snap['omega0_estimate']:.2f}"
            for p in (page, other):
                p.wait_for_function(
                    f"() => document.querySelector('[data-testid=omega0-estimate]').innerText === '{expected}'",
                    timeout=TIMEOUT_MS)
                p.wait_for_function(f"() => ({PLOT_X_MAX_JS})() > 1.19", timeout=TIMEOUT_MS)
            assert "RUNNING" in phase_text(page) and "RUNNING" in phase_text(other)
            assert omega0_text(page) == omega0_text(other) == expected
            assert page.evaluate(PLOT_X_MAX_JS) == pytest.approx(other.evaluate(PLOT_X_MAX_JS))
            assert other.get_by_role("button", name="Start", exact=True).is_disabled()
            other.get_by_role("button", name="Stop", exact=True).click()  # the second browser stops it
            for p in (page, other):
                p.wait_for_function(
                    "() => document.querySelector('[data-testid=phase]').innerText.includes('STOPPED')",
                    timeout=TIMEOUT_MS)
            page.get_by_role("button", name="Start", exact=True).wait_for(state="visible")
            wait_for(lambda: page.get_by_role("button", name="Start", exact=True).is_enabled(),
                     timeout_s=30, what="Start enabled after Stop")
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "dashboard-test.png"))
        assert (ARTIFACTS / "dashboard-test.png").stat().st_size > 10_000


def test_viewer_mode_disables_controls_and_frame_rate(dashboard: tuple[DashboardHandle, FakeSource],
                                                      shared_chromium: Any) -> None:
    handle, source = dashboard
    handle.set_operator(False)
    with chromium_context(browser=shared_chromium) as context:
        received: list[int] = []
        page = open_dashboard(context, handle.port, on_frame=received.append)
        page.wait_for_function("() => document.body.innerText.includes('Viewer mode')", timeout=TIMEOUT_MS)
        for label in BUTTONS:  # a viewer's e-stop stays enabled: any session may stop the arm
            assert page.get_by_role("button", name=label, exact=True).is_disabled() == (label != ESTOP_LABEL), label
        source.pause_at = None  # the 6 s payload-change run plays through while we count
        source.send({"type": "start", "scenario": "payload-change", "params": {}, "mode": "realtime"})
        page.wait_for_function(f"() => ({PLOT_X_MAX_JS})() > 0.3", timeout=TIMEOUT_MS)
        frames0, plots0, t0 = len(received), handle.stats.plot_updates, time.monotonic()
        rates = page.evaluate(COUNT_PLOT_UPDATES_JS, 3.0)
        dt = time.monotonic() - t0
        ws_per_s, pushes_per_s = (len(received) - frames0) / dt, (handle.stats.plot_updates - plots0) / dt
        print(f"\nwebsocket frames received {ws_per_s:.1f}/s, plot pushes {pushes_per_s:.1f}/s,"
              f" browser: {rates['plot_updates_per_s']:.1f} plot redraws/s,"
              f" {rates['animation_frames_per_s']:.1f} animation frames/s")
        # The server sends ~30 frames/s; with software WebGL on 2 cores the renderer and the
        # server share the CPU, so demand half of that reach the browser.
        assert ws_per_s >= 15.0
        assert rates["plot_updates_per_s"] > 0.0
