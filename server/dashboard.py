"""Starting the viser dashboard (web/) on top of the lab, when it is installed."""

from __future__ import annotations

import importlib
import logging
from html import escape
from typing import Any

from server.api.origin import AccessPolicy
from server.lab import Lab
from server.settings import Settings

log = logging.getLogger(__name__)


#: the dashboard's page: a browser must be in the session to open it (else a page that says how)
PAGE_PATHS = ("/", "/index.html")
#: what a refused browser reads on how to get in
WHERE_THE_URL_IS = ("<p>The dashboard opens through the URL <code>flexarm serve</code> printed when it started: "
                    "the line <code>flexarm: dashboard   http://&lt;host&gt;:&lt;port&gt;/?token=...</code> in "
                    "the terminal it runs in (the token changes at every start). A browser already in the "
                    "session also finds it as the Dashboard link on the API's root page.</p>")


def dashboard_gate(policy: AccessPolicy) -> Any:
    """The web.gate check for the dashboard's port: the API's Host and Origin checks on every
    request; the page and the websocket (which carries every button and slider) need the
    browser session of the printed dashboard URL."""
    from web.gate import GateAnswer, HandshakeRequest

    def gate(request: HandshakeRequest) -> GateAnswer | None:
        refusal = policy.check(method="GET", path=request.path, query=request.query, headers=request.headers,
                               websocket=request.websocket,
                               needs_session=request.websocket or request.path in PAGE_PATHS)
        if refusal is None:
            return None
        body = (f"<!doctype html><title>flexarm dashboard</title><h1>flexarm dashboard: {refusal.status}</h1>"
                f"<p>{escape(refusal.message)}</p>{WHERE_THE_URL_IS if refusal.status == 403 else ''}").encode()
        return GateAnswer(status=refusal.status, body=body, headers=refusal.headers)

    return gate


def start_dashboard_if_available(lab: Lab, settings: Settings, *, policy: AccessPolicy) -> Any:
    """Start ``web.dashboard.start_dashboard`` on a :class:`LabDashboardSource`; None if off/absent.

    ``policy`` (the API's) guards the dashboard's port too (:func:`dashboard_gate`)."""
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
    return dashboard.start_dashboard(LabDashboardSource(lab), host=settings.host,
                                     port=settings.dashboard_port, check_token=check,
                                     gate=dashboard_gate(policy), records=StoreRecordLibrary(lab.store))


def stop_dashboard(handle: Any) -> None:
    for name in ("stop", "close"):
        method = getattr(handle, name, None)
        if callable(method):
            method()
            return
