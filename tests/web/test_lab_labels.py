"""Issue 11, finding 3: the labels the dashboard shows are the shown run's, on the real server.

A run started over REST in fast mode with a scenario shows those labels (not the dropdown's
mode); choosing another scenario afterwards does not relabel it; a run started from the
dashboard is recorded with its scenario (it was recorded as null); after an e-stop the
readout says what the amplifier gets (0 V).
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from server.dashboard_source import LabDashboardSource
from tests.server.conftest import LiveServer, settings_for, wait_for
from web.panel import status_html
from web.plots import readout_html


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("labels"))).start()
    yield server
    server.stop()


def test_rest_fast_run_shows_its_own_labels(live: LiveServer) -> None:
    source = LabDashboardSource(live.lab)
    try:
        response = live.client.post("/api/run/start", json={
            "scenario": "payload-change", "mode": "fast", "duration_s": 0.5,
            "params": {"estimator": {"method": "svf-ls"}}})
        assert response.status_code == 200, response.text
        run_id = response.json()["run_id"]
        live.wait_run_status(run_id, {"finished"})
        snap = wait_for(lambda: (s := source.snapshot())["run_id"] == run_id and s, what="the run in the snapshot")
        assert snap["run"] is not None
        assert (snap["run"]["mode"], snap["run"]["scenario"], snap["run"]["method"], snap["run"]["adapt"]) == (
            "fast", "payload-change", "svf-ls", True)
        text = status_html(snap)
        assert "fast" in text and "payload-change" in text and "svf-ls" in text and "realtime" not in text
        # the next run's scenario changes; the shown run keeps its name
        source.send({"type": "select_scenario", "scenario": "fixed-omega0"})
        wait_for(lambda: source.snapshot()["scenario"] == "fixed-omega0", what="the next run's scenario")
        snap = source.snapshot()
        assert snap["run"] is not None and snap["run"]["scenario"] == "payload-change"
        assert "payload-change" in status_html(snap)
    finally:
        source.close()


def test_dashboard_run_is_recorded_with_its_scenario_and_estop_reads_zero_volts(live: LiveServer) -> None:
    lab = live.lab
    source = LabDashboardSource(lab)
    try:
        source.send({"type": "select_scenario", "scenario": "payload-change"})
        wait_for(lambda: source.snapshot()["scenario"] == "payload-change", what="the scenario")
        params = source.snapshot()["params"]
        params["run"]["duration"] = 30.0  # long enough to e-stop it while it runs
        source.send({"type": "start", "scenario": "payload-change", "params": params, "mode": "realtime"})
        snap = wait_for(lambda: (s := source.snapshot())["phase"] == "running" and abs(s["u"]) > 1e-3 and s,
                        timeout_s=30, what="a running run driving the motor")
        run_id = snap["run_id"]
        record = live.client.get(f"/api/runs/{run_id}").json()
        assert record["scenario"] == "payload-change"  # was null for dashboard-started runs
        assert snap["run"] is not None and snap["run"]["scenario"] == "payload-change"
        assert lab.run_config.run.duration == 30.0  # the page's values reached the run
        source.send({"type": "estop"})
        snap = wait_for(lambda: (s := source.snapshot())["phase"] == "fault" and s, timeout_s=10, what="fault")
        assert snap["u"] == 0.0  # the amplifier's 0 V, not the controller's last output
        assert "u +0.00 V" in readout_html(snap)
    finally:
        source.close()
        live.client.post("/api/run/reset")
