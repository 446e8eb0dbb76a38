"""The lab as the API sees it: current parameters, the live run and its record, the loop.

:class:`Lab` ties the loop process (:class:`~server.rt.engine.Engine`) to the
run store: it creates a record before a run starts, appends the samples the
pump hands it, and closes the record when the loop reports the run's end.
"""

from __future__ import annotations

import dataclasses
import itertools
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexarm_core import COLUMNS, Config, apply_overrides, config_to_nested, scenario_config
from flexarm_core.params import flatten
from server.configs import build_config
from server.io.protocol import parse_address
from server.records.store import RunStore, RunWriter, new_run_id, utc_now
from server.rt import messages as m
from server.rt.engine import Engine, EngineError
from server.rt.shared import ESTIMATOR_STATUS, Phase
from server.settings import Settings

SYNC_EVERY_S = 1.0  # fsync of the sample file; os.write every pump period already survives a kill


@dataclass
class ActiveRun:
    run_id: str
    writer: RunWriter
    mode: str
    param_log: list[dict[str, Any]]
    last_sync: float = 0.0


class Lab:
    """Operator-facing state of one server. Thread-safe; every method may block briefly."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.store = RunStore(settings.data_dir)
        base = Config()
        self.config = dataclasses.replace(
            base, run=dataclasses.replace(base.run, sample_time=settings.sample_time_s))
        self.backend_spec = m.BackendSpec(
            kind=settings.backend, rig_address=parse_address(settings.rig_address),
            sync_timeout_s=settings.rig_sync_timeout_s, read_timeout_s=settings.rig_read_timeout_s,
        )
        self.engine = Engine(
            m.LoopSpec(sample_time_s=settings.sample_time_s, spin_s=settings.spin_s,
                       rt_priority=settings.rt_priority, cpu=settings.loop_cpu,
                       watchdog_periods=settings.watchdog_periods),
            on_rows=self._on_rows, on_run_ended=self._on_run_ended, on_info=self._on_info,
        )
        #: extra consumers of each batch of samples (the dashboard's telemetry buffer)
        self.row_listeners: list[Callable[[int, str, np.ndarray], None]] = []
        #: identification windows of the live (or last) run, as the loop reports them
        self.identifications: list[dict[str, Any]] = []
        self.scenario = "paper-exp1" if scenario_config("paper-exp1") == base else "custom"
        self.run_config: Config = self.config  # the live (or last) run's start config
        self.last_run_id: str | None = None
        self._serial = itertools.count(1)
        self._active: dict[int, ActiveRun] = {}
        self._lock = threading.RLock()
        self._patch_lock = threading.Lock()
        self._run_ended = threading.Condition(self._lock)

    # ---- lifecycle ----
    def start(self) -> None:
        self.store.mark_interrupted()
        self.engine.start()

    def stop(self) -> None:
        self.engine.stop()
        with self._lock:
            for serial in list(self._active):
                self._close(serial, "interrupted", "the server stopped", None, [], {})

    # ---- parameters ----
    def params(self) -> dict[str, Any]:
        return config_to_nested(self.config)

    def patch_params(self, nested: Mapping[str, Any]) -> dict[str, Any]:
        """Apply nested overrides now (to the live run too); ParamError/EngineError change nothing."""
        flat = flatten(nested)
        # never hold self._lock while waiting for the loop: the pump needs it to deliver the Ack
        with self._patch_lock:
            new = apply_overrides(self.config, flat)
            with self._lock:
                live = self._live()
            ack = self.engine.request(lambda req: m.UpdateParams(req, dict(flat))) if live else None
            with self._lock:
                if live is not None and ack is not None and live.run_id in self._run_ids():
                    live.param_log.append({"t": ack.t, "changes": flat, "reason": "command"})
                    live.writer.write_json("param_log.json", live.param_log)
                self.config = new
            return self.params()

    def _run_ids(self) -> set[str]:
        return {a.run_id for a in self._active.values()}

    def select_scenario(self, name: str) -> dict[str, Any]:
        """Make scenario ``name``'s preset the current parameters (keeps the sample time)."""
        self.config = build_config(self.config, scenario=name)
        self.scenario = name
        return self.params()

    # ---- runs ----
    def _live(self) -> ActiveRun | None:
        return next(iter(self._active.values()), None)

    def start_run(self, *, scenario: str | None = None, params: Mapping[str, Any] | None = None,
                  mode: str = "realtime", duration_s: float | None = None, seed: int = 0) -> str:
        """Start a run; returns its id. Raises ParamError (bad input) or EngineError (refused)."""
        config = build_config(self.config, scenario=scenario, params=params, duration_s=duration_s)
        with self._lock:
            if self._active:
                raise EngineError("a run is already in progress; stop it first", "conflict")
            serial, run_id = next(self._serial), new_run_id()
            writer = self.store.create(run_id, params=config_to_nested(config), metadata={
                "kind": "live", "status": "running", "scenario": scenario, "mode": mode,
                "backend": self.backend_spec.kind, "seed": seed, "sample_time": config.run.sample_time,
                "duration": config.run.duration, "columns": list(COLUMNS),
            })
            self._active[serial] = ActiveRun(run_id, writer, mode, [], time.monotonic())
            self.identifications, self.run_config = [], config
            if scenario:  # every view (REST, each dashboard) names the scenario of the run it shows
                self.scenario = scenario
        try:
            run_mode: m.Mode = "fast" if mode == "fast" else "realtime"
            self.engine.request(lambda req: m.Start(req, serial, config, run_mode, seed,
                                                    self.backend_spec), timeout_s=10.0)
        except EngineError:
            with self._lock:
                active = self._active.pop(serial, None)
            if active is not None:
                active.writer.close()
                self.store.delete(run_id)
            raise
        with self._lock:
            self.last_run_id = run_id
        return run_id

    def command(self, name: str, **kw: Any) -> m.Ack:
        """stop, estop, reset, payload (tip_mass_kg), reidentify: sent to the loop."""
        makers: dict[str, Callable[[int], m.Command]] = {
            "stop": lambda req: m.Stop(req), "estop": lambda req: m.EmergencyStop(req),
            "reset": lambda req: m.Reset(req), "reidentify": lambda req: m.Reidentify(req),
            "payload": lambda req: m.Payload(req, float(kw["tip_mass_kg"])),
        }
        if name == "reset" and not self.engine.alive:
            self.engine.stop()
            self._interrupt_all("the loop process died")
            self.engine.start()
        return self.engine.request(makers[name])

    def wait_run_ended(self, run_id: str, *, timeout_s: float) -> bool:
        """Block until ``run_id`` is no longer live (for fast-mode callers and tests)."""
        deadline = time.monotonic() + timeout_s
        with self._run_ended:
            while any(a.run_id == run_id for a in self._active.values()):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._run_ended.wait(left)
        return True

    # ---- state ----
    def state(self) -> dict[str, Any]:
        st = self.engine.status() if self.engine.alive else None
        latest = self.engine.latest() if st is not None else None
        with self._lock:
            live = self._live()
            phase = "fault" if st is None else Phase(int(st["phase"])).name.lower()
            reason = self.engine.blocks.reason() if st is not None else "the loop process is not running"
            run_id = live.run_id if live else self.last_run_id
        signals: dict[str, Any] = {}
        if latest is not None:
            signals = {k: _finite(latest[k]) for k in COLUMNS}
            code = int(latest["estimator_status"])
            signals["estimator_status"] = ESTIMATOR_STATUS[code] if 0 <= code < 4 else "unknown"
            signals["saturated"] = bool(latest["saturated"])
        timing = None if st is None else {
            "periods": int(st["periods"]), "missed": int(st["missed"]), "p50_us": _finite(st["p50_us"]),
            "p99_us": _finite(st["p99_us"]), "p999_us": _finite(st["p999_us"]),
            "max_us": _finite(st["max_us"]), "total_periods": int(st["total_periods"]),
            "total_missed": int(st["total_missed"]), "sample_time_s": st["sample_time"],
            "scheduler": self.engine.scheduler,
        }
        return {
            "phase": phase, "run_id": run_id, "mode": live.mode if live else None,
            "fault_reason": reason if phase == "fault" else None, "backend": self.backend_spec.kind,
            "voltage_written": None if st is None else st["last_voltage"],
            "loss_of_control": None if st is None else ("none", "lost", "regained")[int(st["loss_of_control"])],
            **signals, "timing": timing,
            "input": None if st is None else {  # what the loop refused to act on, since the backend opened
                "non_finite_reads": int(st["non_finite_reads"]),
                "bridge_frames": {k: int(st[f"frames_{k}"])
                                  for k in ("accepted", "truncated", "malformed", "duplicate", "stale")},
            },
        }

    # ---- pump callbacks (engine thread) ----
    def _on_rows(self, serial: int, rows: np.ndarray) -> None:
        with self._lock:
            active = self._active.get(serial)
        if active is None:
            return
        for listener in self.row_listeners:
            listener(serial, active.run_id, rows)
        # disk I/O outside the lock, so state() (the stream, the API) never waits on an fsync
        active.writer.append(rows)
        now = time.monotonic()
        if now - active.last_sync >= SYNC_EVERY_S:
            active.writer.sync()
            active.last_sync = now

    def _on_info(self, ev: m.Identifications) -> None:
        with self._lock:
            if ev.serial in self._active:
                self.identifications = ev.windows

    def _on_run_ended(self, ev: m.RunEnded) -> None:
        self._close(ev.serial, ev.status, ev.reason, ev.timing, ev.param_log, ev.summary,
                    voltage_at_end=ev.last_voltage)

    def _close(self, serial: int, status: str, reason: str | None, timing: dict[str, Any] | None,
               param_log: list[dict[str, Any]], summary: dict[str, Any], *,
               voltage_at_end: float | None = None) -> None:
        with self._lock:
            active = self._active.get(serial)
        if active is None:
            return
        writer = active.writer
        writer.write_json("param_log.json", param_log or active.param_log)
        if summary:
            writer.write_json("summary.json", summary)
        writer.update_metadata(status=status, ended=utc_now(), fault_reason=reason, timing=timing,
                               scheduler=self.engine.scheduler, rows_lost=self.engine.rows_lost,
                               voltage_at_end=voltage_at_end)  # None: the loop did not report it
        writer.close()
        with self._lock:
            self._active.pop(serial, None)
            self._run_ended.notify_all()

    def _interrupt_all(self, reason: str) -> None:
        with self._lock:
            for serial in list(self._active):
                self._close(serial, "interrupted", reason, None, [], {})


def _finite(x: float) -> float | None:
    return x if np.isfinite(x) else None
