"""The live Foxglove WebSocket server: ``foxglove.websocket.v1`` on ``websockets``, in a thread of its own.

Why not the Foxglove SDK's server (``foxglove.start_server``, foxglove-sdk 0.30.3): it gives no
hook into the handshake (its ServerListener sees subscriptions, not headers), so it accepts a
connection from a page of any site (measured: ``Origin: https://evil.example`` gets its
``serverInfo``), and the API's access rules (server/api/origin.py) cannot be applied; it also
negotiates only the ``foxglove.sdk.v1`` subprotocol. The subset here (server/live/protocol.py)
is what a viewer of a read-only live run needs.

Nothing here can make the loop or the pump wait: :class:`FoxgloveBridge` runs its own event
loop on its own thread and, at each tick (the stream's rate), calls ``poll`` (which reads the
loop's shared memory, server/live/sampler.py). Each client has its own bounded queue and sender
task: a slow client's queue drops its oldest frames (counted in :attr:`BridgeStats.dropped`), one
whose send does not complete within ``SEND_TIMEOUT_S`` is cut off, and neither delays the tick
or the other clients.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import logging
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response
from websockets.protocol import State
from websockets.typing import Subprotocol

from server.api.origin import AccessPolicy
from server.live import protocol as p
from server.live.sampler import LiveMessage

log = logging.getLogger(__name__)
#: frames queued per client: 256 ticks, 5 s at 50 Hz; a client further behind loses the oldest
QUEUE_FRAMES = 256
SEND_TIMEOUT_S = 2.0  # a client that takes no frame for this long is disconnected (as WS /api/stream)
MAX_CLIENT_MESSAGE = 1 << 16  # bytes: subscribe/unsubscribe are small
START_TIMEOUT_S = 10.0
CLOSE_TIMEOUT_S = 1.0  # at shutdown, a client that does not answer the close is dropped after this


@dataclass
class BridgeStats:
    """Counters since start: ``ticks``, frames ``sent`` and ``dropped`` (queue full: slow client),
    clients ``cut`` (a send timed out), clients ``refused`` at the handshake (access rules), and
    the longest tick (poll + fan-out) in µs."""

    ticks: int = 0
    sent: int = 0
    dropped: int = 0
    cut: int = 0
    refused: int = 0
    clients: int = 0
    max_tick_us: float = 0.0


class _Session:
    """One client: its subscriptions (subscription id -> channel id) and its outgoing frames."""

    def __init__(self, ws: ServerConnection, stats: BridgeStats) -> None:
        self.ws = ws
        self.stats = stats
        self.subs: dict[int, int] = {}
        self.frames: collections.deque[str | bytes] = collections.deque()
        self.control: collections.deque[str] = collections.deque(maxlen=QUEUE_FRAMES)  # serverInfo, status
        self.wake = asyncio.Event()

    def offer(self, frame: str | bytes) -> None:
        if len(self.frames) >= QUEUE_FRAMES:
            self.frames.popleft()  # the oldest goes: a viewer wants the newest
            self.stats.dropped += 1
        self.frames.append(frame)
        self.wake.set()

    def say(self, text: str) -> None:
        self.control.append(text)
        self.wake.set()

    async def send_forever(self) -> None:
        while True:
            await self.wake.wait()
            self.wake.clear()
            while self.control or self.frames:
                frame = self.control.popleft() if self.control else self.frames.popleft()
                try:
                    await asyncio.wait_for(self.ws.send(frame), SEND_TIMEOUT_S)
                except TimeoutError:
                    self.stats.cut += 1
                    self.ws.transport.abort()  # it stopped reading: drop it, not the others
                    return
                except ConnectionClosed:
                    return
                self.stats.sent += 1


class FoxgloveBridge:
    """A read-only ``foxglove.websocket.v1`` server publishing what ``poll`` returns at ``rate_hz``.

    Parameters
    ----------
    poll : returns the new messages at each tick (called on the bridge's thread only).
    channels : the advertised channels; a message's topic picks its channel.
    host, port : where to listen (port 0: any free port; :attr:`port` is the bound one).
    policy : the API's access rules, applied to every handshake.
    rate_hz : ticks per second [Hz].
    """

    def __init__(self, poll: Callable[[], list[LiveMessage]], *, channels: list[p.Channel], host: str, port: int,
                 policy: AccessPolicy, rate_hz: float, name: str = "flexarm",
                 metadata: dict[str, str] | None = None, max_per_address: int = 8, max_clients: int = 64,
                 max_total_rate_hz: float = 10_000.0) -> None:
        self.poll = poll
        self.channels = channels
        self._by_topic = {c.topic: c.id for c in channels}
        self.host, self.port = host, port
        self.policy = policy
        self.period_s = 1.0 / rate_hz
        self.name = name
        self.metadata = metadata or {}
        self.session_id = uuid.uuid4().hex
        self.stats = BridgeStats()
        self._sessions: set[_Session] = set()
        #: the telemetry caps (Settings.stream_max_*): every client gets every tick, so the summed
        #: rate caps the number of clients at max_total_rate_hz / rate_hz
        self.max_per_address = max_per_address
        by_rate = max(1, int(max_total_rate_hz / rate_hz))
        self.max_clients = min(max_clients, by_rate)
        self._cap_name = (f"stream_max_total={max_clients}" if max_clients <= by_rate else
                          f"stream_max_total_rate_hz={max_total_rate_hz:g} at {rate_hz:g} Hz each")
        #: connections let through the handshake and not yet ended (a burst of handshakes all pass
        #: the check before any handler runs: counting sessions alone would admit them all)
        self._admitted: dict[ServerConnection, str] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="foxglove-bridge", daemon=True)

    # ---- life ----
    def start(self) -> int:
        """Listen and start ticking; returns the bound port. OSError if it cannot bind."""
        self._thread.start()
        if not self._ready.wait(START_TIMEOUT_S):
            raise OSError(f"the Foxglove bridge did not start within {START_TIMEOUT_S:g} s")
        if self._error is not None:
            raise self._error
        return self.port

    def stop(self) -> None:
        loop, stop = self._loop, self._stop
        if loop is not None and stop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # its loop already ended
                loop.call_soon_threadsafe(stop.set)
        self._thread.join(timeout=5.0)

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # reported by start(); a later failure is logged
            if not self._ready.is_set():
                self._error = exc
                self._ready.set()
            else:
                log.exception("the Foxglove bridge stopped")

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        async with serve(self._handler, self.host, self.port, subprotocols=[Subprotocol(s) for s in p.SUBPROTOCOLS],
                         process_request=self._check, server_header=None, compression=None,
                         max_size=MAX_CLIENT_MESSAGE, close_timeout=CLOSE_TIMEOUT_S) as server:
            self.port = _bound_port(server)
            self._ready.set()
            ticker = asyncio.create_task(self._tick_forever())
            await self._stop.wait()
            ticker.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await ticker

    # ---- handshake and clients ----
    def _check(self, connection: ServerConnection, request: Request) -> Response | None:
        """The API's Host and Origin rules (reading needs no session, as ``GET /api/state``)."""
        headers: dict[str, list[str]] = {}
        for name, value in request.headers.raw_items():
            headers.setdefault(name.lower(), []).append(value)
        path, _, query = request.path.partition("?")
        refusal = self.policy.check(method="GET", path=path, query=query, headers=headers, websocket=True,
                                    needs_session=False)
        if refusal is None:
            return self._admit(connection)
        self.stats.refused += 1
        log.warning("Foxglove bridge refused a connection: %s", refusal.message)
        return connection.respond(403, refusal.message + "\n")

    def _admit(self, connection: ServerConnection) -> Response | None:
        """Let ``connection`` through unless a cap is reached (429 naming the cap and its value)."""
        self._admitted = {c: a for c, a in self._admitted.items() if c.state is not State.CLOSED}
        address = str(connection.remote_address[0]) if connection.remote_address else "?"
        mine = sum(1 for a in self._admitted.values() if a == address)
        if mine >= self.max_per_address:
            reason = (f"stream cap reached: {mine} Foxglove clients from this address "
                      f"(stream_max_per_credential={self.max_per_address})")
        elif len(self._admitted) >= self.max_clients:
            reason = f"stream cap reached: {len(self._admitted)} Foxglove clients open ({self._cap_name})"
        else:
            self._admitted[connection] = address
            return None
        self.stats.refused += 1
        return connection.respond(429, reason + "\n")

    async def _handler(self, ws: ServerConnection) -> None:
        session = _Session(ws, self.stats)
        self._sessions.add(session)
        self.stats.clients = len(self._sessions)
        sender = asyncio.create_task(session.send_forever())
        session.say(p.server_info(name=self.name, session_id=self.session_id, metadata=self.metadata))
        session.say(p.advertise(self.channels))
        try:
            async for message in ws:
                self._on_message(session, message)
        except ConnectionClosed:
            pass
        finally:
            self._admitted.pop(ws, None)
            self._sessions.discard(session)
            self.stats.clients = len(self._sessions)
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await sender

    def _on_message(self, session: _Session, message: str | bytes) -> None:
        if isinstance(message, bytes):
            session.say(p.status(p.WARNING, "binary client messages are not supported: this server only publishes"))
            return
        try:
            msg = p.parse_client_message(message)
        except ValueError as exc:
            session.say(p.status(p.WARNING, str(exc)))
            return
        if isinstance(msg, p.Unsubscribe):
            for sub_id in msg.subscription_ids:
                session.subs.pop(sub_id, None)
            return
        known = {c.id for c in self.channels}
        for sub_id, channel_id in msg.subscriptions:
            if channel_id not in known:
                session.say(p.status(p.ERROR, f"channel {channel_id} is not advertised (channels: {sorted(known)})"))
            elif sub_id in session.subs:
                session.say(p.status(p.ERROR, f"subscription id {sub_id} is already in use"))
            else:
                session.subs[sub_id] = channel_id

    # ---- publishing ----
    async def _tick_forever(self) -> None:
        next_t = time.monotonic()
        failing = False
        while True:
            started = time.perf_counter()
            try:
                self._publish(self.poll())
                failing = False
            except Exception:  # a bad look must not end the live view; logged once per spell
                if not failing:
                    log.exception("Foxglove bridge: a tick failed (logged once until a tick succeeds)")
                failing = True
            self.stats.ticks += 1
            self.stats.max_tick_us = max(self.stats.max_tick_us, (time.perf_counter() - started) * 1e6)
            next_t = max(next_t + self.period_s, time.monotonic())  # late: skip, no backlog
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))

    def _publish(self, messages: list[LiveMessage]) -> None:
        for msg in messages:
            channel_id = self._by_topic.get(msg.topic)
            if channel_id is None:
                continue
            for session in self._sessions:
                for sub_id, chan in session.subs.items():
                    if chan == channel_id:
                        session.offer(p.message_data(sub_id, msg.log_time_ns, msg.payload))


def _bound_port(server: Server) -> int:
    port: int = next(iter(server.sockets)).getsockname()[1]
    return port


def describe(bridge: FoxgloveBridge | None) -> dict[str, Any]:
    """The bridge's counters as a dict (for logs and tests)."""
    return {} if bridge is None else dict(vars(bridge.stats))
