"""A class on the dashboard: each seat's live view, and the instructor's overview of every seat.

A student's browser opens ``/seat/<secret>`` on the dashboard's port (the server's gate answers
it with viser's page); viser's page then opens its websocket on the same path, so the handshake
names the seat (:func:`client_path`). The dashboard gives that browser views of its own, fed by
that seat's source alone (:class:`SeatViews`): the arm in 3D, the plots, the controller, the run
controls and the e-stop of its seat, and nothing of the other seats or of the ordinary arm.

An operator's browser gets the overview (:class:`Overview`): every seat's state, identified ω0
against the truth and tracking error in a large table, refreshed at ``OVERVIEW_EVERY`` frames,
and each seat's live view one click away (a link that opens that seat's view in a new tab).

web/ never imports server/: the server hands the dashboard a :class:`SeatDirectory`.
"""

from __future__ import annotations

import html
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, TypedDict
from urllib.parse import quote, unquote

import viser

from web import slider_style
from web.controls import ClientControls
from web.display import ClientView
from web.panel import ControllerPanel
from web.plots import TelemetryBuffer
from web.safety import Freshness, SafetyBar
from web.source import DashboardSource, FloatArray, Snapshot

#: where a seat's view is: ``/seat/<its secret>`` on the dashboard's port (page and websocket)
SEAT_PATH = "/seat/"
#: the overview is rebuilt every this many frames: 3 Hz at the dashboard's 30 Hz (>= 2 Hz asked)
OVERVIEW_EVERY = 10
#: what a seat's page never shows: its tip mass is hidden (identify omega0 instead)
HIDDEN_KEYS = ("plant.tip_mass",)


class SeatRow(TypedDict):
    """One seat in the overview: ``id``, ``student`` (None: unnamed), ``state`` (a phase), the
    latest ``omega0_estimate`` and the ``true_omega0`` [rad/s], ``tracking_error`` [rad] (tip
    minus reference), and ``secret`` (for the link to its view)."""

    id: str
    student: str | None
    state: str
    omega0_estimate: float | None
    true_omega0: float | None
    tracking_error: float | None
    secret: str


class SeatDirectory(Protocol):
    """What the dashboard asks of a class (the server's :class:`~server.seats.Classroom`)."""

    def seat_of(self, secret: str) -> tuple[str, DashboardSource] | None:
        """The seat (its id and its source) whose secret ``secret`` is, or None."""
        ...

    def rows(self) -> list[SeatRow]:
        """Every seat, in order, as the instructor's overview shows it."""
        ...

    def rig_line(self) -> str | None:
        """The class's shared rig in one line (in service or why not, who holds it, who waits); None: no rig."""
        ...

    def rig_of(self, seat_id: str) -> str | None:
        """Seat ``seat_id``'s place at the shared rig in one line (its countdown in its slot); None: no rig.
        Asked while a browser shows the seat: that browser is the seat in contact."""
        ...


def seat_path(secret: str) -> str:
    """The path of the seat view of ``secret`` (URL-quoted)."""
    return SEAT_PATH + quote(secret, safe="")


def seat_secret(path: str) -> str | None:
    """The secret in a seat view's path (``/seat/<secret>``, a trailing ``/`` allowed), else None."""
    if not path.startswith(SEAT_PATH):
        return None
    quoted = path[len(SEAT_PATH):].rstrip("/")
    return unquote(quoted) if quoted and "/" not in quoted else None


def client_path(server: viser.ViserServer, client_id: int) -> str | None:
    """The path (query left off) ``client_id``'s websocket was opened on; None if it is not connected.
    viser 1.1's page opens its websocket on the page's own path (web/gate.py pins 1.1)."""
    connection = server._websock_server._live_connections.get(client_id)  # viser 1.1: no public API
    path = getattr(getattr(connection, "request", None), "path", None)
    return None if path is None else str(path).partition("?")[0]


def viser_page() -> bytes:
    """viser's page (self-contained: its scripts and styles inline), which a seat's path serves."""
    return (Path(viser.__file__).resolve().parent / "client" / "build" / "index.html").read_bytes()


def _fmt(value: float | None, spec: str) -> str:
    return "–" if value is None or not math.isfinite(value) else format(value, spec)


def overview_html(rows: list[SeatRow], rig: str | None = None) -> str:
    """The instructor's table: large type for a projector, one row per seat, a link to its view; above it
    the shared rig's line (``rig``), if the class has one."""
    head = ("<tr><th>seat</th><th>student</th><th>state</th><th>ω0 identified</th><th>ω0 true</th>"
            "<th>error</th><th>tip error</th><th></th></tr>")
    body = []
    for row in rows:
        est, true = row["omega0_estimate"], row["true_omega0"]
        off = _fmt(100.0 * (est - true) / true, "+.1f") + " %" if est is not None and true else "–"
        err = row["tracking_error"]
        body.append(
            f'<tr data-testid="overview-{html.escape(row["id"])}"><td><b>{html.escape(row["id"])}</b></td>'
            f"<td>{html.escape(row['student'] or '')}</td><td>{html.escape(row['state'])}</td>"
            f"<td>{_fmt(est, '.2f')}</td><td>{_fmt(true, '.2f')}</td><td>{off}</td>"
            f"<td>{_fmt(None if err is None else 1e3 * err, '+.1f')} mrad</td>"
            f'<td><a href="{html.escape(seat_path(row["secret"]))}" target="_blank" rel="noopener">open</a></td></tr>')
    return ('<div style="font-size:1.05em;line-height:1.35" data-testid="overview">'
            + (f'<div data-testid="overview-rig"><b>Rig:</b> {html.escape(rig)}</div>' if rig else "")
            + f"<div>{len(rows)} seats; ω0 in rad/s; open shows the seat's live view</div>"
            '<table style="border-collapse:collapse;width:100%" cellpadding="3">'
            f"{head}{''.join(body)}</table></div>")


class Overview:
    """The instructor's folder of one operator browser (hidden, and empty, for a viewer)."""

    def __init__(self, gui: viser.GuiApi, *, order: float, visible: bool) -> None:
        self._folder = gui.add_folder("Class overview", order=order, visible=visible)
        with self._folder:
            self._table = gui.add_html("")
        self.visible = visible

    def update(self, rows: list[SeatRow], *, operator: bool, rig: str | None = None) -> None:
        """Show ``rows`` (and the ``rig`` line) if the browser is an operator's, else nothing (frame thread)."""
        if operator != self.visible:
            self.visible = self._folder.visible = operator
        content = overview_html(rows, rig) if operator else ""  # a viewer's page never gets the secrets
        if self._table.content != content:
            self._table.content = content


def rig_html(line: str | None) -> str:
    """A seat's rig line as the seat's view shows it (nothing without a shared rig)."""
    if not line:
        return ""
    return f'<div style="font-size:1.2em" data-testid="seat-rig"><b>Rig:</b> {html.escape(line)}</div>'


def seat_label_html(seat_id: str) -> str:
    return (f'<div style="font-size:1.4em;font-weight:600" data-testid="seat-label">{html.escape(seat_id)}: '
            "your own arm (its tip mass is hidden: identify its ω0)</div>")


@dataclass
class SeatClient:
    """One browser's views of one seat."""

    seat_id: str
    label: viser.GuiHtmlHandle
    rig: viser.GuiHtmlHandle  # its place at the shared rig (SeatDirectory.rig_of), empty without one
    safety: SafetyBar
    panel: ControllerPanel
    controls: ClientControls
    view: ClientView


@dataclass
class SeatFeed:
    """What the frame thread keeps of one seat's source: its samples and its staleness."""

    source: DashboardSource
    buffer: TelemetryBuffer = field(default_factory=TelemetryBuffer)
    freshness: Freshness = field(default_factory=Freshness)


class SeatViews:
    """The seat browsers of one dashboard: built, updated and forgotten on its frame thread."""

    def __init__(self, rig_of: Callable[[str], str | None] = lambda seat_id: None) -> None:
        self._rig_of = rig_of
        self._clients: dict[int, SeatClient] = {}
        self._feeds: dict[str, SeatFeed] = {}
        self._lock = threading.Lock()

    def add(self, client: viser.ClientHandle, seat_id: str, source: DashboardSource, *,
            exaggeration: float, window_s: float) -> None:
        """Build ``client``'s views of seat ``seat_id`` (frame thread). A seat's browser drives
        its own seat: it is that seat's operator."""
        slider_style.install(client)
        feed = self._feeds.setdefault(seat_id, SeatFeed(source))
        safety = SafetyBar(client, feed.source, operator=True)
        label = client.gui.add_html(seat_label_html(seat_id), order=-1.0)
        rig = client.gui.add_html("", order=-0.5)
        panel = ControllerPanel(client.gui, status_order=0.0, panel_order=5.0)
        controls = ClientControls(client.gui, feed.source, operator=True, order=10.0, hidden=HIDDEN_KEYS)
        view = ClientView.build(client, exaggeration=exaggeration, window_s=window_s)
        with self._lock:
            self._clients[client.client_id] = SeatClient(seat_id, label, rig, safety, panel, controls, view)

    def remove(self, client_id: int) -> None:
        with self._lock:
            gone = self._clients.pop(client_id, None)
            if gone is not None and not any(c.seat_id == gone.seat_id for c in self._clients.values()):
                self._feeds.pop(gone.seat_id, None)  # no browser left on it: nothing to read

    def seat_of_client(self, client_id: int) -> str | None:
        with self._lock:
            client = self._clients.get(client_id)
        return None if client is None else client.seat_id

    def frame(self, *, frame: int, plot_frame: bool, text_frame: bool, now_s: float) -> None:
        """Read each watched seat's source once and update its browsers (frame thread)."""
        with self._lock:
            clients = list(self._clients.values())
            feeds = dict(self._feeds)
        for seat_id, feed in feeds.items():
            mine = [c for c in clients if c.seat_id == seat_id]
            if mine:
                self._frame_seat(feed, mine, frame=frame, plot_frame=plot_frame, text_frame=text_frame, now_s=now_s)
                if text_frame:
                    content = rig_html(self._rig_of(seat_id))
                    for client in mine:
                        if client.rig.content != content:
                            client.rig.content = content

    def _frame_seat(self, feed: SeatFeed, clients: list[SeatClient], *, frame: int, plot_frame: bool,
                    text_frame: bool, now_s: float) -> None:
        snap = feed.source.snapshot()
        buffer = feed.buffer
        if snap["run_id"] != buffer.run_id:
            buffer.clear(snap["run_id"])
        last_seq, chunk = feed.source.telemetry(buffer.last_seq)
        buffer.extend(last_seq, chunk)
        banner = feed.freshness.banner(snap, last_seq=buffer.last_seq, now_s=now_s)
        windows: dict[tuple[float, float | None], dict[str, FloatArray]] = {}
        key = (snap["run_id"], buffer.last_seq, len(buffer), len(snap["identifications"]))
        for client in clients:
            view = client.view
            client.safety.sync(snap, banner=banner, frame=frame)
            view.read_settings()
            if view.framed_for[0] > 0:
                client.safety.fit(view.framed_for[0])
            live = view.tick_scope(snap)
            pose = (snap["theta_m"], snap["theta_t"], snap["theta_t_ref"], view.exaggeration)
            if pose != view.last_pose:
                view.last_pose = pose
                view.scene.update(*pose[:3], exaggeration=pose[3])
            end = view.window_end(run_id=snap["run_id"], t_end=buffer.t_end)
            plot_key = (*key, view.window_s, end)
            if plot_frame and live and plot_key != view.last_plot_key:
                view.last_plot_key = plot_key
                if (view.window_s, end) not in windows:
                    windows[view.window_s, end] = buffer.window(view.window_s, end_s=end)
                view.plots.update(snap, windows[view.window_s, end], None)  # a seat has no comparison run
            if text_frame:
                view.plots.update_readout(snap)
                client.panel.update(snap)
            client.controls.sync(snap)



class ClassViews:
    """What a class adds to a dashboard (frame thread): seat browsers get :class:`SeatViews`; the
    ordinary arm's browsers each get their own status and controller panel (in a class the shared
    GUI would reach the seats' browsers too) and, an operator's, the :class:`Overview`."""

    def __init__(self, server: viser.ViserServer, directory: SeatDirectory, *, overview: bool) -> None:
        self.server, self.directory = server, directory
        self.overview = overview  # only with an operator token (the overview links every seat's secret)
        self.seats = SeatViews(directory.rig_of)
        self._paths: dict[int, str | None] = {}  # each browser's websocket path, noted as it connects
        self._paths_lock = threading.Lock()
        self._panels: dict[int, ControllerPanel] = {}
        self._overviews: dict[int, Overview] = {}
        self._rows: list[SeatRow] = []
        self._rig: str | None = None  # the shared rig's line (SeatDirectory.rig_line)

    def note_connect(self, client: viser.ClientHandle) -> None:
        """Note the path ``client`` connected on (viser's connect callback: the connection is live)."""
        path = client_path(self.server, client.client_id)
        with self._paths_lock:
            self._paths[client.client_id] = path

    def admit_seat(self, client: viser.ClientHandle, *, exaggeration: float, window_s: float) -> bool:
        """Build ``client``'s seat views if it opened a seat's path; False if it opened another. It
        fails closed: a browser whose path is unknown, or a seat path with a secret no seat has (the
        gate refuses those), gets nothing (True)."""
        with self._paths_lock:
            path = self._paths.pop(client.client_id, None)
        if path is None:
            return True
        secret = seat_secret(path)
        if secret is None:
            return path.startswith(SEAT_PATH)  # a seat path without a secret gets nothing
        found = self.directory.seat_of(secret)
        if found is not None:
            self.seats.add(client, found[0], found[1], exaggeration=exaggeration, window_s=window_s)
        return True

    def add_ordinary(self, client: viser.ClientHandle, *, operator: bool) -> None:
        self._panels[client.client_id] = ControllerPanel(client.gui, status_order=0.0, panel_order=5.0)
        if self.overview:
            self._overviews[client.client_id] = Overview(client.gui, order=4.0, visible=operator)

    def forget(self, client_id: int) -> None:
        self.seats.remove(client_id)
        with self._paths_lock:
            self._paths.pop(client_id, None)
        self._panels.pop(client_id, None)
        self._overviews.pop(client_id, None)

    def frame(self, snap: Snapshot, *, operators: dict[int, bool], frame: int, plot_frame: bool,
              text_frame: bool, now_s: float) -> None:
        """Update the seat browsers, the ordinary browsers' panels (``snap``, the arm's) and the
        operators' overviews; ``operators`` maps each ordinary browser to whether it is one."""
        self.seats.frame(frame=frame, plot_frame=plot_frame, text_frame=text_frame, now_s=now_s)
        if text_frame:
            for panel in list(self._panels.values()):
                panel.update(snap)
        if frame % OVERVIEW_EVERY:
            return
        overviews = [(cid, o) for cid, o in list(self._overviews.items()) if cid in operators]
        if any(operators[cid] for cid, _ in overviews):
            self._rows, self._rig = self.directory.rows(), self.directory.rig_line()
        for client_id, overview in overviews:
            overview.update(self._rows, operator=operators[client_id], rig=self._rig)
