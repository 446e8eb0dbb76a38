"""The page's "θt fixed ω0" trace of a payload-change run on the real lab, in headless Chromium: it moves
when the run does (both on the schedule), against the reference drawn beside it."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from server.dashboard_source import LabDashboardSource
from tests.server.conftest import LiveServer, settings_for, wait_for
from tests.web.test_records_browser import TIMEOUT_MS, _chart, _series, open_dashboard
from web.browser import chromium, chromium_available
from web.dashboard import DashboardHandle, start_dashboard

pytestmark = [
    pytest.mark.browser,
    pytest.mark.timeout(900),  # a software-WebGL page on 2 cores shared with other work
    pytest.mark.skipif(not chromium_available(), reason="needs /usr/bin/chromium and playwright"),
]
FIXED, REF = "θt fixed ω0", "θt* ref"


@pytest.fixture
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LiveServer, LabDashboardSource, DashboardHandle]]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("comparison-browser"))).start()
    source = LabDashboardSource(server.lab)
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    yield server, source, handle
    handle.stop()
    source.close()
    server.stop()


def _crossing(x: np.ndarray, y: np.ndarray, level: float, after: float) -> float:
    """The first drawn x [s] after ``after`` where ``y`` reaches ``level`` (rising)."""
    k = np.flatnonzero((x > after) & (y >= level))
    assert k.size, f"never reaches {level} after {after} s"
    return float(x[k[0]])


def test_the_fixed_trace_moves_with_the_run(lab: tuple[LiveServer, LabDashboardSource, DashboardHandle],
                                            shared_chromium: Any) -> None:
    server, source, handle = lab
    source.send({"type": "select_scenario", "scenario": "payload-change"})
    wait_for(lambda: server.lab.scenario == "payload-change", timeout_s=30, what="the scenario to load")
    source.send({"type": "start", "scenario": "payload-change", "params": {}, "mode": "fast"})
    run_id = wait_for(lambda: server.state()["run_id"], timeout_s=60, what="the run to start")
    record = server.wait_run_end(run_id)
    assert record["status"] == "finished", record["fault_reason"]
    starts = [m["t_start"] for m in record["summary"]["moves"]]
    assert starts == [0.0, 1.5, 3.0, 4.5]  # on the schedule
    with chromium(browser=shared_chromium) as browsers:
        page = open_dashboard(browsers.new_context(), handle.port)

        def drawn() -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
            chart = _chart(page, FIXED)
            x, fixed = _series(chart, FIXED)
            _, ref = _series(chart, REF)
            return (x, fixed, ref) if x.size and np.isfinite(fixed[x > 5.5]).any() else None

        x, fixed, ref = wait_for(drawn, timeout_s=TIMEOUT_MS / 1000, what="the whole fixed-omega0 trace drawn")
    # the moves out start together: each trace is halfway within 0.1 s of its reference (Fig. 6's arm leads
    # the reference by at most 0.105 rad; the 1 rad move takes 1 s, so its lead is a few hundredths of a second)
    for start in (starts[0], starts[2]):
        assert abs(_crossing(x, fixed, 0.5, start) - _crossing(x, ref, 0.5, start)) < 0.1, start
