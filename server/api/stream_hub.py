"""Telemetry fan-out for WS /api/stream: one producer encodes each frame once for every stream.

A producer thread (not a task: the event loop's timers round up to the millisecond and any
request handler delays them) sleeps to absolute deadlines at the fastest open stream's rate.
During a realtime run the streams are fed the loop's own samples, read from the shared ring: a
stream of rate r gets each sample that opens a new slot k / r of run time (at 500 Hz and Ts =
2 ms, every sample), so a tick that comes late sends every sample that fell due meanwhile, none
is skipped and none sent twice. Otherwise (no run, a fast run, the loop gone) the state is sent
on the wall clock's slots k / r, a late tick making up the slots it missed. Each due sample is
encoded to JSON once for all streams due on it, and a tick's frames reach the event loop in one
``call_soon_threadsafe``. A stream holds the frames of at most ``HOLD_S`` of its rate: a
handler the event loop runs late loses nothing, a reader slower than its rate loses the oldest
(decimated, never buffered without bound). Without a stream the producer waits.

:meth:`TelemetryHub.admit` applies the caps (``Settings.stream_max_per_credential``,
``stream_max_total``, ``stream_max_total_rate_hz``) before a stream is served: one over a cap
gets a reason naming the cap and its value, at once.
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from pydantic import BaseModel

from server.rt.shared import RING_INDEX
from server.settings import Settings

log = logging.getLogger(__name__)

#: the producer ticks at least this often while a stream is open [Hz], so a new stream waits at
#: most 20 ms for its first frame whatever the others' rates
MIN_TICK_HZ = 50.0
#: a stream holds the frames of this much of its rate [s] (at least one), so a handler the event
#: loop runs this late loses none: the server's own lag is given the 2 s a reader is given before
#: it is dropped (stream.SEND_TIMEOUT_S); with 1 s, 8 served 500 Hz streams each lost the same
#: 106 samples in a flood's connect storm on the loaded 2-core machine, with 0.25 s 0.75 s of
#: them. At the summed-rate cap (10,000 msg/s, about 1 kB a frame during a run) all streams
#: together hold about 20 MB, and a reader never lags more than this
HOLD_S = 2.0
#: the producer sleeps to this long before a deadline, then spins (releasing the GIL) [s]; none:
#: bench/bench_stream_producer.py on the loaded machine, a 0.5 ms spin took p50 lateness from
#: 0.077 to 0.052 ms but p99 from 2.7 to 3.8 ms, at more CPU (a late tick loses no sample anyway)
SPIN_S = 0.0
#: a sample at run time t opens slot floor(t * rate + SLOT_EPS): t = steps * Ts is exact to
#: rounding (1e-12 s), so 1e-6 of a slot keeps a sample on a slot's edge in that slot
SLOT_EPS = 1e-6
#: what every telemetry message starts with; the stream's own ``seq`` follows, then the state
_HEAD = '{"type": "telemetry", "seq": '
_SERIAL, _T = RING_INDEX["serial"], RING_INDEX["t"]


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
    """One admitted stream: its rate [Hz], its credential, and the frames waiting to be sent.

    The slots are the producer thread's; ``frames``, ``ready`` and ``dropped`` the event loop's."""

    credential: str
    rate_hz: float
    wall_slot: int = -1  # the last wall-clock slot it was served; -1: due at the next tick
    run_serial: int = 0  # the run of the last sample it was sent (0: none yet)
    run_slot: int = -1  # that sample's slot of run time
    dropped: int = 0  # frames pushed out before the reader took them (it is slower than its rate)
    frames: deque[str] = field(init=False)  # encoded states (without the head and seq), oldest first
    ready: asyncio.Event = field(default_factory=asyncio.Event)

    def __post_init__(self) -> None:
        self.frames = deque(maxlen=max(1, math.ceil(self.rate_hz * HOLD_S)))

    def due_sample(self, serial: int, t: float) -> bool:
        """Whether the loop's sample at run time ``t`` [s] of run ``serial`` opens a slot of this
        stream's rate (and take it if so)."""
        slot = math.floor(t * self.rate_hz + SLOT_EPS)
        if serial == self.run_serial and slot <= self.run_slot:
            return False
        self.run_serial, self.run_slot = serial, slot
        return True

    def offer(self, body: str) -> None:
        if len(self.frames) == self.frames.maxlen:
            self.dropped += 1
        self.frames.append(body)
        self.ready.set()

    async def take(self) -> str | None:
        """The oldest waiting frame, waiting for one if none is there; None when woken by :meth:`wake`."""
        if self.frames:
            # a backlog (the loop ran this handler late): a send that does not block never yields, so
            # without this one stream's catch-up would hold health, the e-stop and the heartbeat back
            await asyncio.sleep(0)
        else:
            self.ready.clear()
            await self.ready.wait()
        return self.frames.popleft() if self.frames else None

    def wake(self) -> None:
        """End a :meth:`take` that waits (its client went away)."""
        self.ready.set()


def message(seq: int, body: str) -> str:
    """The telemetry message number ``seq`` of a stream, from a frame's encoded state (``{...}``)."""
    return f"{_HEAD}{seq}, {body[1:]}" if len(body) > 2 else f"{_HEAD}{seq}}}"


def sleep_until(deadline: float, *, spin_s: float = SPIN_S) -> None:
    """Sleep until ``deadline`` (monotonic clock, s): to ``spin_s`` before it, then spin."""
    while (left := deadline - time.monotonic()) > spin_s:
        time.sleep(left - spin_s)
    while time.monotonic() < deadline:
        time.sleep(0)  # releases the GIL: the event loop runs meanwhile


#: frames of one tick for the event loop: each encoded state with the streams it goes to (a stream
#: listed n times gets it n times: wall-clock slots a late tick makes up)
Batch = list[tuple[str, list[Subscription]]]


class SampleRing(Protocol):
    """Rows of :data:`server.rt.shared.RING_FIELDS`: the arm's ring (:class:`server.rt.shared.SharedBlocks`)
    or one seat's rows of the seat ring (:class:`server.rt.seat_shared.SeatRing`)."""

    def rows_written(self) -> int: ...

    def rows_since(self, start: int) -> tuple[np.ndarray, int, int]: ...


class TelemetrySource(Protocol):
    """What a hub streams: the ordinary arm's lab (:class:`server.lab.LabService`) or a seat's."""

    def telemetry_mode(self) -> tuple[bool, bool]:
        """(a realtime run is live whose ring rows the hub streams, that run is in fast mode)."""
        ...

    def telemetry_ring(self) -> SampleRing | None:
        """The ring of the run's samples, None where the hub streams the state per wall-clock slot."""
        ...

    def state_model(self) -> BaseModel: ...

    def sample_model(self, sample: dict[str, float]) -> BaseModel:
        """The state with one ring row's signals (only called on a source with a ring)."""
        ...


class TelemetryHub:
    """Admits streams under :class:`StreamCaps` and feeds them from one producer thread."""

    def __init__(self, lab: TelemetrySource, caps: StreamCaps) -> None:
        self.lab = lab
        self.caps = caps
        self.subscriptions: list[Subscription] = []
        self.frames_encoded = 0
        self.samples_sent = 0  # loop samples encoded for the streams (the rest: wall-clock frames)
        self.refused: Counter[str] = Counter()  # by cap name
        self._thread: threading.Thread | None = None
        self._wanted = threading.Event()  # set when a stream is admitted or the hub closes
        self._closing = False
        self._cursor: int | None = None  # the next ring row the producer reads (None: from now on)
        self._epoch = time.monotonic()  # of every stream's wall-clock slots and the tick grid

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
        self.subscriptions = [*self.subscriptions, sub]  # a new list: the producer iterates the old one
        if self._thread is None:
            loop = asyncio.get_running_loop()
            self._thread = threading.Thread(target=self._produce, args=(loop,), name="telemetry-producer",
                                            daemon=True)
            self._thread.start()
        self._wanted.set()
        return sub

    def release(self, sub: Subscription) -> None:
        self.subscriptions = [s for s in self.subscriptions if s is not sub]

    async def close(self) -> None:
        self._closing = True
        self._wanted.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            await asyncio.to_thread(thread.join, 1.0)

    # ---- the producer (its own thread) ----
    def _produce(self, loop: asyncio.AbstractEventLoop) -> None:
        """Tick on the grid ``epoch + (k + 1/2) / rate`` at the fastest stream's rate (at least
        ``MIN_TICK_HZ``), hand each tick's frames to the event loop; wait while no stream is open."""
        while not self._closing:
            self._wanted.clear()  # before looking: an admission after the look sets it again
            subs = self.subscriptions
            if not subs:
                self._cursor = None  # a later stream starts from the newest sample, not a backlog
                self._wanted.wait()
                continue
            try:
                batch = self._collect(subs, time.monotonic())
            except Exception:  # a state that cannot be read this tick: try the next one
                log.exception("telemetry frame not encoded")
                batch = []
            if batch:
                try:
                    loop.call_soon_threadsafe(self._deliver, batch)
                except RuntimeError:  # the event loop is closed: the server is gone
                    return
            tick_s = 1.0 / max(MIN_TICK_HZ, max(s.rate_hz for s in subs))
            ticks = math.floor((time.monotonic() - self._epoch) / tick_s - 0.5) + 1
            sleep_until(self._epoch + (ticks + 0.5) * tick_s)

    @staticmethod
    def _deliver(batch: Batch) -> None:
        for body, subs in batch:
            for sub in subs:
                sub.offer(body)

    def _collect(self, subs: list[Subscription], now: float) -> Batch:
        """The frames due at ``now``: the loop's samples since the last tick during a realtime run,
        else the state once per wall-clock slot each stream has not been served."""
        live, fast = self.lab.telemetry_mode()
        rows = self._new_rows(skip=fast)
        wall_slots = [math.floor((now - self._epoch) * sub.rate_hz) for sub in subs]
        batch: Batch = []
        if len(rows):
            for row in rows:
                due = [sub for sub in subs if sub.due_sample(int(row[_SERIAL]), float(row[_T]))]
                if due:
                    batch.append((self._encode(sample=dict(zip(RING_INDEX, row.tolist(), strict=True))), due))
                    self.samples_sent += 1
        elif not (live and not fast):
            # slots a late tick missed are made up (the state is the same), at most a hold's worth
            made_up = [(sub, min(slot - sub.wall_slot if sub.wall_slot >= 0 else 1, sub.frames.maxlen or 1))
                       for sub, slot in zip(subs, wall_slots, strict=True)]
            due = [sub for sub, n in made_up for _ in range(n)]
            if due:
                batch.append((self._encode(), due))
        # (a realtime run whose next sample has not come yet: nothing is due)
        for sub, slot in zip(subs, wall_slots, strict=True):
            sub.wall_slot = slot
        return batch

    def _new_rows(self, *, skip: bool) -> np.ndarray:
        """The ring rows written since the last tick (none on the first tick, or when ``skip``)."""
        blocks = self.lab.telemetry_ring()
        if blocks is None:
            return np.empty((0, len(RING_INDEX)))
        written = blocks.rows_written()
        if skip or self._cursor is None or self._cursor > written:  # (> : a new loop process)
            self._cursor = written
            return np.empty((0, len(RING_INDEX)))
        rows, self._cursor, _lost = blocks.rows_since(self._cursor)
        return rows

    def _encode(self, *, sample: dict[str, float] | None = None) -> str:
        """The state as ``GET /api/state`` shows it (NaN as null), by pydantic's own serializer: a
        tenth of the cost of ``json.dumps(json_safe(state))`` (0.1 ms against 0.7 ms here)."""
        self.frames_encoded += 1
        state = self.lab.state_model() if sample is None else self.lab.sample_model(sample)
        return state.model_dump_json(exclude_unset=True)
