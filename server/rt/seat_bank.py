"""A class's sandbox seats: simulated arms stepped in the seat process, beside the ordinary arm's loop.

Each seat is a :class:`~flexarm_core.run.session.RunSession` on its own
:class:`~flexarm_core.arm.backend.SimulatedArm` (the tip mass it was started with is the seat's,
chosen by the server), with its own phase, run serial and parameter changes; the lifecycle rules
are the ordinary arm's (:func:`flexarm_core.run.lifecycle.transition`).

Soft real time, in a process of its own (:mod:`server.rt.seat_process`): a seat is a simulation and
has no physical deadline, so it is stepped in *passes*, one every :data:`PASS_PERIODS` periods: each
pass :meth:`SeatBank.step_due` steps every running seat through the samples due by then, oldest first,
a seat's samples one after the other (its state stays in the CPU's caches: 8 consecutive steps cost
about 8 % less than 8 interleaved with 29 other seats'), the first seat rotating so none is always
last, until the pass's budget (``until_ns``) is spent. A late wake-up (the kernel held the process
back) is caught up: a seat owed more samples steps up to :data:`BURST` of them a pass, and passes
follow each other without sleeping until it is back on the clock; each sample stepped more than a
pass and a period after its time is counted late, and the most a seat fell behind is kept (its
``lag``). Only a seat more than :data:`MAX_LAG_S` behind skips periods (down to that lag): its run
time falls behind the wall clock and every skipped period is counted (:attr:`SeatSlot.MISSED`), never
hidden. No sample is ever dropped: a seat's record is every period it was stepped.

A seat's run leaves no reference cycles (a collection after thirty runs of 500 steps found none), so
the seat process's collector may stay off (server.rt.seat_process.seat_main) while seats come and go;
a test checks it.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexarm_core.arm.backend import SimulatedArm
from flexarm_core.config.params import ParamError
from flexarm_core.run.lifecycle import LifeCommand, Refusal, transition
from flexarm_core.run.record import row as record_row
from flexarm_core.run.session import RunSession
from server.rt import messages as m
from server.rt.pacer import Pacer
from server.rt.seat_shared import N_SEAT_SLOTS, BankSlot, SeatBlocks
from server.rt.shared import ESTIMATOR_CODE, PHASE_NAMES, PhaseCode

#: periods a pass serves (8 ms at 2 ms): its fixed cost (ring and status writes, the wake-up) is shared by
#: four steps of each seat, and a viewer's frame (20 ms at 50 Hz) still takes samples of two passes
PASS_PERIODS = 4
#: most steps one seat takes in one pass: four passes' worth, so a seat behind catches up at up to
#: four times the clock's pace while the process has the CPU for it
BURST = 4 * PASS_PERIODS
#: how far a seat may fall behind the clock [s] before it skips periods (counted): a second of a
#: simulated arm's time, a hundred times more than a regular pass is late, and a viewer sees its seat
#: at most that far behind
MAX_LAG_S = 1.0
#: the key of a start refused because another seat started less than a period ago: building a seat's
#: arm and session costs 0.5-0.8 ms of CPU, so thirty at once would take the arm's periods; the server
#: sends it again a period later (server.seats.seat.SeatLab.start_run)
START_BUSY = "seat_start_busy"


@dataclass
class SeatRun:
    """One seat between periods: its phase, its run (if any) and where it is on its time grid."""

    index: int
    phase: PhaseCode = PhaseCode.IDLE
    serial: int = 0
    session: RunSession | None = None
    t0_ns: int = 0  # perf_counter_ns of the run's first sample
    steps: int = 0
    missed: int = 0
    late: int = 0
    lag_max_ns: int = 0  # the most a sample of the run was stepped after its time
    last_voltage: float = 0.0
    ids_marker: tuple[int, float | None] = (0, None)

    @property
    def phase_name(self) -> Any:
        return PHASE_NAMES[self.phase]


class SeatBank:
    """Every seat of the class, stepped by :meth:`step_due`; commands through :meth:`handle`."""

    def __init__(self, blocks: SeatBlocks, events: Any, *, sample_time_s: float, pass_periods: int = PASS_PERIODS,
                 burst: int = BURST, max_lag_s: float = MAX_LAG_S) -> None:
        self.blocks = blocks
        self.events = events
        self.period_ns = round(sample_time_s * 1e9)
        self.burst = burst
        self.max_lag = max(round(max_lag_s / sample_time_s), 1)  # periods
        self.late_ns = (pass_periods + 1) * self.period_ns  # a sample stepped later than this is late
        self.seats = [SeatRun(i) for i in range(blocks.seats)]
        self._running: list[SeatRun] = []
        self._first = 0  # the seat stepped first next pass (rotates)
        self._rows: list[tuple[float, ...]] = []  # this pass's seat rows, written at its end
        self._last_start_ns = 0  # perf_counter_ns of the last seat start (one a period: START_BUSY)
        #: paces the seat process's passes; it sleeps (no spin): a late wake-up is caught up
        self.pacer = Pacer(sample_time_s * pass_periods, spin_s=0.0)
        for seat in self.seats:
            self._publish(seat)

    @property
    def running(self) -> bool:
        return bool(self._running)

    # ---- stepping ----
    def step_due(self, *, until_ns: int) -> bool:
        """Step every running seat through its samples due by now (at most :attr:`burst` each), until
        ``until_ns`` (perf_counter_ns). True if a seat is still owed samples: pass again without sleeping."""
        running = self._running
        n = len(running)
        if n == 0:
            return False
        bank, period, burst = self.blocks.bank, self.period_ns, self.burst
        start_ns = now = time.perf_counter_ns()
        stepped, late, owing = 0, 0, False
        first = self._first % n
        self._first = first + 1
        for j in range(n):
            seat = running[(first + j) % n]
            behind_ns = now - seat.t0_ns - seat.steps * period  # how late its oldest due sample is
            owed = behind_ns // period + 1
            if owed <= 0:
                continue
            if now >= until_ns:  # out of time: this seat goes first next pass
                self._first, owing = first + j, True
                bank[BankSlot.SHORT_PERIODS] += 1
                break
            if owed > self.max_lag:  # skip down to the lag allowed, counted: its run time falls behind
                skipped = owed - self.max_lag
                seat.missed += skipped
                bank[BankSlot.MISSED] += skipped
                seat.t0_ns += skipped * period
                behind_ns -= skipped * period
                owed = self.max_lag
            seat.lag_max_ns = max(seat.lag_max_ns, behind_ns)
            take = min(owed, burst)
            owing = owing or owed > take
            # samples of this burst more than late_ns after their time (the oldest are the latest)
            late_here = min(max((behind_ns - self.late_ns) // period + 1, 0), take)
            steps_before = seat.steps
            for _ in range(take):
                self._step(seat)
                if seat.session is None:
                    break
            done = seat.steps - steps_before
            stepped += done
            late_here = min(late_here, done)
            seat.late += late_here
            late += late_here
            now = time.perf_counter_ns()
        self._flush_rows()
        bank[BankSlot.SEAT_STEPS] += stepped
        bank[BankSlot.SEAT_STEP_NS] += now - start_ns
        bank[BankSlot.LATE_STEPS] += late
        lag_us = max((s.lag_max_ns for s in running), default=0) * 1e-3
        if lag_us > bank[BankSlot.LAG_MAX_US]:
            bank[BankSlot.LAG_MAX_US] = lag_us
        self.blocks.begin()  # after the steps: a seat whose run ended in one published itself already
        for seat in running:
            if seat.session is not None:
                self._write(seat)
        self.blocks.end()
        return owing

    def _step(self, seat: SeatRun) -> None:
        session = seat.session
        assert session is not None
        try:
            s = session.step()
        except Exception as exc:  # a seat's error ends that seat's run, never the loop
            self._end(seat, "fault", f"{type(exc).__name__} in the seat's control step: {exc}")
            return
        seat.steps += 1
        seat.last_voltage = s.u
        self._rows.append((seat.index, seat.serial, *record_row(s, session.last_truth),
                           ESTIMATOR_CODE.get(s.estimator_status, -1.0), float(s.saturated)))
        ids = session.controller.identifications
        marker = (len(ids), ids[-1].t_update if ids else None)
        if marker != seat.ids_marker:
            seat.ids_marker = marker
            self.events.put(m.SeatEvent(seat.index, m.Identifications(seat.serial, [i.as_dict() for i in ids])))
        if session.done:
            self._end(seat, "finish", None)

    # ---- commands ----
    def handle(self, cmd: m.SeatCommand) -> m.Ack:
        if not 0 <= cmd.seat < len(self.seats):
            return m.Ack(cmd.req, False, f"no seat {cmd.seat}: seats are 0 to {len(self.seats) - 1}", "conflict")
        seat, inner = self.seats[cmd.seat], cmd.command
        if isinstance(inner, m.Start):
            return self._start(cmd.req, seat, inner)
        if isinstance(inner, m.EmergencyStop):
            driven = seat.session is not None
            t = seat.session.t if seat.session is not None else None
            self._end(seat, "estop", "emergency stop by the seat" if driven else
                      "emergency stop by the seat (no run: the arm was not driven)")
            return m.Ack(cmd.req, True, "0 V written, run recorded as fault" if driven
                         else "no run: the seat's arm is not driven (0 V); the seat latched fault", t=t)
        kind = m.life_command(inner)
        step = transition(seat.phase_name, kind)
        if isinstance(step, Refusal):
            return m.Ack(cmd.req, False, step.reason, "conflict")
        session = seat.session
        if kind in ("reset", "stop"):
            self._end(seat, kind, "reset" if kind == "reset" else "stopped by the seat")
            return m.Ack(cmd.req, True, t=session.t if session is not None else None)
        if session is None:
            return m.Ack(cmd.req, False, "no run: the seat's run ended before this change reached it", "conflict")
        t = session.t
        try:
            if isinstance(inner, m.Reidentify):
                session.reidentify()
            elif isinstance(inner, m.Payload):
                session.change_payload(inner.tip_mass_kg, reason=inner.reason)
            elif isinstance(inner, m.UpdateParams):
                session.update_params(inner.overrides, plan=inner.plan)
        except ParamError as exc:
            return m.Ack(cmd.req, False, exc.message, "param", exc.key)
        except ValueError as exc:  # a plan for another configuration: refused, the run goes on unchanged
            return m.Ack(cmd.req, False, str(exc), "conflict")
        return m.Ack(cmd.req, True, t=t)

    def _start(self, req: int, seat: SeatRun, cmd: m.Start) -> m.Ack:
        refusal = transition(seat.phase_name, "start")
        if isinstance(refusal, Refusal):
            return m.Ack(req, False, refusal.reason, "conflict")
        if cmd.mode != "realtime" or cmd.backend.kind != "sim":
            return m.Ack(req, False, "a seat runs its simulated arm in real time only", "unsupported")
        if round(cmd.config.run.sample_time * 1e9) != self.period_ns:
            return m.Ack(req, False, f"a seat's run.sample_time is the class's, {self.period_ns * 1e-9:g} s",
                         "param", "run.sample_time")
        now = time.perf_counter_ns()
        if now - self._last_start_ns < self.period_ns:
            return m.Ack(req, False, "another seat started in this period; send it again", "unavailable",
                         START_BUSY)
        self._last_start_ns = now
        if cmd.plan is not None and not cmd.plan.serves(cmd.config):
            return m.Ack(req, False, "the run's plan was prepared for another configuration", "conflict")
        try:
            arm = SimulatedArm(cmd.config, np.random.default_rng(cmd.seed))
            seat.session = RunSession(cmd.config, backend=arm, seed=cmd.seed, plan=cmd.plan)
        except ParamError as exc:  # the server checks first; a seat's bad start must never end the loop
            return m.Ack(req, False, exc.message, "param", exc.key)
        except Exception as exc:
            return m.Ack(req, False, f"the seat's run could not start: {type(exc).__name__}: {exc}", "conflict")
        seat.serial, seat.phase = cmd.serial, PhaseCode.RUNNING
        seat.steps = seat.missed = seat.late = seat.lag_max_ns = 0
        seat.ids_marker = (0, None)
        seat.t0_ns = time.perf_counter_ns() + self.period_ns  # its first sample one period from now
        self._running = [s for s in self.seats if s.session is not None]
        self._publish(seat)
        return m.Ack(req, True, t=0.0)

    def _end(self, seat: SeatRun, command: LifeCommand, reason: str | None, *, closes_as: str | None = None) -> None:
        step = transition(seat.phase_name, command)
        if isinstance(step, Refusal):
            return
        session = seat.session
        event: m.RunEnded | None = None
        if "close_run" in step.effects and session is not None:
            seat.session = None
            with contextlib.suppress(Exception):
                session.backend.write(0.0)
            try:
                summary = session.result().summary
            except Exception as exc:  # a summary must never take the loop down
                summary = {"error": f"summary failed: {exc}"}
            timing = {"periods": seat.steps, "missed": seat.missed, "late": seat.late,
                      "lag_max_ms": round(seat.lag_max_ns * 1e-6, 3)}
            event = m.RunEnded(serial=seat.serial, status=closes_as or step.closes_as or "stopped",
                               reason=reason, summary=summary, param_log=session.param_log, timing=timing,
                               last_voltage=0.0, extra={"samples": session.steps})
        seat.last_voltage = 0.0
        seat.phase = PhaseCode[step.phase.upper()]
        self._running = [s for s in self.seats if s.session is not None]
        self._publish(seat)  # before the event: a reader that sees the new phase may start again
        if event is not None:
            self._flush_rows()  # the run's last rows are in the ring before the event that closes its record
            self.events.put(m.SeatEvent(seat.index, event))

    def _flush_rows(self) -> None:
        self.blocks.push_rows(self._rows)
        self._rows.clear()

    def end_all(self, command: LifeCommand, reason: str, *, closes_as: str | None = None) -> None:
        for seat in self.seats:
            self._end(seat, command, reason, closes_as=closes_as)

    # ---- status ----
    def _write(self, seat: SeatRun) -> None:
        # one slice write in SeatSlot order: six writes indexed by the enum cost 7 µs a seat, this 1 µs
        voltage = seat.last_voltage if math.isfinite(seat.last_voltage) else 0.0
        self.blocks.seat_rows[seat.index, :N_SEAT_SLOTS] = (
            int(seat.phase), seat.serial, voltage, seat.steps, seat.missed, seat.late, seat.lag_max_ns * 1e-3)

    def _publish(self, seat: SeatRun) -> None:
        self.blocks.begin()
        self._write(seat)
        self.blocks.end()
