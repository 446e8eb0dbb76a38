"""Starting the viser dashboard (web/) on top of the lab, when it is installed."""

from __future__ import annotations

import collections
import importlib
import logging
import time
from collections.abc import Callable
from html import escape
from typing import Any

from server.api.origin import AccessPolicy
from server.lab import LabService
from server.seats import Classroom
from server.settings import Settings

log = logging.getLogger(__name__)


#: the dashboard's page: a browser must be in the session to open it (else a page that says how)
PAGE_PATHS = ("/", "/index.html")
#: what a refused browser reads on how to get in
WHERE_THE_URL_IS = ("<p>The dashboard opens through the URL <code>flexarm serve</code> printed when it started: "
                    "the line <code>flexarm: dashboard   http://&lt;host&gt;:&lt;port&gt;/?token=...</code> in "
                    "the terminal it runs in (the token changes at every start). A browser already in the "
                    "session also finds it as the Dashboard link on the API's root page.</p>")


NO_SEAT = (b"<!doctype html><title>flexarm seat</title><h1>flexarm: no seat with that secret here</h1>"
           b"<p>Open the URL your instructor gave you (the secrets are new at every start of the server).</p>")

#: a websocket let through the gate counts against the cap for this long [s] before viser lists
#: it as a client: a burst of handshakes all pass the gate before the first registers
PENDING_S = 1.0


class ClientCap:
    """At most ``limit`` viser clients (``Settings.stream_max_total``): those viser lists plus those
    let through in the last ``PENDING_S`` (counted twice for that second at most: a refusal near
    the cap during a burst says to try again, it never admits past it)."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.clients: Callable[[], int] = lambda: 0  # set once the viser server exists
        self._admitted: collections.deque[float] = collections.deque()

    def refusal(self) -> str | None:
        now = time.monotonic()
        while self._admitted and self._admitted[0] < now - PENDING_S:
            self._admitted.popleft()
        count = self.clients() + len(self._admitted)
        if count >= self.limit:
            return f"stream cap reached: {count} dashboard clients open (stream_max_total={self.limit})"
        self._admitted.append(now)
        return None


def dashboard_gate(policy: AccessPolicy, cap: ClientCap | None = None, *,
                   is_seat_secret: Callable[[str], bool] | None = None) -> Any:
    """The web.gate check for the dashboard's port: the API's Host and Origin checks on every
    request; the page and the websocket (which carries every button and slider) need the
    browser session of the printed dashboard URL; a websocket past ``cap`` gets a 429 naming it.
    (Every viewer of a class shares the printed URL's session: one credential, so only the total
    applies here.) A seat's view, ``/seat/<secret>`` (web/seats.py), needs that seat's secret
    (``is_seat_secret``) instead of the session: its page is viser's, its websocket the seat's alone."""
    from web.gate import GateAnswer, HandshakeRequest
    from web.seats import seat_secret, viser_page

    def gate(request: HandshakeRequest) -> GateAnswer | None:
        secret = seat_secret(request.path)
        seat = secret is not None and is_seat_secret is not None and is_seat_secret(secret)
        if request.path.startswith("/seat/") and not seat:
            return GateAnswer(status=404, body=NO_SEAT)
        refusal = policy.check(method="GET", path=request.path, query=request.query, headers=request.headers,
                               websocket=request.websocket,
                               needs_session=not seat and (request.websocket or request.path in PAGE_PATHS))
        if refusal is None and seat and not request.websocket:
            return GateAnswer(status=200, body=viser_page(), headers=(("Cache-Control", "no-store"),))
        if refusal is None:
            over = cap.refusal() if cap is not None and request.websocket else None
            if over is None:
                return None
            return GateAnswer(status=429, body=over.encode(), content_type="text/plain; charset=utf-8",
                              headers=(("Retry-After", "1"),))
        body = (f"<!doctype html><title>flexarm dashboard</title><h1>flexarm dashboard: {refusal.status}</h1>"
                f"<p>{escape(refusal.message)}</p>{WHERE_THE_URL_IS if refusal.status == 403 else ''}").encode()
        return GateAnswer(status=refusal.status, body=body, headers=refusal.headers)

    return gate


def start_dashboard_if_available(lab: LabService, settings: Settings, *, policy: AccessPolicy,
                                 classroom: Classroom | None = None,
                                 rig_status: Callable[[], dict[str, Any]] | None = None,
                                 seat_rig: Callable[[str], dict[str, Any]] | None = None) -> Any:
    """Start ``web.dashboard.start_dashboard`` on a :class:`LabDashboardSource`; None if off/absent.

    ``policy`` (the API's) guards the dashboard's port too (:func:`dashboard_gate`). With a
    ``classroom`` each seat has its view at ``/seat/<secret>`` and operators get the overview (with the
    class's shared rig's line from ``rig_status``, the rig desk's whole-queue status; each seat's view its
    place from ``seat_rig``)."""
    if not settings.dashboard_port:
        return None
    try:
        dashboard = importlib.import_module("web.dashboard")
    except ModuleNotFoundError as exc:
        log.warning("dashboard not available (%s); the API runs without it", exc)
        return None
    from server.api.auth import TokenChecker
    from server.dashboard_source import LabDashboardSource
    from server.records.library import StoreRecordLibrary

    check = TokenChecker(settings.operator_token) if settings.operator_token else None
    cap = ClientCap(settings.stream_max_total)
    seats = None
    if classroom is not None:
        from server.seats.dashboard import ClassDirectory
        seats = ClassDirectory(classroom, rig_status, seat_rig)
    handle = dashboard.start_dashboard(
        LabDashboardSource(lab), host=settings.host, port=settings.dashboard_port, check_token=check,
        gate=dashboard_gate(policy, cap, is_seat_secret=None if classroom is None else (
            lambda secret: classroom.seat_of_token(secret) is not None)),
        records=StoreRecordLibrary(lab.store), seats=seats)
    cap.clients = lambda: len(handle.server.get_clients())
    return handle


def stop_dashboard(handle: Any) -> None:
    for name in ("stop", "close"):
        method = getattr(handle, name, None)
        if callable(method):
            method()
            return
