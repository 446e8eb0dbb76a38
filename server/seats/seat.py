"""One seat of a class as the API sees it: the ordinary endpoints' lab, scoped to one sandbox arm.

A :class:`SeatLab` answers the calls the seat-aware routes make of a
:class:`~server.lab.LabService` (start, stop, e-stop, reset, payload, reidentify, state, the run
store), for its seat alone: its runs are recorded in a store of their own
(``<data_dir>/seats/<seat id>/runs``), so listing them can never show another seat's.

The seat's tip mass is hidden from the seat: its record keeps the true tip and true omega0
columns NaN (as a real arm's would be), its summary has no ``simulation_only`` part and its
parameters no ``plant.tip_mass``; the truth goes to the record's ``truth.json``, which no route
of a seat serves (the instructor's archive carries it: :mod:`server.seats.archive`).
"""

from __future__ import annotations

import asyncio
import dataclasses
import itertools
import math
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np

from flexarm_core import COLUMNS, Config, config_to_nested
from flexarm_core.config.params import ParamError, flatten, omega0_from_tip_mass
from flexarm_core.control.plan import PlanCache, RunPlan, plan_change
from flexarm_core.control.tuning import pole_table_key
from flexarm_core.run.configure import apply_overrides
from flexarm_core.run.lifecycle import Phase as LifePhase
from flexarm_core.run.lifecycle import Refusal, transition
from server.configs import build_config
from server.lab.core import RUN_ENDED_FIRST, PatchResult, Scope
from server.lab.loop_supervisor import EstopResult
from server.lab.params import ParamStore
from server.lab.recorder import RowListener, RunRecords
from server.lab.state import KnownOmega0, LabState, Timing
from server.records.atomic import read_json, write_json_atomic
from server.records.store import RunStore, new_run_id
from server.rt import messages as m
from server.rt.engine import Engine, EngineError
from server.rt.seat_bank import START_BUSY
from server.rt.seat_shared import SeatRing, SeatSlot
from server.rt.shared import ESTIMATOR_STATUS, PHASE_NAMES, PhaseCode
from server.settings import Settings

TRUTH_FILE = "truth.json"
START_TRIES = 500  # periods a seat's start waits for its turn (1 s at 2 ms: thirty seats take 30)
#: the record columns a seat never shows: they would give its hidden tip mass away
HIDDEN_COLUMNS = ("theta_t_true", "omega0_true")
_HIDDEN_INDEX = [COLUMNS.index(name) for name in HIDDEN_COLUMNS]
_OMEGA0_TRUE = COLUMNS.index("omega0_true")
HIDDEN_MASS = ("a seat's tip mass is hidden: the instructor sets it (identify omega0 instead); "
               "a payload change during a run is POST /api/run/payload")


_COMMANDS: dict[str, type[m.Stop | m.EmergencyStop | m.Reset | m.Reidentify]] = {
    "stop": m.Stop, "estop": m.EmergencyStop, "reset": m.Reset, "reidentify": m.Reidentify}


class NoReplays:
    """Seats are not replayed with omega0 known after their runs: thirty replays at the end of an
    exercise would take the API process's cores from the class. ``latest`` is therefore None."""

    def latest(self, run_id: str) -> KnownOmega0 | None:
        return None


@dataclasses.dataclass(frozen=True)
class SeatView:
    alive: bool
    phase: LifePhase
    serial: int
    row: np.ndarray | None  # the seat's status row (SeatSlot), None without a loop


class SeatLab:
    """The lab of one seat: index ``index`` of the loop's seat bank, reached by ``token`` alone."""

    def __init__(self, *, index: int, seat_id: str, token: str, tip_mass_kg: float, settings: Settings,
                 engine: Engine, plans: PlanCache) -> None:
        self.index, self.id, self.token = index, seat_id, token
        self.plans = plans  # the class's run plans, prepared here (request threads), never in the loop process
        self._run_plan: RunPlan | None = None  # the live (or last) run's plan as its changes left it
        self.settings = settings
        self.engine = engine  # the loop process every seat shares (the state's placement)
        self.tip_mass_kg = tip_mass_kg  # hidden from the seat; the instructor may change it
        self.initial_tip_mass_kg = tip_mass_kg  # the class seed's: what the lab's first questions are graded on
        self.student: str | None = None
        self.store = RunStore(Path(settings.data_dir) / "seats" / seat_id)
        self.recorder = RunRecords(self.store, closing_facts=lambda mode: {"seat": self.id, "student": self.student})
        self.param_store = ParamStore(sample_time_s=settings.sample_time_s)
        self.known_ratios = NoReplays()
        self.identifications: list[dict[str, Any]] = []
        self.true_omega0: float | None = None  # of the newest sample (the instructor's view)
        self._latest: tuple[int, np.ndarray] | None = None  # (serial, masked row + estimator, saturated)
        self._serial = itertools.count(1)
        self._lock = threading.Lock()  # one start or reset of this seat at a time
        self._patch_lock = threading.Lock()  # one PATCH of this seat at a time
        self._data_lock = threading.Lock()  # the pump's latest row and windows against readers
        self._fault_reason: str | None = None  # why the seat's last run faulted (its RunEnded)
        self._ring: SeatRing | None = None  # its rows of the seat ring, for its telemetry hub

    # ---- what a dashboard source reads of a lab (server.dashboard_source), the seat's own ----
    @property
    def config(self) -> Config:
        return self.param_store.config

    @property
    def run_config(self) -> Config:
        """The seat's live (or last) run's parameters; its ``plant.tip_mass`` is the hidden one."""
        return self.param_store.run_config

    @property
    def row_listeners(self) -> list[RowListener]:
        """Consumers of each batch of the seat's samples (masked: no truth), as ``Lab.row_listeners``."""
        return self.recorder.row_listeners

    @property
    def scenario(self) -> str:
        return self.param_store.scenario

    backend_spec = m.BackendSpec()  # a seat's arm is always the simulated one

    def params(self) -> dict[str, Any]:
        """The parameters the seat's next run starts with (its hidden tip mass left out)."""
        return _hidden_params(self.config)

    # ---- what the loop published ----
    def view(self) -> SeatView:
        blocks = self.engine.seat_blocks
        if blocks is None or not self.engine.alive:
            return SeatView(False, "fault", 0, None)
        row = blocks.read_status()[self.index]
        return SeatView(True, PHASE_NAMES[PhaseCode(int(row[SeatSlot.PHASE]))], int(row[SeatSlot.SERIAL]), row)

    def _admit(self, command: Literal["start", "reset"]) -> SeatView:
        view = self.view()
        if not view.alive:
            raise EngineError(self.engine.unavailable_reason(), "unavailable")
        step = transition(view.phase, command)
        if isinstance(step, Refusal):
            raise EngineError(step.reason, "conflict")
        return view

    # ---- runs ----
    def start_run(self, *, scenario: str | None = None, params: Mapping[str, Any] | None = None,
                  mode: str = "realtime", duration_s: float | None = None, seed: int = 0) -> str:
        """Start the seat's run with its hidden tip mass; ParamError (bad input) or EngineError (refused)."""
        flat = flatten(params or {})
        if "plant.tip_mass" in flat:
            raise ParamError("plant.tip_mass", HIDDEN_MASS)
        if "run.sample_time" in flat and flat["run.sample_time"] != self.settings.sample_time_s:
            raise ParamError("run.sample_time", f"a seat runs at the class's sample time, "
                             f"{self.settings.sample_time_s:g} s")
        if mode != "realtime":
            raise EngineError("a seat runs its arm in real time only (mode realtime)", "unsupported")
        config = build_config(self.config, scenario=scenario, params=params, duration_s=duration_s)
        with self._lock:
            mass = self.tip_mass_kg
            try:  # the hidden mass with these parameters (run.sample_time is the class's: checked above)
                config = apply_overrides(config, {"plant.tip_mass": mass})
            except ParamError as exc:  # its message would name figures of the hidden mass
                raise ParamError(exc.key, "these parameters cannot run on this seat's arm (its tip mass is "
                                 f"hidden); change {exc.key}") from None
            self._admit("start")
            serial, run_id = next(self._serial), new_run_id()
            self.recorder.open(serial, run_id, params=_hidden_params(config), mode=mode, metadata={
                "kind": "seat", "seat": self.id, "student": self.student, "status": "running",
                "scenario": scenario, "mode": mode, "backend": "sim", "seed": seed,
                "sample_time": config.run.sample_time, "duration": config.run.duration, "columns": list(COLUMNS),
            })
            write_json_atomic(self.store.runs_dir / run_id / TRUTH_FILE, {
                "tip_mass_kg": mass, "omega0_rad_s": config.plant.omega0, "payload_changes": []})
            with self._data_lock:
                self.identifications = []
            self.param_store.begin_run(config, scenario)
            plan = self.plans.plan(config)
            start = m.Start(0, serial, config, "realtime", seed, m.BackendSpec(), plan)
            try:
                self._send_start(start)
            except EngineError:
                self.recorder.discard(serial)
                raise
            self.recorder.confirm(serial)
            self._run_plan = plan
        return run_id

    def _send_start(self, start: m.Start) -> None:
        """Send ``start``; the loop builds one seat's run a period (START_BUSY), so a refusal for that
        is sent again a period later, for at most :data:`START_TRIES` periods."""
        for _ in range(START_TRIES):
            try:
                self.engine.request(lambda req: m.SeatCommand(req, self.index, start), timeout_s=10.0)
                return
            except EngineError as exc:
                if exc.key != START_BUSY:
                    raise
            time.sleep(self.settings.sample_time_s)
        raise EngineError(f"the loop was busy starting other seats for {START_TRIES} periods; try again",
                          "unavailable")

    def patch(self, nested: Mapping[str, Any], *, scope: Scope | None = None) -> PatchResult:
        """``PATCH /api/params`` for this seat, with :meth:`server.lab.LabService.patch`'s rules; its tip mass
        and sample time are not the seat's to change."""
        flat = flatten(nested)
        if "plant.tip_mass" in flat:
            raise ParamError("plant.tip_mass", HIDDEN_MASS)
        if "run.sample_time" in flat:
            raise ParamError("run.sample_time", f"a seat runs at the class's sample time, "
                             f"{self.settings.sample_time_s:g} s")
        with self._patch_lock:
            view = self.view()
            running = view.alive and view.phase == "running"
            scope = scope or ("run" if running else "default")
            if scope == "run" and not running:
                raise EngineError(f"no run in progress ({view.phase}): scope=run needs a live run; nothing "
                                  "changed (scope=default changes what the next run starts with)", "conflict")
            defaults = self.param_store.validated_defaults(flat) if scope != "run" else None
            applied: list[str] = []
            if running and scope in ("run", "both"):
                plan = self._plan_for(flat)
                change = m.UpdateParams(0, dict(flat), plan)
                try:
                    ack = self.engine.request(lambda req: m.SeatCommand(req, self.index, change))
                except EngineError as exc:
                    if exc.kind == "param":  # its message may name figures of the hidden mass
                        raise ParamError(exc.key or "", "these parameters cannot run on this seat's arm (its "
                                         f"tip mass is hidden); change {exc.key}") from None
                    if exc.kind != "conflict":
                        raise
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
            return PatchResult(tuple(applied), _hidden_params(self.run_config) if applied == ["run"] else self.params())

    def _plan_for(self, flat: Mapping[str, Any]) -> RunPlan | None:
        """The run's plan after a change that needs another (a new outer-pole table), as
        :meth:`server.lab.LabService._plan_for`; None where the run's plan still serves."""
        try:
            new = apply_overrides(self.run_config, flat)
        except ParamError:
            return None  # the loop refuses the change
        if pole_table_key(new) == pole_table_key(self.run_config):
            return None
        plan = self._run_plan
        return plan_change(plan, new, table=self.plans.table(new)) if plan is not None else self.plans.plan(new)

    def command(self, name: str, **kw: Any) -> m.Ack:
        """stop, estop, reset, payload (tip_mass_kg), reidentify: for this seat alone."""
        inner: m.Stop | m.EmergencyStop | m.Reset | m.Payload | m.Reidentify
        if name == "payload":
            inner = m.Payload(0, float(kw["tip_mass_kg"]))
        elif name in _COMMANDS:
            inner = _COMMANDS[name](0)
        else:
            raise ValueError(f"no seat command {name!r}: {', '.join([*_COMMANDS, 'payload'])}")
        if not self.engine.alive:  # one loop process for every seat: the operator's reset restarts it
            why = self.engine.died_reason or "the loop process is not running"
            raise EngineError(f"{why}; the instructor restarts it (POST /api/run/reset with the operator token)",
                              "unavailable")
        return self.engine.request(lambda req: m.SeatCommand(req, self.index, inner))

    def estop(self) -> EstopResult:
        if not self.engine.alive:
            return EstopResult(False, "no loop process: the seat's arm is not driven (0 V)", None)
        ack = self.command("estop")
        return EstopResult(ack.t is not None, ack.message, ack.t)

    async def estop_async(self) -> EstopResult:
        """:meth:`estop` off the event loop (a seat's e-stop goes through the command queue)."""
        return await asyncio.to_thread(self.estop)

    def set_tip_mass(self, tip_mass_kg: float) -> None:
        """The instructor sets the hidden tip mass: the next run starts with it, a live run changes now."""
        with self._lock:
            self.tip_mass_kg = tip_mass_kg
        view = self.view()
        if view.alive and view.phase == "running":
            ack = self.engine.request(lambda req: m.SeatCommand(
                req, self.index, m.Payload(0, tip_mass_kg, reason="instructor")))
            run_id = self.recorder.run_id_of(view.serial)
            if run_id is not None:
                plant = self.param_store.run_config.plant
                _add_payload_truth(self.store.runs_dir / run_id / TRUTH_FILE, ack.t, tip_mass_kg,
                                   omega0_from_tip_mass(tip_mass_kg, stiffness=plant.stiffness, length=plant.length))

    # ---- state ----
    # ---- what the telemetry hub reads (server.api.stream_hub.TelemetrySource) ----
    def telemetry_mode(self) -> tuple[bool, bool]:
        view = self.view()
        return view.alive and view.phase == "running", False  # a seat runs in real time only

    def telemetry_ring(self) -> SeatRing | None:
        """The seat's rows of the seat ring, its truth masked: its hub streams every due sample once."""
        blocks = self.engine.seat_blocks
        if blocks is None:
            return None
        if self._ring is None or self._ring.blocks is not blocks:  # (a new loop: new blocks)
            self._ring = SeatRing(blocks, self.index, hidden=HIDDEN_COLUMNS)
        return self._ring

    def sample_model(self, sample: Mapping[str, float]) -> LabState:
        return self.state_model(sample=sample)

    def state_model(self, *, sample: Mapping[str, float] | None = None) -> LabState:
        """The seat's state now; with ``sample`` (a :class:`SeatRing` row by field name, truth masked)
        its signals and run are that sample's instead of the newest."""
        view = self.view()
        serial = int(sample["serial"]) if sample is not None else view.serial
        run_id = self.recorder.run_id_of(serial)
        signals: dict[str, Any] = {}
        if sample is None:
            with self._data_lock:
                latest = self._latest
            if latest is not None and latest[0] == view.serial and view.serial:
                sample = dict(zip((*COLUMNS, "estimator_status", "saturated"), latest[1].tolist(), strict=True))
        if sample is not None:
            signals = {k: _finite(float(sample[k])) for k in COLUMNS}
            code = int(sample["estimator_status"])
            signals["estimator_status"] = ESTIMATOR_STATUS[code] if 0 <= code < 4 else "unknown"
            signals["saturated"] = bool(sample["saturated"])
        row = view.row
        timing = None
        if row is not None:
            timing = Timing(periods=int(row[SeatSlot.STEPS]), missed=int(row[SeatSlot.MISSED]), p50_us=None,
                            p99_us=None, p999_us=None, max_us=None, total_periods=int(row[SeatSlot.STEPS]),
                            total_missed=int(row[SeatSlot.MISSED]), sample_time_s=self.settings.sample_time_s,
                            scheduler="a seat: stepped in the class's seat process", of_run=run_id,
                            frozen=view.phase != "running")
        return LabState(
            phase=view.phase, run_id=run_id, mode="realtime" if view.phase == "running" else None,
            fault_reason=self._fault_reason if view.phase == "fault" else None, backend="sim",
            voltage_written=float(row[SeatSlot.LAST_VOLTAGE]) if row is not None else None,
            **signals, timing=timing, input=None,
        )

    def state(self) -> dict[str, Any]:
        return self.state_model().model_dump(mode="json", exclude_unset=True)

    # ---- the pump (engine thread) ----
    def on_rows(self, serial: int, rows: np.ndarray) -> None:
        """The seat's new samples (record.COLUMNS, then estimator status and saturated): the truth is
        kept for the instructor and masked before anything of the seat's sees it."""
        self.true_omega0 = _finite(float(rows[-1, _OMEGA0_TRUE]))
        rows = rows.copy()
        rows[:, _HIDDEN_INDEX] = np.nan
        with self._data_lock:
            self._latest = (serial, rows[-1])
        self.recorder.append(serial, rows[:, : len(COLUMNS)])

    def on_event(self, event: m.RunEnded | m.Identifications) -> None:
        if isinstance(event, m.Identifications):
            with self._data_lock:
                self.identifications = strip_truth(event.windows)
            return
        run_id = self.recorder.run_id_of(event.serial)
        truth = event.summary.get("simulation_only")
        summary = strip_truth(event.summary)
        log = strip_truth(event.param_log)
        self._fault_reason = event.reason if event.status == "fault" else None
        if run_id is not None and truth is not None:
            _merge_json(self.store.runs_dir / run_id / TRUTH_FILE, {"simulation_only": truth})
        self.recorder.close(event.serial, event.status, event.reason, timing=event.timing, param_log=log,
                            summary=summary, voltage_at_end=event.last_voltage)

    def on_loop_died(self, reason: str) -> None:
        self._fault_reason = reason
        self.recorder.close_all("failed", reason)


def strip_truth(value: Any) -> Any:
    """``value`` without its ``simulation_only`` parts and the instructor's changes (entries whose
    ``reason`` is ``instructor``: the hidden mass), at any depth (a summary, a log, windows)."""
    if isinstance(value, dict):
        return {k: strip_truth(v) for k, v in value.items() if k != "simulation_only"}
    if isinstance(value, list):
        return [strip_truth(v) for v in value if not _by_instructor(v)]
    return value


def _by_instructor(entry: Any) -> bool:
    return isinstance(entry, dict) and entry.get("reason") == "instructor"


def _hidden_params(config: Config) -> dict[str, Any]:
    nested = config_to_nested(config)
    nested.get("plant", {}).pop("tip_mass", None)
    return nested


def _merge_json(path: Path, changes: dict[str, Any]) -> None:
    if path.parent.is_dir():
        write_json_atomic(path, {**(read_json(path) if path.is_file() else {}), **changes})


def _add_payload_truth(path: Path, t: float | None, tip_mass_kg: float, omega0_rad_s: float) -> None:
    if path.is_file():
        truth = read_json(path)
        change = {"t": t, "tip_mass_kg": tip_mass_kg, "omega0_rad_s": omega0_rad_s}
        truth.setdefault("payload_changes", []).append(change)
        write_json_atomic(path, truth)


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None
