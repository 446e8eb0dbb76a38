"""Issue 13: a simulated server run reports its tip-error ratio to a loop that knew omega0, in
the record (known_omega0.json, beside a summary that never changes after the run) and in
/api/state, labelled simulation only; computed after the run, off the loop and off the engine's
pump; absent on hardware."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from flexarm_core import Config, apply_overrides, scenario_config, simulate
from server.lab import known_ratio
from server.lab.known_ratio import KnownRatios
from tests.server.conftest import LiveServer, settings_for, wait_for


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(settings_for(tmp_path_factory.mktemp("known"))).start()
    yield server
    server.stop()


def _run(live: LiveServer, body: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    response = live.client.post("/api/run/start", json=body)
    assert response.status_code == 200, response.text
    run_id = response.json()["run_id"]
    live.wait_run_status(run_id, {"finished"}, timeout_s=60)

    def done() -> dict[str, Any] | None:
        known = live.state().get("known_omega0")
        return known if known and known["run_id"] == run_id and known["status"] != "computing" else None

    return run_id, wait_for(done, timeout_s=60, what="the known-omega0 replay")


def test_a_run_that_knows_omega0_costs_nothing(live: LiveServer) -> None:
    """The known loop against itself: 1.0 exactly only if the replay draws the loop process's noise
    (the same seed gives the same sensor noise) and compares the same samples."""
    w = Config().plant.omega0
    run_id, known = _run(live, {"mode": "realtime", "seed": 5, "duration_s": 2.0, "params": {
        "controller": {"omega0_initial": w, "adapt": False}}})
    assert known["status"] == "done" and known["simulation_only"] is True
    assert known["first_move_ratio_to_known"] == 1.0  # the same loop, the same noise: the same bits
    assert "simulation only" in known["note"]
    recorded = live.client.get(f"/api/runs/{run_id}").json()["known_omega0"]
    assert recorded["status"] == "done" and recorded["first_move_ratio_to_known"] == 1.0
    assert recorded["moves"][0] == {"index": 0, "known_true_rms_tip_error": recorded["moves"][0][
        "known_true_rms_tip_error"], "ratio_to_known": 1.0}


def test_an_adaptive_server_run_reports_the_offline_simulations_ratio(live: LiveServer) -> None:
    """The fast server run is the offline simulation's run (tests/server/test_api.py), so its ratio is
    the one flexarm_core.simulate computes with its own shadow."""
    run_id, known = _run(live, {"mode": "fast", "seed": 3, "scenario": "paper-exp1"})
    offline = simulate(scenario_config("paper-exp1"), seed=3).summary["simulation_only"]["known_omega0"]
    assert offline["first_move_ratio_to_known"] > 1.0  # the adaptive loop pays for not knowing
    # rel 1e-12: the same float64 operations on the same samples; only summation order could differ
    assert known["first_move_ratio_to_known"] == pytest.approx(offline["first_move_ratio_to_known"], rel=1e-12)
    assert known["payload_move_ratio_to_known"] is None and offline["payload_move_ratio_to_known"] is None
    record = live.client.get(f"/api/runs/{run_id}").json()
    assert record["known_omega0"]["first_move_ratio_to_known"] == known["first_move_ratio_to_known"]
    assert record["summary"]["simulation_only"]["known_omega0"] is None  # the loop's summary, as it ended


def test_a_server_payload_change_run_replays_as_offline(live: LiveServer) -> None:
    """payload-change: the server's replay retunes the shadow at the record's change, so its ratios are the
    offline run's."""
    body = {"mode": "fast", "seed": 3, "scenario": "payload-change", "duration_s": 6.0}
    _, known = _run(live, body)
    config = apply_overrides(scenario_config("payload-change"), {"run.duration": 6.0})
    offline = simulate(config, seed=3).summary
    figures = offline["simulation_only"]["known_omega0"]
    assert figures["payload_move_ratio_to_known"] is not None
    for key in ("first_move_ratio_to_known", "payload_move_ratio_to_known"):  # rel 1e-12: summation order only
        assert known[key] == pytest.approx(figures[key], rel=1e-12), key


def test_the_first_move_from_its_request(live: LiveServer) -> None:
    """/api/state and the record carry the default scenario's first move counted from its request, as the
    offline summary does."""
    run_id, known = _run(live, {"mode": "fast", "seed": 3})
    offline = simulate(scenario_config("flexarm-exp1"), seed=3).summary["simulation_only"]["known_omega0"]
    expected = offline["first_move_from_request"]
    got = known["first_move_from_request"]
    assert got is not None and got["t_start"] == expected["t_start"] == 0.0
    assert set(got) == set(expected)
    for key, value in expected.items():  # rel 1e-12: the same float64 operations, summation order only
        assert got[key] == (None if value is None else pytest.approx(value, rel=1e-12)), key
    # the move at once, re-planned at its updates: a few times the known loop's error (seed 3: 2.6), where the
    # first move held 1.5 s for a probe had cost more than 1000 times
    assert 1.0 < got["ratio_to_known"] < 10.0 and known["first_move_ratio_to_known"] < 10.0
    recorded = live.client.get(f"/api/runs/{run_id}").json()["known_omega0"]
    assert recorded["first_move_from_request"] == got


def test_shadow_off_says_why_and_gives_no_number(live: LiveServer) -> None:
    _run_id, known = _run(live, {"mode": "fast", "seed": 1, "params": {"run": {"known_shadow_max": 0.0}}})
    assert known["status"] == "unavailable" and known["first_move_ratio_to_known"] is None
    assert "known_shadow_max" in known["unavailable"]


def test_the_replay_runs_after_the_run_off_the_pump(live: LiveServer, monkeypatch: pytest.MonkeyPatch) -> None:
    """While the replay is held, the run is closed, /api/state answers "computing" and the next run
    starts: nothing waits on it."""
    release, entered = threading.Event(), threading.Event()
    original = known_ratio.ratios_of_record

    def held(store: Any, run_id: str) -> Any:
        entered.set()
        release.wait(60)
        return original(store, run_id)

    monkeypatch.setattr(known_ratio, "ratios_of_record", held)
    try:
        first = live.client.post("/api/run/start", json={"mode": "fast", "seed": 2}).json()["run_id"]
        live.wait_run_status(first, {"finished"}, timeout_s=60)
        assert entered.wait(30)
        state = live.state()
        assert state["known_omega0"]["run_id"] == first and state["known_omega0"]["status"] == "computing"
        assert state["known_omega0"]["first_move_ratio_to_known"] is None  # not yet: no number, not 0
        record = live.client.get(f"/api/runs/{first}").json()
        assert record["status"] == "finished" and record["known_omega0"]["status"] == "computing"
        summary_file = live.settings.data_dir / "runs" / first / "summary.json"
        finished_summary = summary_file.read_bytes()
        second = live.client.post("/api/run/start", json={"mode": "fast", "seed": 2, "duration_s": 0.2})
        assert second.status_code == 200, second.text
        live.wait_run_status(second.json()["run_id"], {"finished"}, timeout_s=60)
    finally:
        release.set()
    second_id = second.json()["run_id"]
    wait_for(lambda: (live.state().get("known_omega0") or {}).get("run_id") == second_id
             and live.state()["known_omega0"]["status"] != "computing", timeout_s=60, what="the second replay")
    # the record said finished before the replay: its summary is the same bytes after it
    assert live.client.get(f"/api/runs/{first}").json()["known_omega0"]["status"] == "done"
    assert summary_file.read_bytes() == finished_summary


def test_no_replay_without_the_truth() -> None:
    """Hardware (and a summary without simulation_only) gets no replay: the field stays absent."""
    assert KnownRatios.wanted({"simulation_only": {"omega0_true_initial": 15.0}}, backend="sim")
    assert not KnownRatios.wanted({"simulation_only": {"omega0_true_initial": 15.0}}, backend="udp")
    assert not KnownRatios.wanted({"simulation_only": None}, backend="sim")
    assert not KnownRatios.wanted(None, backend="sim")


def test_hardware_state_has_no_ratio(tmp_path: Path) -> None:
    """A udp-bridge server: no simulated run, so /api/state never carries the field (absent, not 0)."""
    from server.lab import LabService

    lab = LabService(settings_for(tmp_path, backend="udp", rig_address="127.0.0.1:9"))
    try:
        assert "known_omega0" not in lab.state()
        assert lab.known_ratios.latest("any") is None
    finally:
        lab.known_ratios.close()


def test_config_used_by_the_replay_is_the_records(tmp_path: Path) -> None:
    """ratios_of_record reads the record's start parameters and seed, not the server's defaults."""
    from server.records.store import RunStore

    store = RunStore(tmp_path)
    config = apply_overrides(scenario_config("paper-exp1"), {"run.duration": 2.0})
    result = simulate(config, seed=7)
    from flexarm_core import COLUMNS, config_to_nested

    writer = store.create("20260101T000000-abcdef", params=config_to_nested(config), metadata={"seed": 7})
    import numpy as np

    writer.append(np.column_stack([result.columns[c] for c in COLUMNS]))
    summary = dict(result.summary)
    summary["simulation_only"] = {**summary["simulation_only"], "known_omega0": None}
    writer.write_json("summary.json", summary)
    writer.close()
    before = (store.runs_dir / "20260101T000000-abcdef" / "summary.json").read_bytes()
    figures = known_ratio.ratios_of_record(store, "20260101T000000-abcdef")
    expected = result.summary["simulation_only"]["known_omega0"]["first_move_ratio_to_known"]
    assert figures.status == "done"
    assert figures.first_move_ratio_to_known == pytest.approx(expected, rel=1e-12)  # as above
    record = store.get("20260101T000000-abcdef")
    assert record["known_omega0"]["first_move_ratio_to_known"] == figures.first_move_ratio_to_known
    assert (store.runs_dir / "20260101T000000-abcdef" / "summary.json").read_bytes() == before


def test_the_dashboard_snapshot_carries_it(live: LiveServer) -> None:
    """The server's dashboard source hands the panel the figure of the run it shows (web/panel.py
    labels it simulation only)."""
    from server.dashboard_source import LabDashboardSource
    from web.panel import controller_html

    _run_id, known = _run(live, {"mode": "fast", "seed": 4, "scenario": "paper-exp1"})
    source = LabDashboardSource(live.lab)
    try:
        shown = source.snapshot().get("known_omega0")
        assert shown is not None and shown["status"] == "done"
        assert shown["first_move"] == known["first_move_ratio_to_known"]
        html = controller_html(source.snapshot())
        assert "simulation only" in html and f"×{shown['first_move']:.3g}" in html
    finally:
        source.close()
        live.lab.row_listeners.remove(source.buffer.add)
