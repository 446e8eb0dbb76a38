"""The price of not knowing omega0, per run: a shadow run of the loop that knows it (issue 13, simulation only).

The limit of this control structure is the same two-stage GPI tuned with the
true omega0 from the start. After a simulated run (:func:`result_with_shadow`, which
:func:`flexarm_core.simulator.simulate` returns), :func:`shadow_columns`
replays the run's initial config with ``controller.omega0_initial`` = the true
omega0, ``controller.adapt=false`` and the same seed (so the same sensor
noise), and retunes it (bumpless, ``controller.retune``) to the truth at the
very sample the run's true omega0 changed (a scheduled or commanded payload
change, read from the run's ``omega0_true`` column). The run's held moves
(``trajectory.hold_probe``) are held in the shadow at the same samples with the
same probe, so both loops run the same reference. :func:`move_ratios` then
divides each move's RMS of the true tip minus the reference by the shadow's
over the same window.

Cost: one more simulation of the run up to the last judged move's window
(about the run's own simulation time: ~0.1 s of CPU per 2 s of run at 2 ms, measured),
at most ``run.known_shadow_max`` seconds of run; 0 turns it off. Mid-run
parameter changes other than the payload are not replayed: the shadow runs the
run's initial controller settings.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from flexarm_core.configure import apply_overrides
from flexarm_core.params import Config, ParamError, tip_mass_from_omega0
from flexarm_core.session import RunResult, RunSession
from flexarm_core.trajectory import Hold


def known_config(config: Config) -> Config:
    """``config`` with the controller knowing the true omega0 and not adapting (no detector, no payload schedule,
    no holds of its own: :func:`shadow_columns` replays the run's)."""
    return apply_overrides(config, {
        "controller.omega0_initial": config.plant.omega0,
        "controller.adapt": False,
        "controller.first_tuning": "guess",  # tuned with the truth itself
        "estimator.auto_reidentify": False,
        "divergence.enabled": False,
        "payload.change_time": None,
        "trajectory.hold_probe": 0.0,
    })  # fmt: skip


def shadow_columns(
    config: Config, seed: int, omega0_true: np.ndarray, *, until: float, holds: Sequence[Hold] = ()
) -> dict[str, np.ndarray]:
    """Run the known-omega0 loop of ``config`` with ``seed`` for ``until`` [s] and return its columns.

    ``omega0_true`` [rad/s] (n,): the run's true omega0 per sample; where it changes the shadow's tip
    mass and controller change at the same sample. ``holds``: the run's held moves, held at the same samples.
    """
    cfg = known_config(config)
    s = RunSession(cfg, seed=seed)
    plant = cfg.plant
    n = min(round(until / cfg.run.sample_time), omega0_true.size)
    w_now = float(omega0_true[0]) if omega0_true.size else math.nan
    pending = sorted(holds, key=lambda h: h.t)
    for k in range(n):
        while pending and pending[0].t <= s.t + 1e-9:
            s.controller.reference.insert(pending.pop(0))
        w = float(omega0_true[k])
        if w != w_now and math.isfinite(w):
            w_now = w
            s.backend.set_tip_mass(tip_mass_from_omega0(w, stiffness=plant.stiffness, length=plant.length))
            s.controller.set_omega0(w, t=s.t, reason="known_shadow")
        s.step()
    return s.recorder.columns()


def move_ratios(
    cols: dict[str, np.ndarray], moves: list[dict[str, Any]], config: Config, seed: int, *, holds: Sequence[Hold] = ()
) -> dict[str, Any] | None:
    """Add ``known_true_rms_tip_error`` [rad] and ``ratio_to_known`` to each move's ``simulation_only``.

    Returns the run-level figures: ``first_move_ratio_to_known`` and ``payload_move_ratio_to_known``
    (the first move that starts after the first change of the true omega0), None where not computed,
    and ``unavailable``: why there is no shadow (no move judged, no valid known-omega0 controller).
    None (and the moves untouched) if the shadow is off or the run has no truth.
    """
    limit = config.run.known_shadow_max
    w = cols["omega0_true"]
    if limit <= 0.0 or not moves or not np.isfinite(w).all():
        return None
    none: dict[str, Any] = {"first_move_ratio_to_known": None, "payload_move_ratio_to_known": None,
                            "shadow_until": None, "unavailable": None}  # fmt: skip
    judged = [m for m in moves if m["window_end"] <= limit + 1e-9]
    if not judged:
        return {**none, "unavailable": f"no move ends by run.known_shadow_max = {limit:g} s"}
    until = min(max(m["window_end"] for m in judged), float(cols["t"][-1]) + config.run.sample_time)
    try:
        shadow = shadow_columns(config, seed, w, until=until, holds=holds)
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
    changed = np.flatnonzero(w != w[0])
    t_change = float(t[changed[0]]) if changed.size else None
    after = [m for m in judged if t_change is not None and m["t_start"] >= t_change - 1e-9]
    first = moves[0].get("simulation_only", {}).get("ratio_to_known")
    return {
        "first_move_ratio_to_known": first,
        "payload_move_ratio_to_known": after[0]["simulation_only"].get("ratio_to_known") if after else None,
        "shadow_until": until,
        "unavailable": None,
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
                                          holds=controller.reference.holds)  # fmt: skip
    return result
