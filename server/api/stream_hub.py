"""Telemetry fan-out for WS /api/stream: one producer encodes each frame once for every stream.

A single task on the API's event loop reads the lab's state at the highest rate any open stream
asked for, encodes it to JSON once, and offers it to the streams whose turn it is (each at its
own rate: a 50 Hz stream takes every tenth frame of a 500 Hz producer). A stream holds at most
one frame: a newer one replaces a frame its reader has not taken yet, so a slow reader is
decimated, never buffered. Without a stream the producer does not run.

:meth:`TelemetryHub.admit` applies the caps (``Settings.stream_max_per_credential``,
``stream_max_total``, ``stream_max_total_rate_hz``) before a stream is served: one over a cap
gets a reason naming the cap and its value, at once.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections import Counter
from dataclasses import dataclass, field

from server.lab import Lab
from server.settings import Settings

log = logging.getLogger(__name__)

#: the producer ticks at least this often while a stream is open [Hz], so a new stream waits at
#: most 20 ms for its first frame whatever the others' rates
MIN_TICK_HZ = 50.0
#: what every telemetry message starts with; the stream's own ``seq`` follows, then the state
_HEAD = '{"type": "telemetry", "seq": '


@dataclass(frozen=True)
class StreamCaps:
    """How many streams one credential and all together may hold, and their summed rate [msg/s]."""

    per_credential: int
    total: int
    total_rate_hz: float


def stream_caps(settings: Settings) -> StreamCaps:
    return StreamCaps(settings.stream_max_per_credential, settings.stream_max_total,
                      settings.stream_max_total_rate_hz)


@dataclass(eq=False)
class Subscription:
    """One admitted stream: its rate [Hz], its credential, and its one-frame slot."""

    credential: str
    rate_hz: float
    slot: int = -1  # the last frame slot (of its rate's grid) it was offered; a new stream gets one at the next tick
    frame: str | None = None  # the encoded state waiting to be sent (without the head and seq)
    dropped: int = 0  # frames replaced before the reader took them (it is slower than its rate)
    ready: asyncio.Event = field(default_factory=asyncio.Event)

    def offer(self, body: str) -> None:
        if self.frame is not None:
            self.dropped += 1
        self.frame = body
        self.ready.set()

    async def take(self) -> str | None:
        """The newest frame, waiting for one if none is there; None when woken by :meth:`wake`."""
        await self.ready.wait()
        self.ready.clear()
        body, self.frame = self.frame, None
        return body

    def wake(self) -> None:
        """End a :meth:`take` that waits (its client went away)."""
        self.ready.set()


def message(seq: int, body: str) -> str:
    """The telemetry message number ``seq`` of a stream, from a frame's encoded state (``{...}``)."""
    return f"{_HEAD}{seq}, {body[1:]}" if len(body) > 2 else f"{_HEAD}{seq}}}"


class TelemetryHub:
    """Admits streams under :class:`StreamCaps` and feeds them from one producer task."""

    def __init__(self, lab: Lab, caps: StreamCaps) -> None:
        self.lab = lab
        self.caps = caps
        self.subscriptions: list[Subscription] = []
        self.frames_encoded = 0
        self.refused: Counter[str] = Counter()  # by cap name
        self._producer: asyncio.Task[None] | None = None
        self._epoch = time.monotonic()  # of every stream's frame grid: slots never restart

    # ---- admission (on the event loop, so no two admissions interleave) ----
    def admit(self, credential: str, rate_hz: float) -> Subscription | str:
        """A subscription, or the reason (at most 123 bytes: a close frame's limit) it is refused."""
        caps = self.caps
        mine = sum(1 for s in self.subscriptions if s.credential == credential)
        committed = sum(s.rate_hz for s in self.subscriptions)
        if mine >= caps.per_credential:
            self.refused["per_credential"] += 1
            return (f"stream cap reached: {mine} streams open for this credential "
                    f"(stream_max_per_credential={caps.per_credential})")
        if len(self.subscriptions) >= caps.total:
            self.refused["total"] += 1
            return f"stream cap reached: {len(self.subscriptions)} streams open (stream_max_total={caps.total})"
        if committed + rate_hz > caps.total_rate_hz:
            self.refused["total_rate"] += 1
            return (f"stream cap reached: {committed:g} msg/s taken, {rate_hz:g} more exceeds "
                    f"stream_max_total_rate_hz={caps.total_rate_hz:g}")
        sub = Subscription(credential, rate_hz)
        self.subscriptions.append(sub)
        if self._producer is None or self._producer.done():
            self._producer = asyncio.get_running_loop().create_task(self._produce(), name="telemetry-producer")
        return sub

    def release(self, sub: Subscription) -> None:
        with contextlib.suppress(ValueError):
            self.subscriptions.remove(sub)

    async def close(self) -> None:
        task, self._producer = self._producer, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    # ---- the producer ----
    def _encode(self) -> str:
        """The state as ``GET /api/state`` shows it (NaN as null), by pydantic's own serializer: a
        tenth of the cost of ``json.dumps(json_safe(state))`` (0.1 ms against 0.7 ms here)."""
        self.frames_encoded += 1
        return self.lab.state_model().model_dump_json(exclude_unset=True)

    async def _produce(self) -> None:
        """Tick at twice the fastest stream's rate (at least ``MIN_TICK_HZ``), encode a frame once when
        any stream is due and offer it to those; end when no stream is open.

        A stream of rate r is due once per slot of the grid k / r s from the hub's epoch, so streams of
        one rate are due at the same ticks and share their frames; ticking at twice the rate catches
        every slot although the event loop's timers round up to the millisecond (one tick per slot
        served a 500 Hz stream 366-393 msg/s on an idle machine). A tick late by whole slots gives one
        frame, not a burst.
        """
        next_tick = time.monotonic()
        while self.subscriptions:
            tick_s = 0.5 / max(MIN_TICK_HZ, max(s.rate_hz for s in self.subscriptions))
            since = time.monotonic() - self._epoch
            due = []
            for sub in self.subscriptions:
                slot = int(since * sub.rate_hz)
                if slot > sub.slot:
                    sub.slot = slot
                    due.append(sub)
            if due:
                try:
                    body = self._encode()
                except Exception:  # a state that cannot be read this tick: try the next one
                    log.exception("telemetry frame not encoded")
                else:
                    for sub in due:
                        sub.offer(body)
            # on a fixed grid: the event loop's timers round up to the millisecond, so a tick that
            # waited from "now" would run every 2.3-4 ms at 500 Hz (250 msg/s measured); a tick a
            # whole tick behind skips ahead instead (no burst)
            next_tick += tick_s
            now = time.monotonic()
            if next_tick < now - tick_s:
                next_tick = now
            await asyncio.sleep(max(0.0, next_tick - now))
