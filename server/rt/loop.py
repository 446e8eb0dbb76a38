"""The control loop process: owns the backend, the run session and the pacer.

Per period: wait for the deadline, look at the control block (an e-stop request, the API's
heartbeat), take the commands queued since the last period (never blocking), step the
session, check the watchdog, publish the sample to shared memory. Nothing here waits on the
server: events go out on a queue whose ``put`` never blocks, samples go to a ring the server
reads, and the e-stop comes in through shared memory (:class:`server.rt.shared.C`), not the
command queue, so nothing the server is busy with can delay it.
"""

from __future__ import annotations

import contextlib
import gc
import math
import os
import queue
import signal
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from flexarm_core.arm.backend import Backend, SimulatedArm
from flexarm_core.config.params import ParamError
from flexarm_core.run.lifecycle import NO_RUN, LifeCommand, Refusal, Step, transition
from flexarm_core.run.lifecycle import Phase as LifePhase
from flexarm_core.run.record import row as record_row
from flexarm_core.run.session import RunSession
from server.io.udp_bridge import RigUnavailableError, UdpBridge
from server.rt import messages as m
from server.rt.pacer import Pacer, RealtimeClass, Tick, request_realtime
from server.rt.parentage import let_fork_server_go
from server.rt.shared import ESTIMATOR_CODE, PHASE_NAMES, RING_ROWS, C, PhaseCode, S, SharedBlocks
from server.rt.warmup import warm_up
from server.rt.watchdog import HoldLimit, Watchdog, WatchedBackend

FAST_POLL_EVERY = 16  # fast mode: commands and status every this many steps
STATS_EVERY = 50  # periods between percentile updates (0.1 s at 2 ms)
RING_HEADROOM = 2048  # fast mode pauses when the recorder is this close to being overrun
#: Without a run the loop blocks on its command queue this long per tick (s), then publishes a
#: heartbeat: a command still wakes it at once, and idling costs ~20 wake-ups a second, not a core.
IDLE_TICK_S = 0.05


def open_backend(spec: m.BackendSpec, start: m.Start) -> Backend:
    if spec.kind == "udp":
        return UdpBridge(spec.rig_address, sync_timeout_s=spec.sync_timeout_s,
                         read_timeout_s=spec.read_timeout_s)
    rng = np.random.default_rng(start.seed)
    if spec.kind == "faults":  # tests only: Settings cannot select it
        from server.rt.faults import FaultPlan, FaultyArm

        return FaultyArm(start.config, rng, spec.faults or FaultPlan())
    return SimulatedArm(start.config, rng)


class ControlLoop:
    """State of the loop process between periods."""

    def __init__(self, spec: m.LoopSpec, blocks: SharedBlocks, events: Any) -> None:
        self.spec = spec
        self.blocks = blocks
        self.events = events
        self.pacer = Pacer(spec.sample_time_s, spin_s=spec.spin_s, adaptive=spec.adaptive_spin)
        self.watchdog = Watchdog(spec.watchdog_periods)
        self.realtime = RealtimeClass()  # set aside during a fast run
        self.session: RunSession | None = None
        self.backend: WatchedBackend | None = None
        self.serial = 0
        self.fast = False
        self.phase = PhaseCode.IDLE
        self.running = True
        self.exit_reason: str | None = None  # set by a signal handler; acted on at the next period
        self.last_voltage = 0.0
        self._ids_marker: tuple[int, float | None] = (0, None)
        self._end_by: float | None = None  # the run's wall-clock end (messages.Start.end_by)
        self._estops_seen = 0.0  # the control block's e-stop counter this loop has carried out
        self.blocks.status[S.SAMPLE_TIME] = spec.sample_time_s

    # ---- the loop ----
    def run(self, commands: Any) -> None:
        steps = 0
        tick = Tick(0, 0.0, 0)
        while self.running:
            if self.session is None:
                self._idle_tick(commands)
                continue
            fast = self.fast
            if not fast:
                tick = self.pacer.wait()
            self._check_control()
            if self.session is None:
                continue  # an e-stop or the API's silence ended the run at this boundary
            if not fast or steps % FAST_POLL_EVERY == 0:
                self._poll(commands)
                self._check_exit(steps)
            if self.session is not None:
                if fast:
                    self._wait_for_recorder()
                self._step(tick)
            steps += 1
            if not fast or steps % FAST_POLL_EVERY == 0:
                self._publish(with_stats=steps % STATS_EVERY == 0)

    def _idle_tick(self, commands: Any) -> None:
        """No run: block on the command queue (at most ``IDLE_TICK_S``) instead of pacing.

        Nothing is driven between runs, so there is no deadline to hold: the loop sleeps in
        the kernel and wakes at once for a command, publishing a heartbeat every tick.
        """
        try:
            cmd = commands.get(timeout=IDLE_TICK_S)
        except queue.Empty:
            cmd = None
        except (EOFError, OSError):  # the server end of the queue is gone
            self.exit_reason = self.exit_reason or "the server process went away"
            cmd = None
        self._check_control()  # an e-stop between runs: seen within IDLE_TICK_S
        if cmd is not None:
            self._answer(cmd)
            self._poll(commands)
        self._check_exit(0)
        if self.session is None:
            self._publish(with_stats=False)
        else:
            self.pacer.reanchor()  # a run starts: its first deadline is one period from now

    def _check_control(self) -> None:
        """Act on the control block: a new e-stop request, or an API silent for too long.

        Two reads of shared memory per period; the server writes them without any lock the
        loop could wait on.
        """
        control = self.blocks.control
        requested = float(control[C.ESTOPS_REQUESTED])
        if requested != self._estops_seen:
            self._estops_seen = requested
            self._carry_out_estop(requested)
            return
        limit = self.spec.api_silence_s
        if self.session is None or self.fast or limit <= 0:
            return
        beat = float(control[C.API_HEARTBEAT])
        silent_s = time.monotonic() - beat
        if beat > 0 and silent_s > limit:
            self._fault(f"the API did not answer for {silent_s:.1f} s (its heartbeat stopped; limit "
                        f"{limit:g} s): 0 V, so the arm does not move while nobody can stop it")

    def _carry_out_estop(self, requested: float) -> None:
        """The e-stop of the control block: 0 V, fault latched, then the answer in the status block."""
        driven = self.backend is not None
        t = self.session.t if self.session is not None else math.nan
        reason = ("emergency stop by operator" if driven else
                  "emergency stop by operator (no run: no backend was open, the arm was not driven)")
        zero_at: list[float] = []
        self._end("estop", reason, on_zero=lambda: zero_at.append(time.monotonic()))
        st = self.blocks.status
        self.blocks.begin_status()
        st[S.ESTOP_AT] = zero_at[0] if zero_at else time.monotonic()
        st[S.ESTOP_T] = t
        st[S.ESTOP_DRIVEN] = float(driven)
        st[S.ESTOPS_DONE] = requested
        self.blocks.end_status()

    def _check_exit(self, steps: int) -> None:
        if self.exit_reason is not None:
            self._end("shutdown", self.exit_reason)
            self.running = False
        elif steps % 256 == 0 and os.getppid() != self.spec.parent_pid:
            self._end("shutdown", "the server process went away", closes_as="interrupted")
            self.running = False

    def _wait_for_recorder(self) -> None:
        status = self.blocks.status
        while status[S.ROWS_WRITTEN] - status[S.ROWS_CONSUMED] > RING_ROWS - RING_HEADROOM:
            if os.getppid() != self.spec.parent_pid:
                return  # nobody will ever read; the main loop notices and ends
            time.sleep(1e-3)

    def _step(self, tick: Tick) -> None:
        session, backend = self.session, self.backend
        assert session is not None and backend is not None
        try:
            s = session.step()
        except Exception as exc:  # any backend/controller error ends the run safely
            self._fault(f"{type(exc).__name__} in the control step: {exc}")
            return
        if backend.trip is not None:
            self._fault(backend.trip)
            return
        self.last_voltage = backend.last_voltage
        # the recorder's row (record.COLUMNS), with the true tip of the same sample, then the ring's extras
        self.blocks.push_row((
            self.serial, *record_row(s, session.last_truth),
            ESTIMATOR_CODE.get(s.estimator_status, -1.0), float(s.saturated), tick.lateness_us,
        ))
        ids = session.controller.identifications
        marker = (len(ids), ids[-1].t_update if ids else None)
        if marker != self._ids_marker:  # a few times per run: cheap enough to send
            self._ids_marker = marker
            self.events.put(m.Identifications(self.serial, [i.as_dict() for i in ids]))
        wall_clock = not self.fast and backend.wall_clock  # a held voltage matters only there
        reason = self.watchdog.check(
            sample_ok=backend.last_ok, hold_s=backend.last_hold_s if wall_clock else None,
            held_voltage=backend.held_voltage, sample_time_s=self.pacer.period_ns * 1e-9,
            backend_reason=backend.fault_reason,
        )
        if reason is not None:
            self._fault(reason)
        elif session.done:
            self._end("finish", None)
        elif self._end_by is not None and time.monotonic() >= self._end_by:
            self._end("stop", None)  # its slot is over (messages.Start.end_by)

    def _publish(self, *, with_stats: bool) -> None:
        st, pacer = self.blocks.status, self.pacer
        self.blocks.begin_status()
        st[S.PHASE] = self.phase
        st[S.SERIAL] = self.serial
        st[S.FAST] = float(self.fast)
        st[S.TOTAL_PERIODS] = pacer.total_stats.periods
        st[S.TOTAL_MISSED] = pacer.total_stats.missed
        st[S.LAST_VOLTAGE] = self.last_voltage
        st[S.HEARTBEAT] = time.monotonic()
        st[S.WATCHDOG_BAD] = self.watchdog.bad
        st[S.SAMPLE_TIME] = pacer.period_ns * 1e-9
        st[S.LOSS_OF_CONTROL] = self.session.control_code if self.session is not None else st[S.LOSS_OF_CONTROL]
        if with_stats and self.backend is not None:
            counters = getattr(self.backend.inner, "counters", None)
            if counters is not None:
                st[S.FRAMES_ACCEPTED], st[S.FRAMES_TRUNCATED] = counters.accepted, counters.truncated
                st[S.FRAMES_MALFORMED], st[S.FRAMES_DUPLICATE] = counters.malformed, counters.duplicate
                st[S.FRAMES_STALE] = counters.stale
            st[S.NON_FINITE_READS] = self.backend.non_finite_reads
        if with_stats and not self.fast:
            fig = pacer.run_stats.figures()
            st[S.PERIODS], st[S.MISSED] = fig.periods, fig.missed
            st[S.P50_US], st[S.P99_US], st[S.P999_US], st[S.MAX_US] = (
                fig.p50_us, fig.p99_us, fig.p999_us, fig.max_us)
        self.blocks.end_status()

    # ---- run lifecycle (the rules: flexarm_core.run.lifecycle.transition) ----
    @property
    def phase_name(self) -> LifePhase:
        name: LifePhase = PHASE_NAMES[self.phase]
        return name

    def _fault(self, reason: str) -> None:
        self._end("fault", reason)

    def _end(self, command: LifeCommand, reason: str | None, *, closes_as: str | None = None,
             on_zero: Callable[[], None] | None = None) -> Step | None:
        """Carry out ``transition(phase, command)``: 0 V, close the run, publish the new phase.

        The new phase is published before the RunEnded event is queued, so a reader that
        sees ``stopped`` may start the next run at once; the server closes the record
        while that run begins (records are keyed by the run's serial). ``on_zero`` is called
        right after the 0 V is written (the e-stop's time stamp).
        """
        step = transition(self.phase_name, command)
        if isinstance(step, Refusal):
            return None
        session, backend = self.session, self.backend
        if "zero_volts" in step.effects and backend is not None:
            with contextlib.suppress(Exception):
                backend.write(0.0)
            self.last_voltage = 0.0
        if on_zero is not None:
            on_zero()
        event: m.RunEnded | None = None
        if "close_run" in step.effects and session is not None and backend is not None:
            self._publish(with_stats=True)  # the run's final counters, while its backend is still known
            self.session = self.backend = None
            self.realtime.take_back()
            with contextlib.suppress(Exception):
                backend.close()  # hardware: 0 V and amplifier disabled
            self.last_voltage = 0.0
            timing = None if self.fast else {**self.pacer.run_stats.figures().as_dict(), **self.watchdog.figures()}
            try:
                summary = session.result().summary
            except Exception as exc:  # a summary must never take the loop down
                summary = {"error": f"summary failed: {exc}"}
            event = m.RunEnded(
                serial=self.serial, status=closes_as or step.closes_as or "stopped", reason=reason,
                summary=summary, param_log=session.param_log, timing=timing, last_voltage=0.0,
                extra={"samples": session.steps},
            )
        self.blocks.set_reason((reason or "") if step.phase == "fault" else "")  # before the phase
        self.phase = PhaseCode[step.phase.upper()]
        self._publish(with_stats=event is not None and not self.fast)
        if event is not None:
            self.events.put(event)
            gc.collect()  # between runs, where a pause costs nothing
            self.pacer.reanchor()  # finishing the record is not a control period
        return step

    def _start(self, cmd: m.Start) -> m.Ack:
        refusal = transition(self.phase_name, "start")
        if isinstance(refusal, Refusal):
            return m.Ack(cmd.req, False, refusal.reason, "conflict")
        if cmd.mode == "fast" and cmd.backend.kind != "sim":
            return m.Ack(cmd.req, False, "fast mode needs the simulated arm; hardware runs in realtime",
                         "unsupported")
        if cmd.plan is not None and not cmd.plan.serves(cmd.config):
            return m.Ack(cmd.req, False, "the run's plan was prepared for another configuration", "conflict")
        try:
            inner = open_backend(cmd.backend, cmd)
        except (RigUnavailableError, OSError) as exc:
            return m.Ack(cmd.req, False, str(exc), "unavailable")
        self.backend = WatchedBackend(inner)
        # the plan comes prepared by the sender: this process never evaluates the noise model
        self.session = RunSession(cmd.config, backend=self.backend, seed=cmd.seed, plan=cmd.plan)
        self.serial, self.fast, self.phase = cmd.serial, cmd.mode == "fast", PhaseCode.RUNNING
        self.blocks.set_reason("")
        self.watchdog.reset(HoldLimit.for_plant(cmd.config.plant))  # ~10 ms, before the run's first deadline
        self._ids_marker = (0, None)
        self._end_by = cmd.end_by
        self.pacer.set_period(cmd.config.run.sample_time)
        self.pacer.run_stats.reset()
        if self.fast:
            self.realtime.set_aside()
        return m.Ack(cmd.req, True, t=0.0)

    def _estop(self, cmd: m.EmergencyStop) -> m.Ack:
        driven = self.backend is not None
        t = self.session.t if self.session is not None else None
        reason = ("emergency stop by operator" if driven else
                  "emergency stop by operator (no run: no backend was open, the arm was not driven)")
        self._end("estop", reason)
        return m.Ack(cmd.req, True, "0 V written, run recorded as fault" if driven else
                     "no backend open: the arm is not driven (0 V); the loop latched fault", t=t)

    def _handle(self, cmd: m.Command) -> m.Ack:
        if isinstance(cmd, m.SeatCommand):  # the engine sends these to the seat process (server.rt.seat_process)
            return m.Ack(cmd.req, False, "this server runs no class (flexarm serve --seats N)", "unsupported")
        if isinstance(cmd, m.Start):
            return self._start(cmd)
        if isinstance(cmd, m.EmergencyStop):
            return self._estop(cmd)
        if isinstance(cmd, m.Shutdown):
            self._end("shutdown", "server shutdown")
            self.running = False
            return m.Ack(cmd.req, True)
        kind = m.life_command(cmd)
        step = transition(self.phase_name, kind)
        if isinstance(step, Refusal):
            return m.Ack(cmd.req, False, step.reason, "conflict")
        session = self.session
        if kind in ("reset", "stop"):
            self._end(kind, "reset" if kind == "reset" else "stopped by operator")
            return m.Ack(cmd.req, True, t=session.t if session is not None else None)
        if session is None:  # "params" outside a run: the loop holds no defaults
            return m.Ack(cmd.req, False, f"{NO_RUN}: the run ended before this change reached it",
                         "conflict")
        t = session.t
        if isinstance(cmd, m.Reidentify):
            session.reidentify()
        elif isinstance(cmd, m.Payload):
            if self.backend is None or not isinstance(self.backend.inner, SimulatedArm):
                return m.Ack(cmd.req, False, "the payload of a real arm changes by hand; mount it,"
                             " then POST /api/run/reidentify", "unsupported")
            try:
                session.change_payload(cmd.tip_mass_kg)
            except ParamError as exc:
                return m.Ack(cmd.req, False, exc.message, "param", exc.key)
        elif isinstance(cmd, m.UpdateParams):
            try:  # a change that needs another plan brings it (prepared by the sender, not in this period)
                session.update_params(cmd.overrides, plan=cmd.plan)
            except ParamError as exc:
                return m.Ack(cmd.req, False, exc.message, "param", exc.key)
            except ValueError as exc:  # a plan for another configuration: refused, the run goes on unchanged
                return m.Ack(cmd.req, False, str(exc), "conflict")
        return m.Ack(cmd.req, True, t=t)

    def _answer(self, cmd: m.Command) -> None:
        ack = self._handle(cmd)
        # publish before acknowledging: whoever gets the Ack and then reads /api/state sees
        # the phase and serial this command produced
        self._publish(with_stats=False)
        self.events.put(ack)

    def _poll(self, commands: Any) -> None:
        for _ in range(8):
            try:
                cmd = commands.get_nowait()
            except queue.Empty:
                return
            self._answer(cmd)


def loop_main(spec: m.LoopSpec, blocks: SharedBlocks, commands: Any, events: Any, *,
              loop_class: type[ControlLoop] = ControlLoop) -> None:
    """Entry point of the loop process (spawned by :class:`server.rt.engine.Engine`); ``loop_class`` a
    subclass that times the loop's parts (bench/loop_trace.py)."""
    let_fork_server_go()  # first: the fork server must be free to exit with the server from now on
    # unpinned by the settings, a SCHED_FIFO loop keeps a CPU of its own where there are two or more:
    # job processes keep off it (server.jobs.placement)
    scheduler = request_realtime(priority=spec.rt_priority, cpu=spec.cpu, auto_pin=True)
    # the queue's feeder thread must give the interpreter back within 0.1 ms, not 5 ms
    sys.setswitchinterval(1e-4)
    loop = loop_class(spec, blocks, events)
    # Ctrl-C reaches the whole process group: the server stops this loop through a command.
    # SIGTERM (a service manager stopping the group, or someone killing this process) ends the
    # run at the next period: 0 V, record closed as stopped, then exit.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: setattr(loop, "exit_reason", "loop process terminated (SIGTERM)"))
    warm_up(spec.warm_up_plans)
    # A full collection walks every object (milliseconds with numpy loaded): move what exists
    # now out of the collector's sight and collect only between runs. A period allocates no
    # reference cycles, so nothing piles up.
    gc.collect()
    gc.freeze()
    gc.disable()
    events.put(m.Ready(scheduler))
    try:
        loop.run(commands)
    finally:
        loop._end("shutdown", "loop process exiting", closes_as="interrupted")
