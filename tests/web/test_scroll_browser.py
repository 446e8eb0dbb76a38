"""Issue 11, finding 7 ("after a 60 s run only the last 10 s can be seen"), in headless
Chromium over the fake source: a 40 s fast run can be scrolled back to its start with the
"window end (s)" slider, and "Live" brings the plots back to the run's end."""

from __future__ import annotations

from typing import Any

import pytest

from tests.web.test_dashboard_browser import PLOTS_READY_JS
from web.browser import chromium, chromium_available, wait_for
from web.dashboard import start_dashboard
from web.fake_source import FakeSource
from web.scroll import END_LABEL, LIVE_LABEL

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not chromium_available(), reason="needs /usr/bin/chromium and playwright"),
]
RUN_S = 40.0
TIMEOUT_MS = 240_000  # the page loads in ~75 s here with 5 other helpers' browsers on 2 cores
TS = 0.002  # s, the fake source's sample time (Sec. IV-A)

#: [first x, last x] of the tip plot as the browser holds it
TIP_SPAN_JS = """() => {
  const c = Object.values(window.__viserTestpoints.uplots).map(p => p.chart)
    .find(c => (c.series[2] || {}).label === 'θt tip');
  const x = c.data[0];
  return x.length ? [x[0], x[x.length - 1]] : null;
}"""


def test_a_fast_run_can_be_scrolled_back_to_its_start(shared_chromium: Any) -> None:
    source = FakeSource(speed=1.0)
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    try:
        with chromium(browser=shared_chromium) as browsers:
            page = browsers.new_context().new_page()
            page.goto(f"http://127.0.0.1:{handle.port}/")
            page.wait_for_function(PLOTS_READY_JS, timeout=TIMEOUT_MS)
            source.send({"type": "start", "scenario": "paper-exp1", "mode": "fast",
                         "params": {"run": {"duration": RUN_S}, "trajectory": {"moves": 20, "dwell_time": 0.5}}})
            wait_for(lambda: source.snapshot()["phase"] == "stopped", timeout_s=120, what="the fast run to end")
            t_end = source.snapshot()["t"]
            assert t_end > RUN_S - 1.0
            page.wait_for_function(f"() => {{ const s = ({TIP_SPAN_JS})(); return s && s[1] > {t_end - 0.01}; }}",
                                   timeout=TIMEOUT_MS)
            first, last = page.evaluate(TIP_SPAN_JS)
            assert first > t_end - 10.0 - 1e-6  # live: the last 10 s
            slider_id = page.locator("label", has_text=END_LABEL).get_attribute("for", timeout=TIMEOUT_MS)
            thumb = page.locator(f"[id='{slider_id}'] [role=slider]")
            thumb.focus(timeout=TIMEOUT_MS)
            thumb.press("Home", timeout=TIMEOUT_MS)  # all the way back
            page.wait_for_function(f"() => {{ const s = ({TIP_SPAN_JS})(); return s && s[1] < 10.5; }}",
                                   timeout=TIMEOUT_MS)
            first, last = page.evaluate(TIP_SPAN_JS)
            assert first <= TS + 1e-9 and last <= 10.0 + 1e-6  # the run's start: 0..10 s (the slider's min
            # is 0; the window is then the first window_s of the run)
            page.get_by_role("button", name=LIVE_LABEL, exact=True).click()
            page.wait_for_function(f"() => {{ const s = ({TIP_SPAN_JS})(); return s && s[1] > {t_end - 0.01}; }}",
                                   timeout=TIMEOUT_MS)
    finally:
        handle.stop()
        source.close()
