"""Starting the viser dashboard (web/) on top of the lab, when it is installed."""

from __future__ import annotations

import importlib
import logging
from typing import Any

from server.lab import Lab
from server.settings import Settings

log = logging.getLogger(__name__)


def start_dashboard_if_available(lab: Lab, settings: Settings) -> Any:
    """Start ``web.dashboard.start_dashboard`` on a :class:`LabDashboardSource`; None if off/absent."""
    if not settings.dashboard_port:
        return None
    try:
        dashboard = importlib.import_module("web.dashboard")
    except ModuleNotFoundError as exc:
        log.warning("dashboard not available (%s); the API runs without it", exc)
        return None
    from server.api.auth import TokenChecker
    from server.dashboard_source import LabDashboardSource

    check = TokenChecker(settings.operator_token) if settings.operator_token else None
    return dashboard.start_dashboard(LabDashboardSource(lab), host=settings.host,
                                     port=settings.dashboard_port, check_token=check)


def stop_dashboard(handle: Any) -> None:
    for name in ("stop", "close"):
        method = getattr(handle, name, None)
        if callable(method):
            method()
            return
