"""One browser's "Recorded runs" folder: browse the records, replay one, overlay another.

What a browser replays or overlays is that browser's only (another browser keeps the live
run); the live status line, the e-stop and the banner stay the live run's. GUI callbacks
(viser's thread pool) only queue a request; the frame thread applies them in :meth:`frame`,
and the record I/O (a page of the list, a record's samples) runs on :class:`RecordLoader`'s
thread, whose answers the frame thread picks up: neither the frame thread nor a callback ever
reads a file, and the control loop never waits on any of this.
"""

from __future__ import annotations

import functools
import html
import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import viser

from web.beam import LINK_LENGTH_M, TIP_DISC_DIAMETER_M
from web.controls import assign_value
from web.overlay import Overlay, PlotLayers
from web.panel import run_label_text
from web.plots import Plots, readout_html
from web.records import PAGE_SIZE, RecordLibrary, RecordPage, RecordSummary, record_name
from web.replay import SPEEDS, Replay
from web.source import FloatArray, Snapshot

log = logging.getLogger(__name__)
NO_RECORD = "(no record)"
SEEK_UPDATE_S = 0.25  # the seek slider follows the replay at 4 Hz: enough to see it move
HOLD_OFF_S = 1.0  # after a browser moves the seek slider, the replay does not move it back for 1 s
REPLAY_COLOUR = "#e8590c"
#: The 3D REPLAY label's place (m): at 135 degrees, past the disc's reach (L + its radius)
_REPLAY_LABEL_R_M = LINK_LENGTH_M + TIP_DISC_DIAMETER_M / 2 + 0.015
REPLAY_LABEL_POSITION_M = (-_REPLAY_LABEL_R_M * math.sqrt(0.5), _REPLAY_LABEL_R_M * math.sqrt(0.5), 0.0)


class RecordLoader:
    """One thread that runs the dashboard's record I/O, in order, and hands each answer back."""

    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue[tuple[Callable[[], Any], Callable[[Any], None]] | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="flexarm-records", daemon=True)
        self._thread.start()

    def submit(self, job: Callable[[], Any], done: Callable[[Any], None]) -> None:
        """Run ``job()`` on the loader thread; ``done`` gets its result or the exception it raised."""
        self._jobs.put((job, done))

    def _run(self) -> None:
        while (item := self._jobs.get()) is not None:
            job, done = item
            try:
                result = job()
            except Exception as exc:  # handed to the browser's panel, which shows it
                result = exc
            done(result)

    def stop(self) -> None:
        self._jobs.put(None)
        self._thread.join(timeout=5.0)


@dataclass
class Shown:
    """What a replaying browser's views show this frame instead of the live run."""

    snapshot: Snapshot
    window: dict[str, FloatArray]
    key: tuple[object, ...]


def speed_label(speed: float) -> str:
    return f"{speed:g}×"


def record_facts_text(r: RecordSummary) -> str:
    """A record's second line in the list: tip mass, payload change, Δ and identified omega0."""
    mass = "—" if r["tip_mass_kg"] is None else f"{r['tip_mass_kg']:.3f} kg"
    delta = "—" if r["delta_s"] is None else f"{r['delta_s']:g} s"
    return (f"tip {mass} · payload change: {r['payload_change'] or 'none'} · Δ {delta}"
            f" · identified ω0: {r['identified']}")


def records_html(page: RecordPage | None, *, error: str | None = None) -> str:
    """The list: two rows per record, newest first (start time UTC, scenario, mode, method,
    adaptation, final omega0 and outcome; then :func:`record_facts_text`)."""
    if error:
        return f'<div style="color:#c92a2a;font-size:0.85em" data-testid="records-error">{html.escape(error)}</div>'
    if page is None:
        return '<div style="font-size:0.85em" data-testid="records-list">loading the records …</div>'
    if not page["records"]:
        return '<div style="font-size:0.85em" data-testid="records-list">no recorded runs yet</div>'
    rows = []
    for k, r in enumerate(page["records"], start=page["offset"] + 1):
        omega0 = "—" if r["omega0_final"] is None else f"{r['omega0_final']:.2f}"
        adapt = "fixed" if r["adapt"] is False else "adaptive"
        when = r["created"][:19].replace("T", " ") or r["run_id"]
        rows.append(
            f'<tr data-testid="record-row" data-run-id="{html.escape(r["run_id"])}">'
            f"<td>{k}</td><td>{html.escape(when)}</td><td>{html.escape(r['scenario'] or 'params')}</td>"
            f"<td>{html.escape(r['mode'])} · {html.escape(r['method'] or '?')} · {adapt}</td>"
            f"<td>{omega0}</td><td>{html.escape(r['outcome'])}</td></tr>"
            # what tells runs of one scenario apart: the payload, the estimator's Δ, the result
            f'<tr data-testid="record-facts" style="border-bottom:1px solid #dee2e6"><td></td>'
            f'<td colspan="5" style="color:#495057">{html.escape(record_facts_text(r))}</td></tr>')
    first, last = page["offset"] + 1, page["offset"] + len(page["records"])
    return ('<div style="font-size:0.75em;line-height:1.4" data-testid="records-list">'
            f"records {first}–{last} of {page['total']}, newest first (UTC)"
            '<table style="border-collapse:collapse;width:100%"><tr><th>#</th><th>started</th>'
            "<th>scenario</th><th>mode · method · ω0</th><th>final ω0</th><th>outcome</th></tr>"
            + "".join(rows) + "</table></div>")


def replay_label_html(replay: Replay, snap: Snapshot, *, live_phase: str) -> str:
    """The REPLAY label: the record's own labels (never a control's), the replayed time and speed,
    and what the live run is doing meanwhile."""
    clock = replay.clock
    state = "paused" if not clock.playing else ("ended" if snap["phase"] == "stopped" else "playing")
    r = replay.run.summary
    return (f'<div data-testid="replay-label" style="background:{REPLAY_COLOUR};color:#fff;font-weight:700;'
            'padding:4px 8px;border-radius:4px;margin-bottom:4px">'
            f"REPLAY {speed_label(clock.speed)} {state} · t = {snap['t']:.2f} / {clock.duration_s:.2f} s<br>"
            f"record {html.escape(r['run_id'])}: {html.escape(run_label_text(snap))}<br>"
            f"<small>the live run is {html.escape(live_phase.upper())}: see the status line; "
            "“Back to live” returns</small></div>")


class RecordsPanel:
    """The folder, and this browser's replay and overlay (state owned by the frame thread)."""

    def __init__(self, client: viser.ClientHandle, library: RecordLibrary, loader: RecordLoader, *,
                 plots: Plots, order: float) -> None:
        self._library, self._loader, self._plots = library, loader, plots
        self._requests: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self._answers: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self.layers = PlotLayers()
        plots.layers = self.layers
        self.replay: Replay | None = None
        self.page: RecordPage | None = None
        self._offset = 0
        self._error: str | None = None
        self._choices: dict[str, str] = {}  # dropdown option -> run id
        self._seek_touched = -math.inf
        self._seek_sent = -math.inf
        self._lock = threading.Lock()
        gui = client.gui
        with gui.add_folder("Recorded runs (this browser)", order=order, expand_by_default=True):
            self.status = gui.add_html(self._status_html())
            self.listing = gui.add_html(records_html(None))
            self.record = gui.add_dropdown("record", (NO_RECORD,), hint="Which record Replay and Overlay use")
            self.buttons = {
                "newer": gui.add_button("Newer", icon=viser.Icon.CHEVRON_LEFT),
                "older": gui.add_button("Older", icon=viser.Icon.CHEVRON_RIGHT),
                "refresh": gui.add_button("Refresh list", icon=viser.Icon.REFRESH),
                "replay": gui.add_button("Replay", icon=viser.Icon.PLAYER_PLAY, color="orange"),
                "overlay": gui.add_button("Overlay on plots", icon=viser.Icon.STACK_2),
                "clear": gui.add_button("Clear overlay", icon=viser.Icon.X),
                "live": gui.add_button("Back to live", icon=viser.Icon.ANTENNA_BARS_5),
                "pause": gui.add_button("Pause / play", icon=viser.Icon.PLAYER_PAUSE),
            }
            self.speed = gui.add_dropdown("replay speed", tuple(speed_label(s) for s in SPEEDS),
                                          initial_value=speed_label(1.0))
            self.seek = gui.add_slider("replay time (s)", 0.0, 1.0, 0.01, 0.0, disabled=True)
        # outside the ring the tip disc runs on, between its 90 and 180 degree marks, growing away
        # from the ring: the beam and the disc never pass under it (above the hub it hid the beam)
        self.scene_label = client.scene.add_label("/replay_label", "REPLAY", position=REPLAY_LABEL_POSITION_M,
                                                  anchor="bottom-right", visible=False)
        self._wire()
        self._request("page", 0)

    # -- GUI callbacks (thread pool): only queue ------------------------------------
    def _request(self, kind: str, arg: Any = None) -> None:
        self._requests.put((kind, arg))

    def _wire(self) -> None:
        b = self.buttons
        b["newer"].on_click(lambda _: self._request("page", -1))
        b["older"].on_click(lambda _: self._request("page", +1))
        b["refresh"].on_click(lambda _: self._request("page", 0))
        b["replay"].on_click(lambda _: self._request("replay", str(self.record.value)))
        b["overlay"].on_click(lambda _: self._request("overlay", str(self.record.value)))
        b["clear"].on_click(lambda _: self._request("clear"))
        b["live"].on_click(lambda _: self._request("live"))
        b["pause"].on_click(lambda _: self._request("pause"))

        @self.speed.on_update
        def _(event: viser.GuiEvent[Any]) -> None:
            if event.client is not None:
                self._request("speed", str(self.speed.value))

        @self.seek.on_update
        def _(event: viser.GuiEvent[Any]) -> None:
            if event.client is not None:
                with self._lock:
                    self._seek_touched = time.monotonic()
                self._request("seek", self.seek.value)

    # -- the loader's answers (loader thread): only queue ----------------------------
    def _answer(self, kind: str) -> Callable[[Any], None]:
        return lambda result: self._answers.put((kind, result))

    # -- the frame thread ----------------------------------------------------------------
    def _apply_requests(self, now_s: float) -> None:
        while True:
            try:
                kind, arg = self._requests.get_nowait()
            except queue.Empty:
                return
            replay = self.replay
            if kind == "page":
                step = int(arg)
                offset = 0 if step == 0 and self.page is None else max(0, self._offset + step * PAGE_SIZE)
                if step > 0 and self.page is not None and offset >= self.page["total"]:
                    continue  # no older page
                self._loader.submit(functools.partial(self._library.page, offset=offset, limit=PAGE_SIZE),
                                    self._answer("page"))
            elif kind in ("replay", "overlay"):
                run_id = self._choices.get(arg)
                if run_id is None:
                    self._error = "choose a record first"
                    continue
                self._loader.submit(functools.partial(self._library.load, run_id), self._answer(kind))
            elif kind == "clear":
                self.layers.overlay = None
            elif kind == "live":
                self.replay = None
            elif kind == "pause" and replay is not None:
                if replay.clock.playing and not replay.clock.ended(now_s):
                    replay.clock.pause(now_s=now_s)
                else:
                    replay.clock.play(now_s=now_s)
            elif kind == "speed" and replay is not None:
                speed = _parse_speed(arg)
                if speed is not None:
                    replay.clock.set_speed(speed, now_s=now_s)
            elif kind == "seek" and replay is not None:
                try:
                    t = float(arg)
                    replay.clock.seek(min(max(t, 0.0), replay.clock.duration_s), now_s=now_s)
                except (TypeError, ValueError):
                    pass  # a browser can send anything: a bad value changes nothing

    def _apply_answers(self, now_s: float) -> None:
        while True:
            try:
                kind, result = self._answers.get_nowait()
            except queue.Empty:
                return
            if isinstance(result, Exception):
                self._error = f"{kind}: {result}"
                log.warning("records: %s failed: %s", kind, result)
                continue
            self._error = None
            if kind == "page":
                self._show_page(result)
            elif kind == "replay":
                speed = _parse_speed(str(self.speed.value)) or 1.0
                self.replay = Replay(result, now_s=now_s, speed=speed)
                self.seek.max = max(result.duration_s, 0.01)
                self._seek_sent = -math.inf
            elif kind == "overlay":
                self.layers.overlay = Overlay(result)

    def _show_page(self, page: RecordPage) -> None:
        self.page, self._offset = page, page["offset"]
        self.listing.content = records_html(page)
        first = page["offset"] + 1
        choices = {f"{k}. {record_name(r)}": r["run_id"] for k, r in enumerate(page["records"], start=first)}
        self._choices = choices
        options = tuple(choices) or (NO_RECORD,)
        keep = self.record.value if self.record.value in options else options[0]
        self.record.options = options
        if self.record.value != keep:
            assign_value(self.record, keep)

    def _status_html(self) -> str:
        overlay, replay = self.layers.overlay, self.replay
        lines = []
        if replay is None:
            lines.append('<span data-testid="records-showing">showing: LIVE run</span>')
        else:
            lines.append(f'<b style="color:{REPLAY_COLOUR}" data-testid="records-showing">showing: REPLAY of '
                         f"{html.escape(replay.run.summary['run_id'])}</b>")
        if overlay is not None:
            lines.append(f'<span data-testid="overlay-label">overlay (dashed, “B:” in the legends): '
                         f"{html.escape(overlay.run_id)} · {html.escape(overlay.name)}</span>")
        if self._error:
            lines.append(f'<span style="color:#c92a2a" data-testid="records-error">{html.escape(self._error)}</span>')
        return '<div style="font-size:0.85em">' + "<br>".join(lines) + "</div>"

    def frame(self, live: Snapshot, *, now_s: float, window_s: float) -> Shown | None:
        """Apply the browser's requests and the loader's answers; with a replay, what the views
        show this frame (None: the live run)."""
        self._apply_requests(now_s)
        self._apply_answers(now_s)
        replay = self.replay
        _set_if_changed(self.status, self._status_html())
        if self.seek.disabled != (replay is None):
            self.seek.disabled = replay is None
        if self.scene_label.visible != (replay is not None):
            self.scene_label.visible = replay is not None
        if replay is None:
            return None
        t = replay.advance(now_s)
        snap = replay.snapshot(live)
        with self._lock:
            touched = self._seek_touched
        if now_s - self._seek_sent >= SEEK_UPDATE_S and time.monotonic() - touched > HOLD_OFF_S:
            self._seek_sent = now_s
            value = min(round(t, 2), float(self.seek.max))  # the slider refuses a value past its end
            if not math.isclose(float(self.seek.value), value, abs_tol=1e-9):
                assign_value(self.seek, value)
        key = ("replay", replay.run_id, replay.buffer.last_seq, len(replay.buffer))
        return Shown(snapshot=snap, window=replay.window(window_s), key=key)

    @property
    def overlay_key(self) -> tuple[object, ...]:
        overlay = self.layers.overlay
        return ("overlay", None if overlay is None else overlay.run_id)

    def update_readout(self, snap: Snapshot, *, live_phase: str) -> None:
        """The plots' readout for a replay: the REPLAY label above the record's values."""
        assert self.replay is not None
        _set_if_changed(self._plots.readout, replay_label_html(self.replay, snap, live_phase=live_phase)
                        + readout_html(snap))


def _parse_speed(label: str) -> float | None:
    try:
        speed = float(label.rstrip("×"))
    except ValueError:
        return None
    return speed if speed in SPEEDS else None


def _set_if_changed(handle: viser.GuiHtmlHandle, content: str) -> None:
    if handle.content != content:
        handle.content = content
