"""One run: a backend, the adaptive controller and the recorder, stepped one period at a time.

The same :class:`RunSession` runs offline as fast as possible
(:func:`flexarm_core.run.simulator.simulate`) and inside the server's real-time
loop; only the pacing differs. Commands are queued and take effect at the
next sample boundary.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexarm_core.arm.backend import Backend, Measurement, SimulatedArm
from flexarm_core.config.params import Config, ParamError
from flexarm_core.control.plan import RunPlan
from flexarm_core.control.tuning import tuning_inputs
from flexarm_core.events import ControlRecovered, EmergencyStop, PayloadChange
from flexarm_core.run.configure import apply_overrides
from flexarm_core.run.controller import AdaptiveController, StepSignals
from flexarm_core.run.record import Recorder
from flexarm_core.run.summary import summarize
from flexarm_core.supervise.divergence import (
    DivergenceDetector,
    LossOfControl,
    Response,
    loss_records,
    loss_summary,
    omega0_identified,
    respond,
)

# Keys that cannot change while the loop runs, and why.
_FIXED_DURING_RUN = {
    "run.": "the sample time and run length are fixed once a run starts; stop and start a new run",
    "trajectory.": "the reference is fixed for a run; stop and start a new run",
    "estimator.": "estimator settings take effect at the next run",
    "controller.anti_windup": "fixed for a run",
    "controller.omega0_initial": "the initial guess only matters at the start of a run",
    "divergence.window": "the detector's window is sized at the start of a run",
}


def fixed_during_run(key: str) -> str | None:
    """Why the dotted parameter ``key`` cannot change while a run goes on, or None if it can (on a
    hardware backend the tip mass cannot either: it is the arm's physical payload)."""
    return next((why for prefix, why in _FIXED_DURING_RUN.items() if key.startswith(prefix)), None)


_REAL_PAYLOAD = "the payload of a real arm changes by hand; mount it, then re-identify (POST /api/run/reidentify)"


@dataclass
class RunResult:
    """A finished run: ``columns`` (record.COLUMNS order), ``summary``, ``events``, ``param_log``."""

    config: Config
    columns: dict[str, np.ndarray]
    summary: dict[str, Any]
    events: list[dict[str, Any]] = field(default_factory=list)
    param_log: list[dict[str, Any]] = field(default_factory=list)


class RunSession:
    """A run of ``config`` against ``backend`` (default: the simulated arm seeded with ``seed``), on ``plan``
    (:func:`flexarm_core.control.plan.prepare_run`; prepared here if not given: the server prepares it off the loop)."""

    def __init__(self, config: Config, *, backend: Backend | None = None, seed: int = 0,
                 plan: RunPlan | None = None) -> None:
        self.config = config
        self.seed = seed
        # the seed a known-omega0 shadow replays (known_shadow.result_with_shadow); a given backend's noise is not it
        self.shadow_seed = None if backend is not None else seed
        self.backend: Backend = backend if backend is not None else SimulatedArm(config, np.random.default_rng(seed))
        # A backend without a truth is a real arm (Backend.truth): its payload is physical.
        self.hardware = self.backend.truth() is None
        if self.hardware and config.payload.change_time is not None:
            raise ParamError("payload.change_time", f"not on the {self.backend.name} backend: {_REAL_PAYLOAD}")
        self.controller = AdaptiveController(config, plan)
        self.divergence = DivergenceDetector(config.divergence, sample_time=config.run.sample_time,
                                             omega0=self.controller.omega0)  # fmt: skip
        self.loss_events: list[dict[str, Any]] = []  # one per loss-of-control episode
        self._stopped_by: str | None = None  # 0 V for the rest of the run: "emergency_stop" | "loss_of_control"
        self.recorder = Recorder()
        self.param_log: list[dict[str, Any]] = []
        self._pending: list[Callable[[], None]] = []
        self._payload_due = config.payload.change_time
        self._estopped = False
        self.t = 0.0
        self.steps = 0
        self._sample_time = config.run.sample_time
        self.last_measurement: Measurement | None = None  # its ``ok`` tells a watchdog of backend faults
        self.last_truth: tuple[float, float] | None = None  # (theta_t, omega0) at that sample, simulation only

    @property
    def done(self) -> bool:
        return self.t >= self.config.run.duration - 0.5 * self.config.run.sample_time

    @property
    def plan(self) -> RunPlan:
        """The run's plan as it stands (a mid-run change of the poles, the noise or the arm brings another)."""
        return self.controller.plan

    @property
    def out(self) -> StepSignals:
        return self.controller.out

    # ---- commands ----
    def reidentify(self) -> None:
        self._pending.append(lambda: self.controller.reidentify("command"))

    @property
    def loss_of_control(self) -> dict[str, Any] | None:
        """The first loss-of-control episode of the run (see :meth:`result`), or None."""
        return self._loss_summary()

    @property
    def control_code(self) -> int:
        """0 control held so far, 1 control lost now, 2 lost earlier and regained (for a status slot)."""
        return 0 if not self.loss_events else (1 if self.divergence.lost else 2)

    def change_payload(self, tip_mass: float, *, reason: str = "command") -> None:
        """Change the tip mass [kg] at the next sample (simulation only; hardware: ParamError)."""
        if self.hardware:
            raise ParamError("plant.tip_mass", f"cannot change on the {self.backend.name} backend: {_REAL_PAYLOAD}")
        spec_check = apply_overrides(self.config, {"plant.tip_mass": tip_mass})  # validates the range
        self._pending.append(lambda: self._apply_payload(spec_check.plant.tip_mass, reason))

    def emergency_stop(self) -> None:
        """0 V from the next sample on, for the rest of the run."""
        self._pending.append(self._estop)

    def update_params(self, overrides: Mapping[str, object], *, plan: RunPlan | None = None) -> Config:
        """Validate and queue a mid-run parameter change; returns the new config. Raises ParamError.

        ``plan``: the run's plan after the change (:func:`flexarm_core.control.plan.plan_change`, prepared off the
        loop), where the change needs another (a new pole table); built at the change if None."""
        for key in overrides:
            why = fixed_during_run(key)
            if why is not None:
                raise ParamError(key, f"cannot change during a run: {why}")
        new = apply_overrides(self.config, overrides)
        if self.hardware and new.plant.tip_mass != self.config.plant.tip_mass:
            raise ParamError(
                "plant.tip_mass", f"cannot change during a run on the {self.backend.name} backend: {_REAL_PAYLOAD}"
            )
        if plan is not None and not plan.serves_change(new):
            raise ValueError("the plan given with the change was prepared for another configuration")
        self._pending.append(lambda: self._apply_params(new, dict(overrides), plan))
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
        backend, ctrl = self.backend, self.controller
        meas = self.last_measurement = backend.read()
        truth = self.last_truth = backend.truth()  # at sample k, like meas
        u = ctrl.step(meas)
        out = ctrl.out
        if self._stopped_by is None:
            # the detector takes the measured tip error (eq 30); its verdict acts at this sample
            det = self.divergence
            code = det.step(det.plan.values, det.state, self.t, out.theta_t - out.theta_t_ref, out.saturated,
                            ctrl.omega0)  # fmt: skip
            if code:
                self._watched(code == det.lost_now)
        if self._stopped_by is not None:
            u = out.u = 0.0
        backend.write(u)
        self.recorder.append(out, truth)
        self.steps += 1
        self.t = self.steps * self._sample_time  # run.* is fixed for a run (_FIXED_DURING_RUN)
        return out

    def result(self) -> RunResult:
        """The run's columns and summary; the known-omega0 ratios are the caller's to add (they run a second
        simulation: :func:`flexarm_core.run.known_shadow.result_with_shadow`)."""
        self.controller.finish(self.t)  # an identification still open ends failed: "the run ended before ..."
        cols = self.recorder.columns()
        limit = self.config.plant.voltage_limit
        summary = summarize(cols, self.controller, voltage_limit=limit)
        summary["seed"] = self.seed
        summary["param_log"] = self.param_log
        summary["backend"] = self.backend.name
        summary["emergency_stopped"] = self._estopped
        summary["loss_of_control"] = self._loss_summary()
        return RunResult(self.config, cols, summary, summary["events"], self.param_log)

    # ---- applied at a sample boundary ----
    def _log(self, changes: dict[str, Any], reason: str) -> None:
        self.param_log.append({"t": self.t, "changes": changes, "reason": reason})

    def _apply_payload(self, tip_mass: float, reason: str) -> None:
        self.backend.set_tip_mass(tip_mass)
        self.config = dataclasses.replace(self.config, plant=dataclasses.replace(self.config.plant, tip_mass=tip_mass))
        self.controller.events.append(PayloadChange(self.t, tip_mass=tip_mass, reason=reason))
        self._log({"plant.tip_mass": tip_mass}, reason)

    def _apply_params(self, new: Config, changes: dict[str, Any], plan: RunPlan | None) -> None:
        old, self.config = self.config, new
        if new.plant.tip_mass != old.plant.tip_mass:
            self.backend.set_tip_mass(new.plant.tip_mass)
        ctrl = new.controller
        if tuning_inputs(new) != tuning_inputs(old):  # the poles, or what chooses the outer one (tuning.py)
            self.controller.set_poles(outer_pole=ctrl.outer_pole, inner_pole=ctrl.inner_pole, config=new, plan=plan)
        self.controller.adapt = ctrl.adapt
        self.controller.limit = new.plant.voltage_limit
        self.divergence.params = new.divergence  # the window stays (_FIXED_DURING_RUN)
        if isinstance(self.backend, SimulatedArm):
            self.backend.plant.set_params(new.plant)
            self.backend.sensors.params = new.sensors
            self.backend.voltage_limit = new.plant.voltage_limit
        self._log(changes, "command")

    def _estop(self) -> None:
        self._estopped = True
        self._stopped_by = "emergency_stop"
        self.controller.events.append(EmergencyStop(self.t))

    # ---- loss of control ----
    def _watched(self, newly: bool) -> None:
        """Act on the detector's verdict at this sample: control ``newly`` lost, else regained."""
        if newly:
            det = self.divergence
            self._lose_control(det.plan.verdict(det.state))
        else:
            self.loss_events[-1]["recovered_t"] = self.t
            self.controller.events.append(ControlRecovered(self.t))

    def _lose_control(self, verdict: LossOfControl) -> None:
        """Apply :func:`flexarm_core.supervise.divergence.respond`'s response to the controller and log the loss."""
        ctl, params = self.controller, self.config.divergence
        good = self.divergence.good_omega0
        code, text = respond(params, hardware=self.hardware, identified=omega0_identified(ctl.identifications,
                             ctl.omega0), good=good, now=ctl.omega0)  # fmt: skip
        if code is Response.STOP:
            self._stopped_by = "loss_of_control"
        elif code is Response.RETUNE:
            ctl.set_omega0(good, t=self.t, reason="loss_of_control")
        elif code is Response.FEEDBACK_OFF:
            ctl.outer_feedback_off()  # set_omega0 (the next accepted identification) restores it
        episode, event = loss_records(self.t, verdict, params, text)
        self.loss_events.append(episode)
        self.controller.events.append(event)

    def _loss_summary(self) -> dict[str, Any] | None:
        return loss_summary(self.loss_events, lost_at_end=self.divergence.lost)
