"""The dashboard's view of the lab: :class:`web.source.DashboardSource` on top of :class:`LabService`.

Everything here returns at once: ``snapshot`` reads the loop's shared memory and the
lab's bookkeeping, ``telemetry`` reads a buffer the pump fills, and ``send`` only
enqueues; a worker thread carries commands to the lab (which waits for the loop's
answer there, never in a GUI callback).

Two things never wait on that worker: the emergency stop goes straight onto the loop's
command queue from ``send`` (it must not queue behind a start waiting for the loop's
answer), and the Fig. 6 comparison is simulated on a thread of its own.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
from collections import deque
from typing import Any

import numpy as np

from flexarm_core import COLUMNS, SCENARIOS, ParamError, config_to_nested
from flexarm_core.control.tuning import transfer_functions_at
from flexarm_core.run.known_shadow import fixed_omega0_columns
from server.lab import LabService
from server.lab.loop_supervisor import EstopResult
from server.rt.engine import EngineError
from web.source import (
    TELEMETRY_COLUMNS,
    Command,
    FloatArray,
    KnownRatio,
    RunLabels,
    Snapshot,
    empty_telemetry,
    run_labels,
)

log = logging.getLogger(__name__)
RETAIN_S = 120.0  # telemetry kept for the dashboard (the protocol asks for at least 60 s)
COMPARISON_MAX_S = 30.0  # longer runs get no fixed-omega0 comparison (it is simulated here)
_COL = {name: COLUMNS.index(name) for name in COLUMNS}


class TelemetryBuffer:
    """The current run's samples with increasing sequence numbers, last ``RETAIN_S`` only."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._chunks: deque[tuple[int, np.ndarray]] = deque()  # (seq of the first row, rows)
        self._seq = 0
        self.run_id: str | None = None

    def add(self, serial: int, run_id: str, rows: np.ndarray) -> None:
        with self._lock:
            if run_id != self.run_id:
                self._chunks.clear()
                self.run_id = run_id
            self._chunks.append((self._seq + 1, rows))
            self._seq += rows.shape[0]
            newest_t = rows[-1, _COL["t"]]
            while len(self._chunks) > 1 and self._chunks[0][1][-1, _COL["t"]] < newest_t - RETAIN_S:
                self._chunks.popleft()

    def since(self, since_seq: int) -> tuple[int, dict[str, FloatArray]]:
        with self._lock:
            parts = [rows[max(0, since_seq + 1 - first):] for first, rows in self._chunks
                     if first + rows.shape[0] - 1 > since_seq]
            last = self._seq
        if not parts:
            return last, empty_telemetry()
        data = np.concatenate(parts)
        out = {name: data[:, _COL[name]].copy() for name in TELEMETRY_COLUMNS if name in _COL}
        # the tip as the dashboard draws it: true in simulation, eq (30) on hardware
        true_tip = data[:, _COL["theta_t_true"]]
        out["theta_t"] = np.where(np.isfinite(true_tip), true_tip, data[:, _COL["theta_t"]])
        return last, out


class LabDashboardSource:
    """:class:`web.source.DashboardSource` for a running :class:`LabService`."""

    def __init__(self, lab: LabService) -> None:
        self.lab = lab
        self.buffer = TelemetryBuffer()
        lab.row_listeners.append(self.buffer.add)
        self.last_error: str | None = None
        self._labels: tuple[str, str | None, str] | None = None  # (run id, scenario, mode)
        # the fixed-omega0 comparison of the run started last (:meth:`comparison`)
        self._compared: dict[str, FloatArray] | None = None
        self._commands: queue.SimpleQueue[Command | None] = queue.SimpleQueue()
        # a wake-up for the comparer: it simulates the newest run's comparison
        self._compare_jobs: queue.SimpleQueue[bool | None] = queue.SimpleQueue()
        self._compare_gen = 0  # a newer start makes an older comparison stale
        self._compare_run: tuple[int, str, Any] | None = None  # (generation, run id, config) to compare with
        self._worker = threading.Thread(target=self._work, name="dashboard-commands", daemon=True)
        self._worker.start()
        self._comparer = threading.Thread(target=self._compare_forever, name="dashboard-comparison",
                                          daemon=True)
        self._comparer.start()

    # ---- reads ----
    def snapshot(self) -> Snapshot:
        lab = self.lab
        state = lab.state()
        running = state["phase"] in ("running", "stopped", "fault") and state["run_id"] is not None
        config = lab.run_config if running else lab.config
        # a change during a run applies to that run only: the sliders show what the run uses
        shown = config_to_nested(lab.run_config) if state["phase"] == "running" else lab.params()
        omega0_used = state.get("omega0_used") or config.controller.omega0_initial
        plant = config.plant
        tfs = transfer_functions_at(config, omega0_used, lab.plans.table(config))  # the lab's: built once
        timing = state["timing"] or {}
        true_tip = state.get("theta_t_true")
        # what the amplifier gets: the loop's last written voltage (0 after an e-stop), not the
        # controller's last output
        written = state.get("voltage_written")
        u = written if written is not None else (state.get("u") or 0.0)
        return {
            "phase": state["phase"], "mode": state["mode"] or "realtime",
            "run_id": state["run_id"] or "none",
            "t": state.get("t") or 0.0, "theta_m": state.get("theta_m") or 0.0,
            "theta_t": true_tip if true_tip is not None else (state.get("theta_t") or 0.0),
            "theta_t_ref": state.get("theta_t_ref") or 0.0, "u": float(u),
            "omega0_estimate": state.get("omega0_estimate"),
            "omega0_used": float(omega0_used),
            "omega0_true": state.get("omega0_true") if lab.backend_spec.kind == "sim" else None,
            "omega0_initial": config.controller.omega0_initial,
            "estimator_status": state.get("estimator_status", "not_ready"),
            "identifications": [
                {"t_start": w["t_start"], "t_update": w["t_update"], "omega0_estimate": w["omega0_estimate"]}
                for w in lab.identifications],
            "controller": {
                "outer": {"num": tfs["outer"]["num"], "den": tfs["outer"]["den"]},
                "inner": {"num": tfs["inner"]["num"], "den": tfs["inner"]["den"]},
                "feedforward": {"inv_A": 1.0 / plant.A, "B_over_A": plant.B / plant.A,
                                "inv_omega0_sq": 1.0 / (omega0_used * omega0_used)},
            },
            "timing": {"p50_us": _num(timing.get("p50_us")), "p99_us": _num(timing.get("p99_us")),
                       "max_us": _num(timing.get("max_us")), "missed": int(timing.get("missed", 0))},
            "backend": "simulated" if lab.backend_spec.kind == "sim" else "udp-bridge",
            "fault_reason": state["fault_reason"] or self.last_error,
            "params": shown, "scenario": lab.scenario,
            "run": self._labels_of(state["run_id"]),
            "known_omega0": _known_ratio(state.get("known_omega0")),
        }

    def _labels_of(self, run_id: str | None) -> RunLabels | None:
        """The shown run's labels from its record (read once per run) and its config."""
        if run_id is None:
            return None
        cached = self._labels
        if cached is None or cached[0] != run_id:
            meta = self.lab.store.metadata(run_id)
            cached = (run_id, (meta or {}).get("scenario"), str((meta or {}).get("mode") or "realtime"))
            if meta is not None:  # not readable yet: ask again next frame
                self._labels = cached
        return run_labels(run_id, self.lab.run_config, scenario=cached[1], mode=cached[2])

    def telemetry(self, since_seq: int) -> tuple[int, dict[str, FloatArray]]:
        return self.buffer.since(since_seq)

    def comparison(self) -> dict[str, FloatArray] | None:
        """The fixed-omega0 comparison on the run's reference timeline (both start their moves on the schedule);
        its ``theta_t_ref`` is the run's nominal one. Never waits."""
        compared, run = self._compared, self._compare_run
        if compared is None or run is None or not self.lab.is_latest(run[1]):
            return None  # another run (started by the API) is the one shown: this comparison is not its
        return compared

    def scenarios(self) -> list[str]:
        return list(SCENARIOS)

    # ---- commands ----
    def send(self, command: Command) -> None:
        if command["type"] == "estop":  # its own path: straight to the loop, behind nothing
            log.warning("emergency stop from the dashboard by %s", command.get("by", "an unnamed session"))
            if not self.lab.supervisor.estop_nowait(self._estop_answered):
                self.last_error = None  # no loop process: nothing is driven; the state says fault
            return
        self._commands.put(command)

    def _estop_answered(self, result: EstopResult) -> None:
        self.last_error = None if result.driven else f"estop: {result.message}"

    def close(self) -> None:
        self._commands.put(None)
        self._compare_jobs.put(None)
        self._worker.join(5)
        self._comparer.join(5)

    def _work(self) -> None:
        while (command := self._commands.get()) is not None:
            try:
                self._apply(command)
                self.last_error = None
            except (ParamError, EngineError, KeyError, ValueError) as exc:
                self.last_error = f"{command.get('type')}: {exc}"
                log.warning("dashboard command refused: %s", self.last_error)

    def _apply(self, command: Command) -> None:
        lab, kind = self.lab, command["type"]
        if kind == "start":
            scenario = command.get("scenario")
            params = command.get("params")
            self._compared, self._compare_run = None, None
            self._compare_gen += 1
            # the defaults (which the dropdown's scenario made, and later PATCHes changed) plus the
            # page's values, recorded under the scenario's name: the same config as before, and
            # the record says which scenario it came from
            full = config_to_nested(lab.config)
            for group, values in (params or {}).items():  # type: ignore[attr-defined]
                full.setdefault(group, {}).update(values)
            run_id = lab.start_run(scenario=str(scenario) if scenario else None, params=full,
                                   mode=command.get("mode", "realtime"))  # type: ignore[arg-type]
            self._compare_run = (self._compare_gen, run_id, lab.run_config)
            self._compare_jobs.put(True)
        elif kind == "payload":
            lab.command("payload", tip_mass_kg=float(command["tip_mass"]))  # type: ignore[typeddict-item]
        elif kind == "set_params":
            lab.patch_params(command["params"])  # type: ignore[typeddict-item]
        elif kind == "select_scenario":
            lab.select_scenario(str(command["scenario"]))  # type: ignore[typeddict-item]
        elif kind in ("stop", "reset", "reidentify"):
            lab.command(kind)

    def _compare_forever(self) -> None:
        while self._compare_jobs.get() is not None:
            run = self._compare_run
            if run is None:
                continue
            generation, _, config = run
            try:
                comparison = self._compare(config)
            except Exception as exc:  # a comparison is a nicety: it must not take the thread down
                log.warning("fixed-omega0 comparison failed: %s", exc)
                continue
            if generation == self._compare_gen and comparison is not None:  # not overtaken by a newer start
                self._compared = comparison

    def _compare(self, config: Any) -> dict[str, FloatArray] | None:
        """The same run with omega0 fixed at the initial guess (Fig. 6), simulated aside on the run's reference
        timeline (:func:`flexarm_core.run.known_shadow.fixed_omega0_columns`)."""
        if config.run.duration > COMPARISON_MAX_S or self.lab.backend_spec.kind != "sim":
            return None
        columns = fixed_omega0_columns(config, 0)
        return {"t": columns["t"], "theta_t": columns["theta_t_true"], "theta_t_ref": columns["theta_t_ref"]}


def _known_ratio(known: dict[str, Any] | None) -> KnownRatio | None:
    """/api/state's ``known_omega0`` (simulation only) as the panel shows it; None when absent."""
    if not known:
        return None
    request = known.get("first_move_from_request")
    return {"status": known["status"], "first_move": known["first_move_ratio_to_known"],
            "payload_move": known["payload_move_ratio_to_known"], "unavailable": known["unavailable"],
            "from_request": None if request is None else {
                "ratio": request["ratio_to_known"], "band_time_s": request["band_time"],
                "known_band_time_s": request["known_band_time"]}}


def _num(x: Any) -> float:
    return float(x) if x is not None and math.isfinite(float(x)) else 0.0
