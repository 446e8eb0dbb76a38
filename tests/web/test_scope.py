"""The scope tools' pure logic (web/scope.py), the Plots' scope settings and the PNG renderer:
y-range input validation, the reported span, the on-screen cut and its CSV, the picker."""

from __future__ import annotations

import io
import math
from collections.abc import Iterator

import numpy as np
import pytest
import viser
from matplotlib.image import imread

from web.plots import Plots, TelemetryBuffer
from web.scope import (
    PICKABLE,
    SIGNALS,
    csv_text,
    format_span,
    parse_span,
    parse_y_range,
    read_csv,
    shown_signals,
    visible,
)
from web.scope_png import render_png
from web.source import TELEMETRY_COLUMNS

from .test_panel import snapshot
from .test_plots import chunk


@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


def test_telemetry_columns_carry_the_motor_reference_and_the_coupling_torque() -> None:
    assert {"theta_m", "theta_m_ref", "gamma_coup"} <= set(TELEMETRY_COLUMNS)
    # and the method's diagnostics (issue 11: the residual ratio, the estimator's numerator/denominator)
    assert {s.key for s in PICKABLE} == {"theta_m", "theta_m_ref", "gamma_coup", "residual_ratio",
                                         "estimator_num", "estimator_den"}


@pytest.mark.parametrize("text", ["auto", "", "  AUTO "])
def test_auto_y_range(text: str) -> None:
    assert parse_y_range(text, plot="tip") is None


def test_fixed_y_range() -> None:
    assert parse_y_range(" -0.5, 1.25 ", plot="tip") == (-0.5, 1.25)
    assert parse_y_range("5;20", plot="omega0") == (5.0, 20.0)


@pytest.mark.parametrize(("text", "says"), [
    ("abc", "is not 'auto' or 'min, max'"),
    ("1", "is not 'auto' or 'min, max'"),
    ("1, 2, 3", "is not 'auto' or 'min, max'"),
    ("nan, 2", "not finite"),
    ("-inf, 3", "not finite"),
    ("3, 3", "min 3 is not below max 3"),
    ("5, 2", "min 5 is not below max 2"),
])
def test_bad_y_range_names_the_plot_the_text_and_the_allowed_form(text: str, says: str) -> None:
    with pytest.raises(ValueError) as err:
        parse_y_range(text, plot="voltage")
    message = str(err.value)
    assert message.startswith("motor voltage y range:") and says in message
    assert "in V (two finite numbers, min < max)" in message


def test_span_round_trips_javascripts_shortest_numbers() -> None:
    rng = np.random.default_rng(0)
    for a, b in np.sort(rng.uniform(0, 120, size=(50, 2)), axis=1).tolist():
        assert parse_span(f"{a!r} – {b!r}") == (a, b)  # exact: the export cuts by it
    assert parse_span("1e-7 – 2.5") == (1e-7, 2.5)  # JavaScript's exponent form
    for bad in ("", "–", "2 – 1", "1 – 1", "a – b", "1 – inf"):
        assert parse_span(bad) is None


def test_span_readout_has_three_significant_digits_of_the_width() -> None:
    assert format_span((0.0, 8.998000144958496)) == "0.00 – 9.00 s"  # the idle window's float32 end
    assert format_span((2.2399815929317435, 3.4412)) == "2.24 – 3.44 s"
    assert format_span((2.24, 2.29)) == "2.2400 – 2.2900 s"  # a 0.05 s zoom still tells its ends apart
    assert format_span((0.0, 10.0)) == "0.0 – 10.0 s"
    assert format_span((3.0, 123.4)) == "3 – 123 s"
    assert format_span(None) == ""


def test_visible_cut_is_closed_and_keeps_every_column() -> None:
    t = np.arange(0.0, 1.0, 0.1)
    cols = {"t": t, "u": t * 2}
    cut = visible(cols, (t[2], t[5]))
    np.testing.assert_array_equal(cut["t"], t[2:6])
    np.testing.assert_array_equal(cut["u"], 2 * t[2:6])
    assert len(visible(cols, None)["t"]) == len(t)


def test_csv_round_trips_exactly_with_units_and_gaps() -> None:
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.001, 0.003, 50))
    cols = {"t": t, **{s.key: rng.normal(size=50) for s in SIGNALS}}
    cols["omega0_estimate"][:7] = np.nan  # no estimate yet
    signals = shown_signals({"gamma_coup"})
    text = csv_text(cols, signals, notes=["run r1"])
    lines = text.splitlines()
    assert lines[0] == "# run r1"
    assert lines[1].startswith("t [s],omega0_estimate [rad/s],")
    assert "gamma_coup [N m]" in lines[1] and "theta_m [rad]" not in lines[1]
    assert lines[2].split(",")[1] == ""  # a gap is an empty cell, not 0
    back = read_csv(text)
    np.testing.assert_array_equal(back["t [s]"], t)
    for s in signals:
        np.testing.assert_array_equal(back[s.csv_name], cols[s.key])  # NaN where NaN


def test_shown_signals_add_the_picked_ones_and_refuse_others() -> None:
    base = {s.key for s in shown_signals(())}
    assert not base & {"theta_m", "theta_m_ref", "gamma_coup"}
    assert {s.key for s in shown_signals({"theta_m"})} == base | {"theta_m"}
    with pytest.raises(ValueError, match="not a pickable signal"):
        shown_signals({"omega0_true"})


def _drawn(server: viser.ViserServer) -> tuple[Plots, dict[str, np.ndarray]]:
    plots = Plots(server.gui, sync_key="k")
    buf = TelemetryBuffer()
    buf.extend(1999, chunk(0.0, 2000))
    window = buf.window(10.0)
    plots.update(snapshot(), window, None)
    return plots, window


def test_plots_share_one_cursor_sync_key(server: viser.ViserServer) -> None:
    plots, _ = _drawn(server)
    for handle in (plots.omega0, plots.tip, plots.voltage, plots.gamma):
        assert handle.cursor == {"sync": {"key": "k", "scales": ("x", None)}}


def test_picker_shows_the_motor_angle_and_the_coupling_torque(server: viser.ViserServer) -> None:
    plots, window = _drawn(server)
    labels = [s.get("label") for s in plots.tip.series]
    assert labels[4:] == ["θm motor", "θm* ref"]
    assert [s.get("show") for s in plots.tip.series[4:]] == [False, False]
    assert not plots.gamma.visible
    plots.set_picked(frozenset({"theta_m", "gamma_coup"}))
    assert [s.get("show") for s in plots.tip.series[4:]] == [True, False]
    assert plots.gamma.visible
    # finite series go to the browser as float32 (web/plots.py with_gaps): the window's values, rounded once
    np.testing.assert_array_equal(np.asarray(plots.tip.data[4]), window["theta_m"].astype(np.float32))
    np.testing.assert_array_equal(np.asarray(plots.gamma.data[1]), window["gamma_coup"].astype(np.float32))
    np.testing.assert_array_equal(plots.columns["theta_m_ref"], window["theta_m_ref"])
    with pytest.raises(ValueError):
        plots.set_picked(frozenset({"u"}))


def test_fixed_and_auto_y_ranges(server: viser.ViserServer) -> None:
    plots, _ = _drawn(server)
    auto_tip = plots.tip.scales["y"]["range"]  # auto: the drawn data's (web.plots.tip_axis_range)
    assert auto_tip == plots._tip_range and plots.voltage.scales["y"]["range"] == (-12.0, 12.0)
    plots.set_y_ranges({"tip": (-0.2, 1.4), "voltage": (-3.0, 3.0)})
    assert plots.tip.scales["y"]["range"] == (-0.2, 1.4)
    assert plots.voltage.scales["y"]["range"] == (-3.0, 3.0)
    assert plots.omega0.scales["y"]["range"] == (0.0, 25.0)  # still auto
    plots.set_y_ranges({"tip": None, "voltage": None})
    assert plots.tip.scales["y"]["range"] == auto_tip and plots.voltage.scales["y"]["range"] == (-12.0, 12.0)


def test_png_renders_the_shown_plots() -> None:
    t = np.linspace(0, 2, 200)
    cols = {"t": t, **{s.key: np.sin(t) for s in SIGNALS}}
    cols["omega0_estimate"][:20] = math.nan
    png = render_png(cols, shown_signals({"gamma_coup"}), title="run r1", span=(0.5, 1.5),
                     y_ranges={"tip": (-1.0, 1.0)}, dpi=50)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    image = imread(io.BytesIO(png), format="png")
    assert image.shape[1] == 400  # 8 in at 50 dpi
    assert image.shape[0] == round((2.2 * 4 + 0.6) * 50)  # four panels: ω0, tip, voltage, Γcoup
