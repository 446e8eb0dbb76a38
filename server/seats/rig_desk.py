"""The class's rig desk: drives the handovers the queue decides (``flexarm serve --rig-slot``).

The rig is the ordinary arm's: its real-time loop runs the rig through the UDP bridge, and the
desk sends it start and stop commands like any run (the loop never waits on the desk). The desk's
thread (``flexarm-rig-desk``) looks every :data:`TICK_S` at the queue (:mod:`server.seats.rig_queue`)
and the loop's published phase:

- **A slot ends on time.** A seat's run on the rig is started with its duration cut to what is left
  of its slot, so the loop ends it itself at the slot's end; the desk stops any run still going then
  (and a fault ends a slot early). The next slot begins only after the reset gap: the loop has left
  ``running`` (so 0 V is written and the bridge sent 0 V with the amplifier disabled), a latched
  watchdog fault is reset, the loop beats, and the rig passes its health check
  (:func:`server.io.rig_probe.probe_rest`: frames arriving, the encoder at rest at 0 V). The next
  run's estimator starts afresh with its run.
- **A rig that fails** its check is out of service: no slot begins, the queue waits and every page
  says why; it is checked again every :data:`RETRY_S` and back in service once it passes.
- **The e-stop** (anyone's page) latches the loop in fault as on the ordinary arm; it is recorded
  with who pressed it, ends the slot, and the rig stays out of service until the instructor resets it.
- **A holder whose page goes away** (no request with its secret for ``away_s``) has its run stopped:
  the rig is held at rest; back within the grace it keeps its slot, past the grace the slot passes on.
"""

from __future__ import annotations

import contextlib
import datetime
import math
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from server.configs import build_config
from server.io.protocol import parse_address
from server.io.rig_probe import RigHealth, probe_rest
from server.lab import LabService
from server.lab.loop_supervisor import EstopResult
from server.records.atomic import write_json_atomic
from server.rt.engine import EngineError
from server.seats.rig_queue import QueueRefusedError, RigQueue, Slot
from server.seats.seat import SeatLab
from server.settings import Settings

TICK_S = 0.01  # s between the desk's looks at the queue and the loop: well under a handover
RETRY_S = 2.0  # s between health checks of a rig out of service
MIN_RUN_S = 0.5  # s: a start with less of the slot left is refused (the run could not identify anything)
STOP_WAIT_S = 3.0  # s: the longest a handover waits for the loop to leave running after its stop
BEAT_MAX_S = 1.0  # s: the loop's status heartbeat is younger than this when it is alive and watching
LOG_FILE = "rig-log.json"
#: how the loop words the fault of an e-stop (server.rt.loop): one the desk did not send is latched all the same
ESTOP_REASON = "emergency stop"
ORDINARY_ESTOP = "the ordinary arm's e-stop (the dashboard or POST /api/run/estop)"
KEEP = 200  # handovers and e-stops kept in the log


def _utc() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="milliseconds")


class RigDesk:
    """The rig's queue and its handovers, for one server's class; thread-safe."""

    def __init__(self, settings: Settings, lab: LabService, seats: Mapping[str, SeatLab], *,
                 clock: Callable[[], float] = time.monotonic,
                 probe: Callable[..., RigHealth] = probe_rest) -> None:
        assert settings.rig_slot_s is not None
        self.settings, self.lab, self.seats = settings, lab, seats
        self.queue = RigQueue(slot_s=settings.rig_slot_s, grace_s=settings.rig_grace_s,
                              cap_s=settings.rig_cap_s, clock=clock)
        self.clock = clock
        self.address = parse_address(settings.rig_address)
        self._probe = probe
        self._drive = threading.Lock()  # a start against a slot's end: one at a time
        self._lock = threading.Lock()  # the desk's own fields
        self.in_service = True
        self.out_reason: str | None = None  # why the rig is out of service
        self.health: RigHealth | None = None  # the latest check
        self.estopped_by: str | None = None  # latched until the instructor resets the rig
        self.run: tuple[str, str] | None = None  # (seat, run id) of the slot's latest rig run
        self.handovers: list[dict[str, Any]] = []
        self.estops: list[dict[str, Any]] = []
        self.events: list[dict[str, Any]] = []  # what else the desk did: a run stopped for an away page, ...
        self._pending: dict[str, Any] | None = None  # the handover under way: from its slot's end
        self._retry_at = 0.0
        self._was_running = False  # the loop was running at the desk's last look in a slot
        self._run_left_at: float | None = None  # when the desk saw the slot's run leave running
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="flexarm-rig-desk", daemon=True)
        self._log = Path(settings.data_dir) / LOG_FILE

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(STOP_WAIT_S + REST_JOIN_S)

    # ---- a seat's requests ----
    def refusal(self, seat_id: str) -> str:
        """Why ``seat_id`` may not drive the rig now: who holds it and when the seat's turn comes."""
        slot, now = self.queue.holder(), self.clock()
        status = self.queue.status(seat_id)
        held = (f"the rig is held by {self._name(slot.seat_id)} for {max(0.0, slot.ends_at - now):.0f} s more"
                if slot is not None else "no seat holds the rig now")
        if not self.in_service:
            held += f"; the rig is out of service: {self.out_reason}"
        if status["position"] is None:
            return f"{held}; {seat_id} is not in the rig's queue: POST /api/rig/queue joins it"
        return (f"{held}; {seat_id} is number {status['position']} in the queue, its turn in about "
                f"{status['wait_s'] or 0:.0f} s")

    def start_for(self, seat: SeatLab, *, scenario: str | None, params: Mapping[str, Any] | None,
                  mode: str, duration_s: float | None, seed: int) -> str:
        """Start ``seat``'s configuration on the rig in its slot, its duration cut to the slot's end."""
        with self._drive:
            slot = self.queue.holder()
            if slot is None or slot.seat_id != seat.id:
                raise EngineError(self.refusal(seat.id), "conflict")
            left = slot.ends_at - self.clock()
            if left < MIN_RUN_S:
                raise EngineError(f"{seat.id}'s slot ends in {max(left, 0.0):.1f} s: too little for a run "
                                  f"(at least {MIN_RUN_S:g} s)", "conflict")
            wanted = build_config(seat.config, scenario=scenario, params=params, duration_s=duration_s).run.duration
            ts = self.settings.sample_time_s
            duration = min(wanted, math.floor(left / ts) * ts)
            run_id = self.lab.start_run(
                scenario=scenario, params=params, mode=mode, duration_s=duration, seed=seed,
                defaults=seat.config, store=seat.store,
                metadata={"kind": "rig", "seat": seat.id, "student": seat.student, "duration_requested": wanted,
                          "slot_left_s": left},
                end_by=time.monotonic() + left)  # the loop's own slot end, in case it misses periods
            with self._lock:
                self.run = (seat.id, run_id)
            return run_id

    def refuse_ordinary_start(self) -> None:
        """The ordinary arm's start (the rig) waits for an empty queue: EngineError otherwise."""
        slot, head = self.queue.holder(), self.queue.next_seat()
        if slot is not None or head is not None or self._pending is not None:
            who = f"{self._name(slot.seat_id)} holds its slot" if slot is not None else f"{head} waits for it"
            raise EngineError(f"the rig is the class's queue's now ({who}); the ordinary arm's runs wait for "
                              "an empty queue", "conflict")

    async def estop(self, who: str) -> EstopResult:
        """The rig's e-stop, from any page that shows it: 0 V now, latched; recorded with ``who``."""
        with self._lock:
            self.estopped_by = who  # before the 0 V: the desk must not take the fault for a watchdog's
        result = await self.lab.estop_async()
        entry = {"by": who, "at": _utc(), "t": result.t, "driven": result.driven,
                 "time_to_zero_s": result.time_to_zero_s, "holder": getattr(self.queue.holder(), "seat_id", None)}
        with self._lock:
            self.estops = [*self.estops, entry][-KEEP:]
        self._out(f"e-stop pressed by {who} at {entry['at']}: the instructor resets the rig (POST /api/rig/reset)")
        self._write_log()
        return result

    def reset(self) -> None:
        """The instructor clears the e-stop (and any fault); the rig is checked before the next slot."""
        if self.lab.supervisor.view().phase == "fault":
            self.lab.command("reset")
        with self._lock:
            self.estopped_by = None
            self._retry_at = 0.0

    # ---- what pages show ----
    def status(self, seat_id: str | None) -> dict[str, Any]:
        """``GET /api/rig/queue``: the seat's place and countdown (``seat_id``), or the whole queue (None)."""
        slot = self.queue.holder()
        with self._lock:
            rig: dict[str, Any] = {
                "address": self.settings.rig_address, "in_service": self.in_service, "reason": self.out_reason,
                "estopped_by": self.estopped_by, "health": self.health.as_dict() if self.health else None,
                "handover": self._pending is not None}
            run = self.run
        out: dict[str, Any] = {"slot_s": self.queue.slot_s, "grace_s": self.queue.grace_s, "rig": rig,
                               "holder": {"seat": slot.seat_id, "student": self._student(slot.seat_id),
                                          "ends_in_s": max(0.0, slot.ends_at - self.clock())} if slot else None}
        if seat_id is not None:
            out.update(self.queue.status(seat_id), seat=seat_id)
            if slot is not None and slot.seat_id == seat_id and run is not None and run[0] == seat_id:
                out["run"] = self._run_state(run[1])
            return out
        with self._lock:
            out.update(queue=self.queue.lineup(), handovers=list(self.handovers), estops=list(self.estops),
                       events=list(self.events))
        if run is not None:
            out["run"] = {"seat": run[0], **self._run_state(run[1])}
        return out

    # ---- the desk's thread ----
    def _serve(self) -> None:
        while not self._stop.wait(self._next_look()):
            try:
                self._tick()
            except Exception as exc:  # the loop died or refused, or worse: out of service, never a dead desk
                self._out(f"the rig's desk: {type(exc).__name__}: {exc}")
                self._retry_at = self.clock() + RETRY_S

    def _next_look(self) -> float:
        """Seconds to the desk's next look: a tick, or the holder's slot's end if that comes first."""
        slot = self.queue.holder()
        return TICK_S if slot is None else min(TICK_S, max(0.0, slot.ends_at - self.clock()))

    def _tick(self) -> None:
        self.queue.expire()
        slot = self.queue.holder()
        view = self.lab.supervisor.view()
        if slot is not None:
            running = view.phase == "running"
            if self._was_running and not running:
                self._run_left_at = self.clock()
            self._was_running = running
            over = self.queue.slot_over()
            if over is None and view.phase == "fault":
                over = self._recover(slot, view.reason)
            if over is not None:
                self._end_slot(slot, over)
            elif view.phase == "running" and self.queue.away(slot.seat_id):
                self._stop_run(f"{slot.seat_id}'s page went away: the rig is held at rest")
                self._event(f"{slot.seat_id}'s page went away: its run stopped, the rig held at rest")
            return
        if self._pending is None and self.queue.next_seat() is None:
            return
        if self.estopped_by is not None or self.clock() < self._retry_at:
            return
        if view.phase == "running":  # the instructor's own run: the queue's seats come first
            self._stop_run("a seat waits for the rig's slot")
        self._gap()

    def _recover(self, slot: Slot, reason: str) -> str | None:
        """A fault in a slot: an e-stop ends it; a watchdog fault is reset and the rig checked, and the
        slot goes on if it passes (else it ends: returns why)."""
        if self.estopped_by is None and reason.startswith(ESTOP_REASON):  # not through POST /api/rig/estop
            self._latch_estop(ORDINARY_ESTOP)
        if self.estopped_by is not None:
            return f"the rig's e-stop was pressed by {self.estopped_by}"
        self.lab.command("reset")
        health = self._check()
        if not health.ok:
            self._out(health.reason)
            self._retry_at = self.clock() + RETRY_S
            return f"the rig faulted ({reason}) and failed its check: {health.reason}"
        self._event(f"{slot.seat_id}'s run faulted ({reason}); reset, the rig passed its check: the slot goes on")
        return None

    def _latch_estop(self, who: str) -> None:
        """An e-stop the desk did not send (the dashboard's, ``POST /api/run/estop``): latched as its own."""
        with self._lock:
            self.estopped_by = who
            self.estops = [*self.estops, {"by": who, "at": _utc(), "holder": getattr(
                self.queue.holder(), "seat_id", None)}][-KEEP:]
        self._out(f"e-stop pressed by {who}: the instructor resets the rig (POST /api/rig/reset)")
        self._write_log()

    def _check(self) -> RigHealth:
        health = self._probe(self.address, sample_time_s=self.settings.sample_time_s,
                             quantum_rad=self.lab.config.sensors.encoder_resolution)
        with self._lock:
            self.health = health
        return health

    def _event(self, what: str) -> None:
        with self._lock:
            self.events = [*self.events, {"at": _utc(), "what": what}][-KEEP:]

    def _end_slot(self, slot: Slot, why: str) -> None:
        with self._drive:
            ended = self.queue.end()
            stop_sent = None
            if self.lab.supervisor.view().phase == "running":
                stop_sent = self.clock()
                self._stop_run(f"{slot.seat_id}'s slot is over: {why}")
        zero_seen = self._wait_not_running()
        with self._lock:
            # the run's 0 V: when the desk first saw the loop out of running (the loop writes 0 V before it
            # publishes the phase), whether the run ended by its cut duration, a fault or the desk's stop
            zero_at = zero_seen if stop_sent is not None or self._run_left_at is None else self._run_left_at
            self._pending = {"from": slot.seat_id, "why": why, "slot_end": slot.ends_at,
                             "ended_at": ended.ends_at if ended is not None and why == "its time is up" else zero_seen,
                             "stop_sent": stop_sent is not None, "zero_at": zero_at,
                             "end_lateness_s": zero_at - slot.ends_at, "ended_utc": _utc()}
            self._run_left_at, self._was_running = None, False

    def _gap(self) -> None:
        """The reset gap, then the next slot: fault reset, the loop beating, the rig's health check."""
        view = self.lab.supervisor.view()
        if view.phase == "fault" and view.reason.startswith(ESTOP_REASON):
            self._latch_estop(ORDINARY_ESTOP)  # pressed between slots: it waits for the instructor too
            return
        if view.phase == "fault":
            self.lab.command("reset")  # a watchdog fault (an e-stop waits for the instructor: _tick)
            view = self.lab.supervisor.view()
        beat = view.status["heartbeat"] if view.status is not None else None
        if not view.alive or view.phase == "fault" or beat is None or time.monotonic() - beat > BEAT_MAX_S:
            self._out(f"the loop is not watching the rig ({view.reason or 'its heartbeat stopped'})")
            self._retry_at = self.clock() + RETRY_S
            return
        health = self._check()
        if not health.ok:
            self._out(health.reason)
            self._retry_at = self.clock() + RETRY_S
            return
        with self._lock:
            self.in_service, self.out_reason = True, None
        with self._drive:
            head = self.queue.next_seat()
            if self.queue.holder() is not None or self.lab.supervisor.view().phase == "running":
                return  # a run began meanwhile: the next tick decides again
            slot = None
            if head is not None:
                try:
                    slot = self.queue.begin(head)
                except QueueRefusedError:
                    return
        with self._lock:  # the handover is complete: the arm at rest, and the next slot begun (if any)
            pending, self._pending, self.run = self._pending, None, None
            began = slot.began_at if slot is not None else self.clock()
            entry = {**(pending or {"from": None}), "to": head, "began_at": began if slot is not None else None,
                     "handover_s": began - pending["ended_at"] if pending else None,
                     "rest_after_s": health.rest_after_s, "rest_utc": _utc()}
            self.handovers = [*self.handovers, entry][-KEEP:]
        self._write_log()

    def _stop_run(self, reason: str) -> None:
        try:
            self.lab.command("stop")
        except EngineError as exc:
            if exc.kind != "conflict":  # it ended on its own meanwhile: nothing to stop
                raise

    def _wait_not_running(self) -> float:
        """The clock once the loop has left running (0 V written before that phase is published)."""
        deadline = time.monotonic() + STOP_WAIT_S
        while self.lab.supervisor.view().phase == "running" and time.monotonic() < deadline:
            time.sleep(1e-3)
        return self.clock()

    def _out(self, reason: str) -> None:
        with self._lock:
            self.in_service, self.out_reason = False, reason

    def _run_state(self, run_id: str) -> dict[str, Any]:
        state = self.lab.state()
        if state.get("run_id") != run_id:
            return {"run_id": run_id}
        keys = ("phase", "t", "omega0_estimate", "voltage_written", "fault_reason", "theta_m")
        return {"run_id": run_id, **{k: state.get(k) for k in keys}}

    def _student(self, seat_id: str) -> str | None:
        seat = self.seats.get(seat_id)
        return seat.student if seat is not None else None

    def _name(self, seat_id: str) -> str:
        student = self._student(seat_id)
        return f"{seat_id} ({student})" if student else seat_id

    def _write_log(self) -> None:
        with self._lock:
            log = {"handovers": self.handovers, "estops": self.estops, "events": self.events}
        with contextlib.suppress(OSError):  # a copy of what GET /api/rig/queue shows: the class goes on without it
            write_json_atomic(self._log, log)


REST_JOIN_S = 4.0  # s: a health check under way when the server stops (rig_probe.REST_MAX_S and margin)
