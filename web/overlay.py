"""A second run drawn on the same plots: extra series, dashed, named after the run in the legend.

:class:`PlotLayers` sits between :class:`web.plots.Plots` and viser (``Plots.layers``): every
data tuple a plot gets passes through :meth:`PlotLayers.assign`, which appends the overlaid
record's signals, interpolated onto the plot's own x (uPlot's aligned mode shares one x), with
gaps (``null``) where the record has no value or does not reach. Both runs are on their own run
time (t = 0 at each start), so "adaptive vs fixed" or "before/after a payload change" line up
move by move. Pure numpy but for the two handle assignments; the frame thread calls it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import viser
import viser.uplot as uplot

from web.plots import assign_plot_data, with_gaps
from web.records import RecordedRun, record_name
from web.source import FloatArray

#: Every overlay series' label starts with this, so the base series are the others.
OVERLAY_TAG = "B: "
_DASH = (7.0, 4.0)
#: plot name -> (column, legend word, colour) of the overlaid record's signals on it
OVERLAY_SERIES: dict[str, tuple[tuple[str, str, str], ...]] = {
    "omega0": (("omega0_estimate", "ω0 estimate", "#0ca678"), ("omega0_used", "ω0 used", "#f59f00")),
    "tip": (("theta_t", "θt tip", "#ae3ec9"), ("theta_t_ref", "θt* ref", "#74b816")),
    "voltage": (("u", "u", "#f76707"),),
}


def resample(x: FloatArray, t: FloatArray, y: FloatArray) -> FloatArray:
    """``y(t)`` at ``x`` by linear interpolation; NaN outside ``t``'s span and next to a NaN."""
    if len(t) == 0:
        return np.full(len(x), np.nan)
    finite = np.isfinite(y)
    values = np.interp(x, t, np.where(finite, y, 0.0))
    ok = np.interp(x, t, finite.astype(np.float64)) > 1.0 - 1e-12
    inside = (x >= t[0]) & (x <= t[-1])
    return np.where(ok & inside, values, np.nan)


class Overlay:
    """The record ``run`` as extra series: its signals of :data:`OVERLAY_SERIES` per plot."""

    def __init__(self, run: RecordedRun) -> None:
        self.run = run
        self.name = record_name(run.summary)

    @property
    def run_id(self) -> str:
        return self.run.summary["run_id"]

    def series(self, plot: str) -> tuple[uplot.Series, ...]:
        return tuple({"label": f"{OVERLAY_TAG}{word} · {self.name}", "stroke": colour, "width": 1.5, "dash": _DASH}
                     for _column, word, colour in OVERLAY_SERIES.get(plot, ()))

    def values(self, plot: str, x: FloatArray) -> list[FloatArray]:
        """The record's signals of ``plot`` at the plot's x (s)."""
        t = self.run.columns["t"]
        return [resample(x, t, self.run.columns[column]) for column, _w, _c in OVERLAY_SERIES.get(plot, ())]


def base_series(series: Sequence[Any]) -> tuple[Any, ...]:
    """The plot's own series (those not added by an overlay)."""
    return tuple(s for s in series if not str(s.get("label", "")).startswith(OVERLAY_TAG))


class PlotLayers:
    """What one browser's plots draw over their own data: ``overlay`` (None: nothing)."""

    def __init__(self) -> None:
        self.overlay: Overlay | None = None

    def assign(self, plot: str, handle: viser.GuiUplotHandle, data: tuple[Any, ...]) -> None:
        """Send ``data`` (the plot's own series) plus the overlay's series to ``handle``.

        When the number of series changes, the longer of (series, data) goes second: uPlot
        ignores data arrays past its series, but a series without data breaks its draw."""
        base = base_series(handle.series)
        overlay = self.overlay
        series = base + (overlay.series(plot) if overlay is not None else ())
        if overlay is not None:
            x = np.asarray(data[0], dtype=np.float64)
            data = (*data, *(with_gaps(v) for v in overlay.values(plot, x)))
        current = tuple(handle.series)
        if series == current:
            assign_plot_data(handle, data)
        elif len(series) > len(current):
            assign_plot_data(handle, data)
            handle.series = series
        else:
            handle.series = series
            assign_plot_data(handle, data)
