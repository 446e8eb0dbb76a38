"""The dashboard's fixed-omega0 comparison (Fig. 6) on the real lab runs on the run's reference timeline:
the holds the loop reports are replayed, so its moves start with the run's and the reference it carries
(and is drawn against) is its own and the run's. Until a hold the run reported is replayed, the comparison
is cut where the two timelines part, not drawn moving ahead."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from flexarm_core import Config, scenario_config
from server.dashboard_source import LabDashboardSource
from tests.core.test_fixed_omega0_timeline import move_starts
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
        holds = record["summary"]["holds"]
        assert [h["move"] for h in holds] == [0, 2] and live.lab.holds == holds  # as the loop reported them

        def replayed() -> dict[str, Any] | None:
            comparison = source.comparison()
            full = comparison is not None and comparison["t"].size == live.lab.store.columns(run_id)["t"].size
            return comparison if full else None

        comparison = wait_for(replayed, timeout_s=120, what="the comparison with both holds")
        columns = live.lab.store.columns(run_id)
        np.testing.assert_array_equal(comparison["t"], columns["t"])
        # its own reference is the run's, bit for bit: the tip trace is drawn against the reference it tracked
        np.testing.assert_array_equal(comparison["theta_t_ref"], columns["theta_t_ref"])
        config = scenario_config("payload-change")
        starts = move_starts(columns["t"], columns["theta_t_ref"], config)
        assert starts == [m["t_start"] for m in record["summary"]["moves"]]
        assert move_starts(comparison["t"], comparison["theta_t_ref"], config) == starts
        assert starts[0] == 1.5  # held for the probe: the fixed loop used to start this move at 0
    finally:
        source.close()
        live.settle()


class _Lab:
    """What LabDashboardSource reads of a lab for its comparison: the run's holds, the backend."""

    def __init__(self) -> None:
        self.row_listeners: list[Any] = []
        self.holds: list[dict[str, float]] = []
        self.backend_spec = type("Spec", (), {"kind": "udp"})()  # no simulation here: the comparer keeps what it has

    def holds_of(self, run_id: str) -> list[dict[str, float]] | None:
        return self.holds if run_id == "run-1" else None


def test_a_hold_not_replayed_yet_cuts_the_comparison_and_wakes_the_comparer() -> None:
    lab = _Lab()
    source = LabDashboardSource(lab)  # type: ignore[arg-type]
    try:
        t = np.arange(4500) * 0.002
        columns = {"t": t, "theta_t": np.zeros_like(t), "theta_t_ref": np.zeros_like(t)}
        first = {"move": 0, "t": 0.0, "length": 1.5, "base": 0.0, "amplitude": 0.05}
        lab.holds = [first]
        source._compare_run = (source._compare_gen, "run-1", Config())
        source._compared = (columns, 1)  # as the comparer leaves it: one hold replayed
        assert source.comparison() is columns and source._compare_asked == 0
        lab.holds = [first, {"move": 2, "t": 4.5, "length": 0.56, "base": 0.0, "amplitude": 0.0}]
        cut = source.comparison()
        assert cut is not None and cut["t"][-1] < 4.5 and cut["t"].size == 2250  # up to the new hold
        assert source.comparison() is cut  # the same object each frame: no redraw per frame
        assert source._compare_asked == 2  # the comparer woken once for the comparison with both holds
        source._compared = (columns, 0)  # simulated before the loop reported the first move's hold, at t = 0
        assert source.comparison() is None  # nothing of it is on the run's timeline: nothing drawn (not empty)
        lab.holds = []
        source._compare_run = (source._compare_gen, "run-2", Config())
        assert source.comparison() is None  # another run is shown: not this one's comparison
    finally:
        source.close()
