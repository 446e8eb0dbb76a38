"""The fake source keeps the DashboardSource contract the server must keep too."""

from __future__ import annotations

import typing
from collections.abc import Iterator

import numpy as np
import pytest

from flexarm_core import scenario_config
from web.browser import wait_for
from web.fake_source import FakeSource
from web.source import TELEMETRY_COLUMNS, DashboardSource, Snapshot


@pytest.fixture
def source() -> Iterator[FakeSource]:
    src = FakeSource(speed=1.0)
    yield src
    src.close()


def start(src: FakeSource, mode: str = "fast", **params: dict[str, float]) -> None:
    src.send({"type": "start", "scenario": "paper-exp1", "params": dict(params), "mode": mode})  # type: ignore[typeddict-item]


def test_is_a_dashboard_source(source: FakeSource) -> None:
    assert isinstance(source, DashboardSource)
    assert set(source.snapshot()) == set(typing.get_type_hints(Snapshot))
    assert "paper-exp1" in source.scenarios()


def test_fast_run_and_telemetry_sequence(source: FakeSource) -> None:
    start(source)
    wait_for(lambda: source.snapshot()["phase"] == "stopped", timeout_s=20, what="the fast run to finish")
    last, cols = source.telemetry(-1)
    assert set(cols) == set(TELEMETRY_COLUMNS)
    assert len(cols["t"]) == 1000 and last >= 1000  # 2 s at Ts = 2 ms
    assert np.all(np.diff(cols["t"]) > 0)
    again, empty = source.telemetry(last)
    assert again == last and len(empty["t"]) == 0
    _, tail = source.telemetry(last - 10)
    np.testing.assert_array_equal(tail["t"], cols["t"][-10:])
    snap = source.snapshot()
    # Paper: omega0 identified as 15.2 rad/s at Delta = 0.5 s; 1% covers noise (METHOD-NOTES: ~0.3%).
    assert snap["omega0_used"] == pytest.approx(15.2, rel=0.01)
    assert snap["identifications"][0]["t_update"] == pytest.approx(0.5, abs=0.01)
    comparison = source.comparison()
    assert comparison is not None and len(comparison["t"]) == 1000


def test_estop_faults_and_reset_returns_to_idle(source: FakeSource) -> None:
    start(source, mode="realtime")
    wait_for(lambda: source.snapshot()["phase"] == "running", timeout_s=10, what="running")
    run_id = source.snapshot()["run_id"]
    source.send({"type": "estop"})
    wait_for(lambda: source.snapshot()["phase"] == "fault", timeout_s=10, what="fault")
    assert source.snapshot()["fault_reason"] == "emergency stop" and source.snapshot()["u"] == 0.0
    source.send({"type": "reset"})
    wait_for(lambda: source.snapshot()["phase"] == "idle", timeout_s=10, what="idle")
    assert source.snapshot()["run_id"] != run_id and len(source.telemetry(-1)[1]["t"]) == 0


def test_set_params_when_idle_and_rejected_values(source: FakeSource) -> None:
    source.send({"type": "set_params", "params": {"controller": {"omega0_initial": 20.0}}})
    wait_for(lambda: source.snapshot()["omega0_initial"] == 20.0, timeout_s=10, what="the new guess")
    source.send({"type": "set_params", "params": {"plant": {"tip_mass": -1.0}}})  # out of range
    source.send({"type": "select_scenario", "scenario": "payload-change"})
    wait_for(lambda: source.snapshot()["scenario"] == "payload-change", timeout_s=10, what="scenario")
    snap = source.snapshot()
    assert snap["params"]["plant"]["tip_mass"] == pytest.approx(0.0277)
    assert snap["params"]["payload"]["change_time"] == scenario_config("payload-change").payload.change_time
