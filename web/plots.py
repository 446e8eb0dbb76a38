"""Rolling telemetry and the three uPlot panels (paper Figs 4, 5/6 and 7).

:class:`TelemetryBuffer` is pure numpy: it keeps the whole run (web/history.py) and cuts a
min/max-per-pixel window for display, live or scrolled back. :class:`Plots` owns the viser uPlot handles and assigns
their whole ``.data`` tuple once per frame.

A missing value is a gap, never a number: a NaN (no estimate yet, no true omega0 on
hardware, no comparison run) goes to uPlot as ``null`` (:func:`with_gaps`), which uPlot leaves
undrawn. The controller-update instants are vertical spikes of a marker series inserted at
repeated x values, ``null`` everywhere else; a run that does not adapt has no update to mark.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import viser
import viser.uplot as uplot

from web.history import MAX_BINS, RAW_SAMPLES, RunHistory, decimate
from web.scope import OPTIONAL_PLOTS, PLOT_UNITS, SIGNAL_BY_KEY, shown_signals
from web.source import TELEMETRY_COLUMNS, FloatArray, Snapshot

VOLTAGE_LIMIT_V = 10.0  # Sec. IV-A: the amplifier accepts [-10, 10] V
DEFAULT_WINDOW_S = 10.0
MAX_WINDOW_S = 120.0  # the widest plot window; older parts of the run are scrolled back to
PLOT_WIDTH_PX = 480  # pixel columns of a plot in the 560 px panel (web/display.py): 2 points each at most
PLOT_HEIGHT_PX = 210  # three plots and the readout fit a 900 px tall window


class TelemetryBuffer:
    """The current run's samples, the whole run in bounded memory (web/history.py): the
    newest at full resolution, older ones as min/max bins."""

    def __init__(self, *, raw_samples: int = RAW_SAMPLES, max_bins: int = MAX_BINS) -> None:
        self.last_seq = -1
        self.run_id: str | None = None
        self.history = RunHistory(len(TELEMETRY_COLUMNS), raw_samples=raw_samples, max_bins=max_bins)

    def __len__(self) -> int:
        """Samples of the run received so far (also those now folded into bins)."""
        return self.history.total

    @property
    def columns(self) -> dict[str, FloatArray]:
        """The full-resolution part, by column (views: writing into them changes the buffer)."""
        recent = self.history.recent
        return {name: recent[:, i] for i, name in enumerate(TELEMETRY_COLUMNS)}

    @property
    def t_start(self) -> float:
        """Run time of the oldest sample kept (NaN when empty)."""
        return self.history.t_start

    @property
    def t_end(self) -> float:
        """Run time of the newest sample (NaN when empty)."""
        return self.history.t_end

    def clear(self, run_id: str | None) -> None:
        """Forget everything (a new run); the next fetch asks for all retained samples."""
        self.run_id = run_id
        self.last_seq = -1
        self.history.clear()

    def extend(self, last_seq: int, chunk: Mapping[str, FloatArray]) -> bool:
        """Append a telemetry chunk; returns True if it held new samples."""
        self.last_seq = max(self.last_seq, last_seq)
        n_new = len(chunk.get("t", ()))
        if n_new == 0:
            return False
        t_new = np.asarray(chunk["t"], dtype=np.float64)
        if len(self) and t_new[0] < self.history.t_end:
            # Run time went backwards: the samples belong to a new run.
            self.clear(self.run_id)
            self.last_seq = last_seq
        rows = np.empty((n_new, len(TELEMETRY_COLUMNS)))
        for i, name in enumerate(TELEMETRY_COLUMNS):
            rows[:, i] = np.asarray(chunk.get(name, np.full(n_new, np.nan)), dtype=np.float64)
        self.history.append(rows)
        return True

    def window(self, window_s: float, *, end_s: float | None = None,
               width_px: int = PLOT_WIDTH_PX) -> dict[str, FloatArray]:
        """``window_s`` s ending at run time ``end_s`` (None: the newest sample), min/max
        decimated to ``width_px`` pixel columns (web/history.py :func:`decimate`): every
        column's envelope is the raw one, a spike of one sample stays, a gap stays a gap."""
        if len(self) == 0:
            return {name: np.zeros(0) for name in TELEMETRY_COLUMNS}
        t1 = self.history.t_end if end_s is None else end_s
        t_first, t_last, lo, hi = self.history.items(t1 - window_s, t1)
        x, values = decimate(t_first, t_last, lo, hi, column_s=window_s / max(1, width_px))
        out = {"t": x}
        out.update({name: values[:, i] for i, name in enumerate(TELEMETRY_COLUMNS[1:])})
        return out


#: The tip plot's automatic y range spans at least this (rad) and snaps to this grid (rad).
#: uPlot's default tick labels keep at most 3 decimals (Intl.NumberFormat), so ticks closer than
#: 1 mrad all read the same ("1", "1", "1" around a settled 1 rad step): with >= 0.1 rad on
#: the axis uPlot picks ticks >= 0.02 rad apart, which 3 decimals tell apart.
TIP_MIN_SPAN_RAD = 0.1
TIP_GRID_RAD = 0.05


def tip_axis_range(columns: Sequence[FloatArray]) -> tuple[float, float]:
    """The tip plot's y range (rad) for the drawn ``columns``: their finite extent padded by 5 %,
    at least :data:`TIP_MIN_SPAN_RAD` wide, its ends on the :data:`TIP_GRID_RAD` grid (so the
    range moves in steps, not at every push)."""
    finite = [c[np.isfinite(c)] for c in columns]
    values = np.concatenate(finite) if finite else np.zeros(0)
    lo, hi = (float(values.min()), float(values.max())) if len(values) else (0.0, 0.0)
    pad = 0.05 * (hi - lo)
    lo, hi = lo - pad, hi + pad
    if hi - lo < TIP_MIN_SPAN_RAD:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - TIP_MIN_SPAN_RAD / 2, mid + TIP_MIN_SPAN_RAD / 2
    # 1e-9: a value on the grid stays there (floating-point division)
    return (TIP_GRID_RAD * math.floor(lo / TIP_GRID_RAD + 1e-9), TIP_GRID_RAD * math.ceil(hi / TIP_GRID_RAD - 1e-9))


def omega0_axis_max(snapshot: Snapshot) -> float:
    """Top of the omega0 axis (rad/s): 25 or 1.3x the largest known value, in steps of 5."""
    known = [snapshot["omega0_initial"], snapshot["omega0_used"]]
    known += [v for v in (snapshot["omega0_true"], snapshot["omega0_estimate"]) if v is not None]
    top = 1.3 * max([v for v in known if math.isfinite(v)] + [1.0])
    return max(25.0, 5.0 * math.ceil(top / 5.0))


def with_markers(
    t: FloatArray, series: Sequence[FloatArray], instants: Sequence[float], *, top: float
) -> tuple[FloatArray, list[FloatArray], FloatArray]:
    """Insert a vertical spike (0 -> ``top``, then a break) at each instant inside ``t``'s span.

    Returns the new x, the other series linearly interpolated onto it (NaN next to a NaN),
    and the marker series: NaN (a gap) everywhere but the spikes."""
    inside = sorted(x for x in instants if len(t) and t[0] <= x <= t[-1])
    if not inside:
        return t, list(series), np.full(len(t), np.nan)
    extra = np.repeat(np.asarray(inside, dtype=np.float64), 3)
    x = np.concatenate((t, extra))
    marker = np.concatenate((np.full(len(t), np.nan), np.tile([0.0, top, np.nan], len(inside))))
    order = np.argsort(x, kind="stable")
    x = x[order]
    interpolated = [_interp_with_gaps(x, t, s) for s in series]
    return x, interpolated, marker[order]


def _interp_with_gaps(x: FloatArray, t: FloatArray, y: FloatArray) -> FloatArray:
    """``np.interp`` that keeps NaN (a gap) where either neighbour is NaN."""
    finite = np.isfinite(y).astype(np.float64)
    values = np.interp(x, t, np.where(np.isfinite(y), y, 0.0))
    return np.where(np.interp(x, t, finite) > 1.0 - 1e-12, values, np.nan)


def assign_plot_data(handle: viser.GuiUplotHandle, data: tuple[Any, ...]) -> None:
    """``handle.data = data``, keeping ``None`` as ``null`` on the wire.

    viser's ``data`` setter casts every series to a float64 array, which turns ``None`` into
    NaN, and uPlot draws a line across a NaN (and its auto-range breaks on one) where it leaves
    ``null`` as a gap. So the props and the update message are set here directly (viser 1.1;
    web/gate.py refuses other versions).
    """
    setattr(handle._impl.props, "data", data)  # noqa: B010  (the props protocol does not name it)
    handle._queue_update("data", data)


def with_gaps(values: FloatArray) -> npt.NDArray[np.float32] | list[float | None]:
    """``values`` for uPlot, as few bytes as it takes: a float32 array when all finite and
    varying (sent raw: float32 resolves 0.25 ms at t = 1 h, far below a pixel), else a list
    with ``None`` (a gap) for each NaN/inf up to the last finite value, which viser's zstd packs
    to a few bytes when it is mostly gaps or repeats (a limit line, omega0 held between updates).
    (A NaN in a typed array is not a gap for uPlot: it bridges over it.)"""
    finite = np.isfinite(values)
    if finite.all() and (len(values) < 16 or np.count_nonzero(np.diff(values)) > len(values) // 16):
        return values.astype(np.float32)
    # trailing gaps are left off: uPlot reads past the end of a series as undefined, a gap like
    # null, and viser walks a list element by element once per browser (a hidden or absent
    # series was 960 Nones per push per viewer: a third of the server's time with 30 viewers)
    end = int(np.flatnonzero(finite)[-1]) + 1 if finite.any() else 0
    return [float(v) if ok else None for v, ok in zip(values[:end].tolist(), finite[:end].tolist(), strict=True)]


def _series(label: str, stroke: str, *, width: float = 1.5, dash: tuple[float, ...] = ()) -> uplot.Series:
    out: uplot.Series = {"label": label, "stroke": stroke, "width": width}
    if dash:
        out["dash"] = dash
    return out


_X: uplot.Series = {"label": "t (s)"}
_OPTIONAL_STROKE = {"gamma": "#0c8599", "residual": "#9c36b5", "est_num": "#2b8a3e", "est_den": "#5f3dc4"}
_AXES: tuple[uplot.Axis, ...] = ({"label": "t (s)"}, {"size": 52})
#: the residual monitor's firing threshold on the residual-ratio plot: |ratio| beyond it (for the
#: dwell, at the significance) starts a re-identification (flexarm_core.identify.monitor_kernel.judge)
_THRESHOLD_SERIES = (_series("+threshold", "#9c36b5", width=1, dash=(3, 3)),
                     _series("−threshold", "#9c36b5", width=1, dash=(3, 3)))


class Plots:
    """Three uPlot panels (one more each for Γcoup, the residual ratio and the estimator's
    numerator and denominator, when picked: :data:`web.scope.OPTIONAL_PLOTS`) plus a live
    readout, in the current GUI container.

    The panels share uPlot's cursor sync under ``sync_key`` (each browser its own): one cursor
    across them, so every legend reads its values at the same time (the cursor readout), and
    a drag-zoom in one zooms all. ``picked`` optional signals (:data:`web.scope.PICKABLE`) and
    fixed ``y_ranges`` are this browser's scope settings; :attr:`columns` is what was last
    drawn (the samples on screen, for the exports).
    """

    def __init__(self, gui: viser.GuiApi, *, sync_key: str = "flexarm-plots") -> None:
        self.readout = gui.add_html("")
        def zeros(n: int) -> tuple[FloatArray, ...]:
            return tuple(np.zeros(2) for _ in range(n))

        self._omega_top = 25.0
        self._tip_range = tip_axis_range(())
        self.picked: frozenset[str] = frozenset()
        self.y_ranges: dict[str, tuple[float, float] | None] = dict.fromkeys(PLOT_UNITS)
        self.columns: dict[str, FloatArray] = {}
        self.shown: Snapshot | None = None  # the snapshot the drawn data came with
        self._last: tuple[Snapshot, Mapping[str, FloatArray], Mapping[str, FloatArray] | None] | None = None
        cursor: uplot.Cursor = {"sync": {"key": sync_key, "scales": ("x", None)}}
        self.omega0 = gui.add_uplot(
            zeros(6),
            (_X, _series("estimate", "#1971c2", width=2), _series("used", "#e8590c"),
             _series("true", "#2f9e44", dash=(6, 4)), _series("initial", "#868e96", dash=(2, 3)),
             _series("update", "#c2255c", width=1, dash=(4, 4))),
            title="ω0 (rad/s): estimate vs true (Fig. 4)",
            scales=self._scales("omega0"), axes=_AXES, height=PLOT_HEIGHT_PX, cursor=cursor,
        )
        self.tip = gui.add_uplot(
            zeros(6), self._tip_series(), title="tip vs reference (rad) (Figs 5, 6)",
            scales=self._scales("tip"), axes=_AXES, height=PLOT_HEIGHT_PX, cursor=cursor,
        )
        self.voltage = gui.add_uplot(
            zeros(4),
            (_X, _series("u", "#7048e8", width=1.5), _series("+10 V", "#e03131", dash=(3, 3)),
             _series("−10 V", "#e03131", dash=(3, 3))),
            title="motor voltage (V) (Fig. 7)",
            scales=self._scales("voltage"), axes=_AXES, height=PLOT_HEIGHT_PX, cursor=cursor,
        )
        #: plot key -> its handle, for the plots of one optional signal (hidden until it is picked)
        self.optional: dict[str, viser.GuiUplotHandle] = {}
        for plot, key in OPTIONAL_PLOTS.items():
            name, unit = PLOT_UNITS[plot]
            series = (_X, _series(SIGNAL_BY_KEY[key].label, _OPTIONAL_STROKE[plot], width=1.5),
                      *(_THRESHOLD_SERIES if plot == "residual" else ()))
            self.optional[plot] = gui.add_uplot(
                zeros(len(series)), series,
                title=f"{name} ({unit})", scales=self._scales(plot), axes=_AXES, height=PLOT_HEIGHT_PX,
                cursor=cursor, visible=False,
            )
        self.gamma = self.optional["gamma"]
        # no run yet: an empty window of the default width, 0..10 s (on zeros uPlot spans 0..100 s)
        for handle in (self.omega0, self.tip, self.voltage, *self.optional.values()):
            assign_plot_data(handle, (np.array([0.0, DEFAULT_WINDOW_S], dtype=np.float32),
                                      *([None, None] for _ in handle.series[1:])))
        self.updates_sent = 0
        #: web/overlay.py's PlotLayers: a recorded run drawn over this browser's plots (None: none)
        self.layers: Any = None

    def _assign(self, plot: str, handle: viser.GuiUplotHandle, data: tuple[Any, ...]) -> None:
        if self.layers is not None:
            self.layers.assign(plot, handle, data)
        else:
            assign_plot_data(handle, data)

    def _scales(self, plot: str) -> dict[str, uplot.Scale]:
        """``plot``'s scales: the x axis is uPlot's (zoomable); y is the fixed range if one is
        set, else ω0 0..top, the voltage ±12 V, the tip :func:`tip_axis_range`, the others uPlot's auto range."""
        fixed = self.y_ranges[plot]
        auto = {"omega0": (0.0, self._omega_top), "voltage": (-12.0, 12.0), "tip": self._tip_range}.get(plot)
        y = fixed if fixed is not None else auto
        if y is None:
            return {"x": {"time": False}}
        return {"x": {"time": False}, "y": {"range": y}}

    def _tip_series(self) -> tuple[uplot.Series, ...]:
        theta_m = _series("θm motor", "#f08c00", width=1)
        theta_m_ref = _series("θm* ref", "#f08c00", width=1, dash=(2, 3))
        theta_m["show"], theta_m_ref["show"] = "theta_m" in self.picked, "theta_m_ref" in self.picked
        return (_X, _series("θt* ref", "#495057", dash=(6, 4)), _series("θt tip", "#1971c2", width=2),
                _series("θt fixed ω0", "#e03131", width=1), theta_m, theta_m_ref)

    # -- scope settings (dashboard thread) ----------------------------------------------
    def set_picked(self, picked: frozenset[str]) -> None:
        """Show the ``picked`` optional signals (keys of :data:`web.scope.PICKABLE`) and redraw."""
        shown_signals(picked)  # ValueError for a key that is not pickable
        if picked == self.picked:
            return
        self.picked = picked
        self.tip.series = self._tip_series()
        for plot, key in OPTIONAL_PLOTS.items():
            if self.optional[plot].visible != (key in picked):
                self.optional[plot].visible = key in picked
        self.redraw()

    def set_y_ranges(self, ranges: Mapping[str, tuple[float, float] | None]) -> None:
        """Fixed (min, max) or auto (None) y range per plot key (already checked)."""
        handles = {"omega0": self.omega0, "tip": self.tip, "voltage": self.voltage, **self.optional}
        for plot, rng in ranges.items():
            if self.y_ranges[plot] != rng:
                self.y_ranges[plot] = rng
                handles[plot].scales = self._scales(plot)

    def redraw(self) -> None:
        """Draw the last data again (a setting changed; also while the scope is paused)."""
        if self._last is not None:
            self._draw(*self._last)

    def update(
        self, snapshot: Snapshot, data: Mapping[str, FloatArray], comparison: Mapping[str, FloatArray] | None
    ) -> None:
        """Assign the windowed ``data`` (from :meth:`TelemetryBuffer.window`) to all plots."""
        if len(data["t"]) < 2:
            return
        self._last = (snapshot, data, comparison)
        self._draw(snapshot, data, comparison)

    def _draw(
        self, snapshot: Snapshot, data: Mapping[str, FloatArray], comparison: Mapping[str, FloatArray] | None
    ) -> None:
        t = data["t"]
        top = omega0_axis_max(snapshot)
        if top != self._omega_top:
            self._omega_top = top
            if self.y_ranges["omega0"] is None:
                self.omega0.scales = self._scales("omega0")
        nan = np.full(len(t), np.nan)
        run = snapshot["run"]
        omega0_initial = run["omega0_initial"] if run is not None else snapshot["omega0_initial"]
        initial = np.full(len(t), omega0_initial)
        # no comparison run: nothing drawn (not a copy of another curve)
        fixed = np.interp(t, comparison["t"], comparison["theta_t"], left=np.nan, right=np.nan) if comparison else nan
        columns = {"t": t, "omega0_estimate": data["omega0_estimate"],
                   "omega0_used": data.get("omega0_used", initial), "omega0_true": data.get("omega0_true", nan),
                   "omega0_initial": initial, "theta_t_ref": data["theta_t_ref"], "theta_t": data["theta_t"],
                   "theta_t_fixed": fixed, "theta_m": data.get("theta_m", nan),
                   "theta_m_ref": data.get("theta_m_ref", nan), "u": data["u"],
                   **{key: data.get(key, nan) for key in OPTIONAL_PLOTS.values()}}
        self.columns, self.shown = columns, snapshot
        estimate, used, true = (np.clip(columns[k], 0.0, top)
                                for k in ("omega0_estimate", "omega0_used", "omega0_true"))
        adapts = run is not None and run["adapt"]  # a fixed-omega0 run never updates its controller
        instants = [i["t_update"] for i in snapshot["identifications"]
                    if i["t_update"] is not None and adapts]
        x, (est_i, used_i, true_i, init_i), marker = with_markers(
            t, (estimate, used, true, initial), instants, top=top
        )
        limit = np.full(len(t), VOLTAGE_LIMIT_V)
        omega_data: tuple[Any, ...] = (x.astype(np.float32), with_gaps(est_i), with_gaps(used_i), with_gaps(true_i),
                                       with_gaps(init_i), with_gaps(marker))
        self._assign("omega0", self.omega0, omega_data)
        x_t = t.astype(np.float32)
        # an optional signal not picked goes as gaps (a few bytes once zstd-packed), not as samples
        tip_columns = [columns[k] if k not in ("theta_m", "theta_m_ref") or k in self.picked else nan
                       for k in ("theta_t_ref", "theta_t", "theta_t_fixed", "theta_m", "theta_m_ref")]
        tip_range = tip_axis_range(tip_columns)
        if tip_range != self._tip_range:
            self._tip_range = tip_range
            if self.y_ranges["tip"] is None:
                self.tip.scales = self._scales("tip")
        tip_data: tuple[Any, ...] = (x_t, *(with_gaps(c) for c in tip_columns))
        self._assign("tip", self.tip, tip_data)
        self._assign("voltage", self.voltage, (x_t, with_gaps(data["u"]), with_gaps(limit), with_gaps(-limit)))
        threshold = run.get("residual_threshold") if run is not None else None
        # the shown run's threshold; none drawn for a run whose monitor did not judge
        bound = np.full(len(t), np.nan if threshold is None else threshold)
        for plot, key in OPTIONAL_PLOTS.items():  # a hidden plot gets nothing
            if key in self.picked:
                lines = (with_gaps(bound), with_gaps(-bound)) if plot == "residual" else ()
                self._assign(plot, self.optional[plot], (x_t, with_gaps(columns[key]), *lines))
        self.updates_sent += 1

    def update_readout(self, snapshot: Snapshot) -> None:
        """Current values under the plots' titles (only re-sent when the text changes)."""
        content = readout_html(snapshot)
        if self.readout.content != content:
            self.readout.content = content


def _num(value: float | None, fmt: str) -> str:
    return "—" if value is None or not math.isfinite(value) else format(value, fmt)


def readout_html(snapshot: Snapshot) -> str:
    """Live values: omega0 (estimate, used, true), tip, reference and voltage."""
    return (
        '<div style="font-size:0.85em;font-family:monospace" data-testid="readout">'
        f"ω0 est <b data-testid=\"omega0-estimate\">{_num(snapshot['omega0_estimate'], '.2f')}</b>"
        f" · used {_num(snapshot['omega0_used'], '.2f')}"
        f" · true {_num(snapshot['omega0_true'], '.2f')} rad/s<br>"
        f"θt {snapshot['theta_t']:+.3f} · θt* {snapshot['theta_t_ref']:+.3f} · "
        f"θm {snapshot['theta_m']:+.3f} rad · u {snapshot['u']:+.2f} V"
        "</div>"
    )
