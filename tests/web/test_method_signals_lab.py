"""The method's diagnostics from the real loop process to the dashboard (issue 11, signal picker):
a run on the live server carries the residual ratio and the estimator's numerator/denominator in
its record, in the telemetry the dashboard draws (server/dashboard_source.py) and in the recorded
run the dashboard replays (server/records/library.py), the same values with the same gaps."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from server.dashboard_source import LabDashboardSource
from server.records.library import StoreRecordLibrary
from tests.server.conftest import LiveServer, settings_for, wait_for

KEYS = ("residual_ratio", "estimator_num", "estimator_den")


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("method-signals"))).start()
    yield server
    server.stop()


def test_the_loops_record_telemetry_and_replay_carry_the_methods_signals(live: LiveServer) -> None:
    source = LabDashboardSource(live.lab)
    try:
        response = live.client.post("/api/run/start", json={"scenario": "paper-exp1", "mode": "fast",
                                                            "duration_s": 3.0})
        assert response.status_code == 200, response.text
        run_id = response.json()["run_id"]
        live.wait_run_status(run_id, {"finished"})
        record = live.lab.store.columns(run_id)
        n = len(record["t"])
        assert n == 1500  # 3 s at 2 ms
        _last, telemetry = wait_for(lambda: tm if len((tm := source.telemetry(-1))[1]["t"]) == n else None,
                                    what="the whole run in the dashboard's telemetry")
        for key in KEYS:
            np.testing.assert_array_equal(telemetry[key], record[key], err_msg=key)  # NaN where NaN
            finite = np.isfinite(record[key])
            assert finite.any() and not finite.all(), key  # values, and gaps where there are none
        # the estimator's parts while it identified, gaps after; the ratio after the freeze only
        t = record["t"]
        assert np.isfinite(record["estimator_den"][t < 0.4]).all()
        assert np.isnan(record["residual_ratio"][t < 0.4]).all()
        assert np.isfinite(record["residual_ratio"][t > 1.0]).any()
        replay = StoreRecordLibrary(live.lab.store).load(run_id)
        for key in KEYS:  # a 3 s run is under the replay's row limit: every sample
            np.testing.assert_array_equal(replay.columns[key], record[key], err_msg=key)
    finally:
        source.close()
