"""WS /api/stream: live telemetry as JSON, decimated to ``rate_hz`` (default 50 Hz).

Each connection samples the loop's shared memory on its own schedule, so a
client only ever costs its own messages. A client that does not take a message
within ``SEND_TIMEOUT_S`` is disconnected; one that is merely slow gets fewer
messages (always the newest sample, never a backlog).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from server.api.abort import abort
from server.jsonsafe import json_safe
from server.lab import Lab

router = APIRouter(prefix="/api", tags=["stream"])
SEND_TIMEOUT_S = 2.0
CLOSE_TIMEOUT_S = 1.0  # a closing handshake that takes longer is abandoned
MAX_RATE_HZ = 500.0


@router.websocket("/stream")
async def stream(websocket: WebSocket, rate_hz: float | None = None) -> None:
    """Messages ``{"type": "telemetry", "seq", "phase", "run_id", "t", "theta_m", ...,
    "timing": {...}}`` at ``rate_hz`` (0 < rate <= 500 Hz)."""
    lab: Lab = websocket.app.state.lab
    rate = rate_hz if rate_hz is not None else lab.settings.stream_rate_hz
    if not 0 < rate <= MAX_RATE_HZ:
        await websocket.close(code=1008, reason=f"rate_hz must be in (0, {MAX_RATE_HZ:g}] Hz")
        return
    await websocket.accept()
    period = 1.0 / rate
    seq = 0
    next_t = time.monotonic()
    try:
        while True:
            state = lab.state()
            seq += 1
            text = json.dumps({"type": "telemetry", "seq": seq, **json_safe(state)})
            await asyncio.wait_for(websocket.send_text(text), SEND_TIMEOUT_S)
            next_t = max(next_t + period, time.monotonic())  # slow client: skip, no backlog
            await asyncio.sleep(next_t - time.monotonic())
    except TimeoutError:  # a client that stopped reading (before OSError: TimeoutError is one)
        abort(websocket.scope)  # else the server closes it when the handler returns
        return
    except (WebSocketDisconnect, RuntimeError, OSError):  # OSError: client gone
        pass
    with contextlib.suppress(RuntimeError, TimeoutError):
        await asyncio.wait_for(websocket.close(), CLOSE_TIMEOUT_S)
