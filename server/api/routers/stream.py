"""WS /api/stream: live telemetry as JSON, decimated to ``rate_hz`` (default 50 Hz).

Each connection samples the loop's shared memory on its own schedule, so a
client only ever costs its own messages. A client that does not take a message
within ``SEND_TIMEOUT_S`` is disconnected; one that is merely slow gets fewer
messages (always the newest sample, never a backlog).

A second task per connection waits for the client's close: the sender waits on
it instead of sleeping, so a client that goes away ends its handler at once
(whatever the rate), and no handler outlives its connection by more than a
period (at most 1 s, the slowest rate).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import time

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from server.api.abort import abort
from server.jsonsafe import json_safe
from server.lab import Lab

router = APIRouter(prefix="/api", tags=["stream"])
SEND_TIMEOUT_S = 2.0
CLOSE_TIMEOUT_S = 1.0  # a closing handshake that takes longer is abandoned
#: 1 Hz: slowest useful telemetry, and so the longest a handler waits between looks at its client
MIN_RATE_HZ = 1.0
#: 500 Hz: one message per loop period at the shortest sample time (0.5 ms ... 2 ms: every 1-4 samples)
MAX_RATE_HZ = 500.0
POLICY_VIOLATION = 1008  # RFC 6455 close code for a request the server will not serve


def parse_rate(raw: str | None, default: float) -> float | str:
    """The rate in Hz, or the reason (for the close frame) why ``raw`` is not one."""
    if raw is None:
        rate = default
    else:
        try:
            rate = float(raw)
        except ValueError:
            rate = math.nan
    if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:  # also refuses NaN
        got = raw if raw is not None else f"{default:g} (the server's default)"
        return f"rate_hz must be in [{MIN_RATE_HZ:g}, {MAX_RATE_HZ:g}] Hz, got {got[:40]}"
    return rate


async def _until_disconnect(websocket: WebSocket) -> None:
    """Return when the client closes or goes away; what it sends otherwise is ignored."""
    while (await websocket.receive())["type"] != "websocket.disconnect":
        pass


@router.websocket("/stream")
async def stream(websocket: WebSocket, rate_hz: str | None = None) -> None:
    """Messages ``{"type": "telemetry", "seq", "phase", "run_id", "t", "theta_m", ...,
    "timing": {...}}`` at ``rate_hz`` (1 <= rate <= 500 Hz). A rate out of range is
    accepted and closed at once with code 1008 and a reason naming the range."""
    lab: Lab = websocket.app.state.lab
    rate = parse_rate(rate_hz, lab.settings.stream_rate_hz)
    await websocket.accept()  # before refusing: a close reason reaches the client only once open
    if isinstance(rate, str):
        with contextlib.suppress(RuntimeError, TimeoutError, OSError):
            await asyncio.wait_for(websocket.close(code=POLICY_VIOLATION, reason=rate), CLOSE_TIMEOUT_S)
        return
    period = 1.0 / rate
    seq = 0
    next_t = time.monotonic()
    closed = asyncio.ensure_future(_until_disconnect(websocket))
    try:
        while not closed.done():
            state = lab.state()
            seq += 1
            text = json.dumps({"type": "telemetry", "seq": seq, **json_safe(state)})
            await asyncio.wait_for(websocket.send_text(text), SEND_TIMEOUT_S)
            next_t = max(next_t + period, time.monotonic())  # slow client: skip, no backlog
            await asyncio.wait({closed}, timeout=max(0.0, next_t - time.monotonic()))
    except TimeoutError:  # a client that stopped reading (before OSError: TimeoutError is one)
        abort(websocket.scope)  # else the server closes it when the handler returns
        return
    except (WebSocketDisconnect, RuntimeError, OSError):  # OSError: client gone
        pass
    finally:
        client_closed = closed.done()
        closed.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await closed  # retrieve its outcome, so nothing is left pending or unreported
    if client_closed:
        return  # the client has closed: nothing left to say
    with contextlib.suppress(RuntimeError, TimeoutError, OSError):
        await asyncio.wait_for(websocket.close(), CLOSE_TIMEOUT_S)
