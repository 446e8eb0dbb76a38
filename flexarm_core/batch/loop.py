"""The closed loop of :class:`flexarm_core.RunSession` for B runs at once.

One period, for every member together (the same order as ``RunSession.step``):
sensors (encoder rounding, strain-gauge noise from the member's own
``default_rng(seed)`` in blocks of 4096 as :class:`flexarm_core.arm.sensors.Sensors`
draws it), estimator and freeze/update, outer and inner GPI with the
compensation (18) and saturation, plant. The reference is shared (one
trajectory per batch; :mod:`flexarm_core.batch.replan` re-plans it per member);
per member may differ: tip mass, initial omega0, adaptation on/off, sensor noise
and encoder step, estimator method (members are grouped by method).

The identification (estimator, acceptance, residual monitor and automatic
re-identification) is the single run's sequencing (:mod:`flexarm_core.identify.identification`, with the
batch's figures in :mod:`flexarm_core.batch.identify`), the GPI law and its retunes the controller's
(:mod:`flexarm_core.control.control_law`), both on (B,) arrays; a scheduled
payload change (``payload.change_time``) is applied before the sample's read,
as ``RunSession.step`` does; the loss-of-control detector and its response
(:mod:`flexarm_core.batch.divergence`) run after the control law, as
``RunSession._watch`` does. Not modelled: mid-run commands (a batch run has
none). A member's signals, identifications and events equal
:func:`flexarm_core.simulate` with the same config and seed bit for bit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from flexarm_core.arm.plant import ArmBatch
from flexarm_core.arm.sensors import _NOISE_BLOCK
from flexarm_core.batch.divergence import BatchDivergence
from flexarm_core.batch.estimators import FROZEN, STATUS_NAMES
from flexarm_core.batch.identify import BatchIdentification
from flexarm_core.batch.replan import BatchReplan
from flexarm_core.batch.result import RUN_FIELDS, BatchResult
from flexarm_core.config.params import Config
from flexarm_core.control.control_law import ControlLaw
from flexarm_core.control.gpi import InnerGPI, OuterGPI
from flexarm_core.control.plan import PlanCache, RunPlan
from flexarm_core.control.trajectory import RestToRest
from flexarm_core.events import PayloadChange
from flexarm_core.run.record import COLUMNS
from flexarm_core.run.summary import WITHIN
from flexarm_core.supervise import move_gate

# Keys that may differ between the members of one batch; everything else must be equal.
VARYING_KEYS = (
    "plant.tip_mass",
    "controller.omega0_initial",
    "controller.adapt",
    "sensors.torque_noise_std",
    "sensors.encoder_resolution",
    "estimator.method",
    "payload.new_tip_mass",
)
FALSE_SETTLE = 0.02  # "settled, but later more than 2% off" (issue 5)

__all__ = ["RUN_FIELDS", "VARYING_KEYS", "BatchResult", "check_batch", "run_batch"]


def check_batch(configs: Sequence[Config]) -> None:
    """Raise ValueError if ``configs`` cannot share one batch (see :data:`VARYING_KEYS`)."""
    if not configs:
        raise ValueError("a batch needs at least one config")
    varying: dict[str, set[str]] = {}
    for key in VARYING_KEYS:
        group, name = key.split(".")
        varying.setdefault(group, set()).add(name)
    groups = [f.name for f in dataclasses.fields(Config)]
    base = configs[0]
    base_fields = {g: _fields(getattr(base, g), varying.get(g, set())) for g in groups}
    checked = {id(base)}  # configs are values: a sweep's runs share one per point but their seed
    for i, c in enumerate(configs):
        if id(c) in checked:
            continue
        checked.add(id(c))
        for g in groups:
            part = getattr(c, g)
            if part is getattr(base, g):  # apply_overrides keeps untouched groups: the common, cheap case
                continue
            mine = _fields(part, varying.get(g, set()))
            if mine != base_fields[g]:
                diff = ", ".join(f"{g}.{k}" for k in mine if mine[k] != base_fields[g][k])
                raise ValueError(f"run {i} differs from run 0 in {diff}; only {', '.join(VARYING_KEYS)} may vary")


def _fields(group: object, skip: set[str]) -> dict[str, object]:
    return {k: v for k, v in vars(group).items() if k not in skip}


def run_batch(configs: Sequence[Config], seeds: Sequence[int], *, record: bool = False,
              plans: Sequence[RunPlan] | None = None) -> BatchResult:
    """Run ``configs[i]`` with sensor seed ``seeds[i]`` for every i, vectorised; see the module docstring.

    ``record`` keeps every signal, (B, n) per column (8 bytes x 14 columns per sample and run). ``plans``:
    each run's plan (:func:`flexarm_core.control.plan.prepare_run`; a sweep prepares them once for all its
    chunks), prepared here if None, once per distinct configuration.
    """
    if len(configs) != len(seeds):
        raise ValueError(f"{len(configs)} configs but {len(seeds)} seeds")
    check_batch(configs)
    if plans is None:
        cache = PlanCache()
        plans = [cache.plan(c) for c in configs]
    elif len(plans) != len(configs) or not all(p.serves(c) for p, c in zip(plans, configs, strict=True)):
        raise ValueError("plans must be one per config, each prepared for its config (flexarm_core.control.plan)")
    B = len(configs)
    methods = np.array([c.estimator.method for c in configs])
    runs: dict[str, np.ndarray] = {}
    columns: dict[str, np.ndarray] = {}
    idents: list[list[dict[str, Any]]] = [[] for _ in range(B)]
    events: list[list[dict[str, Any]]] = [[] for _ in range(B)]
    losses: list[dict[str, Any] | None] = [None] * B
    for method in dict.fromkeys(methods.tolist()):
        idx = np.flatnonzero(methods == method)
        members = idx.tolist()
        part = _run_group([configs[i] for i in members], [int(seeds[i]) for i in members],
                          [plans[i] for i in members], record=record)
        for j, i in enumerate(members):
            idents[i], events[i], losses[i] = part.identifications[j], part.events[j], part.loss_of_control[j]
        for k, v in part.runs.items():
            if k not in runs:
                runs[k] = np.empty(B, dtype=v.dtype if v.dtype.kind != "U" else object)
            runs[k][idx] = v
        for k, v in part.columns.items():
            if k not in columns:
                columns[k] = np.empty((B, v.shape[1]))
            columns[k][idx] = v
    for k in ("method", "status"):
        runs[k] = runs[k].astype(str)
    return BatchResult(runs, columns, idents, events, losses)


def _gate_move(t: float, reference: RestToRest, ident: BatchIdentification) -> None:
    """The shared reference's move due at ``t`` [s] starts; each member that re-identifies restarts its
    identification where move_gate's rule says (AdaptiveController._gate_move per member)."""
    reference.go()
    est = ident.estimator
    for b in np.flatnonzero(ident.auto).tolist():
        last = ident.identifications[b][-1]
        reason = move_gate.restart_at_move(
            t, reidentify=True, running=bool(est.running[b]), restart_pending=bool(ident.restart[b]),
            opened=last.t_start, last_accepted=last.accepted, last_verdict=last.verdict,
        )  # fmt: skip
        if reason is not None:
            ident.ask(b, reason)


def _noise(seeds: Sequence[int], stds: np.ndarray, n: int) -> np.ndarray:
    """(B, n) standard normals: member b's stream of ``default_rng(seeds[b])`` as Sensors draws it.

    Sensors draws blocks of 4096; a Generator fills an array one value after
    the other, so the first j values of a block of 4096 are the j values of a
    shorter draw, and the last, partial block is drawn only as far as needed
    (test_batch checks the equality with single runs).
    """
    out = np.zeros((len(seeds), n))
    for b, seed in enumerate(seeds):
        if stds[b] == 0.0:
            continue  # Sensors draws nothing when there is no noise
        rng = np.random.default_rng(seed)
        for start in range(0, n, _NOISE_BLOCK):
            out[b, start : start + _NOISE_BLOCK] = rng.standard_normal(min(_NOISE_BLOCK, n - start))
    return out


def _run_group(configs: Sequence[Config], seeds: Sequence[int], plans: Sequence[RunPlan], *,
               record: bool) -> BatchResult:
    group = _Group(configs, seeds, plans, record=record)
    for k in range(group.n):
        group.period(k)
    return group.result()


class _Tally:
    """The online figures of B runs (summary.summarize's definitions), of the first identification where they
    concern one."""

    def __init__(self, B: int, n: int, w_true: np.ndarray) -> None:
        self.w_true = w_true
        self.last_out = np.full(B, -1)  # last sample in the first identification's window with the estimate off 1%
        self.inside_end = np.zeros(B, dtype=bool)
        self.max_dev = np.full(B, np.nan)
        self.k_update = np.full(B, n)  # the first freeze's sample: "after the update" for accepted members (n: never)
        self.sq_all, self.sq_after, self.max_after = np.zeros(B), np.zeros(B), np.zeros(B)
        self.cnt_after = np.zeros(B)
        self.max_u, self.n_sat = np.zeros(B), np.zeros(B)

    def window(self, k: int, window: np.ndarray, ident: BatchIdentification) -> None:
        """Sample ``k`` of the first identification's window, for the ``window`` members."""
        est, w_true = ident.estimator, self.w_true
        with np.errstate(invalid="ignore"):
            inside = np.abs(est.estimate - w_true) <= WITHIN * w_true
            dev = np.abs(est.estimate - w_true) / w_true
        self.last_out = np.where(window & ~inside, k, self.last_out)
        self.inside_end = np.where(window, inside, self.inside_end)
        settled = window & ~np.isnan(est.settled_at)
        self.max_dev = np.where(settled & ~np.isnan(dev), np.fmax(self.max_dev, dev), self.max_dev)
        self.k_update[window & ~ident.first_open] = k

    def take(self, k: int, err: np.ndarray, u: np.ndarray, limit: float) -> None:
        """Sample ``k``'s true tip error ``err`` [rad] and voltage ``u`` [V]."""
        self.sq_all += err * err
        after = k >= self.k_update
        self.sq_after += np.where(after, err * err, 0.0)
        self.cnt_after += after
        self.max_after = np.where(after, np.maximum(self.max_after, np.abs(err)), self.max_after)
        self.max_u = np.maximum(self.max_u, np.abs(u))
        self.n_sat += np.abs(u) >= limit


class _Group:
    """B runs of one estimator method, stepped one period at a time (the module docstring's order)."""

    def __init__(self, configs: Sequence[Config], seeds: Sequence[int], plans: Sequence[RunPlan], *,
                 record: bool) -> None:  # fmt: skip
        self.configs, self.seeds, self.plans = configs, seeds, plans
        self.cfg = cfg = configs[0]
        B = self.B = len(configs)
        h = self.h = cfg.run.sample_time
        n = self.n = round(cfg.run.duration / h)
        self.arm = ArmBatch([c.plant for c in configs], sample_time=h)
        self.std = np.array([c.sensors.torque_noise_std for c in configs])
        q = np.array([c.sensors.encoder_resolution for c in configs])
        self.noise = _noise(seeds, self.std, n)
        self.has_noise, self.has_q = self.std != 0.0, q > 0.0
        self.q_safe = np.where(self.has_q, q, 1.0)
        self.payload_due = cfg.payload.change_time  # RunSession._payload_due: the same for every member
        self.n_over_c = cfg.plant.gear_ratio / cfg.plant.stiffness
        self.reference = RestToRest(cfg.trajectory)
        self.omega0 = omega0 = np.array([float(c.controller.omega0_initial) for c in configs])  # the guess
        self.ident = ident = BatchIdentification(configs, omega0=omega0)  # updates omega0 in place
        self.div = BatchDivergence(cfg.divergence, size=B, sample_time=h, omega0=omega0)  # RunSession._watch's
        # the law and its retunes, the controller's (control_law.py); each member's outer pole its own config's
        outer = OuterGPI.lanes(plans[0].outer_gains, [p.outer for p in plans])
        inner = InnerGPI(plans[0].inner_gains, plans[0].inner, anti_windup=cfg.controller.anti_windup, size=B)
        self.law = ControlLaw(cfg, outer, inner, np.array([1.0 / w**2 for w in omega0.tolist()]))
        # re-planning at omega0 updates and provisional retunes (controller.replan, provisional_start): replan.py's
        self.rp = None
        if cfg.controller.replan or cfg.controller.provisional_start > 0.0:
            self.rp = BatchReplan(configs, plans, reference=self.reference,
                                  law=self.law, retune=self.retune, events=ident.events)  # fmt: skip
            ident.replan_window = self.rp.window
        self.w_true = self.arm.omega0
        self.tally = _Tally(B, n, self.w_true)
        self.cols = {c: np.empty((B, n)) for c in COLUMNS} if record else {}

    def retune(self, b: int, t: float) -> None:
        """AdaptiveController._retune_omega0 for member ``b`` at ``t`` [s], to its ``omega0[b]``."""
        w = float(self.omega0[b])
        self.law.retune(b, self.plans[b].outer_tuning(self.configs[b], w)[1], None, 1.0 / (w * w))

    def period(self, k: int) -> None:
        """Sample ``k``: read, control, watch, write, record (``RunSession.step``)."""
        t = k * self.h
        if self.payload_due is not None and t >= self.payload_due - 1e-9:  # RunSession._apply_payload, before the read
            self._payload_change(t)
        arm, ident = self.arm, self.ident
        # --- read (SimulatedArm.read) ---
        x0 = arm.x[0]
        theta_m = np.where(self.has_q, np.round(x0 / self.q_safe) * self.q_safe, x0)
        g_true = arm.coupling_torque()
        gamma = np.where(self.has_noise, g_true + self.std * self.noise[:, k], g_true)
        # --- controller.step ---
        theta_t = theta_m - self.n_over_c * gamma
        first = ident.first_open.copy()
        if self.reference.due(t) is not None:  # AdaptiveController._gate_move, before the identification's sample
            _gate_move(t, self.reference, ident)
        running, accepted = ident.take(t, theta_m, gamma)
        if accepted is not False and accepted.any():
            for b in np.flatnonzero(accepted).tolist():  # AdaptiveController._retune_omega0: at this sample's law
                self.retune(b, t)
        window = running & first
        if window.any():
            self.tally.window(k, window, ident)
        r = self.reference.evaluate(t)
        if self.rp is not None:  # AdaptiveController.step: Replanner.reference after the identification
            r = self.rp.reference_at(t, theta_m, gamma, r, ident=ident, omega0=self.omega0)
        u, sat, theta_m_ref = self.law.step(theta_t, theta_m, gamma, *r)
        omega0_used = self.omega0.copy() if self.cols else self.omega0  # out.omega0_used was taken before the watch
        if self.cfg.divergence.enabled:  # disabled, the detector cannot act: its figures are not reported
            u = self._watch(t, theta_t - r[0], sat, u)
        # --- write (SimulatedArm.write: the voltage is already within the limit) ---
        tip_true = arm.x[2]  # sample k's true tip, before the plant moves on (as RunSession records it)
        arm.step(u)
        self.tally.take(k, tip_true - r[0], u, self.cfg.plant.voltage_limit)
        if self.cols:
            self._record(k, t, (theta_m, theta_t, r[0], theta_m_ref, u, gamma, omega0_used, tip_true, running))

    def _payload_change(self, t: float) -> None:
        self.payload_due = None
        configs = self.configs
        self.arm.set_plants([dataclasses.replace(c.plant, tip_mass=c.payload.new_tip_mass) for c in configs])
        self.w_true = self.tally.w_true = self.arm.omega0
        for b, c in enumerate(configs):
            self.ident.events[b].append(PayloadChange(t, tip_mass=c.payload.new_tip_mass, reason="scheduled"))

    def _watch(self, t: float, tip_error: np.ndarray, sat: np.ndarray, u: np.ndarray) -> np.ndarray:
        """RunSession._watch: loss of control, its response; the voltage with 0 V for the members stopped."""
        ident, div = self.ident, self.div
        retune_to, feedback_off = div.watch(t, tip_error, sat != 0.0, self.omega0, ident.events,
                                            ident.identifications)  # fmt: skip
        for b in retune_to:  # AdaptiveController.set_omega0: applied at the next sample's law
            self.retune(b, t)
        for b in feedback_off:  # AdaptiveController.outer_feedback_off: a pending retune is dropped
            self.law.feedback_off(b)
        return np.where(div.stopped, 0.0, u) if div.stopped.any() else u

    def _record(self, k: int, t: float, signals: tuple[Any, ...]) -> None:
        theta_m, theta_t, r0, theta_m_ref, u, gamma, omega0_used, tip_true, running = signals
        est, cols = self.ident.estimator, self.cols
        for name, v in (
            ("t", t), ("theta_m", theta_m), ("theta_t", theta_t), ("theta_t_ref", r0),
            ("theta_m_ref", theta_m_ref), ("u", u), ("gamma_coup", gamma), ("omega0_estimate", est.estimate),
            ("omega0_used", omega0_used), ("theta_t_true", tip_true), ("omega0_true", self.w_true),
            ("residual_ratio", self.ident.monitor.ratio),
            ("estimator_num", np.where(running, est.numerator, np.nan)),
            ("estimator_den", np.where(running, est.denominator, np.nan)),
        ):  # fmt: skip
            cols[name][:, k] = v

    def result(self) -> BatchResult:
        """The runs' figures (RUN_FIELDS), columns, records."""
        ident, n, h, omega0, w_true = self.ident, self.n, self.h, self.omega0, self.w_true
        ident.end(n * h)  # RunSession.result -> AdaptiveController.finish at t = steps * Ts
        configs, tally, div = self.configs, self.tally, self.div
        adapt = ident.adapt
        accepted = (ident.first_status == FROZEN) & adapt
        has_after = tally.cnt_after > 0
        with np.errstate(invalid="ignore", divide="ignore"):
            rms_after = np.sqrt(tally.sq_after / tally.cnt_after)
        # (last_out + 1) * h is summary.time_within's t[first] - t_start, with t = k h as the backend computes it.
        t_within = np.where(tally.inside_end, (tally.last_out + 1) * h, np.nan)
        est = ident.first_value
        idents = [[i.as_dict() for i in member] for member in ident.identifications]
        w_initial = np.array([c.plant.omega0 for c in configs])
        runs = {
            "seed": np.asarray(self.seeds, dtype=np.int64),
            "tip_mass": np.array([c.plant.tip_mass for c in configs]),
            "omega0_true": w_initial,
            "omega0_initial": np.array([c.controller.omega0_initial for c in configs]),
            "torque_noise_std": self.std,
            "adapt": adapt,
            "method": np.array([c.estimator.method for c in configs]),
            "status": np.array([STATUS_NAMES[s] for s in ident.first_status.tolist()]),
            "omega0_estimate": est,
            "rel_error": (est - w_initial) / w_initial,
            "t_update": ident.first_t,
            "accepted": accepted,
            "omega0_final": omega0,
            "t_within_1pct": t_within,
            "settled_at": ident.first_settled_at,
            "false_settle": ~np.isnan(ident.first_settled_at) & (np.nan_to_num(tally.max_dev) > FALSE_SETTLE),
            "max_rel_dev_after_settle": tally.max_dev,
            "rms_tip_error": np.sqrt(tally.sq_all / n),
            "rms_tip_error_after_update": np.where(accepted & has_after, rms_after, np.nan),
            "max_abs_tip_error_after_update": np.where(accepted & has_after, tally.max_after, np.nan),
            "rms_tip_error_after_freeze": np.where(has_after, rms_after, np.nan),
            "max_abs_tip_error_after_freeze": np.where(has_after, tally.max_after, np.nan),
            "max_abs_voltage": tally.max_u,
            "saturated_fraction": tally.n_sat / n,
            "identifications": np.array([len(m) for m in idents]),
            "reidentifications": np.array([sum(i["reason"] == "residual" for i in m) for m in idents]),
            "accepted_identifications": np.array([sum(bool(i["accepted"]) for i in m) for m in idents]),
            "failed_identifications": np.array([sum(i["failure"] is not None for i in m) for m in idents]),
            "omega0_true_final": w_true,
            "final_rel_error": (omega0 - w_true) / w_true,
            "loss_episodes": np.array([len(e) for e in div.episodes]),
            "lost_at_end": div.lost.copy(),
        }
        assert set(runs) == set(RUN_FIELDS)
        events = [[e.to_dict() for e in member] for member in ident.events]  # the record's form, as summarize's
        return BatchResult(runs, self.cols, idents, events, [div.summary(b) for b in range(self.B)])
