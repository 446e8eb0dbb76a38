"""A fresh server's first run, started with no scenario, is the named default scenario (flexarm-exp1):
its record says so and it is that scenario's run, sample for sample; changed defaults are no preset's."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from flexarm_core import config_to_nested, scenario_config, simulate
from flexarm_core.config.scenarios import DEFAULT_SCENARIO
from server.dashboard_source import LabDashboardSource
from tests.server.conftest import LiveServer, settings_for, wait_for


@pytest.fixture(scope="module")
def fresh(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("default-start"))).start()
    yield server
    server.stop()


def test_the_default_start_runs_the_default_scenario(fresh: LiveServer) -> None:
    assert fresh.client.get("/api/params").json() == config_to_nested(scenario_config(DEFAULT_SCENARIO))
    source = LabDashboardSource(fresh.lab)
    try:
        assert source.snapshot()["scenario"] == DEFAULT_SCENARIO  # what the idle page says the next run is
    finally:
        source.close()
    response = fresh.client.post("/api/run/start", json={"mode": "fast"})
    assert response.status_code == 200, response.text
    run_id = response.json()["run_id"]
    record = fresh.wait_run_status(run_id, {"finished"}, timeout_s=120)
    assert record["scenario"] == DEFAULT_SCENARIO
    assert record["params"] == config_to_nested(scenario_config(DEFAULT_SCENARIO))
    offline = simulate(scenario_config(DEFAULT_SCENARIO), seed=0)
    data = fresh.lab.store.columns(run_id)
    # the same code path and seed as `flexarm simulate`: the same samples, bit for bit
    np.testing.assert_array_equal(data["u"], offline.columns["u"])
    # the same moves (the offline summary adds the known-omega0 shadow's figures to each: simulate's, not the loop's)
    keys = ("move", "t_start", "t_end", "rms_tip_error", "max_abs_tip_error")
    assert [[m[k] for k in keys] for m in record["summary"]["moves"]] == [
        [m[k] for k in keys] for m in offline.summary["moves"]]
    assert record["summary"]["moves"][0]["t_start"] == 0.0  # the move on its schedule: no hold


def test_an_experiment_with_no_scenario_runs_the_default_one(fresh: LiveServer) -> None:
    job = fresh.client.post("/api/experiments", json=[{"seed": 1}])
    assert job.status_code == 202, job.text
    done = wait_for(lambda: (b := fresh.client.get(job.headers["location"]).json())["state"] in {"done", "failed"}
                    and b, timeout_s=600, what="the experiments job")
    run_id = done["result"][0]["run_id"]
    assert fresh.client.get(f"/api/runs/{run_id}").json()["scenario"] == DEFAULT_SCENARIO


def test_changed_defaults_are_recorded_as_no_scenario(fresh: LiveServer) -> None:
    assert fresh.client.patch("/api/params", json={"plant": {"tip_mass": 0.05}}).status_code == 200
    try:
        response = fresh.client.post("/api/run/start", json={"mode": "fast", "duration_s": 0.2})
        assert response.status_code == 200, response.text
        record = fresh.wait_run_status(response.json()["run_id"], {"finished"}, timeout_s=120)
        assert record["scenario"] is None  # not flexarm-exp1: its tip mass is not the preset's
    finally:
        fresh.client.patch("/api/params", json={"plant": {"tip_mass": 0.0277}})
        fresh.settle()
