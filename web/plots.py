"""Rolling telemetry and the three uPlot panels (paper Figs 4, 5/6 and 7).

:class:`TelemetryBuffer` is pure numpy: it accumulates the source's samples and cuts a
decimated window for display. :class:`Plots` owns the viser uPlot handles and assigns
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
import viser
import viser.uplot as uplot

from web.source import TELEMETRY_COLUMNS, FloatArray, Snapshot

VOLTAGE_LIMIT_V = 10.0  # Sec. IV-A: the amplifier accepts [-10, 10] V
DEFAULT_WINDOW_S = 10.0
MAX_RETAINED_S = 120.0
MAX_PLOT_POINTS = 400  # per series: 25 ms resolution over the default 10 s window
PLOT_HEIGHT_PX = 210  # three plots and the readout fit a 900 px tall window


class TelemetryBuffer:
    """The current run's samples, oldest first, at most ``retain_s`` s of run time."""

    def __init__(self, *, retain_s: float = MAX_RETAINED_S) -> None:
        self.retain_s = retain_s
        self.last_seq = -1
        self.run_id: str | None = None
        self._dropped = 0  # samples dropped from the front: keeps decimation phase stable
        self.columns: dict[str, FloatArray] = {name: np.zeros(0) for name in TELEMETRY_COLUMNS}

    def __len__(self) -> int:
        return len(self.columns["t"])

    def clear(self, run_id: str | None) -> None:
        """Forget everything (a new run); the next fetch asks for all retained samples."""
        self.run_id = run_id
        self.last_seq = -1
        self._dropped = 0
        self.columns = {name: np.zeros(0) for name in TELEMETRY_COLUMNS}

    def extend(self, last_seq: int, chunk: Mapping[str, FloatArray]) -> bool:
        """Append a telemetry chunk; returns True if it held new samples."""
        self.last_seq = max(self.last_seq, last_seq)
        n_new = len(chunk.get("t", ()))
        if n_new == 0:
            return False
        t_new = np.asarray(chunk["t"], dtype=np.float64)
        if len(self) and t_new[0] < self.columns["t"][-1]:
            # Run time went backwards: the samples belong to a new run.
            self.clear(self.run_id)
            self.last_seq = last_seq
        for name in TELEMETRY_COLUMNS:
            values = np.asarray(chunk.get(name, np.full(n_new, np.nan)), dtype=np.float64)
            self.columns[name] = np.concatenate((self.columns[name], values))
        t = self.columns["t"]
        keep_from = int(np.searchsorted(t, t[-1] - self.retain_s, side="left"))
        if keep_from > 0:
            self._dropped += keep_from
            self.columns = {k: v[keep_from:] for k, v in self.columns.items()}
        return True

    def window(self, window_s: float, *, max_points: int = MAX_PLOT_POINTS) -> dict[str, FloatArray]:
        """The last ``window_s`` s, decimated by a stride to at most about ``max_points``
        samples. The stride keeps absolute sample indices (so the plot does not shimmer as
        the window scrolls) and the newest sample is always included."""
        t = self.columns["t"]
        if len(t) == 0:
            return {name: np.zeros(0) for name in TELEMETRY_COLUMNS}
        start = int(np.searchsorted(t, t[-1] - window_s, side="left"))
        n = len(t) - start
        stride = max(1, math.ceil(n / max_points))
        first = start + (-(self._dropped + start)) % stride
        idx = np.arange(first, len(t), stride)
        if len(idx) == 0 or idx[-1] != len(t) - 1:
            idx = np.append(idx, len(t) - 1)
        return {name: col[idx] for name, col in self.columns.items()}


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


def with_gaps(values: FloatArray) -> FloatArray | list[float | None]:
    """``values`` for uPlot: as is when all finite, else a list with ``None`` (a gap) for
    each NaN/inf. (A NaN in a typed array is not a gap for uPlot: it bridges over it.)"""
    finite = np.isfinite(values)
    if finite.all():
        return values
    return [float(v) if ok else None for v, ok in zip(values.tolist(), finite.tolist(), strict=True)]


def _series(label: str, stroke: str, *, width: float = 1.5, dash: tuple[float, ...] = ()) -> uplot.Series:
    out: uplot.Series = {"label": label, "stroke": stroke, "width": width}
    if dash:
        out["dash"] = dash
    return out


_X: uplot.Series = {"label": "t (s)"}
_AXES: tuple[uplot.Axis, ...] = ({"label": "t (s)"}, {"size": 52})


class Plots:
    """Three uPlot panels plus a live readout, in the current GUI container."""

    def __init__(self, gui: viser.GuiApi) -> None:
        self.readout = gui.add_html("")
        def zeros(n: int) -> tuple[FloatArray, ...]:
            return tuple(np.zeros(2) for _ in range(n))

        self._omega_top = 25.0
        self.omega0 = gui.add_uplot(
            zeros(6),
            (_X, _series("estimate", "#1971c2", width=2), _series("used", "#e8590c"),
             _series("true", "#2f9e44", dash=(6, 4)), _series("initial", "#868e96", dash=(2, 3)),
             _series("update", "#c2255c", width=1, dash=(4, 4))),
            title="ω0 (rad/s): estimate vs true (Fig. 4)",
            scales={"x": {"time": False}, "y": {"range": (0.0, self._omega_top)}},
            axes=_AXES, height=PLOT_HEIGHT_PX,
        )
        self.tip = gui.add_uplot(
            zeros(4),
            (_X, _series("θt* ref", "#495057", dash=(6, 4)), _series("θt tip", "#1971c2", width=2),
             _series("θt fixed ω0", "#e03131", width=1)),
            title="tip vs reference (rad) (Figs 5, 6)",
            scales={"x": {"time": False}}, axes=_AXES, height=PLOT_HEIGHT_PX,
        )
        self.voltage = gui.add_uplot(
            zeros(4),
            (_X, _series("u", "#7048e8", width=1.5), _series("+10 V", "#e03131", dash=(3, 3)),
             _series("−10 V", "#e03131", dash=(3, 3))),
            title="motor voltage (V) (Fig. 7)",
            scales={"x": {"time": False}, "y": {"range": (-12.0, 12.0)}}, axes=_AXES, height=PLOT_HEIGHT_PX,
        )
        self.updates_sent = 0
        #: web/overlay.py's PlotLayers: a recorded run drawn over this browser's plots (None: none)
        self.layers: Any = None

    def _assign(self, plot: str, handle: viser.GuiUplotHandle, data: tuple[Any, ...]) -> None:
        if self.layers is not None:
            self.layers.assign(plot, handle, data)
        else:
            assign_plot_data(handle, data)

    def update(
        self, snapshot: Snapshot, data: Mapping[str, FloatArray], comparison: Mapping[str, FloatArray] | None
    ) -> None:
        """Assign the windowed ``data`` (from :meth:`TelemetryBuffer.window`) to all plots."""
        t = data["t"]
        if len(t) < 2:
            return
        top = omega0_axis_max(snapshot)
        if top != self._omega_top:
            self._omega_top = top
            self.omega0.scales = {"x": {"time": False}, "y": {"range": (0.0, top)}}
        nan = np.full(len(t), np.nan)
        estimate = np.clip(data["omega0_estimate"], 0.0, top)
        true = np.clip(data.get("omega0_true", nan), 0.0, top)
        run = snapshot["run"]
        omega0_initial = run["omega0_initial"] if run is not None else snapshot["omega0_initial"]
        initial = np.full(len(t), omega0_initial)
        used = np.clip(data.get("omega0_used", initial), 0.0, top)
        adapts = run is not None and run["adapt"]  # a fixed-omega0 run never updates its controller
        instants = [i["t_update"] for i in snapshot["identifications"]
                    if i["t_update"] is not None and adapts]
        x, (est_i, used_i, true_i, init_i), marker = with_markers(
            t, (estimate, used, true, initial), instants, top=top
        )
        # no comparison run: nothing drawn (not a copy of another curve)
        fixed = np.interp(t, comparison["t"], comparison["theta_t"], left=np.nan, right=np.nan) if comparison else nan
        limit = np.full(len(t), VOLTAGE_LIMIT_V)
        omega_data: tuple[Any, ...] = (x, with_gaps(est_i), with_gaps(used_i), with_gaps(true_i),
                                       with_gaps(init_i), with_gaps(marker))
        self._assign("omega0", self.omega0, omega_data)
        tip_data: tuple[Any, ...] = (t, with_gaps(data["theta_t_ref"]), with_gaps(data["theta_t"]), with_gaps(fixed))
        self._assign("tip", self.tip, tip_data)
        self._assign("voltage", self.voltage, (t, data["u"], limit, -limit))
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
