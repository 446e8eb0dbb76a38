"""The closed loop of :class:`flexarm_core.RunSession` for B runs at once.

One period, for every member together (the same order as ``RunSession.step``):
sensors (encoder rounding, strain-gauge noise from the member's own
``default_rng(seed)`` in blocks of 4096 as :class:`flexarm_core.sensors.Sensors`
draws it), estimator and freeze/update, outer and inner GPI with the
compensation (18) and saturation, plant. The reference is shared (one
trajectory per batch; :mod:`flexarm_core.batch.replan` re-plans it per member);
per member may differ: tip mass, initial omega0, adaptation on/off, sensor noise
and encoder step, estimator method (members are grouped by method).

The identification (estimator, acceptance, residual monitor and automatic
re-identification) is :mod:`flexarm_core.batch.identify`'s; a scheduled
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

from flexarm_core import move_gate
from flexarm_core import retune as rt
from flexarm_core.batch.divergence import BatchDivergence
from flexarm_core.batch.estimators import FROZEN, STATUS_NAMES
from flexarm_core.batch.identify import BatchIdentification
from flexarm_core.batch.replan import BatchReplan
from flexarm_core.batch.result import RUN_FIELDS, BatchResult
from flexarm_core.gpi import OuterDiscrete
from flexarm_core.params import Config
from flexarm_core.plan import PlanCache, RunPlan
from flexarm_core.plant import ArmBatch
from flexarm_core.record import COLUMNS
from flexarm_core.sensors import _NOISE_BLOCK
from flexarm_core.summary import WITHIN
from flexarm_core.trajectory import RestToRest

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
    for i, c in enumerate(configs):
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
    each run's plan (:func:`flexarm_core.plan.prepare_run`; a sweep prepares them once for all its
    chunks), prepared here if None, once per distinct configuration.
    """
    if len(configs) != len(seeds):
        raise ValueError(f"{len(configs)} configs but {len(seeds)} seeds")
    check_batch(configs)
    if plans is None:
        cache = PlanCache()
        plans = [cache.plan(c) for c in configs]
    elif len(plans) != len(configs) or not all(p.serves(c) for p, c in zip(plans, configs, strict=True)):
        raise ValueError("plans must be one per config, each prepared for its config (flexarm_core.plan)")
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


def _retune(
    mode: str,
    periods: int,
    pending: dict[int, tuple[OuterDiscrete, float]],
    ramps: dict[int, rt.PendingRetune],
    state: tuple[np.ndarray, ...],
    e_outer: np.ndarray,
    r2: float | np.ndarray,
) -> None:
    """Apply the members' pending omega0 updates and running ramps to the outer arrays, in place.

    ``r2`` [rad/s^2]: the reference's acceleration, one for all or (B,) once a member's is re-planned.
    """
    o_g1, o_c, o_ad, o_bd, iw2, ox = state

    def put(b: int, c: OuterDiscrete) -> None:
        o_g1[b], o_c[b], o_ad[b], o_bd[b] = c.d, c.c, c.ad, c.bd

    for b, (new, iw2_new) in pending.items():
        if mode == "reinit":
            e, a = float(e_outer[b]), float(r2[b]) if isinstance(r2, np.ndarray) else r2
            y = rt.outer_law(float(iw2[b]), float(o_g1[b]), float(o_c[b]), float(ox[b]), e, a)
            put(b, new)
            iw2[b] = iw2_new
            ox[b] = rt.outer_reinit_x(y, iw2_new, new.d, new.c, e, a)
        elif mode == "ramp":
            old = OuterDiscrete(d=float(o_g1[b]), c=float(o_c[b]), ad=float(o_ad[b]), bd=float(o_bd[b]))
            ramps[b] = rt.PendingRetune(outer=new, inner=None, iw2=iw2_new, old_outer=old, old_iw2=float(iw2[b]))
        else:
            put(b, new)
            iw2[b] = iw2_new
    pending.clear()
    for b, r in list(ramps.items()):
        assert r.old_outer is not None
        frac = min(1.0, r.k / max(1, periods))
        put(b, rt.blend_outer(r.old_outer, r.outer, frac) if frac < 1.0 else r.outer)
        iw2[b] = rt.blend(r.old_iw2, r.iw2, frac) if frac < 1.0 else r.iw2
        r.k += 1
        if frac >= 1.0:
            del ramps[b]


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
            ident.restart[b] = True
            ident.restart_reason[b] = reason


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
    cfg = configs[0]
    B = len(configs)
    h = cfg.run.sample_time
    n = round(cfg.run.duration / h)
    plant, ctrl = cfg.plant, cfg.controller

    arm = ArmBatch([c.plant for c in configs], sample_time=h)
    std = np.array([c.sensors.torque_noise_std for c in configs])
    q = np.array([c.sensors.encoder_resolution for c in configs])
    noise = _noise(seeds, std, n)
    has_noise, has_q = std != 0.0, q > 0.0
    q_safe = np.where(has_q, q, 1.0)
    limit = plant.voltage_limit
    payload_due = cfg.payload.change_time  # RunSession._payload_due: the same for every member

    # The controller's constants, computed as AdaptiveController.__init__ does.
    n_over_c = plant.gear_ratio / plant.stiffness
    inv_k, inv_A, B_over_A = 1.0 / plant.torque_constant, 1.0 / plant.A, plant.B / plant.A
    reference = RestToRest(cfg.trajectory)
    omega0 = np.array([float(c.controller.omega0_initial) for c in configs])  # AdaptiveController's guess
    ident = BatchIdentification(configs, omega0=omega0)  # updates omega0 in place
    judge = ident.estimator
    div = BatchDivergence(cfg.divergence, size=B, sample_time=h, omega0=omega0)  # RunSession._watch's
    iw2 = np.array([1.0 / w**2 for w in omega0.tolist()])
    # The discrete GPI coefficients are the core's own (flexarm_core.discrete, as AdaptiveController builds them).
    # Each member's outer pole is its own config's (tuning.py: its sensors' noise may lower it).
    outers = [p.outer for p in plans]
    o_g1 = np.array([o.d for o in outers])
    o_c = np.array([o.c for o in outers])
    o_ad = np.array([o.ad for o in outers])
    o_bd = np.array([o.bd for o in outers])
    inner = plans[0].inner  # one inner loop for all (VARYING_KEYS)
    i_a2, i_r1, i_r2, i_ad, i_bd = inner.d, inner.r1, inner.r2, inner.ad, inner.bd
    ox, w1, w2 = np.zeros(B), np.zeros(B), np.zeros(B)
    # Retunes (AdaptiveController._retune_outer, per member with the same float arithmetic: retune.py).
    pending: dict[int, tuple[OuterDiscrete, float]] = {}
    ramps: dict[int, rt.PendingRetune] = {}
    # re-planning at omega0 updates and provisional retunes (controller.replan, provisional_start): replan.py's
    rp = None
    if ctrl.replan or ctrl.provisional_start > 0.0:
        rp = BatchReplan(configs, plans, reference=reference, refs=None, pending=pending, ramps=ramps,
                         events=ident.events, t_retuned=None)  # fmt: skip

    # Online figures (summary.summarize's definitions), of the first identification where they concern one.
    w_true = arm.omega0
    last_out = np.full(B, -1)  # last sample in the first identification's window with the estimate outside 1%
    inside_end = np.zeros(B, dtype=bool)
    max_dev = np.full(B, np.nan)
    k_update = np.full(B, n)  # the first freeze's sample: "after the update" for accepted members (n: never)
    sq_all, sq_after, max_after = np.zeros(B), np.zeros(B), np.zeros(B)
    cnt_after = np.zeros(B)
    max_u, n_sat = np.zeros(B), np.zeros(B)
    cols = {c: np.empty((B, n)) for c in COLUMNS} if record else {}

    for k in range(n):
        t = k * h
        if payload_due is not None and t >= payload_due - 1e-9:  # RunSession._apply_payload, before the read
            payload_due = None
            arm.set_plants([dataclasses.replace(c.plant, tip_mass=c.payload.new_tip_mass) for c in configs])
            w_true = arm.omega0
            for b, c in enumerate(configs):
                ident.events[b].append(
                    {"t": t, "type": "payload_change", "tip_mass": c.payload.new_tip_mass, "reason": "scheduled"}
                )
        # --- read (SimulatedArm.read) ---
        x0 = arm.x[0]
        theta_m = np.where(has_q, np.round(x0 / q_safe) * q_safe, x0)
        g_true = arm.coupling_torque()
        gamma = np.where(has_noise, g_true + std * noise[:, k], g_true)
        # --- controller.step ---
        theta_t = theta_m - n_over_c * gamma
        first = ident.first_open.copy()
        if reference.due(t) is not None:  # AdaptiveController._gate_move, before the identification takes the sample
            _gate_move(t, reference, ident)
        running, retuned = ident.step(t, theta_m, gamma)
        if rp is not None and ident.failed.any():
            rp.restart_failed(ident)  # AdaptiveController._finish_identification after provisional retunes
        window = running & first
        if window.any():
            with np.errstate(invalid="ignore"):
                inside = np.abs(judge.estimate - w_true) <= WITHIN * w_true
                dev = np.abs(judge.estimate - w_true) / w_true
            last_out = np.where(window & ~inside, k, last_out)
            inside_end = np.where(window, inside, inside_end)
            settled = window & ~np.isnan(judge.settled_at)
            max_dev = np.where(settled & ~np.isnan(dev), np.fmax(max_dev, dev), max_dev)
            k_update[window & ~ident.first_open] = k
        for b in np.flatnonzero(retuned).tolist():  # AdaptiveController.set_omega0, applied at this sample's law
            w = float(omega0[b])
            pending[b] = (plans[b].outer_tuning(configs[b], w)[1], 1.0 / (w * w))
        r0, r1, r2, r3, r4 = reference.evaluate(t)
        if rp is not None:  # AdaptiveController.step: Replanner.reference after the identification
            r0, r1, r2, r3, r4 = rp.reference_at(t, theta_m, gamma, (r0, r1, r2, r3, r4), ident=ident,
                                                 omega0=omega0, state=(o_g1, o_c, o_ad, o_bd, iw2, ox))
        e_outer = r0 - theta_t
        if pending or ramps:
            _retune(ctrl.retune, ctrl.ramp_periods, pending, ramps, (o_g1, o_c, o_ad, o_bd, iw2, ox), e_outer, r2)
        theta_m_star = iw2 * r2 + r0
        y_outer = o_g1 * e_outer + o_c * ox
        ox = o_ad * ox + o_bd * e_outer
        theta_m_ref = theta_m_star + y_outer
        u_ff = inv_A * (iw2 * r4 + r2) + B_over_A * (iw2 * r3 + r1)
        e_inner = theta_m_ref - theta_m
        u = u_ff + (i_a2 * e_inner + i_r1 * w1 + i_r2 * w2) + gamma * inv_k
        hi, lo = u > limit, u < -limit
        u = np.where(hi, limit, np.where(lo, -limit, u))
        sat = np.where(hi, 1.0, np.where(lo, -1.0, 0.0))
        hold = (sat * e_inner > 0.0) if ctrl.anti_windup else np.zeros(B, dtype=bool)
        w1 = np.where(hold, w1, w1 + h * e_inner)
        w2 = i_ad * w2 + i_bd * e_inner
        # --- RunSession._watch: loss of control, then 0 V for the members stopped ---
        omega0_used = omega0.copy() if record else omega0  # out.omega0_used was taken before the watch
        if cfg.divergence.enabled:  # disabled, the detector cannot act: its figures are not reported
            retune_to, feedback_off = div.watch(t, theta_t - r0, sat != 0.0, omega0, ident.events,
                                                ident.identifications)
            for b in retune_to:  # AdaptiveController.set_omega0: applied at the next sample's law
                w = float(omega0[b])
                pending[b] = (plans[b].outer_tuning(configs[b], w)[1], 1.0 / (w * w))
            for b in feedback_off:  # AdaptiveController.outer_feedback_off: a pending retune is dropped
                o_g1[b] = o_c[b] = 0.0
                pending.pop(b, None)
                ramps.pop(b, None)
            if div.stopped.any():
                u = np.where(div.stopped, 0.0, u)
        # --- write (SimulatedArm.write: the voltage is already within the limit) ---
        tip_true = arm.x[2]  # sample k's true tip, before the plant moves on (as RunSession records it)
        arm.step(u)
        err = tip_true - r0
        sq_all += err * err
        after = k >= k_update
        sq_after += np.where(after, err * err, 0.0)
        cnt_after += after
        max_after = np.where(after, np.maximum(max_after, np.abs(err)), max_after)
        max_u = np.maximum(max_u, np.abs(u))
        n_sat += np.abs(u) >= limit
        if record:
            for name, v in (
                ("t", t), ("theta_m", theta_m), ("theta_t", theta_t), ("theta_t_ref", r0),
                ("theta_m_ref", theta_m_ref), ("u", u), ("gamma_coup", gamma), ("omega0_estimate", judge.estimate),
                ("omega0_used", omega0_used), ("theta_t_true", tip_true), ("omega0_true", w_true),
                ("residual_ratio", ident.monitor.ratio),
                ("estimator_num", np.where(running, judge.numerator, np.nan)),
                ("estimator_den", np.where(running, judge.denominator, np.nan)),
            ):  # fmt: skip
                cols[name][:, k] = v

    ident.close(n * h)  # RunSession.result -> AdaptiveController.finish at t = steps * Ts
    adapt = ident.adapt
    accepted = (ident.first_status == FROZEN) & adapt
    has_after = cnt_after > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        rms_after = np.sqrt(sq_after / cnt_after)
    # (last_out + 1) * h is summary.time_within's t[first] - t_start, with t = k h as the backend computes it.
    t_within = np.where(inside_end, (last_out + 1) * h, np.nan)
    est = ident.first_value
    idents = [[i.as_dict() for i in member] for member in ident.identifications]
    w_initial = np.array([c.plant.omega0 for c in configs])
    runs = {
        "seed": np.asarray(seeds, dtype=np.int64),
        "tip_mass": np.array([c.plant.tip_mass for c in configs]),
        "omega0_true": w_initial,
        "omega0_initial": np.array([c.controller.omega0_initial for c in configs]),
        "torque_noise_std": std,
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
        "false_settle": ~np.isnan(ident.first_settled_at) & (np.nan_to_num(max_dev) > FALSE_SETTLE),
        "max_rel_dev_after_settle": max_dev,
        "rms_tip_error": np.sqrt(sq_all / n),
        "rms_tip_error_after_update": np.where(accepted & has_after, rms_after, np.nan),
        "max_abs_tip_error_after_update": np.where(accepted & has_after, max_after, np.nan),
        "rms_tip_error_after_freeze": np.where(has_after, rms_after, np.nan),
        "max_abs_tip_error_after_freeze": np.where(has_after, max_after, np.nan),
        "max_abs_voltage": max_u,
        "saturated_fraction": n_sat / n,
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
    return BatchResult(runs, cols, idents, ident.events, [div.summary(b) for b in range(B)])
