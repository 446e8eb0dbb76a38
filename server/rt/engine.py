"""The server's handle on the loop process: spawn it, send commands, pump its output.

One *pump* thread in the server drains the loop's events and its sample ring
(every ``PUMP_PERIOD_S``) and hands them to the owner's callbacks; request
threads send a command and wait for its :class:`~server.rt.messages.Ack`.
The waiting is all on this side: the loop itself never waits for the server.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import multiprocessing as mp
import os
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from server.rt import messages as m
from server.rt.loop import loop_main
from server.rt.shared import DATA_SLICE, RING_INDEX, S, SharedBlocks

PUMP_PERIOD_S = 0.1
ACK_TIMEOUT_S = 5.0

RowsCallback = Callable[[int, np.ndarray], None]
EndedCallback = Callable[[m.RunEnded], None]
InfoCallback = Callable[[m.Identifications], None]


class EngineError(RuntimeError):
    """The loop refused a command (``kind`` as in :class:`~server.rt.messages.Ack`) or is gone."""

    def __init__(self, message: str, kind: str = "unavailable", key: str | None = None) -> None:
        super().__init__(message)
        self.kind = kind
        self.key = key


class Engine:
    """Owns the loop process.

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
    """

    def __init__(self, spec: m.LoopSpec, *, on_rows: RowsCallback, on_run_ended: EndedCallback,
                 on_info: InfoCallback | None = None) -> None:
        self.spec = dataclasses.replace(spec, parent_pid=os.getpid())
        self.on_rows = on_rows
        self.on_run_ended = on_run_ended
        self.on_info = on_info
        self.scheduler = "not started"
        self.rows_lost = 0
        self._ctx = mp.get_context("spawn")
        self._req = itertools.count(1)
        self._waiting: dict[int, tuple[threading.Event, list[m.Ack]]] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._process: Any = None
        self._pump: threading.Thread | None = None
        self._ring_pos = 0

    # ---- lifecycle ----
    def start(self, *, timeout_s: float = 60.0) -> None:
        """Spawn the loop process and wait until it is pacing."""
        self.blocks = SharedBlocks.create()
        self._commands = self._ctx.Queue()
        self._events = self._ctx.Queue()
        self._ring_pos = 0
        self._process = self._ctx.Process(
            target=loop_main, args=(self.spec, self.blocks, self._commands, self._events),
            name="flexarm-loop", daemon=True,
        )
        self._process.start()
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                ready = self._events.get(timeout=0.2)
                break
            except queue.Empty:
                if not self._process.is_alive():
                    raise EngineError("the loop process exited while starting (exit code "
                                      f"{self._process.exitcode}); see its output above") from None
                if time.monotonic() > deadline:
                    self._process.kill()
                    raise EngineError(f"the loop process did not start within {timeout_s:g} s") from None
        assert isinstance(ready, m.Ready)
        self.scheduler = ready.scheduler
        self._stop.clear()
        self._pump = threading.Thread(target=self._pump_forever, name="flexarm-pump", daemon=True)
        self._pump.start()

    def stop(self, *, timeout_s: float = 5.0) -> None:
        """Stop any run (recorded as stopped), end the loop process and the pump."""
        if self._process is None:
            return
        if self._process.is_alive():
            with contextlib.suppress(EngineError):
                self.request(lambda req: m.Shutdown(req), timeout_s=timeout_s)
            self._process.join(timeout_s)
            if self._process.is_alive():
                self._process.kill()
                self._process.join(timeout_s)
        self._stop.set()
        if self._pump is not None:
            self._pump.join(timeout_s)
        self._process = None

    @property
    def alive(self) -> bool:
        return self._process is not None and self._process.is_alive()

    @property
    def pid(self) -> int | None:
        return None if self._process is None else self._process.pid

    # ---- commands ----
    def request(self, make: Callable[[int], m.Command], *, timeout_s: float = ACK_TIMEOUT_S) -> m.Ack:
        """Send ``make(req)`` to the loop and wait for its Ack; raise EngineError on refusal."""
        if not self.alive:
            raise EngineError("the loop process is not running; POST /api/run/reset restarts it")
        req = next(self._req)
        done: tuple[threading.Event, list[m.Ack]] = (threading.Event(), [])
        with self._lock:
            self._waiting[req] = done
        self._commands.put(make(req))
        deadline = time.monotonic() + timeout_s
        while not done[0].wait(0.1):  # in slices: a loop that exits meanwhile will never answer
            if time.monotonic() > deadline or not self.alive:
                if done[0].is_set():
                    break
                with self._lock:
                    self._waiting.pop(req, None)
                if not self.alive:
                    raise EngineError("the loop process exited before answering")
                raise EngineError(f"the loop did not answer within {timeout_s:g} s")
        ack = done[1][0]
        if not ack.ok:
            raise EngineError(ack.message, ack.kind or "conflict", ack.key)
        return ack

    # ---- what the loop publishes ----
    def status(self) -> dict[str, float]:
        """A consistent copy of the status block, by slot name (lower case)."""
        values = self.blocks.read_status()
        return {slot.name.lower(): float(values[slot]) for slot in S}

    def latest(self) -> dict[str, float] | None:
        """The newest sample, by ring field name, or None before the first run."""
        row = self.blocks.latest_row()
        return None if row is None else {name: float(row[i]) for name, i in RING_INDEX.items()}

    # ---- the pump ----
    def _pump_forever(self) -> None:
        while not self._stop.is_set():
            try:
                event = self._events.get(timeout=PUMP_PERIOD_S)
            except queue.Empty:
                event = None
            except (EOFError, OSError):
                break
            self._drain_ring()
            if event is not None:
                self._dispatch(event)
        self._drain_ring()
        # the loop may have ended a run on its own just before it exited (SIGTERM to the process
        # group): deliver what it sent, so that run is closed with its summary, not "interrupted"
        while True:
            try:
                self._dispatch(self._events.get_nowait())
            except (queue.Empty, EOFError, OSError, ValueError):
                break

    def _drain_ring(self) -> None:
        rows, self._ring_pos, lost = self.blocks.rows_since(self._ring_pos)
        self.rows_lost += lost
        self.blocks.status[S.ROWS_CONSUMED] = self._ring_pos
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
        elif isinstance(event, m.RunEnded):
            self.on_run_ended(event)
        elif isinstance(event, m.Identifications) and self.on_info is not None:
            self.on_info(event)
