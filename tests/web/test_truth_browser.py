"""Issue 11 (a), truthful by construction, in headless Chromium over the fake source:

- every message web/ code gives viser is given on the dashboard's frame thread, also while a
  second browser connects mid-run and a third unlocks with the operator token;
- in every sampled animation frame the rendered beam ends where the rendered tip disc is;
- the browser's omega0 plot holds no 0 (and no NaN) while there is no estimate: a gap
  (``null``), and the update series is a gap but at the update's spike.
"""

from __future__ import annotations

import math
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from viser.infra import _async_message_buffer

from tests.web.test_dashboard_browser import PLOTS_READY_JS, TIMEOUT_MS, open_dashboard
from web.browser import chromium, chromium_available, wait_for
from web.dashboard import DashboardHandle, start_dashboard
from web.fake_source import FakeSource

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not chromium_available(), reason="needs /usr/bin/chromium and playwright"),
]
WEB_DIR = str(Path(__file__).resolve().parents[2] / "web")
TOKEN = "truth-token-0123456789"
#: The beam's last point and the disc's centre are computed from the same angle in float32
#: (viser sends float32 points): a few µm apart at most on a 0.5 m beam. 1 mm is 1/90 of the
#: disc's diameter; on main a lagging beam is off by the distance the tip moves in a frame.
COINCIDE_M = 1e-3

#: Per animation frame: the rendered beam's end and the rendered disc's centre (world x, y, z).
SAMPLE_BEAM_AND_DISC_JS = """(frames) => new Promise((resolve) => {
  function world(obj, p) {
    obj.updateWorldMatrix(true, false);
    const e = obj.matrixWorld.elements;
    return [0, 1, 2].map(i => e[i]*p[0] + e[4 + i]*p[1] + e[8 + i]*p[2] + e[12 + i]);
  }
  function find(obj, pred) {
    if (pred(obj)) return obj;
    for (const c of obj.children) { const f = find(c, pred); if (f) return f; }
    return null;
  }
  function beamEnd() {
    const root = window.__viserMutable.nodeRefFromName['/rig/arm/beam']; if (!root) return null;
    const line = find(root, (o) => o.geometry && o.geometry.attributes && o.geometry.attributes.instanceEnd);
    if (!line) return null;
    const a = line.geometry.attributes.instanceEnd, n = a.count - 1;
    return world(line, [a.getX(n), a.getY(n), a.getZ(n)]);
  }
  function discCentre() {
    const root = window.__viserMutable.nodeRefFromName['/rig/arm/tip']; if (!root) return null;
    const mesh = find(root, (o) => o.isMesh && o.geometry && o.geometry.attributes.position);
    if (!mesh) return null;
    mesh.geometry.computeBoundingBox();
    const b = mesh.geometry.boundingBox;
    return world(mesh, [(b.min.x + b.max.x) / 2, (b.min.y + b.max.y) / 2, (b.min.z + b.max.z) / 2]);
  }
  const out = [];
  let k = 0;
  function tick() {
    try {
      const e = beamEnd(), c = discCentre();
      if (e && c) out.push([...e, ...c]);
    } catch (err) { resolve({error: String(err), samples: out}); return; }
    k += 1;
    if (k < frames) requestAnimationFrame(tick); else resolve(out);
  }
  requestAnimationFrame(tick);
})"""

#: The omega0 plot's data as the browser holds it: [x, estimate, used, true, initial, update].
OMEGA0_DATA_JS = """() => {
  const plots = Object.values(window.__viserTestpoints.uplots).map(p => p.chart);
  const chart = plots.find(c => (c.series[1] || {}).label === 'estimate');
  // each series as uPlot reads it over the x values: past a series' end, undefined (a gap)
  const n = chart.data[0].length;
  return chart.data.map(s => Array.from({length: n}, (_, i) => (s[i] === null || s[i] === undefined) ? null
                                                 : (Number.isNaN(s[i]) ? 'NaN' : s[i])));
}"""


class ViserCallLog:
    """Every message pushed to viser from a stack that runs through web/, with its thread."""

    def __init__(self) -> None:
        self.foreign: list[str] = []
        self.on_frame_thread = 0
        self._lock = threading.Lock()

    def record(self) -> None:
        frame = sys._getframe(2)
        through_web = None
        while frame is not None:
            code = frame.f_code
            if code.co_name == "__init__" and code.co_filename.endswith("viser/_viser.py"):
                return  # the server's own construction, before there is a dashboard
            if through_web is None and code.co_filename.startswith(WEB_DIR):
                through_web = f"{Path(code.co_filename).name}:{code.co_name}"
            frame = frame.f_back
        if through_web is None:
            return  # viser's own bookkeeping
        name = threading.current_thread().name
        with self._lock:
            if name == "flexarm-dashboard":
                self.on_frame_thread += 1
            else:
                self.foreign.append(f"{through_web} on thread {name}")


def _sample(page: Any, frames: int) -> list[list[float]]:
    result = page.evaluate(SAMPLE_BEAM_AND_DISC_JS, frames)
    assert not isinstance(result, dict), result  # the sampler failed in the page
    samples: list[list[float]] = result
    return samples


@pytest.fixture
def logged(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[DashboardHandle, FakeSource, ViserCallLog]]:
    log = ViserCallLog()
    original = _async_message_buffer.AsyncMessageBuffer.push

    def push(self: Any, message: Any) -> None:
        log.record()
        original(self, message)

    monkeypatch.setattr(_async_message_buffer.AsyncMessageBuffer, "push", push)
    source = FakeSource(speed=1.0)
    handle = start_dashboard(source, host="127.0.0.1", port=0, check_token=lambda t: t == TOKEN)
    yield handle, source, log
    handle.stop()
    source.close()


def test_one_thread_calls_viser_and_the_beam_meets_the_disc(
    logged: tuple[DashboardHandle, FakeSource, ViserCallLog],
    shared_chromium: Any,
) -> None:
    handle, source, log = logged
    # software WebGL: ~1 frame/s at 1600x900 here
    with chromium(width=1000, height=700, browser=shared_chromium) as browsers:
        page = open_dashboard(browsers.new_context(), handle.port)
        page.wait_for_function("() => !!window.__viserMutable.nodeRefFromName['/rig/arm/tip']", timeout=TIMEOUT_MS)
        # back and forth for 30 s: the arm moves during the whole test
        source.send({"type": "start", "scenario": "paper-exp1", "mode": "realtime",
                     "params": {"run": {"duration": 30.0}, "trajectory": {"moves": 30, "dwell_time": 0.0}}})
        wait_for(lambda: source.snapshot()["phase"] == "running", timeout_s=30, what="the run to start")
        # a second browser connects mid-run: its views are built while the first one's update
        second = browsers.new_context().new_page()
        second.goto(f"http://127.0.0.1:{handle.port}/")
        samples = _sample(page, 20)
        second.wait_for_function(PLOTS_READY_JS, timeout=TIMEOUT_MS)
        field = second.locator("xpath=//*[text()='Operator token']/following::input[1]")
        field.fill(TOKEN)
        field.press("Enter")
        second.get_by_role("button", name="Unlock controls", exact=True).click()
        second.wait_for_function("() => document.body.innerText.includes('controls unlocked')", timeout=TIMEOUT_MS)
        samples += _sample(page, 20)
        moved = {tuple(round(v, 3) for v in s[3:]) for s in samples}
    gaps = [math.dist(s[:3], s[3:]) for s in samples]
    print(f"\n{len(samples)} frames sampled, {len(moved)} distinct disc positions, "
          f"largest beam-end to disc-centre distance {max(gaps) * 1e3:.4f} mm; "
          f"{log.on_frame_thread} viser messages from web/ on the frame thread")
    assert len(moved) >= 2, "the arm did not move while sampled"  # ~1 frame/s in software WebGL here
    assert max(gaps) < COINCIDE_M
    assert log.on_frame_thread > 0
    assert log.foreign == [], log.foreign[:5]


def test_no_estimate_is_a_gap_in_the_browser(shared_chromium: Any) -> None:
    source = FakeSource(speed=1.0, pause_at=0.8)  # holds at 0.8 s: the update at 0.5 s is in view
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    try:
        with chromium(browser=shared_chromium) as browsers:
            page = open_dashboard(browsers.new_context(), handle.port)
            for scenario, marks in (("paper-exp1", True), ("fixed-omega0", False)):
                source.send({"type": "start", "scenario": scenario, "params": {}, "mode": "realtime"})
                wait_for(lambda: source.snapshot()["t"] >= 0.795, timeout_s=60, what=f"{scenario} at 0.8 s")
                snap = source.snapshot()
                # the run's own data, not the last run's (which also ends at 0.8 s): a run that never
                # adapts keeps "used" on the initial guess, the paper-exp1 run before it had moved it
                page.wait_for_function(
                    "(adapts) => { const c = Object.values(window.__viserTestpoints.uplots).map(p => p.chart)"
                    ".find(c => (c.series[1] || {}).label === 'estimate'); const x = c.data[0], n = x.length;"
                    " return n > 10 && x[n - 1] > 0.79 && (adapts || c.data[2][n - 1] === c.data[4][n - 1]); }",
                    arg=marks, timeout=TIMEOUT_MS)
                x, estimate, _used, _true, _initial, update = page.evaluate(OMEGA0_DATA_JS)
                min_time = snap["params"]["estimator"]["min_time"]
                assert "NaN" not in estimate and "NaN" not in update
                early = [e for xi, e in zip(x, estimate, strict=True) if xi < min_time - 1e-9]
                assert early and all(e is None for e in early), early[:5]  # a gap, not 0
                assert all(e is None or e > 0 for e in estimate)
                drawn = sorted({xi for xi, u in zip(x, update, strict=True) if u is not None})
                updates = [i["t_update"] for i in snap["identifications"] if i["t_update"] is not None]
                if marks:
                    assert updates and drawn == pytest.approx(updates)  # the spike, nothing at y=0 elsewhere
                else:
                    assert drawn == []  # fixed omega0: it never updates its controller
                source.send({"type": "stop"})
                wait_for(lambda: source.snapshot()["phase"] == "stopped", timeout_s=30, what="stopped")
    finally:
        handle.stop()
        source.close()
