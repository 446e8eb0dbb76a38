"""One run: a backend, the adaptive controller and the recorder, stepped one period at a time.

The same :class:`RunSession` runs offline as fast as possible
(:func:`flexarm_core.simulator.simulate`) and inside the server's real-time
loop; only the pacing differs. Commands are queued and take effect at the
next sample boundary.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexarm_core.backend import Backend, Measurement, SimulatedArm
from flexarm_core.controller import AdaptiveController, StepSignals
from flexarm_core.params import Config, ParamError, apply_overrides
from flexarm_core.record import Recorder
from flexarm_core.summary import summarize

# Keys that cannot change while the loop runs, and why.
_FIXED_DURING_RUN = {
    "run.": "the sample time and run length are fixed once a run starts; stop and start a new run",
    "trajectory.": "the reference is fixed for a run; stop and start a new run",
    "estimator.": "estimator settings take effect at the next run",
    "controller.anti_windup": "fixed for a run",
    "controller.omega0_initial": "the initial guess only matters at the start of a run",
}


@dataclass
class RunResult:
    """A finished run: ``columns`` (record.COLUMNS order), ``summary``, ``events``, ``param_log``."""

    config: Config
    columns: dict[str, np.ndarray]
    summary: dict[str, Any]
    events: list[dict[str, Any]] = field(default_factory=list)
    param_log: list[dict[str, Any]] = field(default_factory=list)


class RunSession:
    """A run of ``config`` against ``backend`` (default: the simulated arm seeded with ``seed``)."""

    def __init__(self, config: Config, *, backend: Backend | None = None, seed: int = 0) -> None:
        self.config = config
        self.seed = seed
        self.backend: Backend = backend if backend is not None else SimulatedArm(config, np.random.default_rng(seed))
        self.controller = AdaptiveController(config)
        self.recorder = Recorder()
        self.param_log: list[dict[str, Any]] = []
        self._pending: list[Callable[[], None]] = []
        self._payload_due = config.payload.change_time
        self._estopped = False
        self.t = 0.0
        self.steps = 0
        self.last_measurement: Measurement | None = None  # its ``ok`` tells a watchdog of backend faults
        self.last_truth: tuple[float, float] | None = None  # (theta_t, omega0) at that sample, simulation only

    @property
    def done(self) -> bool:
        return self.t >= self.config.run.duration - 0.5 * self.config.run.sample_time

    @property
    def out(self) -> StepSignals:
        return self.controller.out

    # ---- commands ----
    def reidentify(self) -> None:
        self._pending.append(lambda: self.controller.reidentify("command"))

    def change_payload(self, tip_mass: float, *, reason: str = "command") -> None:
        """Change the tip mass [kg] at the next sample (simulation; hardware raises)."""
        spec_check = apply_overrides(self.config, {"plant.tip_mass": tip_mass})  # validates the range
        self._pending.append(lambda: self._apply_payload(spec_check.plant.tip_mass, reason))

    def emergency_stop(self) -> None:
        """0 V from the next sample on, for the rest of the run."""
        self._pending.append(self._estop)

    def update_params(self, overrides: Mapping[str, object]) -> Config:
        """Validate and queue a mid-run parameter change; returns the new config. Raises ParamError."""
        for key in overrides:
            for prefix, why in _FIXED_DURING_RUN.items():
                if key.startswith(prefix):
                    raise ParamError(key, f"cannot change during a run: {why}")
        new = apply_overrides(self.config, overrides)
        self._pending.append(lambda: self._apply_params(new, dict(overrides)))
        return new

    # ---- the period ----
    def step(self) -> StepSignals:
        """Read, control, write, record one period."""
        if self._pending:
            pending, self._pending = self._pending, []
            for action in pending:
                action()
        if self._payload_due is not None and self.t >= self._payload_due - 1e-9:
            self._payload_due = None
            self._apply_payload(self.config.payload.new_tip_mass, "scheduled")
        meas = self.last_measurement = self.backend.read()
        truth = self.last_truth = self.backend.truth()  # at sample k, like meas
        u = self.controller.step(meas)
        if self._estopped:
            u = self.controller.out.u = 0.0
        self.backend.write(u)
        self.recorder.append(self.controller.out, truth)
        self.steps += 1
        self.t = self.steps * self.config.run.sample_time
        return self.controller.out

    def result(self) -> RunResult:
        self.controller.finish(self.t)  # an identification still open ends failed: "the run ended before ..."
        cols = self.recorder.columns()
        summary = summarize(cols, self.controller, voltage_limit=self.config.plant.voltage_limit)
        summary["seed"] = self.seed
        summary["param_log"] = self.param_log
        summary["backend"] = self.backend.name
        summary["emergency_stopped"] = self._estopped
        return RunResult(self.config, cols, summary, self.controller.events, self.param_log)

    # ---- applied at a sample boundary ----
    def _log(self, changes: dict[str, Any], reason: str) -> None:
        self.param_log.append({"t": self.t, "changes": changes, "reason": reason})

    def _apply_payload(self, tip_mass: float, reason: str) -> None:
        self.backend.set_tip_mass(tip_mass)
        self.config = dataclasses.replace(self.config, plant=dataclasses.replace(self.config.plant, tip_mass=tip_mass))
        self.controller.events.append({"t": self.t, "type": "payload_change", "tip_mass": tip_mass, "reason": reason})
        self._log({"plant.tip_mass": tip_mass}, reason)

    def _apply_params(self, new: Config, changes: dict[str, Any]) -> None:
        old, self.config = self.config, new
        if new.plant.tip_mass != old.plant.tip_mass:
            self.backend.set_tip_mass(new.plant.tip_mass)
        ctrl = new.controller
        if (ctrl.outer_pole, ctrl.inner_pole) != (old.controller.outer_pole, old.controller.inner_pole):
            self.controller.set_poles(outer_pole=ctrl.outer_pole, inner_pole=ctrl.inner_pole, config=new)
        self.controller.adapt = ctrl.adapt
        self.controller.limit = new.plant.voltage_limit
        if isinstance(self.backend, SimulatedArm):
            self.backend.plant.set_params(new.plant)
            self.backend.sensors.params = new.sensors
            self.backend.voltage_limit = new.plant.voltage_limit
        self._log(changes, "command")

    def _estop(self) -> None:
        self._estopped = True
        self.controller.events.append({"t": self.t, "type": "emergency_stop"})
