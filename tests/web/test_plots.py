"""Rolling telemetry buffer, decimation, update markers, and NaN-free plot data."""

from __future__ import annotations

import numpy as np
import pytest
import viser

from web.plots import Plots, TelemetryBuffer, omega0_axis_max, with_markers
from web.source import TELEMETRY_COLUMNS

from .test_panel import snapshot

TS = 0.002  # s, Sec. IV-A sample time


def chunk(t0: float, n: int) -> dict[str, np.ndarray]:
    t = t0 + TS * np.arange(n)
    cols = {name: np.sin(t + i) for i, name in enumerate(TELEMETRY_COLUMNS)}
    cols["t"] = t
    cols["omega0_estimate"] = np.where(t < 0.1, np.nan, 15.2)
    return cols


def test_window_decimates_and_keeps_the_newest_sample() -> None:
    buf = TelemetryBuffer()
    assert buf.extend(4999, chunk(0.0, 5000))  # 10 s
    w = buf.window(4.0, max_points=300)
    assert len(w["t"]) <= 301 and w["t"][-1] == buf.columns["t"][-1]
    assert w["t"][0] >= buf.columns["t"][-1] - 4.0 - 1e-12
    strides = np.diff(w["t"][:-1])
    np.testing.assert_allclose(strides, strides[0])  # one stride


def test_decimation_phase_is_stable_as_the_window_scrolls() -> None:
    buf = TelemetryBuffer(retain_s=5.0)
    buf.extend(2999, chunk(0.0, 3000))
    before = set(np.round(buf.window(2.0, max_points=100)["t"][:-1], 9))
    buf.extend(3099, chunk(3000 * TS, 100))  # also drops samples from the front
    after = set(np.round(buf.window(2.0, max_points=100)["t"][:-1], 9))
    overlap = sorted(before & after)
    assert len(overlap) > 50  # the same samples stay on screen: no shimmer


def test_time_going_backwards_starts_a_new_run() -> None:
    buf = TelemetryBuffer()
    buf.extend(99, chunk(1.0, 100))
    buf.extend(109, chunk(0.0, 10))
    assert len(buf) == 10 and buf.columns["t"][0] == 0.0


def test_retention_drops_old_samples() -> None:
    buf = TelemetryBuffer(retain_s=1.0)
    buf.extend(999, chunk(0.0, 1000))
    assert buf.columns["t"][0] >= buf.columns["t"][-1] - 1.0 - 1e-12


def test_markers_are_vertical_spikes_at_the_update() -> None:
    t = np.linspace(0.0, 1.0, 11)
    x, (y,), marker = with_markers(t, (t * 2,), [0.55], top=20.0)
    assert np.all(np.diff(x) >= 0) and len(x) == len(t) + 3
    assert marker.max() == 20.0 and x[np.argmax(marker)] == 0.55
    np.testing.assert_allclose(y, 2 * x)  # other series interpolated onto the new x
    x2, _, m2 = with_markers(t, (t,), [5.0], top=20.0)  # outside the window: nothing added
    assert len(x2) == len(t) and not m2.any()


def test_axis_grows_with_the_values() -> None:
    assert omega0_axis_max(snapshot()) == 25.0
    assert omega0_axis_max(snapshot(omega0_initial=40.0)) == 55.0


@pytest.fixture
def server() -> viser.ViserServer:
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


def test_plot_data_never_holds_nan(server: viser.ViserServer) -> None:
    plots = Plots(server.gui)
    buf = TelemetryBuffer()
    buf.extend(499, chunk(0.0, 500))
    buf.columns["omega0_true"][:] = np.nan  # hardware: no truth
    plots.update(snapshot(omega0_true=None), buf.window(10.0), {"t": np.array([0.0, 1.0]), "theta_t": np.zeros(2)})
    for handle in (plots.omega0, plots.tip, plots.voltage):
        lengths = {len(a) for a in handle.data}
        assert len(lengths) == 1 and all(np.isfinite(a).all() for a in handle.data)
    assert plots.updates_sent == 1
