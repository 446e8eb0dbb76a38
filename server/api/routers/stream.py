"""WS /api/stream: live telemetry as JSON, decimated to ``rate_hz`` (default 50 Hz).

Streams are admitted under caps (per credential, in total, and on their summed rate:
:class:`~server.api.stream_hub.TelemetryHub`); one over a cap is refused before the upgrade with
HTTP 429 and a body naming the cap and its value (a server without the denial extension accepts
and closes it with code 1013 and that reason). The hub encodes each frame once for every stream; a
handler only adds its ``seq`` and sends. During a realtime run a stream is sent the loop's own
samples (each one due at its rate, none skipped). A client that does not take a message within
``SEND_TIMEOUT_S`` is disconnected; one that is merely slow gets fewer messages (a stream holds
the frames of at most ``stream_hub.HOLD_S``, the oldest go first: never a backlog beyond it).

A second task per connection waits for the client's close: the sender waits on
it instead of sleeping, so a client that goes away ends its handler at once
(whatever the rate), and no handler outlives its connection by more than a
period (at most 1 s, the slowest rate).
"""

from __future__ import annotations

import asyncio
import contextlib
import math

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from fastapi.responses import PlainTextResponse

from server.api.abort import abort
from server.api.origin import AccessPolicy, scope_headers
from server.api.seat_scope import seat_of
from server.api.stream_hub import Subscription, TelemetryHub, message
from server.lab import LabService

router = APIRouter(prefix="/api", tags=["stream"])
SEND_TIMEOUT_S = 2.0
CLOSE_TIMEOUT_S = 1.0  # a closing handshake that takes longer is abandoned
#: 1 Hz: slowest useful telemetry, and so the longest a handler waits between looks at its client
MIN_RATE_HZ = 1.0
#: 500 Hz: one message per loop period at the shortest sample time (0.5 ms ... 2 ms: every 1-4 samples)
MAX_RATE_HZ = 500.0
POLICY_VIOLATION = 1008  # RFC 6455 close code for a request the server will not serve
TRY_AGAIN_LATER = 1013  # RFC 6455 close code: the server is at a cap; a later try may be served


def credential_of(websocket: WebSocket) -> str:
    """Whom a stream counts against: the operator token or the browser session when the request
    carries a valid one, else the client's address (token-less readers on this machine: one)."""
    seat = seat_of(websocket)
    if seat is not None:
        return f"seat:{seat.id}"
    checker = websocket.app.state.check_token
    auth = websocket.headers.get("authorization", "")
    scheme, _, token = auth.partition(" ")
    if checker is not None and scheme.lower() == "bearer" and token and checker(token.strip()):
        return "operator"
    policy: AccessPolicy = websocket.app.state.access
    if policy.has_session(scope_headers(websocket.scope)):
        return "browser-session"
    client = websocket.client
    return f"address:{client.host if client is not None else '?'}"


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


async def _deny(websocket: WebSocket, reason: str) -> None:
    """429 before the upgrade: no handshake, no close frame to wait for (a flood costs the least)."""
    if "websocket.http.response" not in websocket.scope.get("extensions", {}):
        await _refuse(websocket, TRY_AGAIN_LATER, reason)
        return
    with contextlib.suppress(RuntimeError, OSError):
        await websocket.send_denial_response(PlainTextResponse(reason + "\n", status_code=429,
                                                               headers={"Retry-After": "1"}))


async def _refuse(websocket: WebSocket, code: int, reason: str) -> None:
    await websocket.accept()  # before refusing: a close reason reaches the client only once open
    with contextlib.suppress(RuntimeError, TimeoutError, OSError):
        await asyncio.wait_for(websocket.close(code=code, reason=reason), CLOSE_TIMEOUT_S)


@router.websocket("/stream")
async def stream(websocket: WebSocket, rate_hz: str | None = None) -> None:
    """Messages ``{"type": "telemetry", "seq", "phase", "run_id", "t", "theta_m", ...,
    "timing": {...}}`` at ``rate_hz`` (1 <= rate <= 500 Hz). A rate out of range is
    accepted and closed at once with code 1008 and a reason naming the range; a stream over
    a cap (``stream_max_per_credential``, ``stream_max_total``, ``stream_max_total_rate_hz``)
    is answered 429 before the upgrade, the body naming the cap and its value."""
    lab: LabService = websocket.app.state.lab
    seat = seat_of(websocket)  # a seat's secret: that seat's own stream, nothing of the arm's
    hub: TelemetryHub = websocket.app.state.seat_hubs[seat.id] if seat is not None else websocket.app.state.telemetry
    rate = parse_rate(rate_hz, lab.settings.stream_rate_hz)
    if isinstance(rate, str):
        await _refuse(websocket, POLICY_VIOLATION, rate)
        return
    sub = hub.admit(credential_of(websocket), rate)
    if isinstance(sub, str):
        await _deny(websocket, sub)
        return
    try:
        await websocket.accept()
        await _serve(websocket, sub)
    finally:
        hub.release(sub)


async def _serve(websocket: WebSocket, sub: Subscription) -> None:
    seq = 0
    closed = asyncio.ensure_future(_until_disconnect(websocket))
    closed.add_done_callback(lambda _: sub.wake())  # a client that goes away ends the wait for a frame
    try:
        while not closed.done():
            body = await sub.take()
            if body is None or closed.done():
                continue
            seq += 1
            async with asyncio.timeout(SEND_TIMEOUT_S):  # a timer, not a task per message (wait_for)
                await websocket.send_text(message(seq, body))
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
