"""The replay player (web/replay.py): its clock (times, speed, pause, seek, end), the snapshot and
window it gives the views from a recorded run, and the overlay's series (web/overlay.py)."""

from __future__ import annotations

import types
from typing import Any

import numpy as np
import pytest

from flexarm_core import config_to_nested, scenario_config, simulate
from web.overlay import OVERLAY_TAG, Overlay, PlotLayers, resample
from web.records import Decimator, RecordedRun, RecordSummary, run_facts, stride_for
from web.replay import MAX_SPEED, MIN_SPEED, Replay, ReplayClock, check_speed
from web.source import TELEMETRY_COLUMNS, Snapshot


def test_clock_runs_at_its_speed_and_stops_at_the_end() -> None:
    clock = ReplayClock(6.0, now_s=100.0, speed=2.0)
    assert clock.position(100.0) == 0.0
    assert clock.position(101.5) == pytest.approx(3.0)  # 1.5 s of wall time at 2x
    assert clock.position(104.0) == 6.0 and clock.ended(104.0)  # held at the end
    clock.play(now_s=104.0)  # at the end: from the start again
    assert clock.position(104.0) == 0.0 and clock.position(104.5) == pytest.approx(1.0)


def test_speed_change_pause_and_seek_do_not_jump() -> None:
    clock = ReplayClock(10.0, now_s=0.0, speed=1.0)
    clock.set_speed(0.25, now_s=2.0)
    assert clock.position(2.0) == pytest.approx(2.0)
    assert clock.position(6.0) == pytest.approx(3.0)  # 4 s at 0.25x
    clock.pause(now_s=6.0)
    assert clock.position(50.0) == pytest.approx(3.0) and not clock.playing
    clock.seek(8.0, now_s=50.0)
    assert clock.position(99.0) == pytest.approx(8.0)  # still paused
    clock.play(now_s=100.0)
    clock.set_speed(MAX_SPEED, now_s=100.0)
    assert clock.position(100.1) == pytest.approx(9.0)


@pytest.mark.parametrize("speed", [0.0, 0.1, 10.5, float("nan"), float("inf"), -1.0])
def test_a_speed_out_of_range_is_refused_naming_the_range(speed: float) -> None:
    with pytest.raises(ValueError, match=rf"\[{MIN_SPEED:g}, {MAX_SPEED:g}\]"):
        check_speed(speed)
    clock = ReplayClock(1.0, now_s=0.0)
    with pytest.raises(ValueError):
        clock.set_speed(speed, now_s=0.5)
    assert clock.speed == 1.0  # refused: nothing changed


@pytest.mark.parametrize("t", [-0.1, 6.01, float("nan")])
def test_a_seek_outside_the_record_is_refused(t: float) -> None:
    clock = ReplayClock(6.0, now_s=0.0)
    with pytest.raises(ValueError, match=r"\[0, 6\] s"):
        clock.seek(t, now_s=1.0)
    assert clock.position(1.0) == pytest.approx(1.0)


def _recorded(scenario: str) -> RecordedRun:
    """A run of flexarm_core.simulate laid out as a record (what a library loads)."""
    config = scenario_config(scenario)
    result = simulate(config, seed=0)
    cols = result.columns
    columns = {name: np.asarray(cols[name], dtype=np.float64) for name in TELEMETRY_COLUMNS}
    columns["theta_t"] = np.asarray(cols["theta_t_true"], dtype=np.float64)
    summary: RecordSummary = {
        "run_id": "20260101T120000-abcdef", "created": "2026-01-01T12:00:00.000+00:00", "kind": "live",
        "scenario": scenario, "mode": "fast", "method": config.estimator.method, "adapt": config.controller.adapt,
        "duration_s": float(columns["t"][-1]), "omega0_final": float(columns["omega0_used"][-1]),
        "status": "finished", "outcome": "finished", "samples": len(columns["t"]),
        **run_facts(config_to_nested(config), identifications=result.summary["identifications"],  # type: ignore[typeddict-item]
                    payload_events=[])}
    idents: list[Any] = [{"t_start": i["t_start"], "t_update": i["t_update"], "omega0_estimate": i["omega0_estimate"]}
                         for i in result.summary["identifications"]]
    return RecordedRun(summary=summary, columns=columns, identifications=idents, params=config_to_nested(config),
                       labels={"run_id": summary["run_id"], "scenario": scenario, "mode": "fast",
                               "method": config.estimator.method, "adapt": config.controller.adapt,
                               "omega0_initial": config.controller.omega0_initial})


def _live() -> Snapshot:
    from web.fake_source import FakeSource

    source = FakeSource()
    try:
        return source.snapshot()
    finally:
        source.close()


def test_replay_gives_the_views_the_records_sample_at_the_clocks_time() -> None:
    run = _recorded("paper-exp1")
    live = _live()
    replay = Replay(run, now_s=10.0, speed=2.0)
    t = replay.advance(10.2)  # 0.2 s of wall time at 2x: 0.4 s of the run
    assert t == pytest.approx(0.4)
    snap = replay.snapshot(live)
    k = int(np.searchsorted(run.columns["t"], 0.4 + 1e-9, side="right")) - 1
    assert snap["t"] == run.columns["t"][k] <= 0.4
    assert (snap["theta_m"], snap["theta_t"], snap["u"]) == (
        run.columns["theta_m"][k], run.columns["theta_t"][k], run.columns["u"][k])
    assert snap["run"] == run.labels and snap["mode"] == "fast" and snap["scenario"] == "paper-exp1"
    assert snap["phase"] == "running"
    # the first update is at 0.5 s: not reached yet, so not shown as made
    assert snap["identifications"] and snap["identifications"][0]["t_update"] is None
    window = replay.window(10.0)
    np.testing.assert_array_equal(window["t"][[0, -1]], run.columns["t"][[0, k]])
    replay.advance(11.0)  # past the end: the whole run, shown as ended
    end = replay.snapshot(live)
    assert end["phase"] == "stopped" and end["t"] == run.columns["t"][-1]
    assert end["identifications"][0]["t_update"] == pytest.approx(0.5)
    assert end["controller"]["feedforward"]["inv_omega0_sq"] == pytest.approx(1.0 / run.columns["omega0_used"][-1] ** 2)
    # a seek back starts the window again from the record's start
    replay.clock.seek(0.1, now_s=11.0)
    replay.advance(11.0)
    assert replay.window(10.0)["t"][-1] <= 0.1


def test_decimator_keeps_every_strideth_row_and_the_last_in_bounded_chunks() -> None:
    rows = np.arange(1003, dtype=np.float64).reshape(-1, 1)
    stride = stride_for(1003, 100)
    d = Decimator(stride)
    for start in range(0, 1003, 64):  # chunks not a multiple of the stride
        d.feed(rows[start:start + 64])
    kept = d.rows(1)[:, 0]
    assert len(kept) <= 100
    np.testing.assert_array_equal(kept, np.unique(np.append(np.arange(0, 1003, stride), 1002)))


def test_overlay_resamples_with_gaps_outside_the_record() -> None:
    t = np.array([0.0, 1.0, 2.0])
    y = np.array([0.0, 10.0, np.nan])
    out = resample(np.array([-0.5, 0.5, 1.0, 1.5, 3.0]), t, y)
    np.testing.assert_array_equal(np.isnan(out), [True, False, False, True, True])
    assert out[1] == 5.0 and out[2] == 10.0


class _Handle:
    """The two props of a uPlot handle that PlotLayers uses, recording the order they are set."""

    def __init__(self, series: tuple[Any, ...]) -> None:
        self.log: list[tuple[str, int]] = []
        self._series = series
        self._impl = types.SimpleNamespace(props=types.SimpleNamespace(data=None))

    @property
    def series(self) -> tuple[Any, ...]:
        return self._series

    @series.setter
    def series(self, value: tuple[Any, ...]) -> None:
        self._series = value
        self.log.append(("series", len(value)))

    def _queue_update(self, name: str, value: Any) -> None:
        self.log.append((name, len(value)))


def test_plot_layers_add_the_overlay_series_in_a_safe_order() -> None:
    run = _recorded("fixed-omega0")
    handle = _Handle(({"label": "t (s)"}, {"label": "u"}))
    layers = PlotLayers()
    x = np.linspace(0.0, 1.0, 11)
    layers.assign("voltage", handle, (x, np.zeros(11)))  # type: ignore[arg-type]
    assert handle.log == [("data", 2)]
    layers.overlay = Overlay(run)
    layers.assign("voltage", handle, (x, np.zeros(11)))  # type: ignore[arg-type]
    # more series: the data first (uPlot ignores extra arrays), then the series
    assert handle.log[1:] == [("data", 3), ("series", 3)]
    label = handle.series[-1]["label"]
    assert label.startswith(OVERLAY_TAG) and "fixed-omega0" in label
    sent = handle._impl.props.data
    # with_gaps sends finite series as float32 (web/plots.py): the record's u, interpolated, then rounded once
    expected = np.interp(x, run.columns["t"], run.columns["u"]).astype(np.float32)
    np.testing.assert_array_equal(np.asarray(sent[2], dtype=np.float32), expected)
    layers.overlay = None
    layers.assign("voltage", handle, (x, np.zeros(11)))  # type: ignore[arg-type]
    assert handle.log[3:] == [("series", 2), ("data", 2)]  # fewer: the series first
