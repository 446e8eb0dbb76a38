"""One lifecycle (issue 10, finding 5, and finding 8's e-stop and PATCH items), through a real
uvicorn on 127.0.0.1: a killed loop, concurrent resets, a run's end raced by start and PATCH,
an e-stop in every phase, and a PATCH's scope.

No test waits on wall-clock luck: every wait is a bounded poll for a condition, and races
are provoked by repeating them, with the invariant checked on every answer.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from tests.server.conftest import LiveServer, settings_for, wait_for

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def life(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("lifecycle"))).start()
    yield server
    server.stop()


def back_to_idle(live: LiveServer) -> None:
    phase = live.state()["phase"]
    if phase == "running":
        live.client.post("/api/run/stop")
    response = live.client.post("/api/run/reset")
    assert response.status_code == 200, response.text
    assert live.state()["phase"] == "idle"


def loop_children() -> list[Any]:
    """Loop processes this (test) process started and has not reaped: exactly one when healthy."""
    return [p for p in mp.active_children() if p.name == "flexarm-loop"]


def kill_loop(live: LiveServer) -> None:
    pid = live.lab.engine.pid
    assert pid is not None
    os.kill(pid, signal.SIGKILL)


def test_concurrent_resets_after_the_loop_is_killed(life: LiveServer) -> None:
    back_to_idle(life)
    run_id = life.client.post("/api/run/start", json={"duration_s": 120.0}).json()["run_id"]
    restarts = life.client.get("/api/health").json().get("loop_restarts", 0)
    kill_loop(life)
    answers: list[httpx.Response] = []
    gate = threading.Barrier(4)

    def reset() -> None:
        with httpx.Client(base_url=life.url, timeout=60) as client:
            gate.wait()
            answers.append(client.post("/api/run/reset"))

    threads = [threading.Thread(target=reset) for _ in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(90)
    # every caller is told the same thing: the loop is back and idle
    assert [a.status_code for a in answers] == [200] * 4, [a.text for a in answers]
    assert {a.json()["state"]["phase"] for a in answers} == {"idle"}
    health = life.client.get("/api/health").json()
    children = loop_children()
    assert health["loop_alive"] and [p.pid for p in children] == [health["loop_pid"]], "a stray loop child"
    assert health["loop_restarts"] == restarts + 1  # one restart, not four
    record = life.client.get(f"/api/runs/{run_id}").json()
    assert record["status"] == "failed" and "SIGKILL" in record["fault_reason"]


def test_a_dead_loop_closes_its_record_and_start_stop_agree_with_the_state(life: LiveServer) -> None:
    back_to_idle(life)
    lab = life.lab
    run_id = life.client.post("/api/run/start", json={"duration_s": 120.0}).json()["run_id"]
    wait_for(lambda: life.state()["phase"] == "running", what="running")
    kill_loop(life)
    # read the record from disk, not through the API: no request may be needed to close it.
    # The pump notices within PUMP_PERIOD_S = 0.1 s; 2 s bounds a loaded 2-core machine.
    record = wait_for(lambda: (r := lab.store.get(run_id))["status"] != "running" and r, timeout_s=2.0,
                      what="the dead loop's record to close")
    assert record["status"] == "failed" and "SIGKILL" in record["fault_reason"]
    state = life.state()
    assert state["phase"] == "fault" and "SIGKILL" in state["fault_reason"]
    assert "reset" in state["fault_reason"]  # it says what to do
    for command in ("start", "stop"):  # both refuse for the reason the state gives, not two stories
        answer = life.client.post(f"/api/run/{command}")
        assert answer.status_code == 503 and answer.json()["detail"] == state["fault_reason"], answer.text
    estop = life.client.post("/api/run/estop")
    assert estop.status_code == 200 and estop.json()["backend_driven"] is False
    assert "not driven" in estop.json()["message"]
    assert life.client.post("/api/run/reset").status_code == 200
    assert life.state()["phase"] == "idle"


def test_start_is_accepted_as_soon_as_the_state_says_stopped(life: LiveServer) -> None:
    back_to_idle(life)
    previous = life.client.post("/api/run/start", json={"mode": "fast", "duration_s": 0.2}).json()["run_id"]
    for _ in range(20):
        wait_for(lambda run=previous: (s := life.state())["run_id"] == run and s["phase"] == "stopped",
                 what="the fast run to end")
        # what the state says must be what the next request may do: stopped -> a start is accepted now
        start = life.client.post("/api/run/start", json={"mode": "fast", "duration_s": 0.2})
        assert start.status_code == 200, start.text
        previous = start.json()["run_id"]
    wait_for(lambda: life.state()["phase"] == "stopped", what="the last run to end")
    stop = life.client.post("/api/run/stop")  # and stopped -> a stop is refused, for that reason
    assert stop.status_code == 409 and "no run in progress" in stop.text, stop.text
    life.wait_run_status(previous, {"finished"})


def test_a_patch_during_a_run_applies_to_that_run_only(life: LiveServer) -> None:
    back_to_idle(life)
    before = life.client.get("/api/params").json()["controller"]["outer_pole"]
    run_id = life.client.post("/api/run/start", json={"duration_s": 120.0}).json()["run_id"]
    patched = life.client.patch("/api/params", json={"controller": {"outer_pole": before + 1.0}})
    assert patched.status_code == 200 and patched.headers["flexarm-applied-to"] == "run"
    assert patched.json()["controller"]["outer_pole"] == before + 1.0  # the run's parameters
    assert life.client.get("/api/params").json()["controller"]["outer_pole"] == before
    both = life.client.patch("/api/params?scope=both", json={"controller": {"inner_pole": 160.0}})
    assert both.status_code == 200 and both.headers["flexarm-applied-to"] == "run,default"
    assert life.client.get("/api/params").json()["controller"]["inner_pole"] == 160.0
    assert life.client.post("/api/run/stop").status_code == 200
    changes = [e["changes"] for e in life.client.get(f"/api/runs/{run_id}").json()["param_log"]]
    assert {"controller.outer_pole": before + 1.0} in changes and {"controller.inner_pole": 160.0} in changes
    # the next run starts with the defaults: the run-only change is gone, the 'both' one kept
    nxt = life.client.post("/api/run/start", json={"mode": "fast", "duration_s": 0.2}).json()["run_id"]
    params = life.client.get(f"/api/runs/{nxt}").json()["params"]["controller"]
    assert params["outer_pole"] == before and params["inner_pole"] == 160.0
    wait_for(lambda: life.state()["phase"] == "stopped", what="the fast run to end")
    refused = life.client.patch("/api/params?scope=run", json={"controller": {"outer_pole": 12.0}})
    assert refused.status_code == 409 and "scope=run needs a live run" in refused.text
    assert life.client.patch("/api/params?scope=sideways", json={}).status_code == 422


def test_a_patch_that_moves_the_outer_pole_ships_its_plan_to_the_loop(life: LiveServer,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """The outer pole's table for the changed config (flexarm_core/control/tuning.py) takes 60-140 ms to build,
    30-70 periods of the loop (its watchdog trips at 5), and building it in the loop process grew that
    process's heap (test_soak's RSS bound failed): the API side prepares the run's plan (with its table)
    and sends it with the Start and with each change that needs another; the loop passes it to the run."""
    from flexarm_core.control.tuning import tuning_inputs

    back_to_idle(life)
    sent: list[Any] = []
    engine = life.lab.engine
    request = engine.request

    def spy(make: Any, **kwargs: Any) -> Any:
        return request(lambda req: sent.append(make(req)) or sent[-1], **kwargs)

    monkeypatch.setattr(engine, "request", spy)
    run_id = life.client.post("/api/run/start", json={"duration_s": 120.0}).json()["run_id"]
    start = next(c for c in sent if type(c).__name__ == "Start")
    assert start.plan is not None and start.plan.pole_table is not None  # the run's own plan comes with its Start
    assert start.plan.serves(start.config)
    before = life.lab.run_config
    patched = life.client.patch("/api/params", json={"controller": {"max_noise_voltage": 3.0}})
    assert patched.status_code == 200, patched.text
    update = next(c for c in sent if type(c).__name__ == "UpdateParams")
    assert update.plan is not None and tuning_inputs(life.lab.run_config) != tuning_inputs(before)
    assert update.plan.serves_change(life.lab.run_config) and not update.plan.serves_change(before)
    # a change that leaves the design alone ships nothing
    sent.clear()
    assert life.client.patch("/api/params", json={"divergence": {"max_tip_error": 0.7}}).status_code == 200
    assert next(c for c in sent if type(c).__name__ == "UpdateParams").plan is None
    assert life.state()["phase"] == "running"
    assert life.client.post("/api/run/stop").status_code == 200
    life.wait_run_status(run_id, {"stopped"})  # stopped by the operator, not faulted by the watchdog


def test_a_patch_racing_the_end_is_kept_or_refused_never_dropped(life: LiveServer) -> None:
    back_to_idle(life)
    for _ in range(5):  # each run gives one end to race
        run_id = life.client.post("/api/run/start", json={"duration_s": 0.3}).json()["run_id"]
        value, last_default = 5.0, None
        while True:
            value += 0.01
            answer = life.client.patch("/api/params?scope=both", json={"controller": {"outer_pole": value}})
            # scope=both: the defaults always take it, whether or not the run still did
            assert answer.status_code == 200, answer.text
            assert "default" in answer.headers["flexarm-applied-to"].split(",")
            last_default = value
            plain = life.client.patch("/api/params", json={"controller": {"outer_pole": value}})
            if plain.status_code == 409:  # the run ended first: said so, nothing changed
                assert "run ended before this change reached it" in plain.text, plain.text
            else:
                assert plain.status_code == 200 and plain.headers["flexarm-applied-to"] in ("run", "default")
            state = life.state()
            if state["phase"] == "stopped" and state["run_id"] == run_id:
                break
        life.wait_run_status(run_id, {"finished"})
        assert life.client.get("/api/params").json()["controller"]["outer_pole"] >= last_default


def test_estop_is_accepted_in_every_phase_and_leaves_zero_volts(life: LiveServer) -> None:
    back_to_idle(life)
    idle = life.client.post("/api/run/estop")
    assert idle.status_code == 200, idle.text
    assert idle.json()["backend_driven"] is False and "not driven" in idle.json()["message"]
    state = idle.json()["state"]
    assert state["phase"] == "fault" and state["voltage_written"] == 0.0  # latched until a reset
    again = life.client.post("/api/run/estop")  # in fault
    assert again.status_code == 200 and again.json()["state"]["phase"] == "fault"
    assert life.client.post("/api/run/start").status_code == 409
    back_to_idle(life)
    run_id = life.client.post("/api/run/start", json={"duration_s": 120.0}).json()["run_id"]
    wait_for(lambda: (life.state().get("t") or 0.0) > 0.05, what="the run to advance")
    running = life.client.post("/api/run/estop")
    assert running.status_code == 200 and running.json()["backend_driven"] is True
    assert running.json()["state"]["voltage_written"] == 0.0
    assert life.client.get(f"/api/runs/{run_id}").json()["status"] == "fault"
    back_to_idle(life)
    fast = life.client.post("/api/run/start", json={"mode": "fast", "duration_s": 0.2}).json()["run_id"]
    wait_for(lambda: life.state()["phase"] == "stopped", what="stopped")
    stopped = life.client.post("/api/run/estop")
    assert stopped.status_code == 200 and stopped.json()["state"]["phase"] == "fault"
    life.wait_run_status(fast, {"finished"})  # an e-stop after the end does not rewrite the record
    back_to_idle(life)


def test_timing_describes_the_last_run_frozen_at_its_end(life: LiveServer) -> None:
    back_to_idle(life)
    lab = life.lab
    run_id = life.client.post("/api/run/start", json={"duration_s": 0.5}).json()["run_id"]
    life.wait_run_status(run_id, {"finished"})
    frozen = life.state()["timing"]
    assert frozen["of_run"] == run_id and frozen["frozen"] is True
    # let the idle loop beat its heartbeat a few times (an idle tick is 50 ms): nothing may count
    beat = lab.engine.status()["heartbeat"]
    wait_for(lambda: lab.engine.status()["heartbeat"] > beat + 0.3, what="idle heartbeats")
    later = life.state()["timing"]
    assert later["periods"] == frozen["periods"] and later["total_periods"] == frozen["total_periods"]
    record = life.client.get(f"/api/runs/{run_id}").json()["timing"]
    assert record["periods"] == later["periods"]  # the state shows the run's own final figures


def test_dashboard_estop_does_not_queue_behind_a_start(life: LiveServer, monkeypatch: pytest.MonkeyPatch) -> None:
    """DESIGN-NOTES defect 1: the dashboard's e-stop reaches the loop while the start before it
    is still busy (here: a Fig. 6 comparison made deliberately slow)."""
    import server.dashboard_source as dashboard_source
    from flexarm_core.run.known_shadow import fixed_omega0_columns

    back_to_idle(life)
    entered, release = threading.Event(), threading.Event()
    order: list[str] = []

    def slow_simulate(config: Any, seed: int, **kw: Any) -> Any:
        entered.set()
        release.wait(60)  # a bound: the test releases it itself
        order.append("comparison done")
        return fixed_omega0_columns(config, seed, **kw)

    monkeypatch.setattr(dashboard_source, "fixed_omega0_columns", slow_simulate)
    source = dashboard_source.LabDashboardSource(life.lab)
    try:
        params = source.snapshot()["params"]
        source.send({"type": "start", "scenario": "paper-exp1", "params": params, "mode": "realtime"})
        entered.wait(30)
        assert entered.is_set(), "the comparison never started"
        wait_for(lambda: life.state()["phase"] == "running", what="running")
        t_sent = life.state().get("t") or 0.0
        source.send({"type": "estop"})
        state = wait_for(lambda: (s := life.state())["phase"] == "fault" and s, timeout_s=10,
                         what="the e-stop to reach the loop while the comparison runs")
        order.append("estop acknowledged")
        assert state["voltage_written"] == 0.0 and "emergency stop" in state["fault_reason"]
        # how far the run got after the e-stop was sent, in loop periods (measured, not asserted)
        ts = life.lab.run_config.run.sample_time
        print(f"e-stop took effect {((state.get('t') or t_sent) - t_sent) / ts:.0f} periods after it was sent")
    finally:
        release.set()
        wait_for(lambda: len(order) == 2, what="the comparison to finish")
        source.close()
    assert order == ["estop acknowledged", "comparison done"]
