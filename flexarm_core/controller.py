"""The adaptive controller: estimator, two-stage GPI, feedforward and re-identification.

One call of :meth:`AdaptiveController.step` is one control period:

1. tip from the sensors, ``theta_t = theta_m - (n/c) Gamma_coup`` (30);
2. the estimator takes the sample; when its identification ends accepted
   (:mod:`flexarm_core.supervisor`) the outer loop is retuned with the new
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

from flexarm_core import move_gate
from flexarm_core import retune as rt
from flexarm_core.backend import Measurement
from flexarm_core.estimator import EstimatorStatus
from flexarm_core.gpi import (
    InnerDiscrete,
    InnerGPI,
    OuterDiscrete,
    OuterGains,
    OuterGPI,
    inner_gains,
    transfer_functions,
)
from flexarm_core.methods import make_estimator
from flexarm_core.monitor import ResidualMonitor, mismatch_event
from flexarm_core.params import Config
from flexarm_core.plan import RunPlan, plan_change, prepare_run
from flexarm_core.replan import Replanner
from flexarm_core.supervisor import Verdict
from flexarm_core.trajectory import RestToRest
from flexarm_core.tuning import poles_report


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


@dataclass
class Identification:
    """One identification: started at ``t_start`` [s] because of ``reason``."""

    t_start: float
    reason: str
    t_update: float | None = None
    omega0_estimate: float | None = None
    accepted: bool = False
    failure: str | None = None  # why no estimate was accepted (insufficient excitation, ...)
    verdict: str | None = None  # how it ended: a supervisor.Verdict name in lower case; None while open

    def as_dict(self) -> dict[str, Any]:
        return {
            "t_start": self.t_start,
            "reason": self.reason,
            "t_update": self.t_update,
            "omega0_estimate": self.omega0_estimate,
            "accepted": self.accepted,
            "failure": self.failure,
            "verdict": self.verdict,
        }


class AdaptiveController:
    """Estimator + adaptive two-stage GPI for one arm.

    Parameters
    ----------
    config : Config
        Plant constants assumed known (A, B, c, n, k: Table I), controller,
        estimator and trajectory settings.
    plan : RunPlan, optional
        What the run reads and never recomputes (:func:`flexarm_core.plan.prepare_run`: the outer-pole
        table, the discrete controllers); prepared here if not given.
    """

    def __init__(self, config: Config, plan: RunPlan | None = None) -> None:
        if plan is None:
            plan = prepare_run(config)
        elif not plan.serves(config):
            raise ValueError("the run plan was prepared for another configuration (flexarm_core.plan.prepare_run)")
        self.plan = plan
        self.config = config
        self.config_initial = config  # what the run started with (a known-omega0 shadow replays it)
        plant, ctrl, est = config.plant, config.controller, config.estimator
        h = config.run.sample_time
        self.n_over_c = plant.gear_ratio / plant.stiffness
        self.inv_k = 1.0 / plant.torque_constant
        self.inv_A = 1.0 / plant.A
        self.B_over_A = plant.B / plant.A
        self.limit = plant.voltage_limit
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
        self._inv_w2 = 1.0 / self.omega0**2
        self._retune: rt.PendingRetune | None = None  # applied inside the next step (retune.py)
        self.adapt = ctrl.adapt
        # fixed for a run (estimator.* and trajectory.*: session._FIXED_DURING_RUN); read every period
        self._auto_reidentify = est.auto_reidentify
        self.identifications: list[Identification] = [Identification(t_start=0.0, reason="start")]
        self.events: list[dict[str, Any]] = []
        self.controller_initial = self.transfer_functions()
        self.out = StepSignals(omega0_used=self.omega0)
        self._restart_at: str | None = None
        # re-planning at an update during a move, provisional retunes (replan.py); None: neither
        self.replanner = Replanner(config, band=plan.band) if ctrl.replan or ctrl.provisional_start > 0.0 else None

    @property
    def auto_reidentify(self) -> bool:
        """Whether the residual monitor may restart the identification: derived, so a mid-run change of
        ``adapt`` takes effect (with adaptation off the omega0 in use is knowingly wrong: it would always fire)."""
        return self._auto_reidentify and self.adapt

    # ---- commands (take effect at the next sample) ----
    def reidentify(self, reason: str = "command") -> None:
        """Restart the identification at the next sample."""
        self._restart_at = reason

    def set_omega0(self, omega0: float, *, t: float, reason: str) -> None:
        """Retune the outer loop and the feedforward for ``omega0`` [rad/s], from the next sample on.

        Bumpless per ``controller.retune`` (:mod:`flexarm_core.retune`).
        """
        self.omega0 = omega0
        # the set pole, or lower where the noise voltage needs it (the plan's table)
        gains, outer = self.plan.outer_tuning(self.config, omega0)
        self._retune_to(gains, outer, None, 1.0 / (omega0 * omega0))
        self.events.append({"t": t, "type": "omega0_update", "omega0": omega0, "reason": reason})

    def outer_feedback_off(self) -> None:
        """Loss-of-control fallback: ``theta_m_ref = theta_m*`` (23), the outer tip feedback off.

        The inner loop needs only A and B (known) and the link driven through the motor angle is a
        passive oscillator, so this holds whatever the true omega0. It is a deliberate step of
        theta_m_ref, not a retune: a pending retune is dropped; the next :meth:`set_omega0`
        restores the outer loop bumplessly (its re-initialisation starts from this law's output).
        """
        o = self.outer
        self._retune = None
        off = OuterDiscrete(d=0.0, c=0.0, ad=o.coefs.ad, bd=o.coefs.bd)
        o.set_gains(OuterGains(g2=o.gains.g2, g1=0.0, g0=0.0), off)
        self.design = (off, self.design[1])

    def set_poles(self, *, outer_pole: float, inner_pole: float, config: Config, plan: RunPlan | None = None) -> None:
        """Move the closed-loop poles (a config already validated by the caller), bumpless like an omega0 update.

        ``plan``: the run's plan for ``config`` (:func:`flexarm_core.plan.plan_change`), built here if None."""
        plan = plan if plan is not None else plan_change(self.plan, config)
        if not plan.serves_change(config):
            raise ValueError("the run plan was prepared for another configuration (flexarm_core.plan.plan_change)")
        self.plan, self.config = plan, config
        plant = config.plant
        inner = plan.inner
        gains, outer = plan.outer_tuning(config, self.omega0)
        self.inner.gains = inner_gains(inner_pole, plant.A, plant.B)
        self._retune_to(gains, outer, inner, self._retune_iw2())

    def _retune_iw2(self) -> float:
        return self._retune.iw2 if self._retune is not None else self._inv_w2

    def _retune_to(self, gains: Any, outer: OuterDiscrete, inner: InnerDiscrete | None, iw2: float) -> None:
        self.design = (outer, inner if inner is not None else self.design[1])
        self.outer.gains = gains  # the continuous form reported from now on
        mode = self.config.controller.retune
        if mode == "none":  # the paper's raw swap, states untouched
            self.outer.set_gains(gains, outer)
            self._inv_w2 = iw2
            if inner is not None:
                self.inner.set_gains(self.inner.gains, inner)
            return
        pending = self._retune
        if pending is not None and inner is None:
            inner = pending.inner  # a pole change still pending keeps its inner loop
        self._retune = rt.PendingRetune(
            outer=outer, inner=inner, iw2=iw2,
            old_outer=self.outer.coefs, old_inner=self.inner.coefs, old_iw2=self._inv_w2,
        )  # fmt: skip

    def _retune_outer(self, pending: rt.PendingRetune, e: float, r2: float) -> None:
        """Apply the pending retune's outer part at this sample's error ``e`` and reference acceleration ``r2``."""
        o = self.outer
        if self.config.controller.retune == "reinit":
            y = rt.outer_law(self._inv_w2, o._g1, o._c, o.x, e, r2)  # what the old law outputs now
            o.set_gains(o.gains, pending.outer)
            self._inv_w2 = pending.iw2
            o.x = rt.outer_reinit_x(y, pending.iw2, pending.outer.d, pending.outer.c, e, r2)
            return
        frac = min(1.0, pending.k / max(1, self.config.controller.ramp_periods))
        assert pending.old_outer is not None
        o.set_gains(o.gains, rt.blend_outer(pending.old_outer, pending.outer, frac) if frac < 1.0 else pending.outer)
        self._inv_w2 = rt.blend(pending.old_iw2, pending.iw2, frac) if frac < 1.0 else pending.iw2

    def _retune_inner(self, pending: rt.PendingRetune, e: float) -> None:
        i, new = self.inner, pending.inner
        if self.config.controller.retune == "reinit":
            if new is not None:
                u = i.output(e)
                i.set_gains(i.gains, new)
                i.w1 = rt.inner_reinit_w1(u, new, e, i.w2)
            self._retune = None
            return
        frac = min(1.0, pending.k / max(1, self.config.controller.ramp_periods))
        if new is not None:
            assert pending.old_inner is not None
            i.set_gains(i.gains, rt.blend_inner(pending.old_inner, new, frac) if frac < 1.0 else new)
        pending.k += 1
        if frac >= 1.0:
            self._retune = None

    def transfer_functions(self) -> dict[str, dict[str, list[float]]]:
        """The continuous design in the paper's form (eqs 39, 41, 43); what runs is :attr:`design`."""
        return transfer_functions(self.outer.gains, self.inner.gains)

    def closed_loop_poles(self) -> dict[str, Any]:
        """The achieved closed-loop poles of the design in use (:func:`flexarm_core.tuning.poles_report`)."""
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
        self._identify(t, theta_m, gamma)

        if self.replanner is None:
            r0, r1, r2, r3, r4 = self.reference.evaluate(t)
        else:
            r0, r1, r2, r3, r4 = self.replanner.reference(self, t, theta_m, gamma)
        e_outer = r0 - theta_t
        pending = self._retune
        if pending is not None:
            self._retune_outer(pending, e_outer, r2)
        iw2 = self._inv_w2
        theta_m_star = iw2 * r2 + r0  # (23)
        theta_m_ref = theta_m_star + self.outer.step(e_outer)
        u_ff = self.inv_A * (iw2 * r4 + r2) + self.B_over_A * (iw2 * r3 + r1)  # (36)
        e_inner = theta_m_ref - theta_m
        if pending is not None:
            self._retune_inner(pending, e_inner)
        inner, limit = self.inner, self.limit
        u = u_ff + inner.output(e_inner) + gamma * self.inv_k  # (18)
        sat = 0.0
        if u > limit:
            u, sat = limit, 1.0
        elif u < -limit:
            u, sat = -limit, -1.0
        inner.update(e_inner, sat)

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
        open_ = self._restart_at is not None or self.estimator.running
        return move_gate.unidentified(open_=open_, last_accepted=last.accepted, last_verdict=last.verdict)

    def _gate_move(self, t: float) -> None:
        """The move due at ``t`` [s] starts; unidentified, it restarts the identification on its first sample
        (:mod:`flexarm_core.move_gate`'s rule; one open since this very sample, the run's first, is kept), so the
        window sees the excitation from its start."""
        last = self.identifications[-1]
        reason = move_gate.due_move(
            self.reference, t, reidentify=self.auto_reidentify, running=self.estimator.running,
            restart_pending=self._restart_at is not None, opened=last.t_start, last_accepted=last.accepted,
            last_verdict=last.verdict,
        )  # fmt: skip
        if reason is not None:
            self._restart_at = reason

    def finish(self, t: float) -> None:
        """Close an identification still open at the end of the run (at ``t`` [s]) as failed, with its reason.

        Idempotent. ``out`` then shows the failure, not a running estimate.
        """
        est = self.estimator
        if est.running:
            est.close(t, Verdict.RUN_ENDED)
            self._finish_identification(self.identifications[-1], t)
        self.out.omega0_estimate = est.estimate
        self.out.estimator_status = est.status.value

    def _identify(self, t: float, theta_m: float, gamma: float) -> None:
        est = self.estimator
        if self._restart_at is not None:
            self._start_identification(t, self._restart_at)
            self._restart_at = None
        ended = est.update(t, theta_m, gamma)  # every sample: its link filter also feeds the monitor
        if ended:
            self._finish_identification(self.identifications[-1], t)
        judge = self._auto_reidentify and self.adapt and not est.running and not ended  # (auto_reidentify)
        m = self.monitor
        if m.update(self.omega0, judge):  # est.recent took this sample in est.update
            self.events.append(mismatch_event(t, m.mismatch, m.significance))
            self._restart_at = "residual"  # the next sample starts the window (this one is taken)

    def _start_identification(self, t: float, reason: str) -> None:
        est = self.estimator
        if est.running:  # a command while identifying: the open one ends, it does not vanish
            est.close(t, Verdict.RESTARTED)
            self._finish_identification(self.identifications[-1], t)
        est.restart(t, omega0_in_use=self.omega0)
        self.identifications.append(Identification(t_start=t, reason=reason))
        self.events.append({"t": t, "type": "identification_start", "reason": reason})

    def _finish_identification(self, ident: Identification, t: float) -> None:
        est = self.estimator
        ident.t_update = t
        ident.verdict = est.verdict.name.lower()
        self.monitor.rearm()
        if est.status is EstimatorStatus.FROZEN:
            ident.omega0_estimate = est.frozen_value
            ident.accepted = self.adapt
            if self.adapt:
                self.set_omega0(est.frozen_value, t=t, reason=ident.reason)
        else:
            ident.failure = est.failure
            self.events.append({"t": t, "type": "identification_failed", "reason": est.failure})
            if self.replanner is not None and self.replanner.provisional_in_window:
                # the omega0 in use is this window's own, not vetted; close to the truth, the monitor would not
                # fire: the identification restarts at once (replan.py)
                self._restart_at = "provisional"
