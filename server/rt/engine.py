"""The server's handle on the loop process: spawn it, send commands, pump its output.

One *pump* thread in the server drains the loop's events and its sample ring
(every ``PUMP_PERIOD_S``) and hands them to the owner's callbacks; request
threads send a command and wait for its :class:`~server.rt.messages.Ack`.
The waiting is all on this side: the loop itself never waits for the server.

The emergency stop takes none of these paths: :meth:`Engine.estop_request` increments a counter
in the control block (shared memory, no lock the loop sees) and the loop carries it out at its
next period; :meth:`Engine.estop_answer` reads the loop's answer from the status block. No
queue, pickle, feeder thread or pump stands between a request and the 0 V.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import os
import queue
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from server.rt import messages as m
from server.rt.loop import loop_main
from server.rt.parentage import child_spec, loop_context
from server.rt.seat_process import SeatLink
from server.rt.seat_shared import SeatBlocks
from server.rt.shared import DATA_SLICE, RING_INDEX, C, S, SharedBlocks

PUMP_PERIOD_S = 0.1
ACK_TIMEOUT_S = 5.0

#: the status block's slot names in slot order (S), for :meth:`Engine.status`: building them per
#: call from the enum took 0.4 ms, half of what a GET /api/state or a telemetry frame cost
_STATUS_NAMES = tuple(slot.name.lower() for slot in sorted(S))
RowsCallback = Callable[[int, np.ndarray], None]
EndedCallback = Callable[[m.RunEnded], None]
InfoCallback = Callable[[m.Identifications], None]
DiedCallback = Callable[[str], None]
AckCallback = Callable[[m.Ack], None]
_Waiter = tuple[threading.Event, list[m.Ack], AckCallback | None]  # set on answer, the Ack, callback


class SeatHooks(Protocol):
    """What the pump hands a class's owner (server.seats): the seats' rows before their events."""

    def drain(self, blocks: SeatBlocks) -> None: ...
    def on_event(self, event: m.SeatEvent) -> None: ...
    def on_loop_died(self, reason: str) -> None: ...


@dataclass(frozen=True)
class EstopTicket:
    """One e-stop request: the loop process it went to and the counter value that answers it."""

    link: Any  # the _Link it was written to: an answer from a later loop process is no answer
    number: float
    requested_at: float  # this process's monotonic clock [s] when the request was written


@dataclass(frozen=True)
class EstopAnswer:
    """The loop's answer to an e-stop: ``driven`` False when no backend was open; ``t`` the run time
    [s] (None without a run); ``zero_at`` the loop's monotonic clock [s] when it wrote 0 V (one clock
    for every process on the machine, so ``zero_at - requested_at`` is the time to 0 V)."""

    driven: bool
    t: float | None
    zero_at: float
    requested_at: float


class EngineError(RuntimeError):
    """The loop refused a command (``kind`` as in :class:`~server.rt.messages.Ack`) or is gone."""

    def __init__(self, message: str, kind: str = "unavailable", key: str | None = None) -> None:
        super().__init__(message)
        self.kind = kind
        self.key = key


@dataclass
class _Link:
    """One loop process and what belongs to it alone: its queues, its blocks, its pump.

    A pump only ever touches its own link, so the pump of a dead loop can never take an
    event meant for the next one (the cause of the AssertionError of two concurrent resets).
    """

    process: Any
    commands: Any
    events: Any
    blocks: SharedBlocks
    seat_blocks: SeatBlocks | None = None  # the class's seats (LoopSpec.seats > 0)
    seats: SeatLink | None = None  # their process: every SeatCommand goes to its queue
    stop: threading.Event = field(default_factory=threading.Event)
    expected_exit: bool = False  # set before a deliberate shutdown: its exit is no death
    pump: threading.Thread | None = None

    def died_reason(self) -> str:
        code = self.process.exitcode
        if code is not None and code < 0:
            with contextlib.suppress(ValueError):
                return f"the loop process was killed by {signal.Signals(-code).name}"
        return f"the loop process exited (exit code {code})"

    def route(self, cmd: m.Command) -> tuple[Any, Any]:
        """The queue ``cmd`` goes to and the process that answers it."""
        if isinstance(cmd, m.SeatCommand) and self.seats is not None:
            return self.seats.commands, self.seats.process
        return self.commands, self.process


class Engine:
    """Owns the loop process: one at a time, started, stopped and restarted under one lock.

    Parameters
    ----------
    spec : LoopSpec
        Period, priority and watchdog of the loop.
    on_rows : callable(serial, rows), keyword-only
        Receives each batch of new samples of run ``serial``, rows shaped (n, len(COLUMNS)).
    on_run_ended : callable(RunEnded), keyword-only
        Called after the last rows of a run have been handed to ``on_rows``.
    on_info : callable(Identifications), keyword-only
        Called when the live run's identification windows change.
    on_loop_died : callable(reason), keyword-only
        Called once, from the pump, within about ``PUMP_PERIOD_S`` of the loop process
        dying unasked (after every event it sent has been delivered), with a sentence.
    """

    def __init__(self, spec: m.LoopSpec, *, on_rows: RowsCallback, on_run_ended: EndedCallback,
                 on_info: InfoCallback | None = None, on_loop_died: DiedCallback | None = None) -> None:
        self.spec = dataclasses.replace(spec, parent_pid=os.getpid())
        self.on_rows = on_rows
        self.on_run_ended = on_run_ended
        self.on_info = on_info
        self.on_loop_died = on_loop_died
        self.scheduler = "not started"
        self.rows_lost = 0
        self.died_reason: str | None = None  # why the last loop process died unasked (None: it did not)
        self.restarts = 0
        self._ctx = loop_context(self.spec.start_method)
        self._req = itertools.count(1)
        self._waiting: dict[int, _Waiter] = {}
        self._lock = threading.Lock()  # guards _waiting only; held for microseconds
        self._life = threading.Lock()  # one start / stop / restart at a time
        self._link: _Link | None = None
        self._ring_pos = 0
        self._estop_lock = threading.Lock()  # one increment of the e-stop counter at a time; microseconds
        self._estop_callbacks: list[tuple[EstopTicket, Callable[[EstopAnswer], None]]] = []
        self.seat_hooks: SeatHooks | None = None  # set by the class's owner before start()

    # ---- lifecycle ----
    def start(self, *, timeout_s: float = 60.0) -> None:
        """Spawn the loop process and wait until it is pacing."""
        with self._life:
            self._end_link(timeout_s=5.0)
            self._spawn(timeout_s)

    def stop(self, *, timeout_s: float = 5.0) -> None:
        """Stop any run (recorded as stopped), end the loop process and the pump."""
        with self._life:
            self._end_link(timeout_s=timeout_s)

    def restart(self, *, timeout_s: float = 60.0) -> bool:
        """Replace a dead (or any) loop process by a fresh one; safe to call concurrently.

        Callers that arrive while another restart is under way wait for it and take its
        result instead of restarting again. The old process is killed and joined before the
        new one is spawned, so there is never a second loop child. Returns True for the
        caller that restarted.
        """
        generation = self.restarts
        with self._life:
            if self.restarts != generation and self.alive:
                return False
            self._end_link(timeout_s=5.0)
            self._spawn(timeout_s)
            self.restarts += 1
            return True

    def _spawn(self, timeout_s: float) -> None:
        blocks = SharedBlocks.create()
        seat_blocks = SeatBlocks.create(self.spec.seats) if self.spec.seats > 0 else None
        commands, events = self._ctx.Queue(), self._ctx.Queue()
        process = self._ctx.Process(target=loop_main, args=(child_spec(self._ctx, self.spec), blocks, commands, events),
                                    name="flexarm-loop", daemon=True)
        process.start()
        seats = SeatLink.spawn(self._ctx, self.spec, seat_blocks, events) if seat_blocks is not None else None
        link = _Link(process, commands, events, blocks, seat_blocks, seats)
        deadline = time.monotonic() + timeout_s
        ready: Any = None
        while ready is None:
            with contextlib.suppress(queue.Empty):
                ready = events.get(timeout=0.2)
            if ready is None and (not process.is_alive() or time.monotonic() > deadline):
                break
        why = (f"the loop process exited while starting (exit code {process.exitcode}); see its output above"
               if not process.is_alive() else f"the loop process did not start within {timeout_s:g} s"
               if ready is None else f"the loop process sent {type(ready).__name__} before Ready"
               if not isinstance(ready, m.Ready) else
               seats.wait_ready(max(deadline - time.monotonic(), 1.0)) if seats is not None else None)
        if why is not None:
            for child in (process, *([seats.process] if seats is not None else [])):
                child.kill()
                child.join()
            raise EngineError(why)
        self.scheduler = ready.scheduler
        self.blocks, self._ring_pos, self.died_reason = blocks, 0, None
        link.pump = threading.Thread(target=self._pump_forever, args=(link,), name="flexarm-pump",
                                     daemon=True)
        self._link = link
        link.pump.start()

    def _end_link(self, *, timeout_s: float) -> None:
        """Shut the current loop down (kill it if it does not go) and join it and its pump."""
        link = self._link
        if link is None:
            return
        # a process already dead when it is ended died unasked (a reset that came before the pump
        # noticed): its pump still reports the death, so the run it drove closes as failed
        link.expected_exit = link.process.is_alive()
        if link.seats is not None:  # first: the seats' records close while the pump still delivers
            link.seats.stop(timeout_s)
        if link.process.is_alive():
            with contextlib.suppress(EngineError):
                self.request(lambda req: m.Shutdown(req), timeout_s=timeout_s)
            link.process.join(timeout_s)
            if link.process.is_alive():
                link.process.kill()
        link.process.join(timeout_s)  # reaps it: no zombie, no stray child
        link.stop.set()
        if link.pump is not None and link.pump is not threading.current_thread():
            link.pump.join(timeout_s)
        self._link = None

    @property
    def alive(self) -> bool:
        link = self._link
        return link is not None and link.process.is_alive()

    @property
    def seat_blocks(self) -> SeatBlocks | None:
        """The seats' shared blocks (None without a class, a loop process or a seat process)."""
        link = self._link
        return link.seat_blocks if link is not None and (link.seats is None or link.seats.process.is_alive()) else None

    @property
    def pid(self) -> int | None:
        link = self._link
        return None if link is None else link.process.pid

    # ---- commands ----
    def request(self, make: Callable[[int], m.Command], *, timeout_s: float = ACK_TIMEOUT_S) -> m.Ack:
        """Send ``make(req)`` to the loop and wait for its Ack; raise EngineError on refusal."""
        link = self._link
        if link is None or not link.process.is_alive():
            raise EngineError(self.unavailable_reason())
        req, done = self._register(None)
        cmd = make(req)
        commands, process = link.route(cmd)
        commands.put(cmd)
        deadline = time.monotonic() + timeout_s
        while not done[0].wait(0.1):  # in slices: a loop that exits meanwhile will never answer
            if time.monotonic() > deadline or not process.is_alive():
                if done[0].is_set():
                    break
                with self._lock:
                    self._waiting.pop(req, None)
                if not process.is_alive():
                    raise EngineError("the loop process exited before answering")
                raise EngineError(f"the loop did not answer within {timeout_s:g} s")
        ack = done[1][0]
        if not ack.ok:
            raise EngineError(ack.message, ack.kind or "conflict", ack.key)
        return ack

    def send_nowait(self, make: Callable[[int], m.Command], *, on_ack: AckCallback | None = None) -> bool:
        """Enqueue ``make(req)`` for the loop's next period and return at once (no lock, no wait).

        For the emergency stop: it never queues behind another request's wait. ``on_ack``
        is called from the pump when the loop answers. False if no loop process is running.
        """
        link = self._link
        if link is None or not link.process.is_alive():
            return False
        req, _ = self._register(on_ack)
        cmd = make(req)
        link.route(cmd)[0].put(cmd)
        return True

    # ---- the emergency stop: through shared memory, past every queue ----
    def estop_request(self, on_answer: Callable[[EstopAnswer], None] | None = None) -> EstopTicket | None:
        """Ask the loop for 0 V at its next period; None if no loop process is running.

        Only a counter in shared memory is written (under a lock no other path takes), so this
        returns at once whatever the rest of the server is doing. ``on_answer`` is called from
        the pump once the loop has answered.
        """
        link = self._link
        if link is None or not link.process.is_alive():
            return None
        with self._estop_lock:
            control = link.blocks.control
            control[C.ESTOPS_REQUESTED] += 1
            ticket = EstopTicket(link, float(control[C.ESTOPS_REQUESTED]), time.monotonic())
            if on_answer is not None:
                self._estop_callbacks.append((ticket, on_answer))
        return ticket

    def estop_answer(self, ticket: EstopTicket) -> EstopAnswer | None:
        """The loop's answer to ``ticket`` once it has written 0 V, else None (not yet).

        EngineError if the loop process it went to is gone (a later one never saw it)."""
        values = ticket.link.blocks.read_status()
        if values[S.ESTOPS_DONE] >= ticket.number:
            t = float(values[S.ESTOP_T])
            return EstopAnswer(bool(values[S.ESTOP_DRIVEN]), t if np.isfinite(t) else None,
                               float(values[S.ESTOP_AT]), ticket.requested_at)
        link: _Link = ticket.link
        if link is not self._link or not link.process.is_alive():
            raise EngineError("the loop process exited before answering the e-stop")
        return None

    def beat(self) -> None:
        """The API's heartbeat (its event loop calls this every few tens of ms); see LoopSpec.api_silence_s."""
        link = self._link
        if link is not None:
            link.blocks.control[C.API_HEARTBEAT] = time.monotonic()

    def _answer_estops(self) -> None:
        if not self._estop_callbacks:
            return
        with self._estop_lock:
            pending, self._estop_callbacks = self._estop_callbacks, []
        waiting = []
        for ticket, callback in pending:
            try:
                answer = self.estop_answer(ticket)
            except EngineError:
                continue  # that loop is gone: the death callback tells the owner
            if answer is None:
                waiting.append((ticket, callback))
            else:
                callback(answer)
        if waiting:
            with self._estop_lock:
                self._estop_callbacks.extend(waiting)

    def _register(self, on_ack: AckCallback | None) -> tuple[int, _Waiter]:
        req = next(self._req)
        done: _Waiter = (threading.Event(), [], on_ack)
        with self._lock:
            self._waiting[req] = done
        return req, done

    def unavailable_reason(self) -> str:
        why = self.died_reason or "the loop process is not running"
        return f"{why}; POST /api/run/reset restarts it"

    # ---- what the loop publishes ----
    def status(self) -> dict[str, float]:
        """A consistent copy of the status block, by slot name (lower case)."""
        return dict(zip(_STATUS_NAMES, self.blocks.read_status().tolist(), strict=True))

    def latest(self, serial: int | None = None) -> dict[str, float] | None:
        """The newest sample, by ring field name; None before the first run, or when ``serial``
        is given and the newest sample is another run's (a run that has not read its first yet)."""
        row = self.blocks.latest_row()
        if row is None or (serial is not None and int(row[RING_INDEX["serial"]]) != serial):
            return None
        return dict(zip(RING_INDEX, row.tolist(), strict=True))

    # ---- the pump ----
    def _pump_forever(self, link: _Link) -> None:
        while not link.stop.is_set():
            try:
                event = link.events.get(timeout=PUMP_PERIOD_S)
            except queue.Empty:
                event = None
            except (EOFError, OSError):
                break
            self._drain_ring(link)
            self._drain_seats(link)
            self._answer_estops()
            if event is not None:
                self._dispatch(event)
            elif not link.process.is_alive():
                break  # the loop is gone (a SIGKILL sends nothing): noticed within PUMP_PERIOD_S
        self._drain_ring(link)
        self._drain_seats(link)
        # the loop may have ended a run on its own just before it exited (SIGTERM to the process
        # group): deliver what it sent, so that run is closed with its summary, not "failed"
        while True:
            try:
                self._dispatch(link.events.get_nowait())
            except (queue.Empty, EOFError, OSError, ValueError):
                break
        if not link.expected_exit:
            if link.seats is not None:  # the seats go with the loop: a restart starts both again
                link.seats.stop(1.0)
            link.process.join(1.0)
            self.died_reason = link.died_reason()
            if self.on_loop_died is not None:
                self.on_loop_died(self.died_reason)
            if self.seat_hooks is not None:
                self.seat_hooks.on_loop_died(self.died_reason)

    def _drain_seats(self, link: _Link) -> None:
        if link is self._link and link.seat_blocks is not None and self.seat_hooks is not None:
            self.seat_hooks.drain(link.seat_blocks)
            why = link.seats.died_unasked() if link.seats is not None else None
            if why is not None:  # the arm's loop goes on; the seats' records close as failed
                self.seat_hooks.on_loop_died(why)

    def _drain_ring(self, link: _Link) -> None:
        if link is not self._link:
            return
        rows, self._ring_pos, lost = link.blocks.rows_since(self._ring_pos)
        self.rows_lost += lost
        link.blocks.status[S.ROWS_CONSUMED] = self._ring_pos
        if rows.shape[0] == 0:
            return
        serials = rows[:, 0]
        for serial in np.unique(serials):
            self.on_rows(int(serial), rows[serials == serial, DATA_SLICE])

    def _dispatch(self, event: m.Event) -> None:
        if isinstance(event, m.Ack):
            with self._lock:
                waiting = self._waiting.pop(event.req, None)
            if waiting is not None:
                waiting[1].append(event)
                waiting[0].set()
                if waiting[2] is not None:
                    waiting[2](event)
        elif isinstance(event, m.RunEnded):
            self.on_run_ended(event)
        elif isinstance(event, m.Identifications) and self.on_info is not None:
            self.on_info(event)
        elif isinstance(event, m.SeatEvent) and self.seat_hooks is not None:
            self.seat_hooks.on_event(event)
