"""The control loop process: owns the backend, the run session and the pacer.

Per period: wait for the deadline, take the commands queued since the last
period (never blocking), step the session, check the watchdog, publish the
sample to shared memory. Nothing here waits on the server: events go out on a
queue whose ``put`` never blocks, samples go to a ring the server reads.
"""

from __future__ import annotations

import contextlib
import gc
import os
import queue
import signal
import sys
import time
from typing import Any

import numpy as np

from flexarm_core.backend import Backend, SimulatedArm
from flexarm_core.params import ParamError
from flexarm_core.record import row as record_row
from flexarm_core.session import RunSession
from server.io.udp_bridge import RigUnavailableError, UdpBridge
from server.rt import messages as m
from server.rt.pacer import Pacer, Tick, request_realtime
from server.rt.shared import ESTIMATOR_CODE, RING_ROWS, Phase, S, SharedBlocks
from server.rt.watchdog import Watchdog, WatchedBackend

FAST_POLL_EVERY = 16  # fast mode: commands and status every this many steps
STATS_EVERY = 50  # periods between percentile updates (0.1 s at 2 ms)
RING_HEADROOM = 2048  # fast mode pauses when the recorder is this close to being overrun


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
        self.pacer = Pacer(spec.sample_time_s, spin_s=spec.spin_s)
        self.watchdog = Watchdog(spec.watchdog_periods)
        self.session: RunSession | None = None
        self.backend: WatchedBackend | None = None
        self.serial = 0
        self.fast = False
        self.phase = Phase.IDLE
        self.running = True
        self.exit_reason: str | None = None  # set by a signal handler; acted on at the next period
        self.last_voltage = 0.0
        self._ids_marker: tuple[int, float | None] = (0, None)
        self.blocks.status[S.SAMPLE_TIME] = spec.sample_time_s

    # ---- the loop ----
    def run(self, commands: Any) -> None:
        steps = 0
        tick = Tick(0, 0.0, 0)
        while self.running:
            fast = self.fast and self.session is not None
            if not fast:
                tick = self.pacer.wait()
            if not fast or steps % FAST_POLL_EVERY == 0:
                self._poll(commands)
                if self.exit_reason is not None:
                    self._end("stopped", self.exit_reason)
                    self.running = False
                elif steps % 256 == 0 and os.getppid() != self.spec.parent_pid:
                    self._end("interrupted", "the server process went away")
                    self.running = False
            if self.session is not None:
                if fast:
                    self._wait_for_recorder()
                self._step(tick)
            steps += 1
            if not fast or steps % FAST_POLL_EVERY == 0:
                self._publish(with_stats=steps % STATS_EVERY == 0)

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
        wall_clock = not self.fast and backend.wall_clock  # late periods matter only there
        reason = self.watchdog.check(
            sample_ok=backend.last_ok, missed=tick.missed if wall_clock else 0,
            backend_reason=backend.fault_reason,
        )
        if reason is not None:
            self._fault(reason)
        elif session.done:
            self._end("finished", None)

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

    # ---- run lifecycle ----
    def _fault(self, reason: str) -> None:
        if self.backend is not None:
            with contextlib.suppress(Exception):
                self.backend.write(0.0)
            self.last_voltage = 0.0
        self._end("fault", reason)

    def _end(self, status: str, reason: str | None) -> None:
        session, backend = self.session, self.backend
        if session is None or backend is None:
            return
        self.session = self.backend = None
        self.blocks.set_reason(reason or "")  # before the phase, so a reader sees both
        with contextlib.suppress(Exception):
            backend.close()  # hardware: 0 V and amplifier disabled
        self.last_voltage = 0.0
        timing = None if self.fast else self.pacer.run_stats.figures().as_dict()
        try:
            summary = session.result().summary
        except Exception as exc:  # a summary must never take the loop down
            summary = {"error": f"summary failed: {exc}"}
        self.events.put(m.RunEnded(
            serial=self.serial, status=status, reason=reason, summary=summary,
            param_log=session.param_log, timing=timing, last_voltage=0.0,
            extra={"samples": session.steps},
        ))
        self.phase = Phase.FAULT if status == "fault" else Phase.STOPPED
        self._publish(with_stats=True)
        gc.collect()  # between runs, where a pause costs nothing
        self.pacer.reanchor()  # finishing the record is not a control period

    def _start(self, cmd: m.Start) -> m.Ack:
        if self.session is not None:
            return m.Ack(cmd.req, False, "a run is already in progress; stop it first", "conflict")
        if self.phase == Phase.FAULT:
            return m.Ack(cmd.req, False, "the loop is in fault; POST /api/run/reset first", "conflict")
        if cmd.mode == "fast" and cmd.backend.kind != "sim":
            return m.Ack(cmd.req, False, "fast mode needs the simulated arm; hardware runs in realtime",
                         "unsupported")
        try:
            inner = open_backend(cmd.backend, cmd)
        except (RigUnavailableError, OSError) as exc:
            return m.Ack(cmd.req, False, str(exc), "unavailable")
        self.backend = WatchedBackend(inner)
        self.session = RunSession(cmd.config, backend=self.backend, seed=cmd.seed)
        self.serial, self.fast, self.phase = cmd.serial, cmd.mode == "fast", Phase.RUNNING
        self.watchdog.reset()
        self._ids_marker = (0, None)
        self.pacer.set_period(cmd.config.run.sample_time)
        self.pacer.run_stats.reset()
        return m.Ack(cmd.req, True, t=0.0)

    def _handle(self, cmd: m.Command) -> m.Ack:
        session = self.session
        if isinstance(cmd, m.Start):
            return self._start(cmd)
        if isinstance(cmd, m.Shutdown):
            self._end("stopped", "server shutdown")
            self.running = False
            return m.Ack(cmd.req, True)
        if isinstance(cmd, m.Reset):
            self._end("stopped", "reset")
            self.phase, self.last_voltage = Phase.IDLE, 0.0
            self.blocks.set_reason("")
            return m.Ack(cmd.req, True)
        if session is None:
            return m.Ack(cmd.req, False, "no run in progress", "conflict")
        t = session.t
        if isinstance(cmd, m.Stop):
            self._end("stopped", "stopped by operator")
        elif isinstance(cmd, m.EmergencyStop):
            self._fault("emergency stop by operator")
        elif isinstance(cmd, m.Reidentify):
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
            try:
                session.update_params(cmd.overrides)
            except ParamError as exc:
                return m.Ack(cmd.req, False, exc.message, "param", exc.key)
        return m.Ack(cmd.req, True, t=t)

    def _poll(self, commands: Any) -> None:
        for _ in range(8):
            try:
                cmd = commands.get_nowait()
            except queue.Empty:
                return
            self.events.put(self._handle(cmd))


def _warm_up(steps: int = 300) -> None:
    """Step a throwaway run so first-call costs (imports, caches) are not paid in a real period."""
    from flexarm_core.params import Config

    session = RunSession(Config(), seed=0)
    # every command path once: their first calls (scipy's expm set-up and the like) cost
    # 10-20 ms, their later ones 0.2 ms
    actions = {
        steps // 4: session.reidentify,
        steps // 2: lambda: session.update_params({"controller.outer_pole": 11.0}),
        3 * steps // 4: lambda: session.change_payload(0.04),
    }
    for k in range(steps):
        if k in actions:
            actions[k]()
        session.step()
    session.result()


def loop_main(spec: m.LoopSpec, blocks: SharedBlocks, commands: Any, events: Any) -> None:
    """Entry point of the loop process (spawned by :class:`server.rt.engine.Engine`)."""
    scheduler = request_realtime(priority=spec.rt_priority, cpu=spec.cpu)
    # the queue's feeder thread must give the interpreter back within 0.1 ms, not 5 ms
    sys.setswitchinterval(1e-4)
    loop = ControlLoop(spec, blocks, events)
    # Ctrl-C reaches the whole process group: the server stops this loop through a command.
    # SIGTERM (a service manager stopping the group, or someone killing this process) ends the
    # run at the next period: 0 V, record closed as stopped, then exit.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: setattr(loop, "exit_reason", "loop process terminated (SIGTERM)"))
    _warm_up()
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
        loop._end("interrupted", "loop process exiting")
