"""The adaptive controller: estimator, two-stage GPI, feedforward and re-identification.

One call of :meth:`AdaptiveController.step` is one control period:

1. tip from the sensors, ``theta_t = theta_m - (n/c) Gamma_coup`` (30);
2. the estimator takes the sample (:mod:`flexarm_core.identify.identification`); when its identification ends accepted
   (:mod:`flexarm_core.identify.acceptance`) the outer loop is retuned with the new
   omega0 (certainty equivalence), when it ends failed the omega0 stays;
3. between identifications, the residual monitor checks the model still fits
   and restarts the identification at the next sample when it does not (a
   payload change); a move that starts while omega0 is not identified restarts
   the identification on its first sample (:meth:`AdaptiveController._gate_move`);
4. outer GPI (28) gives ``theta_m_r = theta_m* + C_o (theta_t* - theta_t)``;
5. inner GPI (35) gives ``u_c = u_c* + C_i (theta_m_r - theta_m)``;
6. compensation (18) ``u = u_c + Gamma_coup/k`` and saturation at the limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from flexarm_core.arm.backend import Measurement
from flexarm_core.config.params import Config
from flexarm_core.control import retune as rt
from flexarm_core.control.control_law import ControlLaw
from flexarm_core.control.gpi import (
    InnerDiscrete,
    InnerGPI,
    OuterDiscrete,
    OuterGains,
    OuterGPI,
    inner_gains,
    transfer_functions,
)
from flexarm_core.control.plan import RunPlan, plan_change, prepare_run
from flexarm_core.control.replan import Replanner
from flexarm_core.control.trajectory import RestToRest
from flexarm_core.control.tuning import poles_report
from flexarm_core.events import Event, Omega0Update
from flexarm_core.identify.estimator import EstimatorStatus
from flexarm_core.identify.identification import Identification, IdentificationSequence
from flexarm_core.identify.methods import make_estimator
from flexarm_core.identify.monitor import ResidualMonitor
from flexarm_core.supervise import move_gate


@dataclass(slots=True)
class StepSignals:
    """The signals of the latest control period (units: s, rad, V, N m, rad/s)."""

    t: float = 0.0
    theta_m: float = 0.0
    theta_t: float = 0.0
    theta_t_ref: float = 0.0
    theta_m_ref: float = 0.0
    u: float = 0.0
    gamma_coup: float = 0.0
    omega0_estimate: float = math.nan
    omega0_used: float = math.nan
    estimator_status: str = EstimatorStatus.NOT_READY.value
    saturated: bool = False
    # Diagnostics of the method (NaN: none at this sample). residual_ratio [1]: the residual monitor's
    # mismatch w_fit^2/omega0^2 - 1 where it judged (ResidualMonitor.ratio); estimator_num [N m s^2] and
    # estimator_den [N m s^4]: the algebraic quotient omega0^2 = num/den while identifying
    # (Omega0Estimator.numerator/denominator; svf-ls has none).
    residual_ratio: float = math.nan
    estimator_num: float = math.nan
    estimator_den: float = math.nan


class AdaptiveController:
    """Estimator + adaptive two-stage GPI for one arm.

    Parameters
    ----------
    config : Config
        Plant constants assumed known (A, B, c, n, k: Table I), controller,
        estimator and trajectory settings.
    plan : RunPlan, optional
        What the run reads and never recomputes (:func:`flexarm_core.control.plan.prepare_run`: the outer-pole
        table, the discrete controllers); prepared here if not given.
    """

    def __init__(self, config: Config, plan: RunPlan | None = None) -> None:
        if plan is None:
            plan = prepare_run(config)
        elif not plan.serves(config):
            raise ValueError("the run plan was prepared for another configuration "
                "(flexarm_core.control.plan.prepare_run)")
        self.plan = plan
        self.config = config
        self.config_initial = config  # what the run started with (a known-omega0 shadow replays it)
        plant, ctrl, est = config.plant, config.controller, config.estimator
        h = config.run.sample_time
        self.n_over_c = plant.gear_ratio / plant.stiffness
        self.inv_A = 1.0 / plant.A
        self.B_over_A = plant.B / plant.A
        self.reference = RestToRest(config.trajectory)
        self.omega0 = float(ctrl.omega0_initial)  # the guess
        self.estimator = make_estimator(
            est, stiffness=plant.stiffness, gear_ratio=plant.gear_ratio, sample_time=h,
            band=plan.band,
        )  # fmt: skip
        self.estimator.restart(0.0, omega0_in_use=self.omega0)
        self.monitor = ResidualMonitor(est, sample_time=h, fit=self.estimator.recent)
        self.design: tuple[OuterDiscrete, InnerDiscrete] = (plan.outer, plan.inner)
        self.outer = OuterGPI(plan.outer_gains, plan.outer)
        self.inner = InnerGPI(plan.inner_gains, plan.inner, anti_windup=ctrl.anti_windup)
        # the law and its retunes (control_law.py), the batch engine's too; a retune applies inside the next step
        self.law = ControlLaw(config, self.outer, self.inner, 1.0 / self.omega0**2)
        self.adapt = ctrl.adapt
        # fixed for a run (estimator.* and trajectory.*: session._FIXED_DURING_RUN); read every period
        self._auto_reidentify = est.auto_reidentify
        self.controller_initial = self.transfer_functions()
        self.out = StepSignals(omega0_used=self.omega0)
        # re-planning at an update during a move, provisional retunes (replan.py); None: neither
        self.replanner = Replanner(config, band=plan.band) if ctrl.replan or ctrl.provisional_start > 0.0 else None
        # start, finish, restart of the identifications (identification.py), the batch engine's too
        self.ident = IdentificationSequence(self.estimator, self.monitor, size=None,
                                            replan_window=self.replanner.window if self.replanner else None)
        self.identifications: list[Identification] = self.ident.identifications[0]
        self.events: list[Event] = self.ident.events[0]

    @property
    def auto_reidentify(self) -> bool:
        """Whether the residual monitor may restart the identification: derived, so a mid-run change of
        ``adapt`` takes effect (with adaptation off the omega0 in use is knowingly wrong: it would always fire)."""
        return self._auto_reidentify and self.adapt

    @property
    def limit(self) -> float:
        """The voltage limit [V] the law saturates at."""
        return self.law.limit

    @limit.setter
    def limit(self, value: float) -> None:
        self.law.limit = value

    @property
    def _inv_w2(self) -> float:
        """1/omega0^2 [s^2] of the law in use (the feedforward (23), (36))."""
        return float(self.law.iw2)

    @_inv_w2.setter
    def _inv_w2(self, value: float) -> None:
        self.law.iw2 = value

    @property
    def _retune(self) -> rt.PendingRetune | None:
        """The retune in progress (retune.py), None when there is none."""
        return self.law.retunes.get(0)

    @_retune.setter
    def _retune(self, pending: rt.PendingRetune | None) -> None:
        if pending is None:
            self.law.retunes.pop(0, None)
        else:
            self.law.retunes[0] = pending

    # ---- commands (take effect at the next sample) ----
    def reidentify(self, reason: str = "command") -> None:
        """Restart the identification at the next sample."""
        self.ident.ask(0, reason)

    def set_omega0(self, omega0: float, *, t: float, reason: str) -> None:
        """Retune the outer loop and the feedforward for ``omega0`` [rad/s], from the next sample on.

        Bumpless per ``controller.retune`` (:mod:`flexarm_core.control.retune`); logged as an ``omega0_update``
        (a provisional retune is the re-plan driver's: :mod:`flexarm_core.control.replan`).
        """
        self._retune_omega0(omega0, t)
        self.events.append(Omega0Update(t, omega0, reason))

    def _retune_omega0(self, omega0: float, t: float) -> None:
        self.omega0 = omega0
        # the set pole, or lower where the noise voltage needs it (the plan's table)
        gains, outer = self.plan.outer_tuning(self.config, omega0)
        self._retune_to(gains, outer, None, 1.0 / (omega0 * omega0))

    def outer_feedback_off(self) -> None:
        """Loss-of-control fallback: ``theta_m_ref = theta_m*`` (23), the outer tip feedback off.

        The inner loop needs only A and B (known) and the link driven through the motor angle is a
        passive oscillator, so this holds whatever the true omega0. It is a deliberate step of
        theta_m_ref, not a retune: a pending retune is dropped; the next :meth:`set_omega0`
        restores the outer loop bumplessly (its re-initialisation starts from this law's output).
        """
        o = self.outer
        self.law.feedback_off(0)
        o.gains = OuterGains(g2=o.gains.g2, g1=0.0, g0=0.0)
        self.design = (o.coefs, self.design[1])

    def set_poles(self, *, outer_pole: float, inner_pole: float, config: Config, plan: RunPlan | None = None) -> None:
        """Move the closed-loop poles (a config already validated by the caller), bumpless like an omega0 update.

        ``plan``: the run's plan for ``config`` (:func:`flexarm_core.control.plan.plan_change`), built here if None."""
        plan = plan if plan is not None else plan_change(self.plan, config)
        if not plan.serves_change(config):
            raise ValueError("the run plan was prepared for another configuration "
                "(flexarm_core.control.plan.plan_change)")
        self.plan, self.config = plan, config
        self.law.configure(config)
        plant = config.plant
        inner = plan.inner
        gains, outer = plan.outer_tuning(config, self.omega0)
        self.inner.gains = inner_gains(inner_pole, plant.A, plant.B)
        self._retune_to(gains, outer, inner, self.law.pending_iw2(0))

    def _retune_to(self, gains: Any, outer: OuterDiscrete, inner: InnerDiscrete | None, iw2: float) -> None:
        self.design = (outer, inner if inner is not None else self.design[1])
        self.outer.gains = gains  # the continuous form reported from now on
        self.law.retune(0, outer, inner, iw2)

    def transfer_functions(self) -> dict[str, dict[str, list[float]]]:
        """The continuous design in the paper's form (eqs 39, 41, 43); what runs is :attr:`design`."""
        return transfer_functions(self.outer.gains, self.inner.gains)

    def closed_loop_poles(self) -> dict[str, Any]:
        """The achieved closed-loop poles of the design in use (:func:`flexarm_core.control.tuning.poles_report`)."""
        return poles_report(self.config, self.omega0, *self.design, table=self.plan.pole_table)

    def feedforward(self) -> dict[str, float]:
        """Coefficients of (36) and of (23) for the omega0 in use: 1/A, B/A, 1/omega0^2."""
        return {"inv_A": self.inv_A, "B_over_A": self.B_over_A, "inv_omega0_sq": self._inv_w2}

    # ---- the control period ----
    def step(self, meas: Measurement) -> float:
        """One period: sample ``meas`` in, voltage [V] to hold until the next sample out."""
        t, theta_m, gamma, _ = meas
        theta_t = theta_m - self.n_over_c * gamma
        if self.reference.due(t) is not None:  # (asked here: a call fewer on most periods)
            self._gate_move(t)
        _, accepted, omega0 = self.ident.step(t, theta_m, gamma, self.omega0, self.adapt,
                                              self._auto_reidentify and self.adapt)  # fmt: skip
        if accepted:
            self._retune_omega0(omega0, t)  # (the event is the identification's)

        if self.replanner is None:
            r0, r1, r2, r3, r4 = self.reference.evaluate(t)
        else:
            r0, r1, r2, r3, r4 = self.replanner.reference(self, t, theta_m, gamma)
        u, sat, theta_m_ref = self.law.step(theta_t, theta_m, gamma, r0, r1, r2, r3, r4)  # (23), (28), (35), (18)

        o, est = self.out, self.estimator
        o.t, o.theta_m, o.theta_t, o.theta_t_ref, o.theta_m_ref = t, theta_m, theta_t, r0, theta_m_ref
        o.u, o.gamma_coup, o.saturated = u, gamma, sat != 0.0
        o.omega0_estimate = est.estimate
        o.omega0_used = self.omega0
        o.estimator_status = est.status._value_  # the str (``.value`` is a property: 5x the cost)
        o.residual_ratio = self.monitor.ratio
        o.estimator_num, o.estimator_den = est.numerator, est.denominator
        return u

    def unidentified(self) -> str | None:
        """Why the omega0 in use is not the estimate of a finished, accepted identification (None: it is)."""
        last = self.identifications[-1]
        open_ = self.ident.restart or self.estimator.running
        return move_gate.unidentified(open_=open_, last_accepted=last.accepted, last_verdict=last.verdict)

    def _gate_move(self, t: float) -> None:
        """The move due at ``t`` [s] starts; unidentified, it restarts the identification on its first sample
        (:mod:`flexarm_core.supervise.move_gate`'s rule; one open since this very sample, the run's first, is kept),
        so the window sees the excitation from its start."""
        last = self.identifications[-1]
        reason = move_gate.due_move(
            self.reference, t, reidentify=self.auto_reidentify, running=self.estimator.running,
            restart_pending=self.ident.restart, opened=last.t_start, last_accepted=last.accepted,
            last_verdict=last.verdict,
        )  # fmt: skip
        if reason is not None:  # one due at this sample (residual) starts anyway
            self.ident.ask(0, reason)

    def finish(self, t: float) -> None:
        """Close an identification still open at the end of the run (at ``t`` [s]) as failed, with its reason.

        Idempotent. ``out`` then shows the failure, not a running estimate.
        """
        est = self.estimator
        self.ident.close(t, self.omega0, self.adapt)
        self.out.omega0_estimate = est.estimate
        self.out.estimator_status = est.status.value
