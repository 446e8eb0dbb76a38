"""A self-contained :class:`~web.source.DashboardSource` for tests and development.

It runs the real closed loop (``flexarm_core.RunSession`` on the simulated arm) in a
background thread paced to wall-clock time (``speed`` x real time, or all at once in
``fast`` mode), so every command of the protocol does what the server's will. It is not
the server's real-time loop: pacing is a 10 ms tick that catches up in batches, and the
"loop timing" it reports is the lateness of those ticks.
"""

from __future__ import annotations

import itertools
import math
import queue
import threading
import time
from collections import deque

import numpy as np

from flexarm_core import (
    SCENARIOS,
    AdaptiveController,
    Config,
    ParamError,
    RunSession,
    apply_overrides,
    config_to_nested,
    scenario_config,
)
from flexarm_core.config.params import flatten
from flexarm_core.config.scenarios import DEFAULT_SCENARIO
from flexarm_core.run.known_shadow import fixed_omega0_columns
from flexarm_core.run.lifecycle import LifeCommand, Refusal, transition
from web.fake_records import FakeRecordLibrary
from web.source import (
    TELEMETRY_COLUMNS,
    Command,
    FloatArray,
    Identification,
    Mode,
    Phase,
    RunLabels,
    Snapshot,
    empty_telemetry,
    run_labels,
)


class FakeSource:
    """Simulated arm behind the dashboard protocol.

    ``speed`` scales run time against wall time (1 = real time); ``pause_at`` (s of run time)
    holds a realtime run at that instant, still "running" (for screenshots); ``tick_s`` is
    the pacing period in s; ``retain_s`` how much telemetry is kept.
    """

    def __init__(
        self, *, speed: float = 1.0, pause_at: float | None = None, seed: int = 0,
        tick_s: float = 0.01, retain_s: float = 120.0, scenario: str = DEFAULT_SCENARIO,
    ) -> None:
        self.speed, self.pause_at, self.seed, self.tick_s, self.retain_s = speed, pause_at, seed, tick_s, retain_s
        self._commands: queue.SimpleQueue[Command] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._run_ids = itertools.count(1)
        self._phase: Phase = "idle"
        self._mode: Mode = "realtime"
        self._scenario = scenario
        self._pending: Config = scenario_config(scenario)
        self._idle_controller = AdaptiveController(self._pending)
        self._session: RunSession | None = None
        self._run_id = "run-0"
        self._fault: str | None = None
        self._comparison: dict[str, FloatArray] | None = None
        self._run_labels: RunLabels | None = None
        self._seq = 0  # sequence number of the newest sample ever produced
        self._chunks: deque[tuple[int, np.ndarray]] = deque()  # (seq of first row, rows)
        self._lateness_us: deque[float] = deque(maxlen=2000)
        self._missed = 0
        self._start_wall = 0.0
        self._stop = threading.Event()
        #: the runs this source ran, as recorded runs for the dashboard (web/records.py)
        self.records = FakeRecordLibrary()
        self._thread = threading.Thread(target=self._loop, name="fake-source", daemon=True)
        self._thread.start()

    # -- DashboardSource ----------------------------------------------------------------
    def scenarios(self) -> list[str]:
        return list(SCENARIOS)

    def send(self, command: Command) -> None:
        self._commands.put(command)

    def comparison(self) -> dict[str, FloatArray] | None:
        with self._lock:
            return self._comparison

    def telemetry(self, since_seq: int) -> tuple[int, dict[str, FloatArray]]:
        with self._lock:
            parts = [rows[max(0, since_seq + 1 - first):] for first, rows in self._chunks
                     if first + len(rows) - 1 > since_seq]
            last = self._seq
        if not parts:
            return last, empty_telemetry()
        rows = np.concatenate(parts)
        return last, {name: rows[:, i].copy() for i, name in enumerate(TELEMETRY_COLUMNS)}

    def snapshot(self) -> Snapshot:
        with self._lock:
            session = self._session
            controller = session.controller if session else self._idle_controller
            config = session.config if session else self._pending
            out = controller.out
            truth = session.backend.truth() if session else None
            lateness = np.asarray(self._lateness_us) if self._lateness_us else np.zeros(1)
            tfs = controller.transfer_functions()
            identifications: list[Identification] = [
                {"t_start": i.t_start, "t_update": i.t_update, "omega0_estimate": i.omega0_estimate}
                for i in controller.identifications
            ] if session else []
            estimate = out.omega0_estimate if session and math.isfinite(out.omega0_estimate) else None
            ff = controller.feedforward()
            return {
                "phase": self._phase, "mode": self._mode, "run_id": self._run_id,
                "t": out.t if session else 0.0,
                "theta_m": out.theta_m if session else 0.0,
                "theta_t": (truth[0] if truth else out.theta_t) if session else 0.0,
                "theta_t_ref": out.theta_t_ref if session else 0.0,
                "u": out.u if session else 0.0,
                "omega0_estimate": estimate,
                "omega0_used": float(controller.omega0),
                "omega0_true": truth[1] if truth else config.plant.omega0,
                "omega0_initial": config.controller.omega0_initial,
                "estimator_status": out.estimator_status if session else "not_ready",  # type: ignore[typeddict-item]
                "identifications": identifications,
                "controller": {
                    "outer": {"num": tfs["outer"]["num"], "den": tfs["outer"]["den"]},
                    "inner": {"num": tfs["inner"]["num"], "den": tfs["inner"]["den"]},
                    "feedforward": {"inv_A": ff["inv_A"], "B_over_A": ff["B_over_A"],
                                    "inv_omega0_sq": ff["inv_omega0_sq"]},
                },
                "timing": {"p50_us": float(np.percentile(lateness, 50)), "p99_us": float(np.percentile(lateness, 99)),
                           "max_us": float(lateness.max()), "missed": self._missed},
                "backend": "simulated", "fault_reason": self._fault,
                "params": config_to_nested(config), "scenario": self._scenario,
                "run": None if self._run_labels is None else RunLabels(**self._run_labels),
                "known_omega0": None,  # no known-omega0 replay here (the server's runs have one)
            }

    def close(self) -> None:
        """Stop the background thread."""
        self._stop.set()
        self._thread.join(timeout=5.0)

    # -- the loop -----------------------------------------------------------------------
    def _loop(self) -> None:
        deadline = time.monotonic()
        while not self._stop.is_set():
            deadline += self.tick_s
            now = time.monotonic()
            if deadline < now - self.tick_s:  # fell behind by more than a tick: skip ahead
                self._missed += int((now - deadline) / self.tick_s)
                deadline = now
            self._stop.wait(max(0.0, deadline - now))
            self._lateness_us.append(max(0.0, time.monotonic() - deadline) * 1e6)
            while True:
                try:
                    command = self._commands.get_nowait()
                except queue.Empty:
                    break
                with self._lock:
                    self._handle(command)
            self._advance()

    def _advance(self) -> None:
        with self._lock:
            session = self._session
            if self._phase != "running" or session is None:
                return
            if self._mode == "fast":
                target = session.config.run.duration
            else:
                target = (time.monotonic() - self._start_wall) * self.speed
                if self.pause_at is not None:
                    target = min(target, self.pause_at)
            rows = []
            while session.t < target - 1e-12 and not session.done:
                s = session.step()
                truth = session.backend.truth()
                theta_t, omega0_true = truth if truth else (s.theta_t, math.nan)
                rows.append((s.t, s.theta_m, theta_t, s.theta_t_ref, s.u, s.omega0_estimate,
                             s.omega0_used, omega0_true, s.theta_m_ref, s.gamma_coup, s.residual_ratio,
                             s.estimator_num, s.estimator_den))
            if rows:
                self._chunks.append((self._seq + 1, np.asarray(rows, dtype=np.float64)))
                self._seq += len(rows)
                while self._chunks and self._chunks[0][1][-1, 0] < rows[-1][0] - self.retain_s:
                    self._chunks.popleft()
            if session.done:
                self._phase = "stopped"
                self._archive("finished")

    def _new_run(self, run_id: str | None = None) -> None:
        self._run_id = run_id or f"run-{next(self._run_ids)}"
        self._chunks.clear()

    def _handle(self, command: Command) -> None:
        kind = command["type"]
        step = transition(self._phase, _LIFE_COMMAND[kind])  # the loop's rules, not a copy
        if isinstance(step, Refusal):
            self._last_error: str | None = step.reason
            return
        try:
            if command["type"] == "start":
                config = apply_overrides(scenario_config(command["scenario"]), flatten(command["params"]))
                self._scenario, self._mode, self._fault = command["scenario"], command["mode"], None
                self._session = RunSession(config, seed=self.seed)
                self._comparison = _fixed_omega0_run(config, self.seed)
                self._new_run()
                self._run_labels = run_labels(self._run_id, config, scenario=command["scenario"],
                                              mode=command["mode"])
                self._start_wall = time.monotonic()
                self._lateness_us.clear()
                self._missed = 0
            elif kind == "reset":
                self._fault, self._session, self._comparison = None, None, None
                self._run_labels = None
                self._new_run()
            elif kind == "estop":
                if "close_run" in step.effects and self._session is not None:
                    self._session.emergency_stop()
                    self._session.step()  # 0 V goes out at once, not at the next tick
                self._fault = "emergency stop"
            elif command["type"] == "payload" and self._session is not None:
                self._session.change_payload(float(command["tip_mass"]))
            elif kind == "reidentify" and self._session is not None:
                self._session.reidentify()
            elif command["type"] == "set_params":
                flat = flatten(command["params"])
                if "to_run" in step.effects and self._session is not None:
                    self._session.update_params(flat)  # that run only, as the server's default scope
                else:
                    self._pending = apply_overrides(self._pending, flat)
                    self._idle_controller = AdaptiveController(self._pending)
            elif command["type"] == "select_scenario":
                self._pending = scenario_config(command["scenario"])
                self._idle_controller = AdaptiveController(self._pending)
                self._scenario = command["scenario"]
        except (ParamError, KeyError) as exc:  # a rejected command changes nothing
            self._last_error = str(exc)
            return
        was = self._phase
        self._phase = step.phase
        if was == "running" and step.phase != "running":
            self._archive("fault" if step.phase == "fault" else "stopped")

    def _archive(self, status: str) -> None:
        """Add the run that just ended to :attr:`records` (lock held)."""
        if self._run_labels is None or self._session is None or not self._chunks:
            return
        rows = np.concatenate([r for _first, r in self._chunks])
        controller = self._session.controller
        self.records.add(
            self._run_labels,
            {name: rows[:, i] for i, name in enumerate(TELEMETRY_COLUMNS)}, status=status,
            outcome=f"fault: {self._fault}" if status == "fault" else status,
            identifications=[{"t_start": i.t_start, "t_update": i.t_update, "omega0_estimate": i.omega0_estimate}
                             for i in controller.identifications],
            params=config_to_nested(self._session.config),
            payload_events=[e.to_dict() for e in controller.events if e.type == "payload_change"])


_LIFE_COMMAND: dict[str, LifeCommand] = {
    "start": "start", "stop": "stop", "reset": "reset", "estop": "estop", "payload": "payload",
    "reidentify": "reidentify", "set_params": "params", "select_scenario": "scenario",
}


def _fixed_omega0_run(config: Config, seed: int) -> dict[str, FloatArray] | None:
    """Fig. 6's comparison: the same run with adaptation off, on the run's reference timeline
    (:func:`flexarm_core.run.known_shadow.fixed_omega0_columns`); None if the run does not adapt."""
    if not config.controller.adapt:
        return None
    columns = fixed_omega0_columns(config, seed)
    tip = columns["theta_t_true"] if np.isfinite(columns["theta_t_true"]).all() else columns["theta_t"]
    return {"t": np.asarray(columns["t"], dtype=np.float64), "theta_t": np.asarray(tip, dtype=np.float64),
            "theta_t_ref": np.asarray(columns["theta_t_ref"], dtype=np.float64)}

