"""Scripts the dashboard runs in one browser's page, for what viser 1.1 has no API for
(reading back a uPlot zoom, an e-stop key that no focused control can swallow)."""

from __future__ import annotations

import viser
from viser import _messages


def run_js(client: viser.ClientHandle, source: str) -> None:
    """Run ``source`` in ``client``'s page (frame thread or connect callback only)."""
    # viser 1.1's message for page scripts (it sends plotly.js with it); web/gate.py pins 1.1
    client._websock_connection.queue_message(_messages.RunJavascriptMessage(source=source))
