"""PNG of what a browser's scope shows, drawn server-side with matplotlib (issue 11, "export
what is on screen as PNG").

web/ does not import server/ (server/plots.py draws the CLI's figures): this is a small
renderer of its own over the columns :class:`web.plots.Plots` last drew. It uses matplotlib's
object API (a :class:`~matplotlib.figure.Figure` on an Agg canvas, no pyplot state), so it may
run on a worker thread; it never calls viser.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from web.scope import PLOT_UNITS, Signal
from web.source import FloatArray

_STYLE: dict[str, dict[str, object]] = {  # the dashboard's colours and dashes
    "omega0_estimate": {"color": "#1971c2", "lw": 2.0},
    "omega0_used": {"color": "#e8590c"},
    "omega0_true": {"color": "#2f9e44", "ls": (0, (6, 4))},
    "omega0_initial": {"color": "#868e96", "ls": (0, (2, 3))},
    "theta_t_ref": {"color": "#495057", "ls": (0, (6, 4))},
    "theta_t": {"color": "#1971c2", "lw": 2.0},
    "theta_t_fixed": {"color": "#e03131", "lw": 1.0},
    "theta_m": {"color": "#f08c00", "lw": 1.0},
    "theta_m_ref": {"color": "#f08c00", "lw": 1.0, "ls": (0, (2, 3))},
    "u": {"color": "#7048e8"},
    "gamma_coup": {"color": "#0c8599"},
}


def render_png(
    columns: Mapping[str, FloatArray], signals: Sequence[Signal], *, title: str,
    span: tuple[float, float] | None, y_ranges: Mapping[str, tuple[float, float] | None],
    dpi: int = 100,
) -> bytes:
    """One panel per plot that has a shown signal, x limited to ``span`` (s; the data's extent
    when None), y fixed where ``y_ranges`` says so. NaN is a gap (matplotlib leaves it undrawn)."""
    t = np.asarray(columns["t"])
    plots = [p for p in PLOT_UNITS if any(s.plot == p for s in signals)]
    fig = Figure(figsize=(8.0, 2.2 * len(plots) + 0.6), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(plots), 1, sharex=True, squeeze=False)[:, 0]
    for ax, plot in zip(axes, plots, strict=True):
        name, unit = PLOT_UNITS[plot]
        for s in signals:
            if s.plot == plot and s.key in columns:
                ax.plot(t, np.asarray(columns[s.key]), label=s.label, **_STYLE.get(s.key, {}))
        ax.set_ylabel(f"{name} ({unit})")
        if y_ranges.get(plot) is not None:
            ax.set_ylim(*y_ranges[plot])  # type: ignore[misc]
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
    if span is not None:
        axes[-1].set_xlim(*span)
    elif len(t) >= 2:
        axes[-1].set_xlim(float(t[0]), float(t[-1]))
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(title, fontsize="medium")
    out = io.BytesIO()
    fig.savefig(out, format="png")
    return out.getvalue()
