"""The price of not knowing omega0, per run: a shadow run of the loop that knows it (issue 13, simulation only).

The limit of this control structure is the same two-stage GPI tuned with the
true omega0 from the start. After a simulated run (:func:`result_with_shadow`, which
:func:`flexarm_core.run.simulator.simulate` returns), :func:`shadow_columns`
replays the run's initial config with ``controller.omega0_initial`` = the true
omega0, ``controller.adapt=false`` and the same seed (so the same sensor
noise), and retunes it (bumpless, ``controller.retune``) to the truth at the
very sample the run's true omega0 changed (a scheduled or commanded payload
change, read from the run's ``omega0_true`` column); both loops run the same
reference. :func:`move_ratios` then divides each move's RMS of the true tip
minus the reference by the shadow's over the same window, and
:func:`first_move_from_request` counts the first move from its request (when
the tip arrives, the error against the move as requested) against the same
shadow.

Cost: one more simulation of the run up to the last judged move's window
(about the run's own simulation time: ~0.1 s of CPU per 2 s of run at 2 ms, measured),
at most ``run.known_shadow_max`` seconds of run; 0 turns it off. Mid-run
parameter changes other than the payload are not replayed: the shadow runs the
run's initial controller settings.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flexarm_core.config.params import Config, ParamError, tip_mass_from_omega0
from flexarm_core.control.plan import RunPlan, prepare_run
from flexarm_core.run.configure import apply_overrides
from flexarm_core.run.from_request import abs_error_integral, band_entry_time, requested_reference
from flexarm_core.run.session import RunResult, RunSession


def known_config(config: Config) -> Config:
    """``config`` with the controller knowing the true omega0 and not adapting (no detector, no payload schedule:
    :func:`shadow_columns` replays the run's change; nothing to re-plan)."""
    return apply_overrides(config, {
        "controller.omega0_initial": config.plant.omega0,
        "controller.adapt": False,
        "estimator.auto_reidentify": False,
        "divergence.enabled": False,
        "payload.change_time": None,
        "controller.replan": False,  # a loop that does not adapt never re-plans: the window is not kept
        "controller.provisional_start": 0.0,
    })  # fmt: skip


def shadow_columns(
    config: Config, seed: int, omega0_true: np.ndarray, *, until: float, plan: RunPlan | None = None
) -> dict[str, np.ndarray]:
    """Run the known-omega0 loop of ``config`` with ``seed`` for ``until`` [s] and return its columns.

    ``omega0_true`` [rad/s] (n,): the run's true omega0 per sample; where it changes the shadow's tip
    mass and controller change at the same sample.
    ``plan``: the run's plan, whose outer-pole table the shadow shares where it serves (the same arm and loop).
    """
    cfg = known_config(config)
    s = RunSession(cfg, seed=seed, plan=prepare_run(cfg, reuse=plan))
    plant = cfg.plant
    n = min(round(until / cfg.run.sample_time), omega0_true.size)
    w_now = float(omega0_true[0]) if omega0_true.size else math.nan
    for k in range(n):
        w = float(omega0_true[k])
        if w != w_now and math.isfinite(w):
            w_now = w
            s.backend.set_tip_mass(tip_mass_from_omega0(w, stiffness=plant.stiffness, length=plant.length))
            s.controller.set_omega0(w, t=s.t, reason="known_shadow")
        s.step()
    return s.recorder.columns()


def fixed_omega0_columns(config: Config, seed: int, *, until: float | None = None) -> dict[str, np.ndarray]:
    """Fig. 6's comparison on the run's reference timeline: ``config`` with omega0 fixed at its guess.

    ``config`` with ``controller.adapt`` off, run with ``seed`` for ``until`` [s] (default ``run.duration``):
    its moves start when the run's do, and its ``theta_t_ref`` is the run's nominal one. The payload schedule
    (``payload.change_time``) is the config's; a commanded change is not replayed. Returns the recorder's
    columns (:data:`flexarm_core.run.record.COLUMNS`), arrays (n,).
    """
    cfg = apply_overrides(config, {"controller.adapt": False})
    s = RunSession(cfg, seed=seed)
    n = round((cfg.run.duration if until is None else until) / cfg.run.sample_time)
    for _ in range(n):
        s.step()
    return s.recorder.columns()


def move_ratios(
    cols: dict[str, np.ndarray], moves: list[dict[str, Any]], config: Config, seed: int, *,
    plan: RunPlan | None = None,
) -> dict[str, Any] | None:
    """Add ``known_true_rms_tip_error`` [rad] and ``ratio_to_known`` to each move's ``simulation_only``.

    Returns the run-level figures: ``first_move_ratio_to_known`` and ``payload_move_ratio_to_known``
    (the first move that starts after the first change of the true omega0), None where not computed,
    ``first_move_from_request`` (:func:`first_move_from_request`: the first move counted from its request),
    and ``unavailable``: why there is no shadow (no move judged, no valid known-omega0 controller).
    None (and the moves untouched) if the shadow is off or the run has no truth.
    """
    limit = config.run.known_shadow_max
    w = cols["omega0_true"]
    if limit <= 0.0 or not moves or not np.isfinite(w).all():
        return None
    none: dict[str, Any] = {"first_move_ratio_to_known": None, "payload_move_ratio_to_known": None,
                            "shadow_until": None, "unavailable": None, "first_move_from_request": None}  # fmt: skip
    judged = [m for m in moves if m["window_end"] <= limit + 1e-9]
    if not judged:
        return {**none, "unavailable": f"no move ends by run.known_shadow_max = {limit:g} s"}
    until = min(max(m["window_end"] for m in judged), float(cols["t"][-1]) + config.run.sample_time)
    try:
        shadow = shadow_columns(config, seed, w, until=until, plan=plan)
    except ParamError as err:  # the true omega0 is no valid controller setting (above its 200 rad/s, say)
        return {**none, "unavailable": f"no known-omega0 loop for this arm: {err}"}
    t, ts = cols["t"], shadow["t"]
    for m in judged:
        sel = (t >= m["t_start"] - 1e-9) & (t < m["window_end"] - 1e-9)
        sels = (ts >= m["t_start"] - 1e-9) & (ts < m["window_end"] - 1e-9)
        if sel.sum() != sels.sum() or not sel.any():
            continue
        e = cols["theta_t_true"][sel] - cols["theta_t_ref"][sel]
        ek = shadow["theta_t_true"][sels] - shadow["theta_t_ref"][sels]
        rms, known = float(np.sqrt(np.mean(e * e))), float(np.sqrt(np.mean(ek * ek)))
        so = m.setdefault("simulation_only", {})
        so["known_true_rms_tip_error"] = known
        so["ratio_to_known"] = rms / known if known > 0.0 else None
    request = first_move_from_request(cols, moves, config, seed, known=shadow)
    changed = np.flatnonzero(w != w[0])
    t_change = float(t[changed[0]]) if changed.size else None
    after = [m for m in judged if t_change is not None and m["t_start"] >= t_change - 1e-9]
    first = moves[0].get("simulation_only", {}).get("ratio_to_known")
    return {
        "first_move_ratio_to_known": first,
        "payload_move_ratio_to_known": after[0]["simulation_only"].get("ratio_to_known") if after else None,
        "shadow_until": until,
        "unavailable": None,
        "first_move_from_request": request,
    }


def result_with_shadow(session: RunSession) -> RunResult:
    """``session.result()`` with the known-omega0 ratios of :func:`move_ratios` in its summary: each move's
    ``simulation_only`` and the run's ``simulation_only.known_omega0``. As ``session.result()`` where the run has
    no truth or was given its backend (whose noise is not the session's seed's: ``known_omega0`` stays None)."""
    result = session.result()
    sim, seed = result.summary["simulation_only"], session.shadow_seed
    if sim is not None and seed is not None:
        controller = session.controller
        sim["known_omega0"] = move_ratios(result.columns, result.summary["moves"], controller.config_initial, seed,
                                          plan=controller.plan)  # fmt: skip
    return result


def first_move_from_request(
    cols: dict[str, np.ndarray], moves: list[dict[str, Any]], config: Config, seed: int, *,
    known: dict[str, np.ndarray] | None = None, plan: RunPlan | None = None,
) -> dict[str, Any] | None:
    """The first move counted from its request (``trajectory.start_time``) against the known loop.

    The span judged is [request, the run's first-move window end). The known loop (:func:`shadow_columns`:
    ``known``, the shadow :func:`move_ratios` ran, or run here with ``plan``) has the same seed; both are judged
    against the move as requested (:func:`flexarm_core.run.from_request.requested_reference`). Returns ``t_start``
    [s] (the move's start), ``band_time`` / ``known_band_time`` [s] (from the request until the true tip stays
    within 1 % of the target to the span's end; None: not by then), ``abs_error_integral`` /
    ``known_abs_error_integral`` [rad s] (:func:`flexarm_core.run.from_request.abs_error_integral` over the span)
    and their ``ratio_to_known``, ``t_to`` [s] the span's end (the run's end if that comes first). None if the
    first move's window ends after ``run.known_shadow_max`` or the move has no amplitude.
    """
    first = moves[0] if moves else None
    p = config.trajectory
    if first is None or first["window_end"] > config.run.known_shadow_max + 1e-9 or p.amplitude == 0.0:
        return None
    # a run that ends inside the window is judged to its end, as the move's own figures are
    t_to = min(float(first["window_end"]), float(cols["t"][-1]) + config.run.sample_time)
    if known is None:
        known = shadow_columns(config, seed, cols["omega0_true"], until=t_to, plan=plan)
    out: dict[str, Any] = {"t_start": float(first["t_start"]), "t_to": t_to}
    for prefix, c in (("", cols), ("known_", known)):
        t = c["t"]
        sel = t < t_to - 1e-9
        t, tip = t[sel], c["theta_t_true"][sel]
        requested = requested_reference(p, t)
        out[prefix + "band_time"] = band_entry_time(t, tip, target=p.amplitude, amplitude=p.amplitude,
                                                    t_request=p.start_time)  # fmt: skip
        out[prefix + "abs_error_integral"] = abs_error_integral(
            t, tip, requested, t_request=p.start_time, sample_time=config.run.sample_time, t_end=t_to)
    k = out["known_abs_error_integral"]
    out["ratio_to_known"] = out["abs_error_integral"] / k if k > 0.0 else None
    return out
