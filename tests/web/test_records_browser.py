"""Issue 11, recorded runs in the page, in headless Chromium on the real server's records.

Two runs recorded by the real lab (loop process, recorder): paper-exp1 (adaptive) and
fixed-omega0. One browser replays a record through the plots and the 3D arm and shows the
record's own labels; another browser keeps the live run; the e-stop works during a replay;
a replay with a second record overlaid shows both runs' series, each the record's samples.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from server.dashboard_source import LabDashboardSource
from server.records.library import StoreRecordLibrary
from tests.server.conftest import LiveServer, settings_for
from tests.web.test_dashboard_browser import PLOTS_READY_JS
from web.beam import LINK_LENGTH_M, drawn_angles
from web.browser import chromium, chromium_available, wait_for
from web.dashboard import DashboardHandle, start_dashboard
from web.safety import ESTOP_LABEL

pytestmark = [
    pytest.mark.browser,
    pytest.mark.timeout(1200),  # two software-WebGL browsers on 2 cores shared with other work
    pytest.mark.skipif(not chromium_available(), reason="needs /usr/bin/chromium and playwright"),
]
DURATION_S = 3.0
TIMEOUT_MS = 180_000  # two software-WebGL pages on 2 cores shared with other work: page loads take minutes
#: the plots send float32 (web/plots.py with_gaps) and, per pixel column, each series' min and max
#: on one shared x (web/history.py): a drawn value is a recorded value's float32, bit for bit, but
#: not necessarily the one recorded at that x. The overlay is np.interp of the record onto the
#: plot's x: the same x for both series, so that one is recomputed here; ω0 used is held, exact.
F32 = np.float32
INTERP_TOL = 1e-6  # float32 rounding of values up to ~1.2 rad: half an ulp is 6e-8, with margin
#: the rendered disc is placed from float32 positions (viser) on a 0.5 m beam: ~1e-7 m; 1 mm
#: is 1/90 of the disc (the truth test's bound)
DISC_TOL_M = 1e-3

#: {labels, data} of the uPlot chart that has a series labelled ``label``
CHART_JS = """(label) => {
  const charts = Object.values(window.__viserTestpoints.uplots).map(p => p.chart);
  const c = charts.find(c => c.series.some(s => s.label === label));
  if (!c) return null;
  return {labels: c.series.map(s => s.label),
          data: c.data.map(s => Array.from(s, v => (v === null || v === undefined) ? null : v))};
}"""


def _next_second() -> None:
    time.sleep(1.0 - (time.time() % 1.0) + 0.01)  # run ids are to the second: keep name order = time order


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LiveServer, dict[str, str]]]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("records-browser"))).start()
    ids = {}
    try:
        for scenario in ("paper-exp1", "fixed-omega0"):
            _next_second()
            response = server.client.post("/api/run/start", json={
                "scenario": scenario, "mode": "fast", "duration_s": DURATION_S})
            assert response.status_code == 200, response.text
            ids[scenario] = response.json()["run_id"]
            server.wait_run_status(ids[scenario], {"finished"})
        yield server, ids
    finally:
        server.stop()


@pytest.fixture
def dashboard(lab: tuple[LiveServer, dict[str, str]]) -> Iterator[tuple[DashboardHandle, LabDashboardSource]]:
    server, _ids = lab
    source = LabDashboardSource(server.lab)
    handle = start_dashboard(source, host="127.0.0.1", port=0, records=StoreRecordLibrary(server.lab.store))
    yield handle, source
    handle.stop()
    source.close()
    server.client.post("/api/run/reset")


def open_dashboard(context: Any, port: int) -> Any:
    page = context.new_page()
    page.goto(f"http://127.0.0.1:{port}/", timeout=TIMEOUT_MS)
    page.wait_for_function(PLOTS_READY_JS, timeout=TIMEOUT_MS)
    page.get_by_role("button", name=ESTOP_LABEL, exact=True).wait_for(timeout=TIMEOUT_MS)
    return page


def _press(page: Any, name: str) -> None:
    """Click a button of the records folder (as a DOM click: under load a dropdown's closing
    popover can keep Playwright's pointer click waiting for the button to be "stable")."""
    button = page.get_by_role("button", name=name, exact=True)
    button.wait_for(state="attached", timeout=TIMEOUT_MS)
    button.dispatch_event("click")


def _choose_record(page: Any, scenario: str) -> None:
    page.locator("[data-testid=record-row]").first.wait_for(state="attached", timeout=TIMEOUT_MS)
    page.locator("xpath=//*[text()='record']/following::input[1]").click(force=True)
    page.get_by_role("option", name=re.compile(rf"\d\d:\d\d:\d\d {re.escape(scenario)} ")).click(force=True)


def _chart(page: Any, label: str) -> dict[str, Any]:
    chart: dict[str, Any] | None = page.evaluate(CHART_JS, label)
    assert chart is not None, f"no plot has a series {label!r}"
    return chart


def _series(chart: dict[str, Any], label: str) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(chart["data"][0], dtype=float)
    y = chart["data"][chart["labels"].index(label)]
    return x, np.asarray([math.nan if v is None else v for v in y], dtype=float)


def _record(server: LiveServer, run_id: str) -> dict[str, np.ndarray]:
    return server.lab.store.columns(run_id)  # the record itself, read apart from the dashboard


def _text(page: Any, testid: str) -> str | None:
    """The element's text now, or None (read in one evaluation: the readout is re-rendered at
    every frame of a replay, so a locator's element may be replaced before it is read)."""
    text: str | None = page.evaluate(
        "(id) => { const e = document.querySelector(`[data-testid=${id}]`); return e ? e.innerText : null; }", testid)
    return text


def _wait_text(page: Any, testid: str, needle: str = "") -> str:
    page.wait_for_function(
        "([id, needle]) => { const e = document.querySelector(`[data-testid=${id}]`);"
        " return !!e && e.innerText.includes(needle); }", arg=[testid, needle], timeout=TIMEOUT_MS)
    text = _text(page, testid)
    assert text is not None
    return text


def _is_from(record: dict[str, np.ndarray], x: np.ndarray, tip: np.ndarray) -> bool:
    """Every drawn t is a recorded time and every drawn θt a recorded value of ``record`` (float32)."""
    return bool(len(x) > 20 and np.isin(x.astype(F32), record["t"].astype(F32)).all()
                and np.isin(tip.astype(F32), record["theta_t_true"].astype(F32)).all())


def _drawn_samples_of(page: Any, record: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The tip plot's (t, θt) once it holds ``record``'s samples (the plots follow the label by a
    frame or two); fails with what was drawn if it never does."""
    deadline = time.monotonic() + TIMEOUT_MS / 1000
    while True:
        x, tip = _series(_chart(page, "θt tip"), "θt tip")
        if _is_from(record, x, tip):
            return x, tip
        if time.monotonic() > deadline:
            raise AssertionError(f"the tip plot never held the record's samples: x {x[:5]} .. tip {tip[:5]}")
        time.sleep(0.5)


def _label(page: Any) -> str:
    return _wait_text(page, "replay-label")


def test_replay_shows_the_records_samples_and_labels_in_one_browser_only(
    lab: tuple[LiveServer, dict[str, str]], dashboard: tuple[DashboardHandle, LabDashboardSource],
    shared_chromium: Any,
) -> None:
    server, ids = lab
    handle, source = dashboard
    replayed = _record(server, ids["paper-exp1"])
    # a live run of another scenario goes on meanwhile: the replay's labels must be the record's
    source.send({"type": "select_scenario", "scenario": "payload-change"})
    wait_for(lambda: source.snapshot()["scenario"] == "payload-change", timeout_s=30, what="the next scenario")
    # software WebGL on 2 loaded cores: small pages
    with chromium(width=1000, height=700, browser=shared_chromium) as browsers:
        page = open_dashboard(browsers.new_context(), handle.port)
        other = open_dashboard(browsers.new_context(), handle.port)
        source.send({"type": "start", "scenario": "payload-change", "mode": "realtime",
                     "params": {"run": {"duration": 120.0}, "trajectory": {"amplitude": -1.0}}})  # unlike any record
        wait_for(lambda: source.snapshot()["phase"] == "running", timeout_s=30, what="the live run")
        live_id = source.snapshot()["run_id"]  # (web.browser.wait_for returns nothing)
        _choose_record(page, "paper-exp1")
        page.locator("xpath=//*[text()='replay speed']/following::input[1]").click(force=True)
        page.get_by_role("option", name="0.5×", exact=True).click(force=True)
        _press(page, "Replay")
        label = _label(page)
        assert label.startswith("REPLAY 0.5×")
        assert ids["paper-exp1"] in label
        assert "fast · paper-exp1 · algebraic · adaptive ω0" in label  # the record's, not the dropdown's
        assert "payload-change" not in label
        assert "REPLAY" in _wait_text(page, "records-showing", "REPLAY")

        # time-driven: the replayed span grows, and every drawn sample is a recorded one
        spans = []
        for _ in range(2):
            x, _tip = _drawn_samples_of(page, replayed)
            spans.append(x[-1])
            time.sleep(1.0)
        assert spans[1] > spans[0], spans
        # the readout's values are the record's at the replayed time (printed to 0.01 s and 1 mrad)
        text = page.evaluate(  # the label and the values are one html element: read both at once
            "() => document.querySelector('[data-testid=replay-label]').innerText + ' ' +"
            " document.querySelector('[data-testid=readout]').innerText")
        t_shown = float(re.search(r"t = (\d+\.\d\d) /", text).group(1))  # type: ignore[union-attr]
        tip_shown = float(re.search(r"θt ([+-]\d\.\d{3})", text).group(1))  # type: ignore[union-attr]
        near = np.abs(replayed["t"] - t_shown) <= 0.005 + 1e-9
        assert replayed["theta_t_true"][near].min() - 5e-4 <= tip_shown <= replayed["theta_t_true"][near].max() + 5e-4

        # the other browser keeps the live run: no label, the live run's samples (checked below)
        assert "LIVE" in _wait_text(other, "records-showing", "LIVE")
        assert _text(other, "replay-label") is None
        other.wait_for_function(f"() => ({CHART_JS})('θt tip').data[0].length > 20", timeout=TIMEOUT_MS)
        live_x, live_tip = _series(_chart(other, "θt tip"), "θt tip")

        # at the replay's end the 3D arm stands where the record's last sample puts it
        _wait_text(page, "replay-label", "ended")
        client_id, panel = next((c, p) for c, p in handle._dashboard._record_panels.items() if p.replay is not None)
        assert panel.replay is not None
        time.sleep(1.0)  # the frame thread sends the held pose
        k = panel.replay._fed - 1
        assert k == len(replayed["t"]) - 1
        row = {name: float(replayed[name][k]) for name in ("theta_m", "theta_t_true", "theta_t_ref")}
        exaggeration = handle.display_of(client_id)[0]
        _hub, tip_angle, _ref = drawn_angles(row["theta_m"], row["theta_t_true"], row["theta_t_ref"],
                                             exaggeration=exaggeration)
        # what this browser's scene was sent (the truth test holds the rendered disc to it)
        disc = handle._dashboard.view_of(client_id).scene.disc_centre()
        expected = (LINK_LENGTH_M * math.cos(tip_angle), LINK_LENGTH_M * math.sin(tip_angle))
        assert math.dist(tuple(disc)[:2], expected) < DISC_TOL_M
        other_id = next(c for c in handle._dashboard._record_panels if c != client_id)
        assert math.dist(tuple(handle._dashboard.view_of(other_id).scene.disc_centre())[:2], expected) > 0.1

        # the e-stop stays reachable and stops the live run while this browser replays
        assert source.snapshot()["phase"] == "running"
        # (the button: Esc with a dropdown focused is taken by the dropdown, see the report)
        page.get_by_role("button", name=ESTOP_LABEL, exact=True).click()
        wait_for(lambda: source.snapshot()["phase"] == "fault", timeout_s=60, what="the e-stop")
        assert source.snapshot()["u"] == 0.0
        server.wait_run_status(live_id, {"fault"})
        assert _is_from(_record(server, live_id), live_x, live_tip)  # the live run's samples
        assert not _is_from(replayed, live_x, live_tip)
        assert "FAULT: emergency stop" in _wait_text(page, "banner", "FAULT")
        assert _text(page, "replay-label") is not None

        _press(page, "Back to live")
        _wait_text(page, "records-showing", "LIVE")
        page.wait_for_function("() => !document.querySelector('[data-testid=replay-label]')", timeout=TIMEOUT_MS)


def test_overlay_of_two_recorded_runs_shows_both_series(
    lab: tuple[LiveServer, dict[str, str]], dashboard: tuple[DashboardHandle, LabDashboardSource],
    shared_chromium: Any,
) -> None:
    server, ids = lab
    handle, _source = dashboard
    adaptive, fixed = _record(server, ids["paper-exp1"]), _record(server, ids["fixed-omega0"])
    with chromium(width=1000, height=700, browser=shared_chromium) as browsers:
        page = open_dashboard(browsers.new_context(), handle.port)
        _choose_record(page, "paper-exp1")
        page.locator("xpath=//*[text()='replay speed']/following::input[1]").click(force=True)
        page.get_by_role("option", name="10×", exact=True).click(force=True)
        _press(page, "Replay")
        _choose_record(page, "fixed-omega0")
        _press(page, "Overlay on plots")
        assert ids["fixed-omega0"] in _wait_text(page, "overlay-label", ids["fixed-omega0"])
        _wait_text(page, "replay-label", "ended")
        _drawn_samples_of(page, adaptive)  # run A's samples, to its end (checked below)
        page.wait_for_function(f"() => ({CHART_JS})('θt tip').labels.some(l => l && l.startsWith('B: '))",
                               timeout=TIMEOUT_MS)
        overlay_tip = next(lbl for lbl in _chart(page, "θt tip")["labels"]
                           if lbl and lbl.startswith("B: θt tip") and "fixed-omega0" in lbl)
        chart = _chart(page, overlay_tip)
        x, tip_a = _series(chart, "θt tip")
        _, tip_b = _series(chart, overlay_tip)
        assert x[0] < 0.1 and x[-1] == pytest.approx(adaptive["t"][-1])  # the whole 3 s run in the 10 s window
        assert _is_from(adaptive, x, tip_a)  # run A: its values
        np.testing.assert_allclose(tip_b, np.interp(x, fixed["t"], fixed["theta_t_true"]), rtol=0, atol=INTERP_TOL)
        assert np.isfinite(tip_b).all()
        assert np.max(np.abs(tip_a - tip_b)) > 0.01  # two different runs: adaptive vs fixed omega0 differ
        # the omega0 plot: B's controller stays at its initial guess, A's moves to its estimate
        omega = _chart(page, "used")
        used_b_label = next(lbl for lbl in omega["labels"] if lbl and lbl.startswith("B: ω0 used"))
        xo, used_a = _series(omega, "used")
        _, used_b = _series(omega, used_b_label)
        assert np.nanmax(np.abs(used_b - fixed["omega0_used"][0])) < INTERP_TOL
        assert used_a[-1] == pytest.approx(adaptive["omega0_used"][-1])
        assert abs(used_a[-1] - used_b[-1]) > 1.0
        volts = _chart(page, "u")
        assert any(lbl and lbl.startswith("B: u") for lbl in volts["labels"])

        _press(page, "Clear overlay")
        page.wait_for_function(f"() => !({CHART_JS})('θt tip').labels.some(l => l && l.startsWith('B: '))",
                               timeout=TIMEOUT_MS)
        page.wait_for_function("() => !document.querySelector('[data-testid=overlay-label]')", timeout=TIMEOUT_MS)
        assert xo.size > 0
