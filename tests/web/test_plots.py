"""Rolling telemetry buffer, decimation, update markers, and NaN-free plot data."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import viser

from flexarm_core.config.params import Config
from flexarm_core.run.configure import apply_overrides
from web.plots import (
    DEFAULT_WINDOW_S,
    PLOT_WIDTH_PX,
    Plots,
    TelemetryBuffer,
    omega0_axis_max,
    tip_axis_range,
    with_gaps,
    with_markers,
)
from web.source import TELEMETRY_COLUMNS, run_labels

from .test_panel import snapshot

TS = 0.002  # s, Sec. IV-A sample time


def chunk(t0: float, n: int) -> dict[str, np.ndarray]:
    t = t0 + TS * np.arange(n)
    cols = {name: np.sin(t + i) for i, name in enumerate(TELEMETRY_COLUMNS)}
    cols["t"] = t
    cols["omega0_estimate"] = np.where(t < 0.1, np.nan, 15.2)
    return cols


def test_window_decimates_to_two_points_per_pixel_and_keeps_the_newest_sample() -> None:
    buf = TelemetryBuffer()
    assert buf.extend(4999, chunk(0.0, 5000))  # 10 s
    w = buf.window(4.0, width_px=300)
    assert len(w["t"]) <= 2 * 301 and w["t"][-1] == buf.columns["t"][-1]  # 4 s may touch 301 columns
    assert w["t"][0] >= buf.columns["t"][-1] - 4.0 - 1e-12
    assert np.all(np.diff(w["t"]) > 0)


def test_window_can_end_anywhere_in_the_run() -> None:
    buf = TelemetryBuffer()
    buf.extend(4999, chunk(0.0, 5000))
    w = buf.window(2.0, end_s=3.0)
    assert 1.0 <= w["t"][0] <= 1.0 + TS and 3.0 - TS <= w["t"][-1] <= 3.0


def test_time_going_backwards_starts_a_new_run() -> None:
    buf = TelemetryBuffer()
    buf.extend(99, chunk(1.0, 100))
    buf.extend(109, chunk(0.0, 10))
    assert len(buf) == 10 and buf.columns["t"][0] == 0.0


def test_the_whole_run_is_retained() -> None:
    """Issue 11, finding 7: after a 60 s run only the last 10 s could be seen (120 s kept)."""
    buf = TelemetryBuffer()
    for i in range(0, 150_000, 1500):  # 300 s at 2 ms in 3 s chunks
        buf.extend(i + 1499, chunk(i * TS, 1500))
    assert len(buf) == 150_000
    assert buf.window(300.0)["t"][0] == 0.0  # main: 180 s (the first 180 s were dropped)


def test_a_one_sample_spike_is_on_screen() -> None:
    """10 s at 2 ms on a ~480 px plot: main's stride (13 samples) dropped 12 of 13 spikes."""
    rng = np.random.default_rng(5)
    for i in rng.integers(0, 5000, size=10):
        buf = TelemetryBuffer()
        data = chunk(0.0, 5000)
        data["u"][i] = 9.5
        buf.extend(4999, data)
        w = buf.window(10.0)
        # drawn in the spike's own pixel column (points sit at the column's first/last sample)
        assert w["u"].max() == 9.5 and abs(w["t"][np.argmax(w["u"])] - data["t"][i]) < 10.0 / PLOT_WIDTH_PX


def test_markers_are_vertical_spikes_at_the_update() -> None:
    t = np.linspace(0.0, 1.0, 11)
    x, (y,), marker = with_markers(t, (t * 2,), [0.55], top=20.0)
    assert np.all(np.diff(x) >= 0) and len(x) == len(t) + 3
    assert np.nanmax(marker) == 20.0 and x[np.nanargmax(marker)] == 0.55
    np.testing.assert_allclose(y, 2 * x)  # other series interpolated onto the new x
    assert np.isnan(marker).sum() == len(t) + 1  # a gap everywhere but the spike's two points
    x2, _, m2 = with_markers(t, (t,), [5.0], top=20.0)  # outside the window: nothing added
    assert len(x2) == len(t) and np.isnan(m2).all()


def test_axis_grows_with_the_values() -> None:
    assert omega0_axis_max(snapshot()) == 25.0
    assert omega0_axis_max(snapshot(omega0_initial=40.0)) == 55.0


@pytest.fixture
def server() -> viser.ViserServer:
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


def _values(series: object, n: int | None = None) -> list[float | None]:
    """A series as uPlot reads it over ``n`` x values: past its end, a gap (undefined, like null)."""
    values = [None if v is None else float(v) for v in series]  # type: ignore[attr-defined]
    return values + [None] * ((n if n is not None else len(values)) - len(values))


def test_missing_values_are_gaps_never_zero_or_nan(server: viser.ViserServer) -> None:
    """Issue 11, finding 2: no estimate (t < min_time), no truth (hardware) and no comparison
    run are gaps (None for uPlot); the update series is a gap but at its spike."""
    plots = Plots(server.gui)
    buf = TelemetryBuffer()
    buf.extend(499, chunk(0.0, 500))
    buf.columns["omega0_true"][:] = np.nan  # hardware: no truth
    not_ready = buf.columns["t"] < 0.1
    buf.columns["omega0_estimate"][not_ready] = np.nan
    plots.update(snapshot(omega0_true=None), buf.window(10.0), None)
    for handle in (plots.omega0, plots.tip, plots.voltage):
        # no series runs past x; one that stops short is a gap from there (with_gaps leaves trailing gaps off)
        assert all(len(a) <= len(handle.data[0]) for a in handle.data)
        for series in handle.data:
            assert all(v is None or np.isfinite(v) for v in _values(series))
    n = len(plots.omega0.data[0])
    x, estimate, _used, true, _initial, marker = (_values(a, n) for a in plots.omega0.data)
    assert all(e is None for xi, e in zip(x, estimate, strict=True) if xi is not None and xi < 0.1 - 1e-9)
    assert all(e is not None and e > 0 for xi, e in zip(x, estimate, strict=True) if xi is not None and xi > 0.1)
    assert all(v is None for v in true)
    drawn = [(xi, m) for xi, m in zip(x, marker, strict=True) if m is not None]
    assert drawn == [(0.5, 0.0), (0.5, plots._omega_top)]  # the update at 0.5 s, nothing at y=0 elsewhere
    assert all(v is None for v in _values(plots.tip.data[3]))  # no comparison: no fixed-omega0 curve
    assert plots.updates_sent == 1


def test_a_run_that_does_not_adapt_has_no_update_marker(server: viser.ViserServer) -> None:
    """Issue 11, finding 4: fixed-omega0 closes its identification window but never updates."""
    plots = Plots(server.gui)
    buf = TelemetryBuffer()
    buf.extend(499, chunk(0.0, 500))
    run = {"run_id": "r1", "scenario": "fixed-omega0", "mode": "realtime", "method": "algebraic",
           "adapt": False, "omega0_initial": 9.0}
    plots.update(snapshot(run=run), buf.window(10.0), None)
    assert all(v is None for v in _values(plots.omega0.data[5]))


def test_trailing_gaps_are_left_off_and_the_rest_is_unchanged() -> None:
    """A list series stops at its last finite value (uPlot reads past the end as a gap), so
    viser does not walk hundreds of Nones per browser per push; gaps before it stay."""
    nan = math.nan
    assert with_gaps(np.array([nan, 1.0, nan, 2.0, nan, nan])) == [None, 1.0, None, 2.0]
    assert with_gaps(np.full(960, nan)) == []  # a hidden or absent series: nothing to walk
    assert with_gaps(np.full(960, 10.0)) == [10.0] * 960  # a held value stays a list (zstd packs it)
    varying = np.linspace(0.0, 1.0, 32)
    out = with_gaps(varying)
    assert isinstance(out, np.ndarray) and out.dtype == np.float32  # all finite and varying: raw float32


@pytest.mark.parametrize(("labels", "drawn"), [
    ({"adapt": True, "residual_threshold": 0.2}, 0.2),
    ({"adapt": False, "residual_threshold": None}, None),  # its monitor never judged: no line
    ({"adapt": True}, None),  # labels from elsewhere, without a threshold: none made up
], ids=["judged", "not-judged", "unknown"])
def test_the_residual_plot_draws_the_shown_runs_threshold(
    server: viser.ViserServer, labels: dict[str, object], drawn: float | None,
) -> None:
    """The residual ratio beside the ±threshold past which the shown run's monitor fires (its
    labels, never the next run's parameters)."""
    plots = Plots(server.gui)
    plots.set_picked(frozenset({"residual_ratio"}))
    buf = TelemetryBuffer()
    buf.extend(499, chunk(0.0, 500))
    run = {"run_id": "r1", "scenario": "paper-exp1", "mode": "realtime", "method": "algebraic",
           "omega0_initial": 9.0, **labels}
    plots.update(snapshot(run=run), buf.window(10.0), None)
    handle = plots.optional["residual"]
    assert [s["label"] for s in handle.series][2:] == ["+threshold", "−threshold"]
    n = len(handle.data[0])
    upper, lower = _values(handle.data[2], n), _values(handle.data[3], n)
    if drawn is None:
        assert all(v is None for v in upper + lower)
    else:
        assert upper == pytest.approx([drawn] * n) and lower == pytest.approx([-drawn] * n)
    sent = buf.window(10.0)["residual_ratio"]
    # the ratio itself: all finite here, so sent as float32 (6e-8 relative rounding)
    np.testing.assert_allclose(_values(handle.data[1], n), sent, rtol=1e-7, atol=0)


def test_run_labels_carry_the_monitors_threshold_only_where_it_judges() -> None:
    judged = run_labels("r", Config(), scenario=None, mode="fast")
    assert judged["residual_threshold"] == Config().estimator.residual_threshold
    for overrides in ({"controller.adapt": False}, {"estimator.auto_reidentify": False}):
        config = apply_overrides(Config(), overrides)
        assert run_labels("r", config, scenario=None, mode="fast")["residual_threshold"] is None


def test_the_tip_axis_spans_enough_for_its_tick_labels_to_differ(server: viser.ViserServer) -> None:
    """A tip settled at 1 rad (0.1 mrad of ripple) was drawn on uPlot's auto range, 1 mrad wide,
    whose tick labels (3 decimals at most) all read "1". The range now spans >= 0.1 rad."""
    plots = Plots(server.gui)
    buf = TelemetryBuffer()
    buf.extend(499, chunk(0.0, 500))
    for name in ("theta_t", "theta_t_ref", "theta_m", "theta_m_ref"):
        buf.columns[name][:] = 1.0 + 1e-4 * np.sin(buf.columns["t"])
    plots.update(snapshot(), buf.window(10.0), None)
    scales: Any = plots.tip.scales  # what the browser gets
    low, high = scales["y"]["range"]
    assert high - low >= 0.1 and low <= 1.0 - 1e-4 and high >= 1.0 + 1e-4
    # five ticks across it are >= 0.02 rad apart: distinct at 3 decimals
    assert len({f"{v:.3f}" for v in np.linspace(low, high, 5)}) == 5
    wide = tip_axis_range([np.array([-0.3, 1.2])])
    assert wide[0] <= -0.3 - 0.05 * 1.5 + 1e-12 and wide[1] >= 1.2 + 0.05 * 1.5 - 1e-12  # 5 % padding kept


def test_idle_plots_span_one_default_window_not_uplots_0_to_100_s(server: viser.ViserServer) -> None:
    plots = Plots(server.gui)
    for handle in (plots.omega0, plots.tip, plots.voltage):
        x = handle.data[0]
        assert (float(x[0]), float(x[-1])) == (0.0, DEFAULT_WINDOW_S)
        assert all(v is None for series in handle.data[1:] for v in series)  # nothing drawn: gaps
