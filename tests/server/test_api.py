"""The REST API and the stream through a real uvicorn on 127.0.0.1."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterator

import numpy as np
import pytest
from websockets.sync.client import connect

from flexarm_core import COLUMNS, apply_overrides, scenario_config, simulate
from tests.server.conftest import LiveServer, wait_for


@pytest.fixture(autouse=True)
def _settled(live: LiveServer) -> Iterator[None]:
    yield
    live.settle()  # these tests share one server: a failure mid-run must not fail the ones after it


def test_health_root_and_scenarios(live: LiveServer) -> None:
    health = live.client.get("/api/health").json()
    assert health["status"] == "ok" and health["loop_alive"]
    root = live.client.get("/").text
    assert 'href="/docs"' in root
    assert live.client.get("/docs").status_code == 200
    names = {s["name"] for s in live.client.get("/api/scenarios").json()}
    assert "paper-exp1" in names


def test_patch_params_validates_and_changes_nothing_on_error(live: LiveServer) -> None:
    before = live.client.get("/api/params").json()
    bad = live.client.patch("/api/params", json={"plant": {"tip_mass": 5.0}})
    assert bad.status_code == 422
    detail = bad.json()["detail"][0]
    assert detail["field"] == "plant.tip_mass"
    assert "plant.tip_mass" in detail["msg"] and "[0.001, 1] kg" in detail["msg"]
    assert live.client.patch("/api/params", json={"plant": {"no_such": 1}}).status_code == 422
    assert live.client.patch("/api/params", json={"plant": 3}).status_code == 422
    # two keys, the second bad: the first must not stick either
    mixed = live.client.patch("/api/params", json={"controller": {"outer_pole": 12.0, "inner_pole": -1}})
    assert mixed.status_code == 422 and mixed.json()["detail"][0]["field"] == "controller.inner_pole"
    assert live.client.get("/api/params").json() == before
    good = live.client.patch("/api/params", json={"controller": {"omega0_initial": 20.0}})
    assert good.status_code == 200 and good.json()["controller"]["omega0_initial"] == 20.0
    live.client.patch("/api/params", json={"controller": {"omega0_initial": before["controller"]["omega0_initial"]}})


def test_start_rejects_bad_input(live: LiveServer) -> None:
    response = live.client.post("/api/run/start", json={"params": {"run": {"sample_time": 1.0}}})
    assert response.status_code == 422 and response.json()["detail"][0]["field"] == "run.sample_time"
    response = live.client.post("/api/run/start", json={"scenario": "nope"})
    assert response.status_code == 422 and "paper-exp1" in response.json()["detail"][0]["msg"]
    assert live.client.post("/api/run/start", json={"mode": "warp"}).status_code == 422
    assert live.client.post("/api/run/stop").status_code == 409  # nothing running


def test_fast_run_is_recorded_like_the_offline_simulation(live: LiveServer) -> None:
    response = live.client.post("/api/run/start", json={
        "mode": "fast", "duration_s": 1.0, "seed": 3, "scenario": "paper-exp1"})
    assert response.status_code == 200, response.text
    run_id = response.json()["run_id"]
    record = live.wait_run_status(run_id, {"finished"})
    reference = simulate(apply_overrides(scenario_config("paper-exp1"), {"run.duration": 1.0}), seed=3)
    assert record["samples"] == reference.columns["t"].size
    # same code path, same seed: the estimate is the same number, not merely close
    assert record["summary"]["omega0_estimate"] == reference.summary["omega0_estimate"]
    text = live.client.get(f"/api/runs/{run_id}/data.csv").text
    rows = list(csv.reader(io.StringIO(text)))
    assert tuple(rows[0]) == COLUMNS
    data = np.array(rows[1:], dtype=float)
    np.testing.assert_array_equal(data[:, COLUMNS.index("u")], reference.columns["u"])
    assert run_id in {r["id"] for r in live.client.get("/api/runs").json()["runs"]}


def test_realtime_run_streams_takes_params_and_stops(live: LiveServer) -> None:
    run_id = live.client.post("/api/run/start", json={"duration_s": 120.0}).json()["run_id"]
    with connect(f"{live.ws_url}/api/stream?rate_hz=25", open_timeout=10) as ws:
        messages = [json.loads(ws.recv(timeout=10)) for _ in range(10)]
    assert all(m["type"] == "telemetry" for m in messages)
    # signals appear with the run's first sample (none of the last run's before it)
    running = [m for m in messages if m["phase"] == "running" and m["run_id"] == run_id and "t" in m]
    assert len(running) >= 5
    assert running[-1]["t"] > running[0]["t"]  # time advances in the loop
    assert running[-1]["timing"]["periods"] > 0
    # a mid-run change is accepted at a sample boundary and logged with its run time
    patched = live.client.patch("/api/params", json={"controller": {"outer_pole": 11.0}})
    assert patched.status_code == 200, patched.text
    refused = live.client.patch("/api/params", json={"trajectory": {"amplitude": 0.5}})
    assert refused.status_code == 422 and "during a run" in refused.json()["detail"][0]["msg"]
    assert live.client.post("/api/run/reidentify").status_code == 200
    assert live.client.post("/api/run/payload", json={"tip_mass_kg": 2.0}).status_code == 422
    assert live.client.post("/api/run/payload", json={"tip_mass_kg": 0.04}).status_code == 200
    assert live.client.post("/api/run/start").status_code == 409  # one run at a time
    stopped = live.client.post("/api/run/stop")
    assert stopped.status_code == 200, (stopped.text, live.state())
    record = live.client.get(f"/api/runs/{run_id}").json()
    assert record["status"] == "stopped"
    changes = [entry["changes"] for entry in record["param_log"]]
    assert {"controller.outer_pole": 11.0} in changes and {"plant.tip_mass": 0.04} in changes
    assert all(entry["t"] >= 0 for entry in record["param_log"])
    timing = record["timing"]
    assert timing["periods"] > 0 and timing["p99_us"] >= timing["p50_us"]
    assert live.state()["phase"] == "stopped"
    live.client.patch("/api/params", json={"controller": {"outer_pole": 10.0}})
    assert live.client.post("/api/run/reset").json()["state"]["phase"] == "idle"


def test_slow_stream_client_does_not_stall_others(live: LiveServer) -> None:
    run_id = live.client.post("/api/run/start", json={"duration_s": 120.0}).json()["run_id"]
    try:
        # a client that never reads, at the highest rate, next to one that reads
        with connect(f"{live.ws_url}/api/stream?rate_hz=500", max_queue=1) as _stalled, \
                connect(f"{live.ws_url}/api/stream?rate_hz=50") as reader:
            seqs = [json.loads(reader.recv(timeout=10))["seq"] for _ in range(100)]
        assert seqs == sorted(seqs)
        state = live.state()
        assert state["run_id"] == run_id and state["phase"] == "running", state
    finally:
        live.client.post("/api/run/stop")
    with pytest.raises(Exception), connect(f"{live.ws_url}/api/stream?rate_hz=0") as ws:  # noqa: B017
        ws.recv(timeout=5)


def test_experiments_run_headless_and_are_recorded(live: LiveServer) -> None:
    specs = [{"scenario": "paper-exp1", "seed": 1, "duration_s": 1.0},
             {"params": {"controller": {"omega0_initial": 20.0}}, "seed": 2, "duration_s": 1.0}]
    job = live.client.post("/api/experiments", json=specs)
    assert job.status_code == 202, job.text
    done = wait_for(lambda: (b := live.client.get(job.headers["location"]).json())["state"] in {"done", "failed"}
                    and b, timeout_s=600, what="the experiments job")
    results = done["result"]
    assert [r["seed"] for r in results] == [1, 2]
    for result in results:
        assert math.isclose(result["summary"]["omega0_estimate"], 15.2, rel_tol=0.01)  # paper: 15.2
        assert live.client.get(f"/api/runs/{result['run_id']}").json()["kind"] == "experiment"
    bad = live.client.post("/api/experiments", json=[{}, {"params": {"plant": {"tip_mass": -1}}}])
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"][0] == "body[1]"


def test_dashboard_source_drives_the_lab(live: LiveServer) -> None:
    from server.dashboard_source import LabDashboardSource
    from web.source import TELEMETRY_COLUMNS, DashboardSource

    source = LabDashboardSource(live.app.state.lab)
    try:
        assert isinstance(source, DashboardSource)
        assert "paper-exp1" in source.scenarios()
        params = source.snapshot()["params"]
        source.send({"type": "start", "scenario": "paper-exp1", "params": params, "mode": "realtime"})
        snap = wait_for(lambda: (s := source.snapshot())["phase"] == "running" and s, what="running")
        assert snap["backend"] == "simulated" and snap["controller"]["outer"]["den"][0] == 1.0
        seq, cols = wait_for(lambda: (r := source.telemetry(-1))[1]["t"].size > 50 and r, what="telemetry")
        assert set(cols) == set(TELEMETRY_COLUMNS)
        assert all(cols[c].size == cols["t"].size for c in cols)
        later_seq, later = wait_for(lambda: (r := source.telemetry(seq))[1]["t"].size > 0 and r,
                                    what="more telemetry")
        assert later_seq > seq and later["t"][0] > cols["t"][-1]  # only new samples, in order
        wait_for(source.comparison, what="the fixed-omega0 comparison (simulated on its own thread)")
        source.send({"type": "stop"})
        wait_for(lambda: source.snapshot()["phase"] == "stopped", what="stopped")
        source.send({"type": "reset"})
        wait_for(lambda: source.snapshot()["phase"] == "idle", what="idle")
    finally:
        source.close()


def test_emergency_stop_and_a_dead_loop_process(live: LiveServer) -> None:
    import os
    import signal

    run_id = live.client.post("/api/run/start", json={"duration_s": 120.0}).json()["run_id"]
    wait_for(lambda: live.state().get("t", 0.0) > 0.1, what="the run to advance")
    assert live.client.post("/api/run/estop").status_code == 200
    state = live.state()
    assert state["phase"] == "fault" and "emergency stop" in state["fault_reason"]
    assert state["voltage_written"] == 0.0
    assert live.client.get(f"/api/runs/{run_id}").json()["status"] == "fault"
    assert live.client.post("/api/run/reset").status_code == 200
    # the loop process dies: the API says so, and reset brings a new one
    lab = live.app.state.lab
    os.kill(lab.engine.pid, signal.SIGKILL)
    wait_for(lambda: live.client.get("/api/health").json()["loop_alive"] is False, what="loop gone")
    assert live.state()["phase"] == "fault"
    assert live.client.post("/api/run/start").status_code == 503
    assert live.client.post("/api/run/reset").status_code == 200
    assert live.client.get("/api/health").json()["loop_alive"] is True
    assert live.state()["phase"] == "idle"


def test_the_dashboard_renders_the_lab_without_errors(live: LiveServer) -> None:
    from server.dashboard_source import LabDashboardSource
    from tests.web.test_display import WireClient
    from web.dashboard import start_dashboard

    source = LabDashboardSource(live.app.state.lab)
    handle = start_dashboard(source, host="127.0.0.1", port=0)
    browser = WireClient(handle.port)  # plots are drawn per browser: one has to be there
    try:
        run_id = live.client.post("/api/run/start", json={"duration_s": 120.0}).json()["run_id"]
        try:
            wait_for(lambda: handle.stats.plot_updates > 3, what="the dashboard to plot the run")
        except AssertionError as e:  # say what the run did meanwhile (CI once timed out here under load)
            state = live.state()
            raise AssertionError(f"{e}; plot updates {handle.stats.plot_updates}, phase {state.get('phase')}, "
                                 f"t {state.get('t')}, fault {state.get('fault_reason')}") from e
        assert source.snapshot()["run_id"] == run_id
        assert handle.stats.errors == 0
        live.client.post("/api/run/stop")
    finally:
        browser.close()
        handle.stop()
        source.close()
