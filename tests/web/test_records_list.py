"""The recorded-runs list tells runs apart: two runs of one scenario that differ in tip mass, in
payload change, in the estimator's Δ and in their result read differently (they read the same:
scenario, mode, method, final omega0 and outcome were all the list showed)."""

from __future__ import annotations

import numpy as np

from flexarm_core import config_to_nested, scenario_config
from web.fake_records import FakeRecordLibrary
from web.records import run_facts
from web.records_panel import record_facts_text, records_html
from web.source import TELEMETRY_COLUMNS, RunLabels


def _columns() -> dict[str, np.ndarray]:
    t = np.linspace(0.0, 2.0, 50)
    columns = {name: np.zeros_like(t) for name in TELEMETRY_COLUMNS}
    columns["t"], columns["omega0_used"] = t, np.full_like(t, 15.2)
    return columns


def test_two_runs_of_one_scenario_read_differently_in_the_list() -> None:
    library = FakeRecordLibrary()
    labels: RunLabels = {"run_id": "", "scenario": "paper-exp1", "mode": "fast", "method": "algebraic",
                         "adapt": True, "omega0_initial": 9.0, "residual_threshold": None}
    light = config_to_nested(scenario_config("paper-exp1"))
    heavy = {**light, "plant": {**light["plant"], "tip_mass": 0.06}, "estimator": {**light["estimator"], "delta": 0.4}}
    library.add(labels, _columns(), status="stopped", outcome="stopped", params=light,
                identifications=[{"t_start": 0.0, "t_update": 0.5, "omega0_estimate": 15.21}])
    library.add(labels, _columns(), status="stopped", outcome="stopped", params=heavy,
                identifications=[{"t_start": 0.0, "t_update": 0.5, "omega0_estimate": 11.02}],
                payload_events=[{"type": "payload_change", "t": 3.0, "tip_mass": 0.055}])
    page = library.page()
    newest, oldest = page["records"]
    assert record_facts_text(newest) != record_facts_text(oldest)
    assert "tip 0.060 kg" in record_facts_text(newest) and "Δ 0.4 s" in record_facts_text(newest)
    assert "payload change: 0.055 kg at 3.00 s" in record_facts_text(newest)
    assert "identified ω0: 11.02 rad/s" in record_facts_text(newest)
    assert f"tip {light['plant']['tip_mass']:.3f} kg" in record_facts_text(oldest)
    assert "payload change: none" in record_facts_text(oldest)
    listed = records_html(page)
    assert listed.count('data-testid="record-facts"') == 2 and "11.02 rad/s" in listed and "15.21 rad/s" in listed


def test_the_facts_come_from_the_params_and_the_summary_with_the_verdict() -> None:
    params = {"plant": {"tip_mass": 0.03}, "estimator": {"delta": 0.25},
              "payload": {"change_time": 5.0, "new_tip_mass": 0.055}}
    facts = run_facts(params, identifications=[{"omega0_estimate": 15.2, "accepted": True},
                                               {"omega0_estimate": 12.1, "accepted": False}], payload_events=[])
    assert facts == {"tip_mass_kg": 0.03, "payload_change": "0.055 kg at 5.00 s", "delta_s": 0.25,
                     "identified": "12.10 rad/s not accepted"}  # the last window's, the scheduled change
    none = run_facts({}, identifications=[{"omega0_estimate": None}], payload_events=[])
    assert none == {"tip_mass_kg": None, "payload_change": None, "delta_s": None, "identified": "none"}
