"""The controller shown in the paper's printed form, and the status line.

Pure formatting (``format_coefficient``, ``format_polynomial``, ``format_transfer_function``)
plus :class:`ControllerPanel`, which renders a :class:`~web.source.Snapshot` into two
viser HTML elements and re-sends them only when the text changes.
"""

from __future__ import annotations

import functools
import html
import json
import math
import time
from collections import Counter
from collections.abc import Sequence
from typing import Any

import viser

from flexarm_core import Config, ParamError, config_from_nested
from flexarm_core.control.tuning import PoleTable, design, pole_table, poles_report
from web.source import ControllerView, FromRequestFigures, KnownRatio, Snapshot

MINUS = "\u2212"  # the paper prints a real minus sign
_SUPERSCRIPT = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")
#: How long a coefficient change stays highlighted (s), so a class sees the update happen.
HIGHLIGHT_S = 2.5


def _power_of_ten(exponent: int) -> str:
    return "10" + str(exponent).translate(_SUPERSCRIPT)


def format_coefficient(value: float) -> str:
    """A coefficient's magnitude as the paper prints it (sign handled by the caller).

    Whole numbers print bare (``30``); below 100 two decimals (``2.70``, ``17.65``);
    up to 10^4 one decimal (``364.8``); from 10^4 three significant digits times a power
    of ten (``5.61·10⁴``); below 0.1 three significant digits times 10⁻³ or another power
    (``12.3·10⁻³``, as eq (42)).
    """
    x = abs(float(value))
    if not math.isfinite(x):
        return "?"
    if x == 0.0:
        return "0"
    if x < 1e4 and abs(x - round(x)) < 1e-9 * max(1.0, x):
        return str(round(x))
    if x >= 1e4:
        exponent = math.floor(math.log10(x))
        mantissa = x / 10**exponent
        if round(mantissa, 2) >= 10.0:
            exponent, mantissa = exponent + 1, mantissa / 10
        return f"{mantissa:.2f}·{_power_of_ten(exponent)}"
    if x >= 100.0:
        return f"{x:.1f}"
    if x >= 0.1:
        return f"{x:.2f}"
    exponent = 3 * math.floor(math.log10(x) / 3)  # engineering: 10⁻³, 10⁻⁶, ...
    return f"{x / 10**exponent:.3g}·{_power_of_ten(exponent)}"


def format_polynomial(coefficients: Sequence[float], *, var: str = "s") -> str:
    """``[2.7037, -17.654]`` -> ``"2.70 s − 17.65"``; highest power first, zeros skipped.
    A polynomial with trailing zeros is printed factored, ``[1, 364.8, 0]`` -> ``"s (s + 364.8)"``."""
    coeffs = [float(c) for c in coefficients]
    trailing = 0
    while len(coeffs) > 1 and coeffs[-1] == 0.0:
        coeffs.pop()
        trailing += 1
    degree = len(coeffs) - 1
    parts: list[str] = []
    for i, c in enumerate(coeffs):
        power = degree - i
        if c == 0.0 and not (power == 0 and not parts):
            continue
        magnitude = format_coefficient(c)
        if power == 0:
            term = magnitude
        else:
            monomial = var if power == 1 else var + str(power).translate(_SUPERSCRIPT)
            term = monomial if magnitude == "1" else f"{magnitude} {monomial}"
        negative = c < 0
        if not parts:
            parts.append(MINUS + term if negative else term)
        else:
            parts.append(f"{MINUS if negative else '+'} {term}")
    body = " ".join(parts) if parts else "0"
    if trailing == 0:
        return body
    factor = var if trailing == 1 else var + str(trailing).translate(_SUPERSCRIPT)
    return factor if body == "1" else f"{factor} ({body})"


def format_transfer_function(num: Sequence[float], den: Sequence[float]) -> str:
    """One-line ``"(num)/(den)"``, e.g. eq (41): ``"(2.70 s − 17.65)/(s + 30)"``."""
    return f"({format_polynomial(num)})/({format_polynomial(den)})"


def feedforward_lines(controller: ControllerView) -> tuple[str, str]:
    """Eq (40) and eq (42)/(44) with the current gains, as plain text."""
    ff = controller["feedforward"]
    inner = f"u_c* = {format_coefficient(ff['inv_A'])} θ̈m* + {format_coefficient(ff['B_over_A'])} θ̇m*"
    outer = f"θm* = {format_coefficient(ff['inv_omega0_sq'])} θ̈t* + θt*"
    return inner, outer


def format_poles(poles: Sequence[Sequence[float]]) -> str:
    """``[[-28.0, -28.4], [-28.0, 28.4], [-95, 0], [-95, 0]]`` -> ``"−28.0 ± 28.4j, −95.0 (×2)"`` (rad/s).

    Rounded to 0.1 rad/s; a conjugate pair prints once, repeated poles with their count.
    """
    counts: Counter[tuple[float, float]] = Counter()
    for re, im in poles:
        if im < -0.05:
            continue  # the conjugate prints with its pair
        counts[(round(re, 1) + 0.0, round(abs(im), 1) + 0.0)] += 1
    parts = []
    for (re, im), n in sorted(counts.items(), key=lambda kv: -kv[0][0]):
        sign = MINUS if re < 0 else ""
        text = f"{sign}{abs(re):.1f}" + (f" ± {im:.1f}j" if im > 0.0 else "")
        parts.append(text + (f" (×{n})" if n > 1 else ""))
    return ", ".join(parts)


@functools.lru_cache(maxsize=64)
def _poles(params_json: str, omega0: float) -> dict[str, Any] | None:
    found = _table(params_json)
    if found is None:
        return None
    config, table = found
    return poles_report(config, omega0, *design(config, omega0, table), table=table)


@functools.lru_cache(maxsize=4)  # the dashboard's: a run's retunes reuse its outer-pole table (60-140 ms to build)
def _table(params_json: str) -> tuple[Config, PoleTable | None] | None:
    try:
        config = config_from_nested(json.loads(params_json))
    except ParamError:
        return None
    return config, pole_table(config)


def poles_lines(snapshot: Snapshot) -> tuple[str, ...]:
    """The achieved closed-loop poles of the controller in ``snapshot`` (its params and omega0 in use), as text.

    Computed from the discrete closed-loop matrices (:func:`flexarm_core.control.discrete.poles_report`), cached.
    """
    report = _poles(json.dumps(snapshot["params"], sort_keys=True), float(snapshot["omega0_used"]))
    if report is None:
        return ()
    designed = report["designed"]
    return (
        f"closed-loop poles achieved, {report['discretisation']} (designed {MINUS}{abs(designed['inner']):g} ×4,"
        f" {MINUS}{abs(designed['outer']):.3g} ×3), rad/s:",
        f"inner {format_poles(report['inner'])} · outer {format_poles(report['outer'])}",
        f"both loops {format_poles(report['full'])}",
        noise_line(report),
    )


def noise_line(report: dict[str, Any]) -> str:
    """What the sensors' noise drives into the amplifier, and whether it lowered the outer pole (tuning.py)."""
    rms, bound, set_pole = report["noise_voltage_rms"], report["max_noise_voltage"], report["outer_pole_set"]
    limit = f"limit {bound:g} V" if bound > 0 else "no limit"
    if report["noise_limited"] and report["noise_bound_met"]:
        return (f"sensor noise: {rms:.2f} V RMS at the outer pole lowered from {set_pole:g} to"
                f" {abs(report['designed']['outer']):.3g} rad/s ({report['noise_voltage_rms_at_set_pole']:.3g} V at"
                f" {set_pole:g}; {limit})")
    if not report["noise_bound_met"]:
        where = (f"the lowest within 10 % at {abs(report['designed']['outer']):.3g} rad/s" if report["noise_limited"]
                 else "a slower outer pole does not lower it")  # fmt: skip
        return f"sensor noise: {rms:.2f} V RMS, above the {limit} ({where}): the amplifier will clip on noise"
    return f"sensor noise: {rms:.2f} V RMS predicted ({limit})"


def _fraction_html(num: str, den: str) -> str:
    return (
        '<span style="display:inline-flex;flex-direction:column;align-items:center;'
        'vertical-align:middle;margin:0 4px">'
        f'<span style="padding:0 4px">{html.escape(num)}</span>'
        f'<span style="border-top:1px solid currentColor;padding:0 4px">{html.escape(den)}</span>'
        "</span>"
    )


def controller_html(snapshot: Snapshot, *, highlight: bool = False) -> str:
    """The panel body: outer and inner GPI (eqs 28/35, printed as 41/43 and 39) and the
    feedforward (36 -> 40, 23 -> 42/44) with the coefficients in ``snapshot``."""
    ctl = snapshot["controller"]
    outer, inner = ctl["outer"], ctl["inner"]
    ff_inner, ff_outer = feedforward_lines(ctl)
    accent = "color:#e8590c;font-weight:600" if highlight else ""
    w_used = format_coefficient(snapshot["omega0_used"])
    return (
        '<div style="font-size:0.85em;line-height:1.9">'
        f'<div>Outer loop, eq (28) tuned with ω0 = <b style="{accent}">{w_used}</b> rad/s</div>'
        f'<div style="{accent}">(θm − θm*)/(θt* − θt) = '
        f"{_fraction_html(format_polynomial(outer['num']), format_polynomial(outer['den']))}</div>"
        f'<div style="{accent}">{html.escape(ff_outer)} <small>(eq 23)</small></div>'
        "<div>Inner loop, eq (35)</div>"
        "<div>(u_c − u_c*)/(θm* − θm) = "
        f"{_fraction_html(format_polynomial(inner['num']), format_polynomial(inner['den']))}</div>"
        f"<div>{html.escape(ff_inner)} <small>(eq 36)</small></div>"
        + "".join(f'<div data-testid="poles"><small>{html.escape(x)}</small></div>' for x in poles_lines(snapshot))
        + known_ratio_html(snapshot.get("known_omega0"))
        + "</div>"
    )


def known_ratio_text(known: KnownRatio) -> str:
    """The price of not knowing ω0 as one line (issue 13): a figure only the simulated arm can give."""
    if known["status"] == "computing":
        return "computing the replay with ω0 known…"
    if known["first_move"] is None:
        return f"no figure: {known['unavailable'] or 'no move judged'}"
    text = f"first move's tip error ×{known['first_move']:.3g} that of the same loop knowing ω0"
    request = known.get("from_request")
    if request is not None:
        text += " · " + from_request_text(request)
    if known["payload_move"] is not None:
        text += f" · after the payload change ×{known['payload_move']:.3g}"
    return text


def from_request_text(request: FromRequestFigures) -> str:
    """The first move counted from its request against the known-omega0 loop: the error integral's ratio and
    when the tip arrived (within 1 % of the target to the span's end)."""
    r = request["ratio"]
    ratio = "no ratio" if r is None else f"×{r:.3g}" if r < 1000.0 else f"×{r:,.0f}"  # ×4,930, not ×4.93e+03

    def arrived(t: float | None) -> str:
        return "not in the window" if t is None else f"at {t:.2f} s"

    return (f"from the request: ∫|error| {ratio} that of the known loop; within 1 %"
            f" {arrived(request['band_time_s'])} (known loop {arrived(request['known_band_time_s'])})")


def known_ratio_html(known: KnownRatio | None) -> str:
    """The panel's "simulation only" line, or nothing (hardware: no truth, no line)."""
    if known is None:
        return ""
    return ('<div data-testid="known-ratio" style="border-top:1px dashed #adb5bd;margin-top:4px">'
            '<small><b>simulation only</b> (the arm\'s true ω0 is known here, never on a bench): '
            f"{html.escape(known_ratio_text(known))}</small></div>")


_PHASE_COLOURS = {"idle": "#868e96", "running": "#2f9e44", "stopped": "#1971c2", "fault": "#e03131"}


def run_label_text(snapshot: Snapshot) -> str:
    """The shown run's own labels (its record's), or what the next run would start from."""
    run = snapshot["run"]
    if run is None:
        return f"no run yet · next: {snapshot['scenario']}"
    adapt = "adaptive ω0" if run["adapt"] else f"fixed ω0 = {run['omega0_initial']:g} rad/s"
    return (f"{run['mode']} · {run['scenario'] or 'no scenario (parameters)'} · {run['method']} · {adapt}"
            f" · ω0 in use {snapshot['omega0_used']:.2f} rad/s")


def status_html(snapshot: Snapshot) -> str:
    """One status block: phase, run time, the run's labels, estimator status, loop timing,
    backend, fault."""
    phase = snapshot["phase"]
    timing = snapshot["timing"]
    fault = snapshot["fault_reason"]
    lines = [
        f'<b style="color:{_PHASE_COLOURS.get(phase, "#868e96")}" data-testid="phase">'
        f"● {phase.upper()}</b> · t = {snapshot['t']:.2f} s",
        f'<span data-testid="run-labels">{html.escape(run_label_text(snapshot))}</span>',
        f"estimator: <b>{html.escape(snapshot['estimator_status'])}</b> · "
        f"backend: {html.escape(snapshot['backend'])}",
        f"loop lateness p50 {timing['p50_us']:.0f} µs · p99 {timing['p99_us']:.0f} µs · "
        f"max {timing['max_us']:.0f} µs · missed {timing['missed']}",
    ]
    if fault:
        lines.append(f'<b style="color:#e03131">fault: {html.escape(fault)}</b>')
    return '<div style="font-size:0.85em;line-height:1.6">' + "<br>".join(lines) + "</div>"


class ControllerPanel:
    """Status line and controller panel in the current GUI container."""

    def __init__(self, gui: viser.GuiApi, *, status_order: float, panel_order: float) -> None:
        self._status = gui.add_html("", order=status_order)
        with gui.add_folder("Controller (paper form)", order=panel_order):
            self._controller = gui.add_html("")
        self._last_coefficients: str = ""
        self._changed_at = -math.inf

    def update(self, snapshot: Snapshot) -> None:
        """Refresh from ``snapshot``; sends to the browsers only what changed."""
        coefficients = repr(snapshot["controller"])
        now = time.monotonic()
        if coefficients != self._last_coefficients:
            if self._last_coefficients:
                self._changed_at = now
            self._last_coefficients = coefficients
        highlight = now - self._changed_at < HIGHLIGHT_S
        _set_if_changed(self._status, status_html(snapshot))
        _set_if_changed(self._controller, controller_html(snapshot, highlight=highlight))


def _set_if_changed(handle: viser.GuiHtmlHandle, content: str) -> None:
    if handle.content != content:
        handle.content = content
