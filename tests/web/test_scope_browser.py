"""Issue 11, scope tools, in headless Chromium over the fake source: pause keeps the plots'
data frozen while the run's t advances (and resume goes live); a drag-zoom in one plot zooms
the others; the cursor shows in every plot; the CSV export is the visible window's samples;
a bad y range is refused with its message and changes nothing; the picker adds a series; the
PNG export is a PNG."""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.web.test_dashboard_browser import PLOTS_READY_JS
from web.browser import chromium, chromium_available, wait_for
from web.dashboard import DashboardHandle, start_dashboard
from web.fake_source import FakeSource
from web.scope import format_span, read_csv
from web.scope_panel import PAUSE_LABEL, RESUME_LABEL

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not chromium_available(), reason="needs /usr/bin/chromium and playwright"),
    pytest.mark.timeout(900),  # software WebGL on 2 shared cores: a page takes 1-2 min to load here
]
TIMEOUT_MS = 180_000

#: Every chart as the browser holds it, named by its first series' label.
CHARTS_JS = """() => Object.fromEntries(Object.values(window.__viserTestpoints.uplots).map(p => {
  const c = p.chart, x = c.data[0];
  return [c.series[1].label, {min: c.scales.x.min, max: c.scales.x.max, ymin: c.scales.y.min, ymax: c.scales.y.max,
    box: c.over.getBoundingClientRect().toJSON(), n: x.length, last: x.length ? x[x.length - 1] : null,
    data: c.data.map(s => Array.from(s, v => (v === null || v === undefined) ? null : v)),
    series: c.series.map(s => ({label: s.label, show: s.show})),
    cursor: c.cursor.idx == null ? null : x[c.cursor.idx]}];
}))"""
OMEGA0, TIP, VOLTAGE, GAMMA = "estimate", "θt* ref", "u", "Γcoup"


def charts(page: Any) -> dict[str, Any]:
    out: dict[str, Any] = page.evaluate(CHARTS_JS)
    return out


def _run(source: FakeSource, duration: float) -> None:
    source.send({"type": "start", "scenario": "paper-exp1", "mode": "realtime",
                 "params": {"run": {"duration": duration}, "trajectory": {"moves": 20, "dwell_time": 0.5}}})
    wait_for(lambda: source.snapshot()["phase"] == "running", timeout_s=30, what="the run to start")


def _wait_drawn(page: Any, t: float) -> None:
    page.wait_for_function(
        "(t) => { const c = Object.values(window.__viserTestpoints.uplots).map(p => p.chart)"
        ".find(c => c.series[1].label === 'θt* ref'); const x = c.data[0];"
        " return x.length > 10 && x[x.length - 1] >= t; }", arg=t, timeout=TIMEOUT_MS)


def _field(page: Any, label: str) -> Any:
    # force=True where used: under load Playwright's visibility wait timed out on these inputs
    return page.locator(f"xpath=//*[contains(text(), '{label}')]/following::input[1]")


def open_dashboard(context: Any, port: int) -> Any:
    page = context.new_page()
    page.goto(f"http://127.0.0.1:{port}/", timeout=TIMEOUT_MS)
    page.wait_for_function(PLOTS_READY_JS, timeout=TIMEOUT_MS)
    page.get_by_role("button", name=PAUSE_LABEL, exact=True).wait_for(timeout=TIMEOUT_MS)
    return page


def _download(page: Any, button: str) -> Path:
    with page.expect_download(timeout=TIMEOUT_MS) as info:
        page.get_by_role("button", name=button, exact=True).click(no_wait_after=True)
    return Path(info.value.path())


@pytest.fixture
def live() -> Iterator[tuple[DashboardHandle, FakeSource]]:
    source = FakeSource(speed=1.0)
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    yield handle, source
    handle.stop()
    source.close()


@pytest.fixture
def held() -> Iterator[tuple[DashboardHandle, FakeSource]]:
    source = FakeSource(speed=1.0, pause_at=4.0)  # the run holds at 4 s, still running: fixed data
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    yield handle, source
    handle.stop()
    source.close()


def test_pause_freezes_the_plots_while_the_run_goes_on_and_resume_goes_live(
    live: tuple[DashboardHandle, FakeSource],
    shared_chromium: Any,
) -> None:
    handle, source = live
    with chromium(browser=shared_chromium) as browsers:
        page = open_dashboard(browsers.new_context(), handle.port)
        _run(source, 120.0)  # long: software WebGL on a loaded machine makes the page slow
        _wait_drawn(page, 1.0)
        view = handle._dashboard.views()[-1]
        page.get_by_role("button", name=PAUSE_LABEL, exact=True).click(timeout=TIMEOUT_MS)
        page.get_by_role("button", name=RESUME_LABEL, exact=True).wait_for(timeout=TIMEOUT_MS)
        page.wait_for_function(
            "() => document.querySelector('[data-testid=scope-status]').innerText.includes('PAUSED')",
            timeout=TIMEOUT_MS)
        assert view.scope.paused
        # every push sent before the pause has landed: the charts hold float32 (web/plots.py)
        _wait_drawn(page, float(np.float32(view.plots.columns["t"][-1])))
        frozen = charts(page)
        scene_updates = handle.stats.scene_updates
        t_frozen = source.snapshot()["t"]
        wait_for(lambda: source.snapshot()["t"] > t_frozen + 2.0, timeout_s=60, what="the run 2 s on")
        later = charts(page)
        for name in (OMEGA0, TIP, VOLTAGE):
            assert later[name]["data"] == frozen[name]["data"], name  # not one sample changed
        assert source.snapshot()["t"] > frozen[TIP]["last"] + 2.0  # the run went on
        assert handle.stats.scene_updates > scene_updates  # the 3D arm stays live
        page.get_by_role("button", name=RESUME_LABEL, exact=True).click(timeout=TIMEOUT_MS)
        _wait_drawn(page, frozen[TIP]["last"] + 2.0)  # live again
        assert "LIVE" in page.locator("[data-testid=scope-status]").inner_text()


def test_zoom_is_linked_the_cursor_shows_everywhere_and_the_csv_is_on_screen(
    held: tuple[DashboardHandle, FakeSource],
    shared_chromium: Any,
) -> None:
    handle, source = held
    with chromium(browser=shared_chromium) as browsers:
        page = open_dashboard(browsers.new_context(), handle.port)
        _run(source, 30.0)
        _wait_drawn(page, 3.99)
        before = charts(page)
        box = before[TIP]["box"]
        y = box["y"] + box["height"] / 2
        page.mouse.move(box["x"] + 0.3 * box["width"], y)
        page.mouse.down()
        page.mouse.move(box["x"] + 0.6 * box["width"], y, steps=8)
        page.mouse.up()
        page.wait_for_function(
            "() => Object.values(window.__viserTestpoints.uplots).every(p => p.chart.scales.x.min > 0.5)",
            timeout=TIMEOUT_MS)
        zoomed = charts(page)
        span = (zoomed[TIP]["min"], zoomed[TIP]["max"])
        # zoomed in the tip plot: the others show the same span. uPlot's sync hands each chart the
        # drag as pixels and each converts it with its own width, so the ends agree to float64
        # rounding (one ulp seen, 2.2399815929317435 against ...743): 1e-12 of the span allows a
        # few thousand ulps and is still a million times finer than one 2 ms sample.
        def same_span(other: tuple[float, float]) -> bool:
            width = span[1] - span[0]
            return all(abs(a - b) <= 1e-12 * width for a, b in zip(other, span, strict=True))
        for name in (OMEGA0, VOLTAGE):
            assert same_span((zoomed[name]["min"], zoomed[name]["max"])), name
        view = handle._dashboard.views()[-1]
        wait_for(lambda: (s := view.scope.span()) is not None and same_span(s), timeout_s=30,
                 what="the browser to report its span")
        exact = view.scope.span()
        assert exact is not None
        # a reader sees the span rounded: a ~1.2 s zoom to 0.01 s, not JavaScript's 17 digits;
        # the exact ends are nowhere in the page's text or inputs
        readout = format_span(exact)
        assert re.fullmatch(r"\d+\.\d{2} – \d+\.\d{2} s", readout), readout
        page.wait_for_function("(text) => [...document.querySelectorAll('input')].some(i => i.value === text)",
                               arg=readout, timeout=TIMEOUT_MS)
        shown = page.evaluate("() => document.body.innerText + ' '"
                              " + [...document.querySelectorAll('input')].map(i => i.value).join(' ')")
        assert repr(exact[0]) not in shown and repr(exact[1]) not in shown

        # the cursor over the voltage plot shows in all three, at the same time
        vbox = zoomed[VOLTAGE]["box"]
        page.mouse.move(vbox["x"] + 0.5 * vbox["width"], vbox["y"] + 0.5 * vbox["height"])
        page.wait_for_function(
            "() => Object.values(window.__viserTestpoints.uplots).every(p => p.chart.cursor.idx != null)",
            timeout=TIMEOUT_MS)
        at = charts(page)
        spacing = (span[1] - span[0]) / 50  # the window has ~400 samples over 4 s: 0.01 s apart
        assert abs(at[TIP]["cursor"] - at[VOLTAGE]["cursor"]) < spacing
        assert abs(at[OMEGA0]["cursor"] - at[VOLTAGE]["cursor"]) < spacing
        legends = page.evaluate("() => Object.values(window.__viserTestpoints.uplots).map(p =>"
                                " [...p.chart.root.querySelectorAll('.u-legend .u-value')].map(e => e.innerText))")
        assert all(values and values[0] not in ("", "--") for values in legends)  # the time at the cursor

        # the CSV is the visible window's samples, cut by the exact span (not the rounded readout)
        exported = read_csv(_download(page, "Export CSV").read_text(encoding="utf-8"))
        assert view.scope.span() == exact
        tip_x, ref, tip = (zoomed[TIP]["data"][i] for i in range(3))
        on_screen = [i for i, x in enumerate(tip_x) if span[0] <= x <= span[1]]
        # the charts hold the float32 the plots send (web/plots.py with_gaps); the CSV the float64 drawn
        def f32(values: Any) -> list[float]:
            return np.asarray(values, dtype=np.float32).tolist()
        assert f32(exported["t [s]"]) == f32([tip_x[i] for i in on_screen])
        assert f32(exported["theta_t [rad]"]) == f32([tip[i] for i in on_screen])
        assert f32(exported["theta_t_ref [rad]"]) == f32([ref[i] for i in on_screen])
        volt_x, u = zoomed[VOLTAGE]["data"][:2]
        assert f32(exported["u [V]"]) == f32([u[i] for i, x in enumerate(volt_x) if span[0] <= x <= span[1]])

        page.get_by_role("button", name="Reset zoom", exact=True).click(timeout=TIMEOUT_MS)
        page.wait_for_function(
            "() => Object.values(window.__viserTestpoints.uplots).map(p => p.chart).every(c =>"
            " c.scales.x.min === c.data[0][0] && c.scales.x.max === c.data[0][c.data[0].length - 1])",
            timeout=TIMEOUT_MS)


def test_bad_y_range_is_refused_the_picker_adds_series_and_png_exports(
    held: tuple[DashboardHandle, FakeSource],
    shared_chromium: Any,
) -> None:
    handle, source = held
    with chromium(browser=shared_chromium) as browsers:
        page = open_dashboard(browsers.new_context(), handle.port)
        _run(source, 30.0)
        _wait_drawn(page, 3.99)
        view = handle._dashboard.views()[-1]
        before = charts(page)
        _field(page, "motor voltage y (V)").fill("-3, 3", force=True, timeout=TIMEOUT_MS)
        _field(page, "tip angle y (rad)").fill("5, 2", force=True, timeout=TIMEOUT_MS)
        wait_for(lambda: view.scope.y_fields["tip"].value == "5, 2", timeout_s=30, what="the typed text")
        page.get_by_role("button", name="Apply y ranges", exact=True).click(timeout=TIMEOUT_MS)
        error = page.locator("[data-testid=scope-error]")
        error.wait_for(timeout=TIMEOUT_MS)
        assert "tip angle y range: min 5 is not below max 2" in error.inner_text()
        assert "Nothing was changed" in error.inner_text()
        time.sleep(1.0)
        after = charts(page)
        for name in (TIP, VOLTAGE):  # the good voltage field was not applied either
            assert (after[name]["ymin"], after[name]["ymax"]) == (before[name]["ymin"], before[name]["ymax"])
        assert all(r is None for r in view.plots.y_ranges.values())

        _field(page, "tip angle y (rad)").fill("-0.5, 1.5", force=True, timeout=TIMEOUT_MS)
        wait_for(lambda: view.scope.y_fields["tip"].value == "-0.5, 1.5", timeout_s=30, what="the typed text")
        page.get_by_role("button", name="Apply y ranges", exact=True).click(timeout=TIMEOUT_MS)
        error.wait_for(state="detached", timeout=TIMEOUT_MS)
        page.wait_for_function(
            "() => Object.values(window.__viserTestpoints.uplots).map(p => p.chart)"
            ".some(c => c.series[1].label === 'θt* ref' && c.scales.y.min === -0.5 && c.scales.y.max === 1.5)",
            timeout=TIMEOUT_MS)
        assert (charts(page)[VOLTAGE]["ymin"], charts(page)[VOLTAGE]["ymax"]) == (-3, 3)

        assert [s["show"] for s in before[TIP]["series"] if s["label"] == "θm motor"] == [False]
        assert GAMMA not in before
        _field(page, "show θm motor (rad)").check(force=True, timeout=TIMEOUT_MS)
        _field(page, "show Γcoup (N m)").check(force=True, timeout=TIMEOUT_MS)
        page.wait_for_function(
            "() => { const c = Object.values(window.__viserTestpoints.uplots).map(p => p.chart);"
            " return c.some(c => c.series.some(s => s.label === 'θm motor' && s.show))"
            " && c.some(c => c.series[1].label === 'Γcoup'); }", timeout=TIMEOUT_MS)
        picked = charts(page)
        theta_m = picked[TIP]["data"][[s["label"] for s in picked[TIP]["series"]].index("θm motor")]
        # the motor angle and the coupling torque, drawn, in the float32 the plots send
        assert theta_m == view.plots.columns["theta_m"].astype(np.float32).tolist()
        assert picked[GAMMA]["data"][1] == view.plots.columns["gamma_coup"].astype(np.float32).tolist()

        png = _download(page, "Export PNG").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n"


#: True when every drawn chart shows its whole data span (no zoom): uPlot's x scale on the first
#: and last x sample. The ends are compared to 1e-9 of the span: viser's client sets them as
#: first + 1.0 * (last - first), a few ulps from last, and a wrong slice is off by whole samples.
WHOLE_SPAN_JS = """() => Object.values(window.__viserTestpoints.uplots).map(p => p.chart)
  .filter(c => c.root.offsetParent !== null).every(c => {
    const x = c.data[0], s = c.scales.x, w = x[x.length - 1] - x[0];
    return x.length > 10 && s.min != null && s.max != null
      && Math.abs(s.min - x[0]) <= 1e-9 * w && Math.abs(s.max - x[x.length - 1]) <= 1e-9 * w;
  })"""


def test_a_plot_redrawn_with_a_new_y_range_keeps_showing_the_whole_window(shared_chromium: Any) -> None:
    """A new y range re-creates the chart in the browser; viser's client then took the zoom it
    keeps (a fraction of the data span) from the new chart's unsettled scale, and the plot showed
    a wrong slice of the window (1.1 s of 10, or nothing) for the rest of the run."""
    source = FakeSource(speed=1.0, pause_at=10.0)  # live while the ranges change, then held
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    try:
        with chromium(browser=shared_chromium) as browsers:
            page = open_dashboard(browsers.new_context(), handle.port)
            _run(source, 30.0)
            _wait_drawn(page, 1.0)
            field = handle._dashboard.views()[-1].scope.y_fields["voltage"]
            for text, low in (("-3, 3", -3), ("auto", -12), ("-4, 4", -4)):  # auto: the ±12 V default
                _field(page, "motor voltage y (V)").fill(text, force=True, timeout=TIMEOUT_MS)
                wait_for(lambda t=text: field.value == t, timeout_s=30, what="the typed text")
                page.get_by_role("button", name="Apply y ranges", exact=True).click(timeout=TIMEOUT_MS)
                page.wait_for_function(
                    "(low) => Object.values(window.__viserTestpoints.uplots).map(p => p.chart)"
                    ".some(c => c.series[1].label === 'u' && c.scales.y.min === low)", arg=low, timeout=TIMEOUT_MS)
            wait_for(lambda: source.snapshot()["t"] >= 9.99, timeout_s=60, what="the run to hold at 10 s")
            _wait_drawn(page, float(np.float32(source.snapshot()["t"])) - 0.01)
            page.wait_for_function(WHOLE_SPAN_JS, timeout=60_000)  # a wrong slice stays wrong: no wait fixes it
    finally:
        handle.stop()
        source.close()
