"""One browser's scope tools (issue 11): pause/resume, linked zoom and its reset, the signal
picker, fixed or auto y ranges, and CSV/PNG export of what is on screen.

Built in the browser's own GUI (display settings are per browser). GUI callbacks only
enqueue an action; :meth:`ScopePanel.tick` runs them on the dashboard's frame thread, the one
thread that calls viser. Pausing freezes this browser's plots (the data stays as drawn while
the run goes on); the 3D arm, the status and the safety bar stay live: they show the rig now.

Zoom is uPlot's own: the plots share a cursor-sync key, so a drag in one zooms all three and
the cursor shows in all (each legend then reads its values at that time). The server cannot
see a zoom by itself, so a small script (:func:`scope_js`, sent once to the browser) reports
the exact x span the plots show, whenever it changes, to a GUI value that is never drawn; the
exports cut that span out of the samples the plots last received, and the read-only
"shown t (s)" field shows it rounded for a reader (:func:`web.scope.format_span`).
"""

from __future__ import annotations

import datetime as _dt
import html
import json
import logging
import queue
import threading
from typing import Any

import viser

from web.controls import assign_value
from web.page_script import run_js
from web.plots import PLOT_WIDTH_PX, Plots
from web.scope import (
    PICKABLE,
    PLOT_UNITS,
    csv_text,
    format_span,
    parse_span,
    parse_y_range,
    shown_signals,
    visible,
)
from web.scope_png import render_png
from web.source import Snapshot

log = logging.getLogger(__name__)
SPAN_LABEL = "shown t (s)"
PAUSE_LABEL, RESUME_LABEL = "Pause plots", "Resume live"

#: Installed once per browser. Hooks every uPlot chart's setScale (charts are re-created when
#: their options change, so it looks for new ones every 50 ms) and sends the exact x span to
#: the hidden GUI value ``__SPAN_UUID__`` as the message viser's own inputs send when a value is
#: typed (its client's ``sendMessage``). A hidden value is not in the page at all, so nothing a
#: reader sees carries the 17-digit numbers. ``__flexarmScopeReset`` shows each chart's whole
#: data span again.
#:
#: A re-created chart (new y range, series picked) is put back on the span the others show:
#: viser's client keeps each chart's zoom as a fraction of its data span and, on re-creation,
#: took that fraction from the new chart's not yet settled scale, so the plot kept showing a
#: wrong slice of its window (1.1 s of 10 s, or nothing) for the rest of the run. For its first
#: second a chart's x changes are re-aligned (after viser's own, in a microtask) to the oldest
#: settled chart's span, or to its whole data span when every chart is new; viser then reads the
#: right fraction back from it.
_SCOPE_JS = """(() => {
  if (window.__flexarmScope) return;
  window.__flexarmScope = true;
  const SPAN_UUID = __SPAN_UUID__;
  const charts = () => Object.values((window.__viserTestpoints || {}).uplots || {}).map(p => p.chart);
  let sent = null;
  let pending = null;  // at most 4 reports a second: live data moves the span at every push
  function report(u) {
    if (pending === null) pending = setTimeout(() => { pending = null; write(u); }, 250);
  }
  function write(u) {
    const x = u.scales.x, viewer = window.__viserMutable;
    if (!viewer || x.min == null || x.max == null || !(x.max > x.min)) return;
    const text = x.min + ' – ' + x.max;  // shortest round-trip form: the server reads it exactly
    if (text === sent) return;
    sent = text;
    viewer.sendMessage({type: 'GuiUpdateMessage', uuid: SPAN_UUID, updates: {value: text}});
  }
  window.__flexarmScopeReset = () => {
    for (const u of charts()) {
      const x = u.data[0];
      if (x && x.length > 1) u.setScale('x', {min: x[0], max: x[x.length - 1]});
    }
  };
  const SETTLE_MS = 1000;
  const born = new WeakMap();  // chart -> when this script first saw it (ms)
  const settled = (u) => performance.now() - born.get(u) > SETTLE_MS;
  function align(u) {
    const x = u.data[0];
    if (!x || x.length < 2 || settled(u)) return;
    const leader = charts().filter(c => c !== u && born.has(c) && settled(c) && c.scales.x.min != null)
      .sort((a, b) => born.get(a) - born.get(b))[0];
    const min = leader ? leader.scales.x.min : x[0], max = leader ? leader.scales.x.max : x[x.length - 1];
    if (u.scales.x.min !== min || u.scales.x.max !== max) u.setScale('x', {min, max});
  }
  setInterval(() => {
    for (const u of charts()) {
      if (u.__flexarmScope) continue;
      u.__flexarmScope = true;
      born.set(u, performance.now());
      (u.hooks.setScale = u.hooks.setScale || []).push((chart, key) => {
        if (key !== 'x') return;
        if (!settled(chart)) queueMicrotask(() => align(chart));
        report(chart);
      });
      align(u);
      report(u);
    }
  }, 50);
})();"""


def scope_js(span_uuid: str) -> str:
    """:data:`_SCOPE_JS` reporting to the hidden GUI value whose uuid is ``span_uuid``."""
    return _SCOPE_JS.replace("__SPAN_UUID__", json.dumps(span_uuid))


class ScopePanel:
    """The "Scope (this browser)" folder over ``plots``, in ``client``'s GUI."""

    def __init__(self, client: viser.ClientHandle, plots: Plots) -> None:
        gui = client.gui
        self.client, self.plots = client, plots
        self.paused = False
        self._actions: queue.SimpleQueue[str] = queue.SimpleQueue()
        self._finished: queue.SimpleQueue[tuple[str, bytes | str]] = queue.SimpleQueue()
        with gui.add_folder("Scope (this browser)"):
            self.status = gui.add_html("")
            self.pause_button = gui.add_button(PAUSE_LABEL, icon=viser.Icon.PLAYER_PAUSE)
            self.reset_button = gui.add_button("Reset zoom", icon=viser.Icon.ZOOM_RESET)
            self.span_field = gui.add_text(
                SPAN_LABEL, "", disabled=True,
                hint="The time span the plots show: drag in a plot to zoom all of them, Reset zoom for all")
            # the exact span the browser reports (never drawn); span_field shows it rounded
            self._span_exact = gui.add_text("shown t exact (s)", "", visible=False)
            self.picks = {s.key: gui.add_checkbox(f"show {s.label} ({s.unit})", False) for s in PICKABLE}
            self.y_fields = {
                plot: gui.add_text(f"{name} y ({unit})", "auto", hint=f"'auto' or 'min, max' in {unit}")
                for plot, (name, unit) in PLOT_UNITS.items()}
            self.apply_button = gui.add_button("Apply y ranges")
            self.error = gui.add_html("")
            self.csv_button = gui.add_button("Export CSV", icon=viser.Icon.FILE_SPREADSHEET)
            self.png_button = gui.add_button("Export PNG", icon=viser.Icon.PHOTO)
        for button, action in ((self.pause_button, "toggle_pause"), (self.reset_button, "reset_zoom"),
                               (self.apply_button, "apply_y"), (self.csv_button, "csv"),
                               (self.png_button, "png")):
            button.on_click(self._enqueue(action))
        run_js(client, scope_js(self._span_exact._impl.uuid))  # viser has no public uuid
        self._status_text = ""

    def _enqueue(self, action: str) -> Any:
        def on_click(_event: viser.GuiEvent[Any]) -> None:  # viser's thread pool: only enqueue
            self._actions.put(action)

        return on_click

    # -- frame thread ---------------------------------------------------------------------
    def tick(self, snap: Snapshot) -> bool:
        """Run the queued actions and sync the picker and the status; True when the scope
        just resumed (the caller draws the live window at once)."""
        resumed = False
        picked = frozenset(key for key, box in self.picks.items() if box.value)
        if picked != self.plots.picked:
            self.plots.set_picked(picked)
        while True:
            try:
                action = self._actions.get_nowait()
            except queue.Empty:
                break
            if action == "toggle_pause":
                self.paused = not self.paused
                resumed = not self.paused
                self.pause_button.label = RESUME_LABEL if self.paused else PAUSE_LABEL
            elif action == "reset_zoom":
                run_js(self.client, "window.__flexarmScopeReset && window.__flexarmScopeReset();")
            elif action == "apply_y":
                self.apply_y_ranges()
            elif action == "csv":
                self._export_csv()
            elif action == "png":
                self._start_png()
        while True:
            try:
                name, content = self._finished.get_nowait()
            except queue.Empty:
                break
            if isinstance(content, str):
                self._show_error(content)
            else:
                self.client.send_file_download(name, content, save_immediately=True)
        self._sync_status(snap)
        readout = format_span(self.span())
        if self.span_field.value != readout:
            assign_value(self.span_field, readout)
        return resumed

    def apply_y_ranges(self) -> bool:
        """Take every y-range field; all or nothing: one bad field changes no plot and the
        error says which field, what was typed and what is allowed."""
        ranges: dict[str, tuple[float, float] | None] = {}
        errors = []
        for plot, field in self.y_fields.items():
            try:
                ranges[plot] = parse_y_range(str(field.value), plot=plot)
            except ValueError as exc:
                errors.append(str(exc))
        if errors:
            self._show_error("; ".join(errors) + ". Nothing was changed.")
            return False
        self.plots.set_y_ranges(ranges)
        self._show_error("")
        return True

    def _show_error(self, message: str) -> None:
        content = (f'<div data-testid="scope-error" style="color:#c92a2a;font-size:0.85em">'
                   f"{html.escape(message)}</div>") if message else ""
        if self.error.content != content:
            self.error.content = content

    def span(self) -> tuple[float, float] | None:
        """The time span the browser reported showing (s), None before it reported one."""
        return parse_span(str(self._span_exact.value))

    def on_screen(self) -> tuple[dict[str, Any], tuple[float, float] | None]:
        """The shown signals' samples inside the shown span, and that span."""
        span = self.span()
        return visible(self.plots.columns, span), span

    def _notes(self, span: tuple[float, float] | None) -> list[str]:
        snap = self.plots.shown
        run = snap["run"] if snap is not None else None
        shown = "the whole window" if span is None else f"t {span[0]:.4f} to {span[1]:.4f} s"
        return [
            "flexarm dashboard scope export: the samples the plots show "
            f"(min and max per pixel column, at most {2 * PLOT_WIDTH_PX} per window; an empty cell is a gap)",
            f"run {run['run_id'] if run else '-'}; scenario {run['scenario'] if run else '-'}; "
            f"mode {run['mode'] if run else '-'}; method {run['method'] if run else '-'}",
            f"{shown}; {'paused' if self.paused else 'live'}; "
            f"exported {_dt.datetime.now(_dt.UTC).isoformat(timespec='seconds')}",
        ]

    def _filename(self, span: tuple[float, float] | None, ext: str) -> str:
        snap = self.plots.shown
        run_id = snap["run_id"] if snap is not None else "none"
        return f"flexarm-{run_id}.{ext}" if span is None else f"flexarm-{run_id}-{span[0]:.3f}-{span[1]:.3f}s.{ext}"

    def _export_csv(self) -> None:
        if not self.plots.columns:
            self._show_error("Nothing to export: no run has been drawn yet.")
            return
        columns, span = self.on_screen()
        text = csv_text(columns, shown_signals(self.plots.picked), notes=self._notes(span))
        self.client.send_file_download(self._filename(span, "csv"), text.encode("utf-8"), save_immediately=True)

    def _start_png(self) -> None:
        """Render on a worker thread (matplotlib takes ~0.2 s; the frame thread must not wait);
        :meth:`tick` sends the file when it is done."""
        if not self.plots.columns:
            self._show_error("Nothing to export: no run has been drawn yet.")
            return
        columns, span = self.on_screen()
        signals = shown_signals(self.plots.picked)
        title = " · ".join(self._notes(span)[1:2])
        ranges = dict(self.plots.y_ranges)
        name = self._filename(span, "png")

        def render() -> None:
            try:
                png = render_png(columns, signals, title=title, span=span, y_ranges=ranges)
            except Exception as exc:  # an export must not take the dashboard down
                log.exception("PNG export failed")
                self._finished.put((name, f"PNG export failed: {exc}"))
                return
            self._finished.put((name, png))

        threading.Thread(target=render, name="flexarm-scope-png", daemon=True).start()

    def _sync_status(self, snap: Snapshot) -> None:
        t = self.plots.columns.get("t")
        if self.paused and t is not None and len(t):
            text = (f"⏸ PAUSED: the plots hold t ≤ {t[-1]:.2f} s; the run is at {snap['t']:.1f} s"
                    " (the arm stays live)")
        else:
            text = "● LIVE"
        if text != self._status_text:
            self._status_text = text
            self.status.content = (f'<div data-testid="scope-status" style="font-size:0.85em;font-weight:600">'
                                   f"{html.escape(text)}</div>")
