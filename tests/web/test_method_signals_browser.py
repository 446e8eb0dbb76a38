"""Issue 11 in headless Chromium, one page over the fake source: the signal picker adds the
residual ratio and the algebraic estimator's numerator and denominator, each in its own plot,
with the source's values (gaps where it has none); and a slider disabled while the run goes on
draws its handle at its value (finding 6: Mantine hid it, what showed was the mark at the left end).

One browser and one page load for both (a page takes 1-2 min under load here).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from tests.mechanisms_on import MECHANISMS_ON
from tests.server.conftest import wait_for
from tests.web.test_scope_browser import TIMEOUT_MS, _field, _wait_drawn, charts, open_dashboard
from web.browser import chromium, chromium_available
from web.dashboard import DashboardHandle, start_dashboard
from web.fake_source import FakeSource
from web.scope import SIGNAL_BY_KEY

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not chromium_available(), reason="needs /usr/bin/chromium and playwright"),
    pytest.mark.timeout(900),  # software WebGL on 2 shared cores: a page takes 1-2 min to load here
]
KEYS = ("residual_ratio", "estimator_num", "estimator_den")

#: Each disabled slider's thumb as drawn: display, box, and where its value puts it on the track.
DISABLED_THUMBS_JS = """() => Array.from(document.querySelectorAll('.mantine-Slider-thumb[data-disabled]')).map(th => {
  const root = th.closest('.mantine-Slider-root'), track = root.querySelector('.mantine-Slider-track');
  const lo = +th.getAttribute('aria-valuemin'), hi = +th.getAttribute('aria-valuemax');
  const v = +th.getAttribute('aria-valuenow');
  return {display: getComputedStyle(th).display, thumb: th.getBoundingClientRect().toJSON(),
          track: track.getBoundingClientRect().toJSON(), fraction: (v - lo) / (hi - lo), value: v};
})"""


@pytest.fixture
def held() -> Iterator[tuple[DashboardHandle, FakeSource]]:
    source = FakeSource(speed=1.0, pause_at=3.0)  # the run holds at 3 s, still running: fixed data
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    yield handle, source
    handle.stop()
    source.close()


def _run_with_mechanisms(source: FakeSource, duration: float) -> None:
    """The scope tests' paper-exp1 run with the product's mechanisms on: the paper presets run the paper's
    method, which has no residual monitor whose ratio this test draws."""
    params: dict[str, dict[str, Any]] = {"run": {"duration": duration}, "trajectory": {"moves": 20, "dwell_time": 0.5}}
    for key, value in MECHANISMS_ON.items():
        group, name = key.split(".")
        params.setdefault(group, {})[name] = value
    source.send({"type": "start", "scenario": "paper-exp1", "mode": "realtime", "params": params})
    wait_for(lambda: source.snapshot()["phase"] == "running", timeout_s=30, what="the run to start")


def _as_sent(values: np.ndarray) -> list[float | None]:
    """What a series with gaps holds in the browser: null for NaN, else the float64 value (web/plots.py
    sends a list when there is a gap; all finite and varying goes as float32, not the case here)."""
    return [float(v) if math.isfinite(v) else None for v in values.tolist()]


def test_the_picker_draws_the_methods_signals_and_disabled_sliders_keep_their_handle(
    held: tuple[DashboardHandle, FakeSource],
    shared_chromium: Any,
) -> None:
    handle, source = held
    with chromium(browser=shared_chromium) as browsers:
        page = open_dashboard(browsers.new_context(), handle.port)
        _run_with_mechanisms(source, 30.0)
        _wait_drawn(page, 2.99)
        view = handle._dashboard.views()[-1]

        # -- finding 6: the controls of the next run are disabled while this one goes on -----------
        page.wait_for_function("() => document.querySelectorAll('.mantine-Slider-thumb[data-disabled]').length >= 3",
                               timeout=TIMEOUT_MS)
        thumbs: list[dict[str, Any]] = page.evaluate(DISABLED_THUMBS_JS)
        assert len(thumbs) >= 3
        inside = [t for t in thumbs if 0.05 < t["fraction"] < 0.95]
        assert inside, thumbs  # tip mass, omega0 guess, Δ freeze: values away from the ends
        for t in thumbs:
            assert t["display"] != "none", t  # Mantine's own rule hides a disabled thumb
            centre = t["thumb"]["x"] + t["thumb"]["width"] / 2
            expected = t["track"]["x"] + t["fraction"] * t["track"]["width"]
            # at its value on the track: within the thumb's own width (0.5 rem = 8 px) of the spot
            assert t["thumb"]["width"] > 0 and abs(centre - expected) <= t["thumb"]["width"], t

        # -- the signal picker ----------------------------------------------------------------------
        before = charts(page)
        labels = {key: SIGNAL_BY_KEY[key].label for key in KEYS}
        assert not set(labels.values()) & set(before)  # hidden until picked
        for key in KEYS:
            s = SIGNAL_BY_KEY[key]
            box = _field(page, f"show {s.label} ({s.unit})")
            # a click event on the box itself, not at its screen spot: each plot the picker adds above it moves
            # the picker, and a click at a spot read before the move can miss ("did not change its state")
            box.dispatch_event("click", timeout=TIMEOUT_MS)
            # its plot appears above the picker and moves it: the next click waits for the layout
            page.wait_for_function(
                "(l) => Object.values(window.__viserTestpoints.uplots).some(p => p.chart.series[1].label === l)",
                arg=s.label, timeout=TIMEOUT_MS)
        page.wait_for_function(
            "(labels) => { const c = Object.values(window.__viserTestpoints.uplots).map(p => p.chart);"
            " return labels.every(l => c.some(c => c.series[1].label === l && c.data[0].length > 10)); }",
            arg=list(labels.values()), timeout=TIMEOUT_MS)
        picked = charts(page)
        _last, raw = source.telemetry(-1)
        record = source._session.recorder.columns() if source._session is not None else {}
        for key, label in labels.items():
            drawn = view.plots.columns[key]
            x, values = picked[label]["data"][:2]
            values = values + [None] * (len(x) - len(values))  # uPlot reads past a series' end as a gap
            assert values == _as_sent(drawn), key  # what the plots drew, as they send it
            assert x == np.asarray(view.plots.columns["t"], dtype=np.float32).tolist(), key
            finite = np.isfinite(drawn)
            assert finite.any() and not finite.all(), key  # values, and gaps (never 0) where there are none
            # the values are the source's samples (min/max per pixel column picks samples) ...
            assert set(drawn[finite].tolist()) <= set(raw[key][np.isfinite(raw[key])].tolist()), key
            # ... and the source's are the loop's record, gaps included
            n = len(raw[key])
            np.testing.assert_array_equal(raw[key], record[key][:n], err_msg=key)
        # the estimator's parts while it identified (the first 0.5 s), the ratio after it froze
        t = view.plots.columns["t"]
        assert np.isfinite(view.plots.columns["estimator_den"][t < 0.4]).all()
        assert np.isnan(view.plots.columns["residual_ratio"][t < 0.4]).all()
        assert np.isfinite(view.plots.columns["residual_ratio"][t > 1.0]).any()
