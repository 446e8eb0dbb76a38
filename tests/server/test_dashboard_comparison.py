"""The dashboard's fixed-omega0 comparison (Fig. 6) on the real lab runs on the run's reference timeline:
both start their moves on the schedule, and the reference the comparison carries (and is drawn against) is
its own, the nominal one the run's re-planned reference rejoins."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from flexarm_core import Config, scenario_config
from flexarm_core.run.from_request import requested_reference
from server.dashboard_source import LabDashboardSource
from tests.server.conftest import LiveServer, settings_for, wait_for


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("comparison"))).start()
    yield server
    server.stop()


def test_a_payload_change_runs_comparison_moves_with_the_run(live: LiveServer) -> None:
    source = LabDashboardSource(live.lab)
    try:
        source.send({"type": "select_scenario", "scenario": "payload-change"})
        wait_for(lambda: live.lab.scenario == "payload-change", timeout_s=30, what="the scenario to load")
        source.send({"type": "start", "scenario": "payload-change", "params": {}, "mode": "fast"})
        run_id = wait_for(lambda: live.state()["run_id"], timeout_s=60, what="the run to start")
        record = live.wait_run_status(run_id, {"finished"}, timeout_s=120)

        def full() -> dict[str, Any] | None:
            comparison = source.comparison()
            done = comparison is not None and comparison["t"].size == live.lab.store.columns(run_id)["t"].size
            return comparison if done else None

        comparison = wait_for(full, timeout_s=120, what="the comparison")
        columns = live.lab.store.columns(run_id)
        np.testing.assert_array_equal(comparison["t"], columns["t"])
        config = scenario_config("payload-change")
        # its own reference: the nominal one, bit for bit, whose moves start when the run's do
        np.testing.assert_array_equal(comparison["theta_t_ref"], requested_reference(config.trajectory, columns["t"]))
        starts = [m["t_start"] for m in record["summary"]["moves"]]
        assert starts == [0.0, 1.5, 3.0, 4.5]
        k = np.searchsorted(columns["t"], [s - 1e-9 for s in starts])
        np.testing.assert_array_equal(comparison["theta_t_ref"][k], columns["theta_t_ref"][k])
    finally:
        source.close()
        live.settle()


class _Lab:
    """What LabDashboardSource reads of a lab for its comparison: which run is the latest, the backend."""

    def __init__(self) -> None:
        self.row_listeners: list[Any] = []
        self.latest = "run-1"
        self.backend_spec = type("Spec", (), {"kind": "udp"})()  # no simulation here: the comparer keeps what it has

    def is_latest(self, run_id: str) -> bool:
        return run_id == self.latest


def test_the_comparison_is_the_latest_runs_only() -> None:
    lab = _Lab()
    source = LabDashboardSource(lab)  # type: ignore[arg-type]
    try:
        t = np.arange(4500) * 0.002
        columns = {"t": t, "theta_t": np.zeros_like(t), "theta_t_ref": np.zeros_like(t)}
        source._compare_run = (source._compare_gen, "run-1", Config())
        source._compared = columns  # as the comparer leaves it
        assert source.comparison() is columns  # the same object each frame: no redraw per frame
        lab.latest = "run-2"  # another run (started by the API) is shown: not this one's comparison
        assert source.comparison() is None
    finally:
        source.close()
