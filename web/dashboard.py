"""The dashboard: a viser server that shows a :class:`~web.source.DashboardSource`.

One thread (``flexarm-dashboard``) reads the source about 30 times a second and pushes
the status and the controls' state to every browser, and each browser's own plots and
scene (web/display.py: what a viewer sets for its display is that browser's only). It is
the only thread that calls viser: it builds the page, builds each browser's views (the
connect callback only queues the client) and shows an unlock's outcome; GUI callbacks only
enqueue commands. One owner means no frame is sent half-updated by a second writer (issue
11: "deque mutated during iteration" from two writers). Nothing here ever waits on the
control loop: the source's methods return at once.

Run it against the fake source: ``python -m web.dashboard --port 8080``.
"""

from __future__ import annotations

import argparse
import logging
import queue
import threading
import time
from dataclasses import dataclass, field

import viser

from web import slider_style
from web.banner import no_viser_banner
from web.controls import ClientControls
from web.display import EXAGGERATION, WINDOW_S, ClientView
from web.gate import HandshakeGate, gated_viser_server
from web.panel import ControllerPanel
from web.plots import TelemetryBuffer
from web.presence import Roster, presence_html
from web.records import RecordLibrary
from web.records_panel import RecordLoader, RecordsPanel
from web.safety import EstopPress, Freshness, SafetyBar
from web.scene import RigScene, set_initial_camera
from web.seats import ClassViews, SeatDirectory
from web.source import DashboardSource, FloatArray
from web.unlock import OperatorUnlock, TokenCheck

log = logging.getLogger(__name__)
FRAME_RATE_HZ = 30.0  # scene, status and controls
PLOT_EVERY = 4  # plots at 7.5 Hz: a push is ~24-30 kB (2 float32 points per pixel): <= 250 kB/s per viewer
TEXT_EVERY = 3  # status, readouts at 10 Hz: read by eye, 30 re-rendered HTML blocks a second cost the page


@dataclass
class FrameStats:
    """Counters of the dashboard thread since start (frames run, plot pushes and scene
    pushes summed over the browsers, and the time the last frame took in s)."""

    frames: int = 0
    plot_updates: int = 0
    scene_updates: int = 0
    last_frame_s: float = 0.0
    errors: int = 0
    text_frames: int = 0  # frames that refreshed the status and the readouts (TEXT_EVERY)


@dataclass
class DashboardHandle:
    """A running dashboard: ``port`` it listens on, ``stop()`` to shut it down."""

    server: viser.ViserServer
    port: int
    stats: FrameStats
    _dashboard: Dashboard = field(repr=False)

    def stop(self) -> None:
        """Stop the frame thread and the viser server."""
        self._dashboard.stop()

    @property
    def scene(self) -> RigScene:
        """The rig's scene objects of the newest browser (for tests and embedding)."""
        views = self._dashboard.views()
        if not views:
            raise LookupError("no browser is connected: every browser has its own scene")
        return views[-1].scene

    def display_of(self, client_id: int) -> tuple[float, float]:
        """(deflection exaggeration, plot window in s) that browser ``client_id`` uses now."""
        view = self._dashboard.view_of(client_id)
        return view.exaggeration, view.window_s

    def set_display(self, *, exaggeration: float | None = None, window_s: float | None = None) -> None:
        """Set the display settings of every browser and the default of new ones: deflection
        exaggeration (1 = true scale) and the plots' rolling window in s. ValueError names
        the range of a bad value; the frame thread applies them."""
        self._dashboard.set_display(
            exaggeration=None if exaggeration is None else EXAGGERATION.check(exaggeration),
            window_s=None if window_s is None else WINDOW_S.check(window_s))

    def set_operator(self, enabled: bool, *, client_id: int | None = None) -> None:
        """Make one browser (or all, and the default for new ones) operator or viewer."""
        self._dashboard.set_operator(enabled, client_id=client_id)


class Dashboard:
    """Builds the GUI and the scene on ``server`` and runs the frame thread."""

    def __init__(
        self, server: viser.ViserServer, source: DashboardSource, *, operator: bool, frame_rate_hz: float,
        check_token: TokenCheck | None = None, records: RecordLibrary | None = None,
        seats: SeatDirectory | None = None,
    ) -> None:
        self.server, self.source, self.operator = server, source, operator
        # a class (web/seats.py): each seat's browsers see that seat alone, operators the overview
        self.classroom = ClassViews(server, seats, overview=check_token is not None) if seats is not None else None
        # recorded runs (web/records.py): each browser browses, replays and overlays its own
        self.records = records
        self._loader = RecordLoader() if records is not None else None
        self._record_panels: dict[int, RecordsPanel] = {}
        self.check_token = check_token
        self._unlocks: dict[int, OperatorUnlock] = {}
        self.period_s = 1.0 / frame_rate_hz
        self.stats = FrameStats()
        self.buffer = TelemetryBuffer()
        self._clients: dict[int, ClientControls] = {}
        self._views: dict[int, ClientView] = {}
        self._safety: dict[int, SafetyBar] = {}
        self._presence: dict[int, viser.GuiHtmlHandle] = {}
        self._roster: Roster = ()
        #: every e-stop pressed on the dashboard, whose and when (SafetyBar appends from viser's pool)
        self.estops: list[EstopPress] = []
        self._unfaulted_at_s = 0.0  # Unix time of the last frame not in fault
        self._text_phase = ""  # the phase the status text last showed
        self._arrivals: queue.SimpleQueue[tuple[str, viser.ClientHandle]] = queue.SimpleQueue()
        self._gone: set[int] = set()
        self._clients_lock = threading.Lock()
        self._freshness = Freshness()
        self._stop = threading.Event()
        # display defaults for new browsers, and a set_display() waiting for the frame thread
        self._display = (EXAGGERATION.default, WINDOW_S.default)
        self._display_request: tuple[float | None, float | None] | None = None

        self._built = threading.Event()
        self._build_error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="flexarm-dashboard", daemon=True)
        self._thread.start()
        if not self._built.wait(timeout=30.0):
            raise RuntimeError("the dashboard thread did not build the page within 30 s")
        if self._build_error is not None:
            raise self._build_error

    def _build(self) -> None:
        """The shared GUI (frame thread, before the first frame)."""
        gui = self.server.gui
        gui.configure_theme(control_width="medium", show_share_button=False, brand_color=(25, 113, 194))
        gui.set_panel_label("flexarm: flexible arm lab")
        gui.main_panel.dock_left()
        # in a class each ordinary browser has its own panel: the shared GUI reaches the seats' browsers too
        self.panel = ControllerPanel(gui, status_order=0.0, panel_order=5.0) if self.classroom is None else None
        set_initial_camera(self.server)
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)

    # -- clients ------------------------------------------------------------------------
    # viser runs these callbacks on its own threads: they only queue the client, and the frame
    # thread builds (or forgets) its GUI and scene, so every viser call has one owner.
    def _on_connect(self, client: viser.ClientHandle) -> None:
        if self.classroom is not None:
            self.classroom.note_connect(client)  # which seat's path, while the connection is live
        self._arrivals.put(("connect", client))

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        self._arrivals.put(("disconnect", client))

    def _admit_clients(self) -> None:
        """Build the views of browsers that connected since the last frame (frame thread)."""
        while True:
            try:
                event, client = self._arrivals.get_nowait()
            except queue.Empty:
                return
            client_id = client.client_id
            if event == "disconnect":
                with self._clients_lock:
                    self._clients.pop(client_id, None)
                    self._views.pop(client_id, None)
                    self._unlocks.pop(client_id, None)
                    self._safety.pop(client_id, None)
                    self._presence.pop(client_id, None)
                    self._record_panels.pop(client_id, None)
                    self._gone.add(client_id)
                if self.classroom is not None:
                    self.classroom.forget(client_id)
                continue
            with self._clients_lock:
                if client_id in self._gone:  # left before its view was built
                    continue
                operator = self.operator
                exaggeration, window_s = self._display
            if self.classroom is not None and self.classroom.admit_seat(client, exaggeration=exaggeration,
                                                                        window_s=window_s):
                continue  # a seat's browser: its own seat's views alone
            slider_style.install(client)  # before any slider: a disabled one keeps its handle
            safety = SafetyBar(client, self.source, operator=operator, on_estop=self.estops.append)
            presence = client.gui.add_html("", order=9.5)
            controls = ClientControls(client.gui, self.source, operator=operator, order=10.0)
            view = ClientView.build(client, exaggeration=exaggeration, window_s=window_s)
            if self.classroom is not None:
                self.classroom.add_ordinary(client, operator=operator)
            records = None
            if self.records is not None and self._loader is not None:
                records = RecordsPanel(client, self.records, self._loader, plots=view.plots, order=12.0)
            unlock = None
            if self.check_token is not None and not operator:
                unlock = OperatorUnlock(client.gui, self.check_token, order=9.0)
            with self._clients_lock:
                self._clients[client_id] = controls
                self._views[client_id] = view
                self._safety[client_id] = safety
                self._presence[client_id] = presence
                if records is not None:
                    self._record_panels[client_id] = records
                if unlock is not None:
                    self._unlocks[client_id] = unlock

    def _show_presence(self) -> None:
        """Each browser's "who is connected" line, re-sent when the roster changes (frame thread)."""
        with self._clients_lock:
            roster: Roster = tuple((cid, controls.operator) for cid, controls in self._clients.items())
            presence = dict(self._presence)
        if roster == self._roster:
            return
        self._roster = roster
        for client_id, handle in presence.items():
            handle.content = presence_html(roster, you=client_id)

    def views(self) -> list[ClientView]:
        """The connected browsers' views, oldest first."""
        with self._clients_lock:
            return list(self._views.values())

    def view_of(self, client_id: int) -> ClientView:
        with self._clients_lock:
            return self._views[client_id]

    def set_display(self, *, exaggeration: float | None, window_s: float | None) -> None:
        """Every browser's display settings and the default of new ones (checked values)."""
        with self._clients_lock:
            old = self._display
            self._display = (old[0] if exaggeration is None else exaggeration,
                             old[1] if window_s is None else window_s)
            self._display_request = (exaggeration, window_s)

    def set_operator(self, enabled: bool, *, client_id: int | None = None) -> None:
        with self._clients_lock:
            if client_id is None:
                self.operator = enabled
                targets = list(self._clients.values())
            else:
                targets = [self._clients[client_id]] if client_id in self._clients else []
        for controls in targets:
            controls.operator = enabled
        with self._clients_lock:
            bars = list(self._safety.values()) if client_id is None else (
                [self._safety[client_id]] if client_id in self._safety else [])
        for bar in bars:
            bar.operator = enabled

    # -- the frame thread ---------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._build()
        except BaseException as exc:  # handed to the constructor, which raises it
            self._build_error = exc
            return
        finally:
            self._built.set()
        deadline = time.monotonic()
        while not self._stop.is_set():
            started = time.monotonic()
            try:
                self._frame()
            except Exception:  # a view must not die of one bad snapshot
                self.stats.errors += 1
                log.exception("dashboard frame failed")
            self.stats.frames += 1
            self.stats.last_frame_s = time.monotonic() - started
            deadline += self.period_s
            now = time.monotonic()
            if deadline < now:  # overran: skip ahead rather than burst
                deadline = now
            self._stop.wait(deadline - now)

    def _frame(self) -> None:
        self._admit_clients()
        snap = self.source.snapshot()
        if snap["run_id"] != self.buffer.run_id:
            self.buffer.clear(snap["run_id"])
        last_seq, chunk = self.source.telemetry(self.buffer.last_seq)
        self.buffer.extend(last_seq, chunk)
        banner = self._freshness.banner(snap, last_seq=self.buffer.last_seq, now_s=time.monotonic())

        with self._clients_lock:
            clients = list(self._clients.values())
            views = list(self._views.items())
            record_panels = dict(self._record_panels)
            bars_by_id = dict(self._safety)
            bars = list(bars_by_id.values())
            unlocks = list(self._unlocks.items())
            request, self._display_request = self._display_request, None
        for client_id, unlock in unlocks:
            if unlock.apply():
                self.set_operator(True, client_id=client_id)
        if snap["phase"] != "fault":
            self._unfaulted_at_s = time.time()
        # a dashboard press names whose it was, if it came just before this fault (not an older one,
        # nor a REST e-stop: the loop faults within a period; 1 s covers a busy frame thread)
        elif (banner is not None and (snap["fault_reason"] or "").startswith("emergency stop") and self.estops
              and self.estops[-1].at_s >= self._unfaulted_at_s - 1.0):
            banner = ("FAULT", f"{banner[1]} (pressed on the dashboard by {self.estops[-1].who})")
        for bar in bars:
            bar.sync(snap, banner=banner, frame=self.stats.frames)
        self._show_presence()
        comparison = self.source.comparison()
        content_key = (snap["run_id"], self.buffer.last_seq, len(self.buffer), id(comparison),
                       len(snap["identifications"]), tuple(i["t_update"] for i in snap["identifications"]))
        plot_frame = self.stats.frames % PLOT_EVERY == 0
        # numbers that change every sample are re-drawn at TEXT_EVERY's rate (a page re-renders a
        # whole HTML block per update); a new phase is shown at once
        text_frame = self.stats.frames % TEXT_EVERY == 0 or snap["phase"] != self._text_phase
        self._text_phase = snap["phase"] if text_frame else self._text_phase
        windows: dict[tuple[float, float | None], dict[str, FloatArray]] = {}  # one cut per window, shared
        now_s = time.monotonic()
        for client_id, view in views:
            if request is not None:
                view.set(exaggeration=request[0], window_s=request[1])
            view.read_settings()
            safety = bars_by_id.get(client_id)
            if safety is not None and view.framed_for[0] > 0:  # the 3D view's width is known
                safety.fit(view.framed_for[0])
            live = view.tick_scope(snap)  # a paused scope keeps its plots' data as drawn
            records = record_panels.get(client_id)
            # a browser replaying a record shows it through the same plots and scene (web/replay.py)
            shown = records.frame(snap, now_s=now_s, window_s=view.window_s) if records is not None else None
            view_snap = snap if shown is None else shown.snapshot
            pose = (view_snap["theta_m"], view_snap["theta_t"], view_snap["theta_t_ref"], view.exaggeration)
            if pose != view.last_pose:
                view.last_pose = pose
                view.scene.update(*pose[:3], exaggeration=pose[3])
                self.stats.scene_updates += 1
            # None: live (a replay has its own seek, web/records_panel.py)
            end = view.window_end(run_id=snap["run_id"], t_end=self.buffer.t_end) if shown is None else None
            # scrolled back, the window's data change only while the live edge is inside it
            seen = content_key if end is None or end >= self.buffer.t_end else content_key[:1] + content_key[3:]
            plot_key = (*(seen if shown is None else shown.key), view.window_s, end,
                        *(records.overlay_key if records is not None else ()))
            if plot_key != view.last_plot_key and plot_frame and live:
                view.last_plot_key = plot_key
                if shown is not None:
                    view.plots.update(view_snap, shown.window, None)  # a record has no comparison run
                else:
                    if (view.window_s, end) not in windows:
                        windows[view.window_s, end] = self.buffer.window(view.window_s, end_s=end)
                    view.plots.update(snap, windows[view.window_s, end], comparison)
                self.stats.plot_updates += 1
            if not text_frame:
                continue
            if shown is not None and records is not None:
                records.update_readout(view_snap, live_phase=snap["phase"])
            else:
                view.plots.update_readout(snap)
        if text_frame:
            if self.panel is not None:
                self.panel.update(snap)
            self.stats.text_frames += 1
        for controls in clients:
            controls.sync(snap)
        if self.classroom is not None:
            with self._clients_lock:
                operators = {cid: controls.operator for cid, controls in self._clients.items()}
            self.classroom.frame(snap, operators=operators, frame=self.stats.frames, plot_frame=plot_frame,
                                 text_frame=text_frame, now_s=now_s)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        if self._loader is not None:
            self._loader.stop()
        self.server.stop()


def start_dashboard(
    source: DashboardSource,
    *,
    host: str = "127.0.0.1",
    port: int = 8080,
    operator: bool = True,
    frame_rate_hz: float = FRAME_RATE_HZ,
    verbose: bool = False,
    check_token: TokenCheck | None = None,
    gate: HandshakeGate | None = None,
    records: RecordLibrary | None = None,
    seats: SeatDirectory | None = None,
) -> DashboardHandle:
    """Serve the dashboard for ``source`` on ``host:port`` (``port=0``: any free port).

    ``operator=False`` starts every browser as a read-only viewer. ``check_token`` (a
    yes/no checker, never the token) makes every browser start as a viewer with an
    "Operator token" field that unlocks its controls. Returns at once; the handle's
    ``port`` is the port actually bound (viser takes the next free one if ``port`` is taken).
    ``gate`` (web/gate.py) checks every HTTP request and websocket handshake first.
    ``records`` (web/records.py) gives every browser a "Recorded runs" folder to replay and
    overlay recorded runs in its own views. ``seats`` (web/seats.py) serves a class: a browser on
    a seat's path sees that seat alone, an operator's browser the overview of every seat.
    """
    with no_viser_banner():  # its URL lacks the gate's secret: the caller prints the right one
        if gate is not None:
            server = gated_viser_server(gate, host=host, port=port, verbose=verbose)
        else:
            server = viser.ViserServer(host=host, port=port, verbose=verbose)
    if check_token is not None:
        operator = False
    dashboard = Dashboard(server, source, operator=operator, frame_rate_hz=frame_rate_hz,
                          check_token=check_token, records=records, seats=seats)
    return DashboardHandle(server=server, port=server.get_port(), stats=dashboard.stats, _dashboard=dashboard)


def main(argv: list[str] | None = None) -> int:
    """Serve the dashboard over the fake source until interrupted."""
    from web.fake_source import FakeSource

    parser = argparse.ArgumentParser(description="flexarm dashboard over the fake source (development)")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8080)
    parser.add_argument("--viewer", action="store_true", help="read-only viewer mode")
    args = parser.parse_args(argv)
    source = FakeSource()
    handle = start_dashboard(source, host=args.host, port=args.port, operator=not args.viewer,
                             records=source.records)
    print(f"flexarm dashboard on http://{args.host}:{handle.port}/  (Ctrl-C to stop)")
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        handle.stop()
        source.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
