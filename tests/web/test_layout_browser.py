"""Issue 11, finding 6 and "a layout that fits 1366x768 and 1920x1080", in headless Chromium:

- the rig at any angle (the tip disc at 0 deg included) is drawn where the page shows the 3D
  canvas, not under a panel: the disc's rim and the beam's circle, projected with the page's own
  three.js camera, land on the canvas (``document.elementFromPoint`` finds the canvas there);
- the status line and the e-stop are visible without scrolling, covered by nothing;
- the gauge-noise box shows its value in a sane format (the number fits its box, and means the
  parameter in the label's unit);
- the projector view (per browser) makes the ω0 plot tall and the readout large, in that browser only.
"""

from __future__ import annotations

import contextlib
import math
import re
from collections.abc import Iterator
from typing import Any

import pytest

from tests.web.test_dashboard_browser import PLOTS_READY_JS
from web.beam import LINK_LENGTH_M, TIP_DISC_DIAMETER_M
from web.browser import chromium, chromium_available, wait_for
from web.dashboard import DashboardHandle, start_dashboard
from web.fake_source import FakeSource
from web.safety import ESTOP_LABEL

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not chromium_available(), reason="needs /usr/bin/chromium and playwright"),
]
SIZES = ((1366, 768), (1920, 1080))
#: Page load in software WebGL with the machine shared by several test runs took over 60 s here.
TIMEOUT_MS = 180_000
HIDE_TOAST = ".mantine-Notifications-root { display: none !important; }"  # software-WebGL warning only

#: Screen position (CSS px) of world points with the page's camera, and what the page draws there.
PROJECT_JS = """(points) => {
  const cam = window.__viserMutable.camera;
  const canvas = [...document.querySelectorAll('canvas')]
    .find(c => c.width > 0 && c.closest('[class*=uplot]') === null);
  const r = canvas.getBoundingClientRect();
  cam.updateMatrixWorld();
  return points.map(([name, x, y, z]) => {
    const v = cam.position.clone().set(x, y, z).project(cam);
    const sx = r.x + (v.x + 1) / 2 * r.width, sy = r.y + (1 - v.y) / 2 * r.height;
    const hit = document.elementFromPoint(sx, sy);
    return {name, x: Math.round(sx), y: Math.round(sy), in_front: v.z < 1,
            on_canvas: hit !== null && hit.tagName === 'CANVAS'};
  });
}"""
#: Where an element is and whether it is the topmost thing at its centre (looked up in the same
#: call: the status line's HTML is re-sent whenever its text changes, a held handle goes stale).
VISIBLE_JS = """(which) => {
  const el = which === 'status' ? document.querySelector('[data-testid=phase]')
    : [...document.querySelectorAll('button')].find(b => b.innerText.includes('EMERGENCY STOP'));
  if (!el) return null;
  const r = el.getBoundingClientRect();
  const hit = document.elementFromPoint(r.x + r.width / 2, r.y + r.height / 2);
  return {top: r.top, bottom: r.bottom, left: r.left, right: r.right, width: innerWidth, height: innerHeight,
          uncovered: hit !== null && (el === hit || el.contains(hit) || hit.contains(el))};
}"""


def open_dashboard(context: Any, port: int) -> Any:
    page = context.new_page()
    page.set_default_timeout(TIMEOUT_MS)
    page.goto(f"http://127.0.0.1:{port}/", timeout=TIMEOUT_MS)
    page.wait_for_function(PLOTS_READY_JS, timeout=TIMEOUT_MS)
    page.get_by_role("button", name=ESTOP_LABEL, exact=True).wait_for(timeout=TIMEOUT_MS)
    return page


def rig_points() -> list[list[Any]]:
    """[name, x, y, z]: the tip disc's rim at 0 deg, and the disc's centre every 30 deg round the hub (m)."""
    r, L = TIP_DISC_DIAMETER_M / 2.0, LINK_LENGTH_M
    rim = [[f"disc at 0 deg, rim {d} deg", L + r * math.cos(math.radians(d)), r * math.sin(math.radians(d)), 0.0]
           for d in (0, 90, 180, 270)]
    circle = [[f"disc at {d} deg", L * math.cos(math.radians(d)), L * math.sin(math.radians(d)), 0.0]
              for d in range(0, 360, 30)]
    return [*rim, *circle, ["hub", 0.0, 0.0, 0.0]]


@pytest.fixture
def dashboard() -> Iterator[tuple[DashboardHandle, FakeSource]]:
    source = FakeSource(speed=1.0)
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    yield handle, source
    handle.stop()
    source.close()


def _rig_on_canvas(page: Any) -> list[dict[str, Any]]:
    """The projected rig points not drawn on the canvas (empty: all visible); polled, since the
    camera is framed once the browser has reported its canvas' size."""
    last: list[dict[str, Any]] = []

    def all_on_canvas() -> bool:
        nonlocal last
        last = [p for p in page.evaluate(PROJECT_JS, rig_points()) if not (p["on_canvas"] and p["in_front"])]
        return not last

    with contextlib.suppress(TimeoutError):  # then ``last`` says which points are hidden
        wait_for(all_on_canvas, timeout_s=30, what="the rig inside the 3D canvas", poll_s=0.5)
    return last


@pytest.mark.parametrize(("width", "height"), SIZES, ids=lambda v: str(v))
def test_the_rig_the_status_and_the_estop_fit(dashboard: tuple[DashboardHandle, FakeSource],
                                              width: int, height: int, shared_chromium: Any) -> None:
    handle, _source = dashboard
    with chromium(width=width, height=height, browser=shared_chromium) as browsers:
        page = open_dashboard(browsers.new_context(), handle.port)
        page.add_style_tag(content=HIDE_TOAST)
        page.wait_for_function("() => !!window.__viserMutable.nodeRefFromName['/rig/arm/tip']", timeout=TIMEOUT_MS)
        hidden = _rig_on_canvas(page)
        assert hidden == [], f"rig points not drawn on the canvas at {width}x{height}: {hidden}"
        for name in ("status", "e-stop"):
            box = page.evaluate(VISIBLE_JS, name)
            assert box["top"] >= 0 and box["bottom"] <= box["height"], (name, box)  # no scrolling needed
            assert box["left"] >= 0 and box["right"] <= box["width"], (name, box)
            assert box["uncovered"], (name, box)


def test_the_gauge_noise_box_shows_a_sane_number(dashboard: tuple[DashboardHandle, FakeSource],
                                                 shared_chromium: Any) -> None:
    handle, source = dashboard
    noise = source.snapshot()["params"]["sensors"]["torque_noise_std"]
    with chromium(width=1366, height=768, browser=shared_chromium) as browsers:
        page = open_dashboard(browsers.new_context(), handle.port)
        label = page.locator("xpath=//*[starts-with(normalize-space(text()), 'gauge noise')]").first
        box = page.locator("xpath=//*[starts-with(normalize-space(text()), 'gauge noise')]/following::input[1]")
        text, fits = box.evaluate("(el) => [el.value, el.scrollWidth <= el.clientWidth + 1]")
        unit = re.search(r"\((.*)\)", label.inner_text().replace("\n", " "))
        print(f"\ngauge noise box: {text!r} under label {label.inner_text()!r}, fits its box: {fits}")
        assert re.fullmatch(r"-?\d+(\.\d{1,3})?", text), text  # a short number, no "0.0000:"
        assert fits, text
        scale = {"µN m": 1e6, "mN m": 1e3, "N m": 1.0}[unit.group(1) if unit else "N m"]
        assert float(text) / scale == pytest.approx(noise, rel=1e-6), (text, noise)  # the parameter, exactly


def test_the_projector_view_makes_the_omega0_plot_and_the_readout_big(
        dashboard: tuple[DashboardHandle, FakeSource], shared_chromium: Any) -> None:
    """In the page (that it is per browser: tests/web/test_layout_wire.py, with wire clients)."""
    handle, _source = dashboard
    height_js = ("() => { const c = Object.values(window.__viserTestpoints.uplots).map(p => p.chart)"
                 ".find(c => (c.series[1] || {}).label === 'estimate'); return c.height; }")
    font_js = "() => parseFloat(getComputedStyle(document.querySelector('[data-testid=readout]')).fontSize)"
    with chromium(width=1920, height=1080, browser=shared_chromium) as browsers:
        page = open_dashboard(browsers.new_context(), handle.port)
        page.add_style_tag(content=HIDE_TOAST)
        before, font = page.evaluate(height_js), page.evaluate(font_js)
        page.get_by_text("projector view", exact=True).click()
        page.wait_for_function(f"() => ({height_js})() > {1.5 * before}", timeout=TIMEOUT_MS)
        page.wait_for_function(f"() => ({font_js})() > {1.4 * font}", timeout=TIMEOUT_MS)
        assert _rig_on_canvas(page) == []  # the narrower canvas is re-framed


#: The Safety panel's box and the boxes of the plots panel's Display folder labels (CSS px).
SAFETY_AND_DISPLAY_JS = """() => {
  const button = [...document.querySelectorAll('button')].find(b => b.innerText.includes('EMERGENCY STOP'));
  let panel = button;
  while (panel && !['absolute', 'fixed'].includes(getComputedStyle(panel).position)) panel = panel.parentElement;
  const box = (e) => { const r = e.getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom]; };
  const names = ['deflection ×', 'plot window (s)', 'window end (s)', 'projector view'];
  const labels = [...document.querySelectorAll('*')]
    .filter(e => e.children.length === 0 && names.includes((e.innerText || '').trim()))
    .map(e => [e.innerText.trim(), ...box(e)]);
  return {safety: panel ? box(panel) : null, labels};
}"""


def _overlaps(a: list[float], b: list[float]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


@pytest.mark.parametrize("projector", [False, True], ids=["normal", "projector"])
def test_the_safety_panel_covers_no_display_label_at_1366(dashboard: tuple[DashboardHandle, FakeSource],
                                                           projector: bool, shared_chromium: Any) -> None:
    """At 1366x768 (a projector) the 400 px Safety panel, floated 72 px into the 3D view, covered
    the Display folder's labels once the plots panel widened (the projector view leaves the 3D
    view 282 px). It now fits inside the view."""
    handle, _source = dashboard
    with chromium(width=1366, height=768, browser=shared_chromium) as browsers:
        page = open_dashboard(browsers.new_context(), handle.port)
        page.add_style_tag(content=HIDE_TOAST)
        if projector:
            page.get_by_text("projector view", exact=True).click()
        page.mouse.move(1300, 500)
        page.mouse.wheel(0, 4000)  # the plots panel scrolled to its Display folder, at the bottom

        def clear() -> bool:
            boxes = page.evaluate(SAFETY_AND_DISPLAY_JS)
            clear.last = boxes  # type: ignore[attr-defined]
            return bool(boxes["safety"]) and len(boxes["labels"]) == 4 and not any(
                _overlaps(boxes["safety"], label[1:]) for label in boxes["labels"])

        with contextlib.suppress(TimeoutError):  # the panel is re-floated once the page reports its size
            wait_for(clear, timeout_s=30, what="the Safety panel clear of the Display labels", poll_s=0.5)
        assert clear(), clear.last  # type: ignore[attr-defined]
        assert _rig_on_canvas(page) == [] or projector  # (the projector's narrow view: test above, 1920)


#: Every plot's drawing area (uPlot's ``over``, where the traces are) and its legend's box (CSS px).
LEGEND_AND_PLOT_JS = """() => Object.values(window.__viserTestpoints.uplots).map(p => p.chart)
  .filter(c => c.root.offsetParent !== null).map(c => {
    const box = (e) => { const r = e.getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom]; };
    const legend = c.root.querySelector('.u-legend');
    return {plot: c.series[1].label, over: box(c.over), legend: legend ? box(legend) : null,
            rows: legend ? legend.querySelectorAll('.u-series').length : 0};
  })"""
TIP_INTO_VIEW_JS = """() => Object.values(window.__viserTestpoints.uplots).map(p => p.chart)
  .find(c => c.series[1].label === 'θt* ref').over.scrollIntoView({block: 'center'})"""


CURSOR_ON_EVERY_PLOT_JS = ("() => Object.values(window.__viserTestpoints.uplots).map(p => p.chart)"
                           ".filter(c => c.root.offsetParent !== null).every(c => c.cursor.idx != null)")


def _cursor_on_every_plot(page: Any) -> None:
    """Put the mouse on the tip plot until every shown plot has a cursor (every legend its values).

    A chart is re-created when its options change (the tip's y range steps as the run goes on),
    and a new chart has no cursor until the mouse moves again: one move followed by a wait for
    every cursor waited for ever when a chart was re-created just after it (a 180 s timeout on a
    loaded run). Each poll moves the mouse to the tip plot's centre where it is now, 1 px to
    one side or the other (a move to where the mouse already is sends no event)."""
    moves = 0

    def cursor_everywhere() -> bool:
        nonlocal moves
        if page.evaluate(CURSOR_ON_EVERY_PLOT_JS):
            return True
        tip = next(p for p in page.evaluate(LEGEND_AND_PLOT_JS) if p["plot"] == "θt* ref")
        x0, y0, x1, y1 = tip["over"]
        moves += 1
        page.mouse.move((x0 + x1) / 2 + moves % 2, (y0 + y1) / 2)
        return bool(page.evaluate(CURSOR_ON_EVERY_PLOT_JS))

    wait_for(cursor_everywhere, timeout_s=TIMEOUT_MS / 1000, what="a cursor on every plot", poll_s=0.5)


@pytest.mark.parametrize(("width", "height"), ((1600, 900), (1366, 768)), ids=lambda v: str(v))
def test_no_legend_covers_a_plots_traces(dashboard: tuple[DashboardHandle, FakeSource],
                                         width: int, height: int, shared_chromium: Any) -> None:
    """The legends (with the cursor's values in them, the widest they get) sit outside every
    plot's drawing area: with the optional signals picked (the tip plot's legend then has six
    entries and wraps), and in the projector view (wider plots, a tall ω0 plot)."""
    handle, source = dashboard
    with chromium(width=width, height=height, browser=shared_chromium) as browsers:
        page = open_dashboard(browsers.new_context(), handle.port)
        page.add_style_tag(content=HIDE_TOAST)
        source.send({"type": "start", "scenario": "paper-exp1", "mode": "realtime",
                     "params": {"run": {"duration": 60.0}}})
        page.wait_for_function("() => Object.values(window.__viserTestpoints.uplots)"
                               ".every(p => p.chart.data[0].length > 10)", timeout=TIMEOUT_MS)
        for label in ("show θm motor (rad)", "show θm* ref (rad)", "show residual ratio (1)"):
            page.locator(f"xpath=//*[contains(text(), '{label}')]/following::input[1]").check(
                force=True, timeout=TIMEOUT_MS)
        page.wait_for_function("() => Object.values(window.__viserTestpoints.uplots).map(p => p.chart)"
                               ".some(c => c.series[1].label === 'residual ratio' && c.root.offsetParent !== null)",
                               timeout=TIMEOUT_MS)
        for view in ("normal", "projector"):
            if view == "projector":
                page.get_by_text("projector view", exact=True).click()
                page.wait_for_function("() => { const c = Object.values(window.__viserTestpoints.uplots)"
                                       ".map(p => p.chart).find(c => c.series[1].label === 'estimate');"
                                       " return c.height > 300; }", timeout=TIMEOUT_MS)
            page.evaluate(TIP_INTO_VIEW_JS)
            _cursor_on_every_plot(page)

            def settled_clear() -> bool:  # a chart re-created this instant (the tip's range steps) lays out again
                plots = page.evaluate(LEGEND_AND_PLOT_JS)
                settled_clear.last = plots  # type: ignore[attr-defined]
                return all(p["legend"] is not None and not _overlaps(p["legend"], p["over"]) for p in plots)

            with contextlib.suppress(TimeoutError):
                wait_for(settled_clear, timeout_s=20, what="every legend clear of its plot", poll_s=0.5)
            plots = settled_clear.last  # type: ignore[attr-defined]
            assert {"estimate", "θt* ref", "u", "residual ratio"} <= {p["plot"] for p in plots}, plots
            for p in plots:
                assert p["legend"] is not None and p["rows"] >= 2, (view, p)
                assert not _overlaps(p["legend"], p["over"]), (f"{width}x{height} {view}: the legend of "
                                                               f"{p['plot']!r} covers its plot", p)


#: The page's 3D canvas drawing-buffer size, and when (page ms) it last changed (observed from the test).
CANVAS_WATCH_JS = """() => {
  const c = window.__viserMutable.canvas;
  window.__testCanvas = {changed_ms: performance.now()};
  new MutationObserver(() => { window.__testCanvas.changed_ms = performance.now(); })
    .observe(c, {attributes: true, attributeFilter: ['width', 'height']});
}"""
CANVAS_NOW_JS = """() => { const c = window.__viserMutable.canvas;
  return {size: [c.width, c.height], quiet_ms: performance.now() - window.__testCanvas.changed_ms}; }"""
#: CPU slow-down of the page (Chromium's DevTools throttling): at 4 the projector view's canvas
#: resized twice, the second time after the server's last ask, and was never reported (5 runs of 6
#: failed here before web/display.py's CANVAS_SIZE_JS; at 8, 0 of 3: the resizes came in time).
SLOW_PAGE_RATE = 4
#: How long (page ms) the canvas keeps its size before it counts as settled: its resizes after the
#: projector switch came up to 2.6 s apart on the slowed page.
SETTLED_MS = 5000


def test_the_server_learns_the_canvas_size_a_slow_page_settles_on(
        dashboard: tuple[DashboardHandle, FakeSource], shared_chromium: Any) -> None:
    """The Safety panel is floated (and the camera framed) for the canvas size the browser
    reported: on a loaded machine the page resized its 3D canvas after the projector switch and
    said nothing, and the panel stayed over the Display labels (the test above, failed once in the
    full suite). Whatever the page settles on, the server must hear."""
    handle, _source = dashboard
    with chromium(width=1366, height=768, browser=shared_chromium) as browsers:
        context = browsers.new_context()
        page = open_dashboard(context, handle.port)
        page.add_style_tag(content=HIDE_TOAST)
        page.evaluate(CANVAS_WATCH_JS)
        cdp = context.new_cdp_session(page)
        cdp.send("Emulation.setCPUThrottlingRate", {"rate": SLOW_PAGE_RATE})
        page.get_by_text("projector view", exact=True).click()
        (client,) = handle.server.get_clients().values()

        def settled_and_known() -> bool:
            now = page.evaluate(CANVAS_NOW_JS)
            known = [int(client.camera.image_width), int(client.camera.image_height)]
            settled_and_known.last = (now, known)  # type: ignore[attr-defined]
            return now["quiet_ms"] > SETTLED_MS and now["size"] == known

        with contextlib.suppress(TimeoutError):
            wait_for(settled_and_known, timeout_s=60, what="the settled canvas size known to the server", poll_s=0.5)
        cdp.send("Emulation.setCPUThrottlingRate", {"rate": 1})
        now, known = settled_and_known.last  # type: ignore[attr-defined]
        assert now["quiet_ms"] > SETTLED_MS, now  # the page settled (else the test says nothing)
        assert now["size"] == known, f"the page's canvas is {now['size']}, the server was told {known}"
