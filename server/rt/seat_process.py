"""A class's seats in a process of their own, beside the loop process: the arm's periods stay the arm's.

The loop process (SCHED_FIFO, pinned to a CPU of its own where it may) steps the ordinary arm alone;
the seat process steps every seat (:class:`~server.rt.seat_bank.SeatBank`) on the ordinary scheduler,
in a session of its own at nice :data:`SEAT_NICE` (:func:`place`): the arm preempts it at once wherever
they meet, and it has a GIL of its own, so thirty seat steps (1-2 ms of CPU a period) no longer stand
between the arm and its deadline, and the arm's spin is the settings' again. Not SCHED_FIFO: measured
on the shared 2-core machine, seats at a real-time priority below the arm's, on the other CPU, took the
API process's time (the overview answered in 2.9 s, not 0.06 s) and the arm's lateness p99 went from 1
to 291 µs with the network work pushed onto its CPU; docs/classroom.md has the figures.

The server sends a seat's commands to this process's queue (:meth:`server.rt.engine.Engine.request`
routes every :class:`~server.rt.messages.SeatCommand` here); its answers, the seats' events and the
seat ring go to the server as before (the loop's event queue and :class:`SeatBlocks`). Nothing here
waits on the server or on the loop process.
"""

from __future__ import annotations

import contextlib
import gc
import os
import queue
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from server.rt import messages as m
from server.rt.parentage import child_spec, let_fork_server_go
from server.rt.seat_bank import SeatBank
from server.rt.seat_shared import SeatBlocks
from server.rt.warmup import warm_up

#: without a running seat the process blocks on its queue this long [s], then checks its parent
IDLE_TICK_S = 0.05
#: the seat process's nice: below the API process (a third of its CPU share where both want more than
#: there is: CFS weights 335 against 1024). A starved API starves the arm too: its run faults once the
#: API's heartbeat is Settings.api_silence_s old
SEAT_NICE = 5
#: commands taken between two passes: thirty seats started (or stopped) at once take a few periods
COMMANDS_PER_PASS = 32


def place() -> str:
    """The ordinary scheduler on every CPU, in a session of its own at nice :data:`SEAT_NICE`; what was
    granted. (A process spawned by a SCHED_FIFO one would inherit its policy and CPU: both are set here.)

    With autogroup scheduling (Linux's default on many distributions) every session shares the CPU
    equally, whatever the nice values inside it: in the server's session the seats would halve the API's
    share. Measured on the shared machine, 30 seats got 14 % of a core in the server's session, 32 % in
    their own. The session's group gets nice :data:`SEAT_NICE` too: a seat process catching up does not
    sleep while a seat is owed samples (seat_bank), and at the group's default weight it weighs as much
    as the whole server session: in a bench run at load 15-33 the overview answered in 1.1 s and the
    arm's run faulted (the API's heartbeat stopped 1 s). At nice 5 the API's group weighs three times
    the seats' where both want the CPU: in two runs at load 17-26 the arm's runs finished and the
    overview answered in 0.22-0.33 s, but on that shared machine the seats got a third of the steps
    (75,000-99,000 in 40 s against 270,000): the seats, which catch up, give way, not the arm."""
    granted = []
    with contextlib.suppress(OSError, AttributeError):
        if os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        granted.append("SCHED_OTHER")
    if hasattr(os, "sched_setaffinity"):
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, range(os.cpu_count() or 1))
    with contextlib.suppress(OSError):
        os.setsid()  # the server ends it through its queue, or it sees its parent gone (SeatWorker._check_exit)
        granted.append("own session")
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, SEAT_NICE)
    granted.append(f"nice {os.getpriority(os.PRIO_PROCESS, 0)}")
    with contextlib.suppress(OSError):  # (raising one's own nice needs no privilege)
        Path("/proc/self/autogroup").write_text(str(SEAT_NICE))
        granted.append(f"autogroup nice {SEAT_NICE}")
    return ", ".join(granted)


class SeatWorker:
    """The seat process's state: its bank, its commands and why it should end (if it should)."""

    def __init__(self, spec: m.LoopSpec, blocks: SeatBlocks, commands: Any, events: Any) -> None:
        self.spec = spec
        self.commands = commands
        self.events = events
        self.bank = SeatBank(blocks, events, sample_time_s=spec.sample_time_s)
        self.exit_reason: str | None = None  # set by SIGTERM; acted on at the next pass
        self.running = True

    def run(self) -> None:
        """Pass after pass: sleep to the next pass's time, take commands, step the seats due. A pass that
        left a seat owed samples (a late wake-up's catch-up: seat_bank.BURST a pass) is followed by the
        next at once, without sleeping, until every seat is back on the clock."""
        bank = self.bank
        owing = False
        while self.running:
            if not bank.running:
                owing = False
                self._take(block=True)
                if bank.running:
                    bank.pacer.reanchor()  # a seat started: the first pass one pass from now
                self._check_exit()
                continue
            if not owing:
                bank.pacer.wait()
            self._take(block=False)
            self._check_exit()
            if self.running:
                owing = bank.step_due(until_ns=time.perf_counter_ns() + bank.pacer.period_ns)

    def _take(self, *, block: bool) -> None:
        for n in range(COMMANDS_PER_PASS):
            try:
                cmd = self.commands.get(timeout=IDLE_TICK_S) if block and n == 0 else self.commands.get_nowait()
            except queue.Empty:
                return
            except (EOFError, OSError):  # the server end of the queue is gone
                self.exit_reason = self.exit_reason or "the server process went away"
                return
            self._answer(cmd)
            if not self.running:
                return

    def _answer(self, cmd: Any) -> None:
        if isinstance(cmd, m.Shutdown):
            self.bank.end_all("shutdown", "server shutdown")
            self.running = False
            self.events.put(m.Ack(cmd.req, True))
        elif isinstance(cmd, m.SeatCommand):
            self.events.put(self.bank.handle(cmd))
        else:
            self.events.put(m.Ack(cmd.req, False, f"the seat process takes seat commands, not {type(cmd).__name__}",
                                  "unsupported"))

    def _check_exit(self) -> None:
        if self.exit_reason is None and os.getppid() != self.spec.parent_pid:  # (a syscall: 1 µs)
            self.exit_reason = "the server process went away"
        if self.exit_reason is not None and self.running:
            self.bank.end_all("shutdown", self.exit_reason, closes_as="interrupted")
            self.running = False


def seat_main(spec: m.LoopSpec, blocks: SeatBlocks, commands: Any, events: Any, ready: Any) -> None:
    """Entry point of the seat process (started by the engine beside the loop process)."""
    let_fork_server_go()  # as the loop process does
    place()
    sys.setswitchinterval(1e-4)  # the queue's feeder thread gives the interpreter back within 0.1 ms
    worker = SeatWorker(spec, blocks, commands, events)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the server stops this process through a command
    signal.signal(signal.SIGTERM, lambda *_: setattr(worker, "exit_reason", "seat process terminated (SIGTERM)"))
    warm_up(spec.warm_up_plans)
    # as in the loop process: a seat's run leaves no reference cycles (tests/server/test_seat_bank.py),
    # so the collector stays off and never pauses a pass for milliseconds
    gc.collect()
    gc.freeze()
    gc.disable()
    ready.set()
    try:
        worker.run()
    finally:
        worker.bank.end_all("shutdown", "seat process exiting", closes_as="interrupted")


@dataclass
class SeatLink:
    """The server's handle on one seat process: the process, its command queue, its readiness."""

    process: Any
    commands: Any
    ready: Any
    told: bool = False  # its death has been reported (died_unasked)

    @classmethod
    def spawn(cls, ctx: Any, spec: m.LoopSpec, blocks: SeatBlocks, events: Any) -> SeatLink:
        commands, ready = ctx.Queue(), ctx.Event()
        process = ctx.Process(target=seat_main, args=(child_spec(ctx, spec), blocks, commands, events, ready),
                              name="flexarm-seats", daemon=True)
        process.start()
        return cls(process, commands, ready)

    def wait_ready(self, timeout_s: float) -> str | None:
        """None once the process is stepping, else why not (it exited, or took longer than ``timeout_s``)."""
        deadline = time.monotonic() + timeout_s
        while not self.ready.wait(0.2):
            if not self.process.is_alive():
                return f"the seat process exited while starting (exit code {self.process.exitcode})"
            if time.monotonic() > deadline:
                return f"the seat process did not start within {timeout_s:g} s"
        return None

    def died_unasked(self) -> str | None:
        """Why the process is gone, the first time this is asked after it died; else None."""
        if self.told or self.process.is_alive():
            return None
        self.told = True
        code = self.process.exitcode
        return f"the seat process exited (exit code {code})" if code is None or code >= 0 else (
            f"the seat process was killed by signal {-code}")

    def stop(self, timeout_s: float) -> None:
        """Close every seat's run (through its queue, after what was sent before), then end the process."""
        self.told = True  # an exit asked for is no death
        if self.process.is_alive():
            self.commands.put(m.Shutdown(0))
            self.process.join(timeout_s)
        if self.process.is_alive():
            self.process.kill()
        self.process.join(timeout_s)
