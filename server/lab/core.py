"""The lab as the API sees it: the facade over the parameter store, the recorder and the loop.

:class:`LabService` composes :class:`~server.lab.params.ParamStore` (defaults and the run's copy),
:class:`~server.lab.recorder.RunRecords` (one record per run serial, I/O outside the locks)
and :class:`~server.lab.loop_supervisor.LoopSupervisor` (the engine and the lifecycle lock), and
assembles :class:`~server.lab.state.LabState`. The lifecycle rules themselves are
:func:`flexarm_core.run.lifecycle.transition`, shared with the loop and the dashboard.
"""

from __future__ import annotations

import asyncio
import dataclasses
import itertools
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from flexarm_core import COLUMNS, Config, config_to_nested
from flexarm_core.config.params import ParamError, flatten
from flexarm_core.control.plan import PlanCache, RunPlan, plan_change
from flexarm_core.control.tuning import pole_table_key
from flexarm_core.run.configure import apply_overrides
from server.configs import build_config
from server.io.protocol import parse_address
from server.lab.known_ratio import KnownRatios
from server.lab.loop_supervisor import EstopResult, LoopSupervisor, LoopView
from server.lab.params import ParamStore
from server.lab.recorder import RowListener, RunRecords
from server.lab.state import BridgeFrames, InputCounters, KnownOmega0, LabState, Timing
from server.records.store import RunStore, new_run_id
from server.rt import messages as m
from server.rt.engine import EngineError
from server.rt.pacer import run_scheduler
from server.rt.shared import ESTIMATOR_STATUS, SharedBlocks
from server.rt.warmup import warm_up_plans
from server.settings import Settings

Scope = Literal["run", "default", "both"]
#: an e-stop's answer waits at most this long [s] for the record of the run it ended to close
RECORD_CLOSE_WAIT_S = 1.0
RUN_ENDED_FIRST = ("the run ended before this change reached it; nothing changed (between runs a "
                   "PATCH changes the defaults; scope=both would have kept it for the next run)")


@dataclass(frozen=True)
class PatchResult:
    """Where a PATCH landed (``applied_to`` ⊆ {"run", "default"}) and the parameters it shows."""

    applied_to: tuple[str, ...]
    params: dict[str, Any]


class LabService:
    """Operator-facing state of one server. Thread-safe; every method may block briefly."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.store = RunStore(settings.data_dir)
        self.param_store = ParamStore(sample_time_s=settings.sample_time_s)
        self.backend_spec = m.BackendSpec(
            kind=settings.backend, rig_address=parse_address(settings.rig_address),
            sync_timeout_s=settings.rig_sync_timeout_s, read_timeout_s=settings.rig_read_timeout_s,
        )
        #: run plans and outer-pole tables, prepared here (request threads), never in the loop process
        self.plans = PlanCache()
        self._run_plan: RunPlan | None = None  # the live (or last) run's plan as its changes left it
        self.supervisor = LoopSupervisor(
            m.LoopSpec(sample_time_s=settings.sample_time_s, spin_s=settings.spin_s,
                       rt_priority=settings.rt_priority, cpu=settings.loop_cpu,
                       watchdog_periods=settings.watchdog_periods, api_silence_s=settings.api_silence_s,
                       seats=settings.seats),
            on_rows=self._on_rows, on_run_ended=self._on_run_ended, on_info=self._on_info,
            on_died=self._on_loop_died,
        )
        self.engine = self.supervisor.engine
        self.recorder = RunRecords(self.store, closing_facts=lambda mode: {
            "scheduler": run_scheduler(self.engine.scheduler, fast=mode == "fast"),
            "rows_lost": self.engine.rows_lost})
        #: simulation only: each closed simulated run replayed with omega0 known, off the loop (issue 13)
        self.known_ratios = KnownRatios(self.store)
        #: identification windows of the live (or last) run, as the loop reports them
        self.identifications: list[dict[str, Any]] = []
        # the serial and id of the run they belong to: a late report of an earlier run is dropped
        self._windows_of, self._windows_run_id = 0, ""
        self._windows_lock = threading.Lock()  # the pump's check-and-set against a start's reset
        self._serial = itertools.count(1)
        self._patch_lock = threading.Lock()  # one PATCH at a time: validate, send, store

    # ---- compatibility views (the dashboard and tests read these) ----
    @property
    def row_listeners(self) -> list[RowListener]:
        return self.recorder.row_listeners

    @property
    def config(self) -> Config:
        return self.param_store.config

    @property
    def run_config(self) -> Config:
        return self.param_store.run_config

    @property
    def scenario(self) -> str:
        return self.param_store.scenario

    @scenario.setter
    def scenario(self, name: str) -> None:
        self.param_store.scenario = name

    @property
    def last_run_id(self) -> str | None:
        return self.recorder.last_run_id

    # ---- lifecycle of the server ----
    def start(self) -> None:
        self.store.mark_interrupted()
        if self.engine.spec.warm_up_plans is None:  # prepared once here, for every loop process this lab starts
            warm = warm_up_plans()
            self.plans.keep(warm[0])
            self.engine.spec = dataclasses.replace(self.engine.spec, warm_up_plans=warm)
        self.engine.start()

    def stop(self) -> None:
        self.engine.stop()
        self.recorder.close_all("interrupted", "the server stopped")
        self.known_ratios.close()

    # ---- parameters ----
    def params(self) -> dict[str, Any]:
        return self.param_store.defaults()

    def _plan_for(self, flat: Mapping[str, Any]) -> RunPlan | None:
        """The run's plan after a mid-run change that needs another (a new outer-pole table), prepared here
        (a request thread), not in the loop; None where the run's plan still serves."""
        try:
            new = apply_overrides(self.run_config, flat)
        except ParamError:
            return None  # the loop refuses the change with the same message
        # a table depends on more than the poles (the motor, the link, the discretisation): its own key says
        if pole_table_key(new) == pole_table_key(self.run_config):
            return None
        plan = self._run_plan
        return plan_change(plan, new, table=self.plans.table(new)) if plan is not None else self.plans.plan(new)

    def patch(self, nested: Mapping[str, Any], *, scope: Scope | None = None) -> PatchResult:
        """Apply nested overrides per ``scope``; ParamError/EngineError change nothing.

        ``scope`` None means ``run`` during a run and ``default`` otherwise; ``run`` outside
        a run is refused; ``both`` during a run that ends before the change reaches it still
        changes the defaults (and says so in ``applied_to``).
        """
        flat = flatten(nested)
        # never hold a lock the pump needs while waiting for the loop (it delivers the Ack)
        with self._patch_lock:
            view = self.supervisor.view()
            running = view.alive and view.phase == "running"
            scope = scope or ("run" if running else "default")
            if scope == "run" and not running:
                raise EngineError(f"no run in progress ({view.phase}): scope=run needs a live run; "
                                  "nothing changed (scope=default changes what the next run starts with)",
                                  "conflict")
            defaults = self.param_store.validated_defaults(flat) if scope != "run" else None
            applied: list[str] = []
            if running and scope in ("run", "both"):
                plan = self._plan_for(flat)
                try:
                    ack = self.engine.request(lambda req: m.UpdateParams(req, dict(flat), plan))
                except EngineError as exc:
                    if exc.kind != "conflict":
                        raise  # a bad value for a running loop (422) or a dead loop (503)
                    if scope == "run":
                        raise EngineError(RUN_ENDED_FIRST, "conflict") from None
                else:
                    self.param_store.patch_run(flat)
                    self._run_plan = plan or self._run_plan
                    self.recorder.log_param(view.serial, {"t": ack.t, "changes": flat, "reason": "command"})
                    applied.append("run")
            if defaults is not None:
                self.param_store.set_defaults(defaults)
                applied.append("default")
            shown = config_to_nested(self.run_config) if applied == ["run"] else self.params()
            return PatchResult(tuple(applied), shown)

    def patch_params(self, nested: Mapping[str, Any], *, scope: Scope | None = None) -> dict[str, Any]:
        """:meth:`patch`, returning only the parameters it shows."""
        return self.patch(nested, scope=scope).params

    def select_scenario(self, name: str) -> dict[str, Any]:
        """Make scenario ``name``'s preset the defaults (keeps the sample time); not during a run."""
        view = self.supervisor.view()
        if view.alive and view.phase == "running":
            raise EngineError("a run is in progress; a scenario applies to the next run", "conflict")
        self.param_store.select_scenario(name)
        return self.params()

    # ---- runs ----
    def start_run(self, *, scenario: str | None = None, params: Mapping[str, Any] | None = None,
                  mode: str = "realtime", duration_s: float | None = None, seed: int = 0,
                  defaults: Config | None = None, store: RunStore | None = None,
                  metadata: Mapping[str, Any] | None = None, end_by: float | None = None) -> str:
        """Start a run; returns its id. Raises ParamError (bad input) or EngineError (refused).

        ``defaults`` (default: this lab's), ``store`` (where its record goes, default this lab's) and
        ``metadata`` (added to the record's) are a class's rig run's: a seat's configuration, recorded
        in the seat's store (server.seats.rig_desk), with ``end_by`` (time.monotonic() s) its slot's end, at
        which the loop stops it whatever its samples (messages.Start.end_by)."""
        config = build_config(defaults or self.config, scenario=scenario, params=params, duration_s=duration_s)
        scenario = scenario or self.param_store.preset_of(config)  # the defaults as they are: their scenario's
        with self.supervisor.lock:
            # decided on what the loop published, not on whether the last record has closed yet
            self.supervisor.admit("start")
            serial, run_id = next(self._serial), new_run_id()
            self.recorder.open(serial, run_id, params=config_to_nested(config), mode=mode, metadata={
                "kind": "live", "status": "running", "scenario": scenario, "mode": mode,
                "backend": self.backend_spec.kind, "seed": seed, "sample_time": config.run.sample_time,
                "duration": config.run.duration, "columns": list(COLUMNS), **(metadata or {}),
            }, store=store)
            with self._windows_lock:
                self.identifications, self._windows_of, self._windows_run_id = [], serial, run_id
            self.param_store.begin_run(config, scenario)
            run_mode: m.Mode = "fast" if mode == "fast" else "realtime"
            plan = self.plans.plan(config)  # prepared here, not in the loop process (messages.Start)
            try:
                self.engine.request(lambda req: m.Start(req, serial, config, run_mode, seed,
                                                        self.backend_spec, plan, end_by), timeout_s=10.0)
            except EngineError:
                self.recorder.discard(serial)
                raise
            self._run_plan = plan
            self.recorder.confirm(serial)
        return run_id

    def command(self, name: str, **kw: Any) -> m.Ack:
        """stop, estop, reset, payload (tip_mass_kg), reidentify: sent to the loop."""
        if name == "reset":
            return self.supervisor.reset()
        if name == "estop":
            result = self.estop()
            return m.Ack(0, True, result.message, t=result.t)
        makers: dict[str, Callable[[int], m.Command]] = {
            "stop": lambda req: m.Stop(req), "reidentify": lambda req: m.Reidentify(req),
            "payload": lambda req: m.Payload(req, float(kw["tip_mass_kg"])),
        }
        if not self.engine.alive:
            raise EngineError(self.engine.unavailable_reason(), "unavailable")
        return self.engine.request(makers[name])

    def estop(self) -> EstopResult:
        """Emergency stop: always accepted, 0 V (or: nothing is driven), never queued behind a request."""
        return self.supervisor.estop()

    async def estop_async(self) -> EstopResult:
        """:meth:`estop` for the API's event loop: the request is written to the loop's control block
        before the first ``await``, then the answer is awaited (no thread pool, no lock, no queue)."""
        live = self.recorder.run_id_of(self.supervisor.view().serial)
        ticket = self.supervisor.estop_request()
        if ticket is None:
            return self.supervisor.estop()  # no loop process: says so without waiting
        result = await self.supervisor.estop_answered(ticket)
        # the 0 V is written; the record closes as fault a few ms later (the pump): an answer that
        # says "recorded as fault" waits for it, a bounded while (the time to 0 V is in the result)
        deadline = time.monotonic() + RECORD_CLOSE_WAIT_S
        while live is not None and self.recorder.is_open(live) and time.monotonic() < deadline:
            await asyncio.sleep(2e-3)
        return result

    def wait_run_ended(self, run_id: str, *, timeout_s: float) -> bool:
        """Block until ``run_id``'s record is closed (for fast-mode callers and tests)."""
        return self.recorder.wait_closed(run_id, timeout_s=timeout_s)

    # ---- state ----
    # ---- what the telemetry hub reads (server.api.stream_hub.TelemetrySource) ----
    def telemetry_mode(self) -> tuple[bool, bool]:
        view = self.supervisor.view()
        fast = view.status is not None and bool(view.status["fast"])
        return view.alive and view.phase == "running", fast

    def telemetry_ring(self) -> SharedBlocks | None:
        return getattr(self.engine, "blocks", None)

    def sample_model(self, sample: Mapping[str, float]) -> LabState:
        return self.state_model(sample=sample)

    def state_model(self, *, sample: Mapping[str, float] | None = None) -> LabState:
        """The state now; with ``sample`` (a ring row by field name) its signals and run are that
        sample's instead of the newest (the telemetry streams send each sample they are due)."""
        view = self.supervisor.view()
        st = view.status
        # the signals of the run the state names: none while it has not read its first sample
        latest = sample if sample is not None else self.engine.latest(view.serial) if st is not None else None
        run_id = self.recorder.run_id_of(int(sample["serial"]) if sample is not None else view.serial)
        signals: dict[str, Any] = {}
        if latest is not None:
            signals = {k: _finite(latest[k]) for k in COLUMNS}
            code = int(latest["estimator_status"])
            signals["estimator_status"] = ESTIMATOR_STATUS[code] if 0 <= code < 4 else "unknown"
            signals["saturated"] = bool(latest["saturated"])
        known = self.known_ratios.latest(run_id) if view.phase != "running" else None
        if known is not None:  # every field set, so the JSON (exclude_unset) shows them all
            signals["known_omega0"] = KnownOmega0(**known.model_dump())
        return LabState(
            phase=view.phase, run_id=run_id,
            mode=self.recorder.mode_of(view.serial) if view.phase == "running" else None,
            fault_reason=view.reason if view.phase == "fault" else None, backend=self.backend_spec.kind,
            voltage_written=None if st is None or not view.alive else st["last_voltage"],
            loss_of_control=None if st is None or not view.alive else _LOSS_OF_CONTROL[int(st["loss_of_control"])],
            **signals, timing=self._timing(view, run_id), input=_input(st) if view.alive else None,
        )

    def state(self) -> dict[str, Any]:
        """:meth:`state_model` as the JSON of ``GET /api/state``."""
        # signals stay absent (not null) before the first sample, as clients have always seen
        return self.state_model().model_dump(mode="json", exclude_unset=True)

    def _timing(self, view: LoopView, run_id: str | None) -> Timing | None:
        st = view.status
        if st is None or not view.alive:
            return None
        return Timing(
            periods=int(st["periods"]), missed=int(st["missed"]), p50_us=_finite(st["p50_us"]),
            p99_us=_finite(st["p99_us"]), p999_us=_finite(st["p999_us"]), max_us=_finite(st["max_us"]),
            total_periods=int(st["total_periods"]), total_missed=int(st["total_missed"]),
            sample_time_s=st["sample_time"], scheduler=run_scheduler(self.engine.scheduler, fast=bool(st["fast"])),
            of_run=run_id if view.serial else None, frozen=view.phase != "running",
        )

    def is_latest(self, run_id: str) -> bool:
        """Whether run ``run_id`` is the run started last."""
        with self._windows_lock:
            return run_id == self._windows_run_id

    # ---- pump callbacks (engine thread) ----
    def _on_rows(self, serial: int, rows: np.ndarray) -> None:
        self.recorder.append(serial, rows)

    def _on_info(self, ev: m.Identifications) -> None:
        with self._windows_lock:
            if ev.serial == self._windows_of:  # the run started last, not one whose report came late
                self.identifications = ev.windows

    def _on_run_ended(self, ev: m.RunEnded) -> None:
        run_id = self.recorder.run_id_of(ev.serial) if ev.serial else None
        self.recorder.close(ev.serial, ev.status, ev.reason, timing=ev.timing, param_log=ev.param_log,
                            summary=ev.summary, voltage_at_end=ev.last_voltage)
        if run_id is not None and KnownRatios.wanted(ev.summary, backend=self.backend_spec.kind):
            self.known_ratios.submit(run_id)  # only enqueues: the pump goes on at once

    def _on_loop_died(self, reason: str) -> None:
        # at once, without a request: the run is over (nothing drives the arm) and says why
        self.recorder.close_all("failed", reason)


def _input(st: dict[str, float] | None) -> InputCounters | None:
    if st is None:
        return None
    return InputCounters(non_finite_reads=int(st["non_finite_reads"]), bridge_frames=BridgeFrames(
        **{k: int(st[f"frames_{k}"]) for k in ("accepted", "truncated", "malformed", "duplicate", "stale")}))


_LOSS_OF_CONTROL: tuple[Literal["none", "lost", "regained"], ...] = ("none", "lost", "regained")  # control_code


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None  # math, not numpy: 20 of these per state, each 5x slower in numpy
