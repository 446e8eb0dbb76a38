"""The scope tools' pure logic: which signals each plot can show, y-range input, the shown
time span, and the CSV of what is on screen (issue 11, "Scope tools").

Nothing here touches viser: :mod:`web.scope_panel` owns the widgets, :class:`web.plots.Plots`
the uPlot handles. The columns handed around are the ones :class:`~web.plots.Plots` last
drew (``Plots.columns``: ``t`` plus one array per :data:`SIGNALS` key, the samples sent to
the browser), so an export is the data on screen, not a re-read of the source.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from web.source import FloatArray

#: The plots, in page order: key -> (title stem, unit of the y axis).
PLOT_UNITS: dict[str, tuple[str, str]] = {
    "omega0": ("ω0", "rad/s"),
    "tip": ("tip angle", "rad"),
    "voltage": ("motor voltage", "V"),
    "gamma": ("coupling torque Γcoup", "N m"),
    "residual": ("residual ratio w_fit²/ω0² − 1", "1"),
    "est_num": ("estimator numerator (c/n) F n_e", "N m s²"),
    "est_den": ("estimator denominator F d_e", "N m s⁴"),
}


@dataclass(frozen=True)
class Signal:
    """One drawn signal: ``key`` (a :data:`~web.source.TELEMETRY_COLUMNS` name, or a derived
    one), its legend ``label``, ``unit``, the ``plot`` it belongs to, and ``optional``: shown
    only when picked in the signal picker."""

    key: str
    label: str
    unit: str
    plot: str
    optional: bool = False

    @property
    def csv_name(self) -> str:
        """The CSV header cell: ``key [unit]``."""
        return f"{self.key} [{self.unit}]"


SIGNALS: tuple[Signal, ...] = (
    Signal("omega0_estimate", "estimate", "rad/s", "omega0"),
    Signal("omega0_used", "used", "rad/s", "omega0"),
    Signal("omega0_true", "true", "rad/s", "omega0"),
    Signal("omega0_initial", "initial", "rad/s", "omega0"),
    Signal("theta_t_ref", "θt* ref", "rad", "tip"),
    Signal("theta_t", "θt tip", "rad", "tip"),
    Signal("theta_t_fixed", "θt fixed ω0", "rad", "tip"),  # the Fig. 6 comparison run
    Signal("theta_m", "θm motor", "rad", "tip", optional=True),
    Signal("theta_m_ref", "θm* ref", "rad", "tip", optional=True),
    Signal("u", "u", "V", "voltage"),
    Signal("gamma_coup", "Γcoup", "N m", "gamma", optional=True),
    # The method's diagnostics, each in its own plot (their units differ by 10^2 and more); NaN is a
    # gap: the monitor did not judge, the estimator is idle, or the method (svf-ls) forms no quotient.
    Signal("residual_ratio", "residual ratio", "1", "residual", optional=True),
    Signal("estimator_num", "estimator num", "N m s²", "est_num", optional=True),
    Signal("estimator_den", "estimator den", "N m s⁴", "est_den", optional=True),
)
#: The plots that show one optional signal and appear only while it is picked: plot -> signal key.
OPTIONAL_PLOTS: dict[str, str] = {
    "gamma": "gamma_coup", "residual": "residual_ratio", "est_num": "estimator_num", "est_den": "estimator_den",
}
SIGNAL_BY_KEY = {s.key: s for s in SIGNALS}
#: What the signal picker offers: the optional signals, in page order.
PICKABLE: tuple[Signal, ...] = tuple(s for s in SIGNALS if s.optional)


def shown_signals(picked: Iterable[str]) -> tuple[Signal, ...]:
    """The signals on screen: every fixed one plus the ``picked`` optional ones, in order."""
    chosen = set(picked)
    unknown = chosen - {s.key for s in PICKABLE}
    if unknown:
        raise ValueError(f"not a pickable signal: {sorted(unknown)}; allowed: {[s.key for s in PICKABLE]}")
    return tuple(s for s in SIGNALS if not s.optional or s.key in chosen)


def parse_y_range(text: str, *, plot: str) -> tuple[float, float] | None:
    """A y-range field's text: ``"auto"`` (or empty) -> None, ``"min, max"`` -> (min, max).

    Raises ValueError naming the plot, what was typed and what is allowed: two finite
    numbers with min < max, in the plot's unit."""
    raw = text.strip()
    if raw.lower() in ("", "auto"):
        return None
    title, unit = PLOT_UNITS[plot]
    allowed = f"'auto' or 'min, max' in {unit} (two finite numbers, min < max)"
    parts = raw.replace(";", ",").split(",")
    if len(parts) != 2:
        raise ValueError(f"{title} y range: {raw!r} is not {allowed}")
    try:
        low, high = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"{title} y range: {raw!r} is not {allowed}") from None
    if not (math.isfinite(low) and math.isfinite(high)):
        raise ValueError(f"{title} y range: {raw!r} is not finite; allowed: {allowed}")
    if not low < high:
        raise ValueError(f"{title} y range: min {low:g} is not below max {high:g}; allowed: {allowed}")
    return low, high


def parse_span(text: str) -> tuple[float, float] | None:
    """The shown time span (s) as the browser reports it on its hidden channel, ``"min – max"``
    (JavaScript's shortest round-trip numbers, so exact); None if the text is not one (nothing
    reported yet)."""
    parts = text.replace("–", ",").split(",")
    if len(parts) != 2:
        return None
    try:
        low, high = (float(p) for p in parts)
    except ValueError:
        return None
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        return None
    return low, high


def format_span(span: tuple[float, float] | None) -> str:
    """The span as a reader wants it: both ends to three significant digits of the width
    (``(0.0, 8.998000144958496)`` -> ``"0.00 – 9.00 s"``; a 0.05 s zoom shows 4 decimals), ""
    for None. Display only: the exact ends travel apart from it (:func:`parse_span`)."""
    if span is None:
        return ""
    low, high = span
    decimals = max(0, 2 - math.floor(math.log10(high - low)))
    return f"{low:.{decimals}f} – {high:.{decimals}f} s"


def visible(columns: Mapping[str, FloatArray], span: tuple[float, float] | None) -> dict[str, FloatArray]:
    """The samples of ``columns`` whose ``t`` lies in ``span`` (closed; all when None), as
    uPlot draws them: a sample at the edge of the x scale is on screen."""
    t = columns["t"]
    if span is None:
        return {k: np.asarray(v) for k, v in columns.items()}
    inside = (t >= span[0]) & (t <= span[1])
    return {k: np.asarray(v)[inside] for k, v in columns.items()}


def _cell(value: float) -> str:
    return repr(float(value)) if math.isfinite(value) else ""  # a gap is an empty cell


def csv_text(columns: Mapping[str, FloatArray], signals: Iterable[Signal], *, notes: Iterable[str] = ()) -> str:
    """The CSV of ``columns`` (``t`` first, then each of ``signals``): ``#`` lines for the
    ``notes``, a header of ``name [unit]`` cells, one row per sample; a missing value (NaN,
    no estimate yet, no truth on hardware) is an empty cell. Values round-trip exactly."""
    chosen = [s for s in signals if s.key in columns]
    out = io.StringIO()
    for note in notes:
        out.write(f"# {note}\n")
    out.write(",".join(["t [s]", *(s.csv_name for s in chosen)]) + "\n")
    arrays = [np.asarray(columns["t"]), *(np.asarray(columns[s.key]) for s in chosen)]
    for i in range(len(arrays[0])):
        out.write(",".join(_cell(a[i]) for a in arrays) + "\n")
    return out.getvalue()


def read_csv(text: str) -> dict[str, FloatArray]:
    """The columns of a :func:`csv_text` export, keyed by header cell (empty cells -> NaN)."""
    lines = [line for line in text.splitlines() if line and not line.startswith("#")]
    header = lines[0].split(",")
    rows = [[float(c) if c else math.nan for c in line.split(",")] for line in lines[1:]]
    data = np.asarray(rows, dtype=np.float64).reshape(len(rows), len(header))
    return {name: data[:, i] for i, name in enumerate(header)}
