"""The method's diagnostics from the real loop process to the dashboard (issue 11, signal picker):
a run on the live server carries the residual ratio and the estimator's numerator/denominator in
its record, in the telemetry the dashboard draws (server/dashboard_source.py) and in the recorded
run the dashboard replays (server/records/library.py), the same values with the same gaps; a
record written before those columns existed still reads right, with them as gaps."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from flexarm_core.run.record import COLUMNS
from server.dashboard_source import LabDashboardSource
from server.records.export_source import from_run_dir
from server.records.library import StoreRecordLibrary
from server.records.store import RunStore, new_run_id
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
        # the residual monitor on (the paper's preset turns it off): its ratio is one of the signals
        response = live.client.post("/api/run/start", json={"scenario": "paper-exp1", "mode": "fast",
                                                            "duration_s": 3.0,
                                                            "params": {"estimator": {"auto_reidentify": True}}})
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


def test_a_record_written_before_the_new_columns_reads_with_them_as_gaps(tmp_path: Path) -> None:
    """Records on disk from before: 11 values per row (their metadata says which). Every reader
    takes them in their own layout, the new columns NaN, instead of misaligning the rows."""
    old = COLUMNS[:11]
    assert old[-1] == "omega0_true" and COLUMNS[11:] == KEYS
    store = RunStore(tmp_path)
    run_id = new_run_id()
    writer = store.create(run_id, metadata={"status": "finished", "columns": list(old), "scenario": "paper-exp1",
                                            "mode": "fast", "kind": "live"}, params={})
    n = 5
    rows = np.arange(n * len(old), dtype=float).reshape(n, len(old))
    rows[:, 0] = 0.002 * np.arange(n)  # t
    writer.append(rows)
    writer.close()
    assert store.get(run_id)["samples"] == n
    columns = store.columns(run_id)
    for i, name in enumerate(old):
        np.testing.assert_array_equal(columns[name], rows[:, i], err_msg=name)
    for key in KEYS:
        assert np.isnan(columns[key]).all(), key
    src = from_run_dir(tmp_path / "runs" / run_id)
    data = np.concatenate(list(src.rows(2)))
    np.testing.assert_array_equal(data[:, : len(old)], rows)
    assert np.isnan(data[:, len(old):]).all()
    replay = StoreRecordLibrary(store).load(run_id)
    np.testing.assert_array_equal(replay.columns["omega0_used"], rows[:, old.index("omega0_used")])
    for key in KEYS:
        assert np.isnan(replay.columns[key]).all(), key
