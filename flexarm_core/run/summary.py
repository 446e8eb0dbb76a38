"""The figures a run is judged by (the ``flexarm simulate --json`` summary).

Tip errors are ``theta_t - theta_t*`` with ``theta_t`` from the sensors (eq 30):
the same figure on every backend. Figures that need the simulator's truth (the
true omega0, the true tip) are grouped under ``simulation_only`` (None on
hardware).

Per move (``moves``): move ``i`` is judged over its window ``[start, end +
SETTLE_WINDOW_S)``, cut at the next move's start and flagged ``complete: false``
when the run ended first; the figures do not depend on how long the run went on
after it (issue 9, finding 7). Per identification: the same figures from its
update to the end of the window it falls in (``after_update``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexarm_core.config.params import TrajectoryParams
from flexarm_core.control.trajectory import RestToRest
from flexarm_core.run.controller import AdaptiveController, Identification

WITHIN = 0.01  # "within 1% of the truth"
#: s after a move's end that still belong to it: a triple closed-loop pole at -a settles to 2 % in
#: about 7.5/a (0.75 s at the paper's a = 10 rad/s); 1 s covers it and ends exactly at the default 2 s run.
SETTLE_WINDOW_S = 1.0
#: the settling band: +-2 % of the move's amplitude around its target
SETTLE_BAND = 0.02


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def time_within(
    t: np.ndarray, estimate: np.ndarray, truth: np.ndarray, *, t_start: float, t_end: float, tol: float = WITHIN
) -> float | None:
    """Time since ``t_start`` [s] from which the estimate stays within ``tol`` of the truth up to ``t_end``.

    NaN estimates (not ready) count as outside. None if it is outside at ``t_end``.
    """
    sel = (t >= t_start) & (t <= t_end)
    ts, est, tru = t[sel], estimate[sel], truth[sel]
    if ts.size == 0:
        return None
    inside = np.abs(est - tru) <= tol * tru  # False for NaN
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    first = 0 if outside.size == 0 else outside[-1] + 1
    return float(ts[first] - t_start)


@dataclass(frozen=True)
class Move:
    """Move ``index``: from ``base`` to ``target`` [rad] over [t_start, t_end] s, judged until ``window_end``."""

    index: int
    t_start: float
    t_end: float
    window_end: float
    base: float
    target: float


def moves_of(trajectory: TrajectoryParams, *, t_last: float) -> list[Move]:
    """The moves of a rest-to-rest reference (trajectory.RestToRest) that started by ``t_last`` [s]; a move's
    window ends at the next one's start."""
    p = trajectory
    out: list[Move] = []
    reference = RestToRest(p)  # its schedule
    for i in range(p.moves):
        start = reference.move_start(i)
        if start > t_last:
            break
        end = start + p.move_time
        window_end = end + SETTLE_WINDOW_S
        if i + 1 < p.moves:
            window_end = min(window_end, reference.move_start(i + 1))
        base = p.amplitude if i % 2 else 0.0
        out.append(Move(i, start, end, window_end, base, p.amplitude - base))
    return out


def tip_figures(
    t: np.ndarray, tip: np.ndarray, ref: np.ndarray, move: Move, *, t_from: float | None = None
) -> dict[str, Any]:
    """RMS and max |tip error| [rad] over [t_from (default move start), window end), settling time, overshoot.

    ``settling_time`` [s]: from the move's end until the tip enters the band of +-2 % of the amplitude
    around the target for the rest of the window (0 if inside from the end on; None if outside at the
    window's last sample or the move has no amplitude). ``overshoot``: the largest excursion past the
    target in the direction of the move, as a fraction of the amplitude (0 if none).
    """
    lo = move.t_start if t_from is None else t_from
    sel = (t >= lo - 1e-9) & (t < move.window_end - 1e-9)
    e = tip[sel] - ref[sel]
    span = move.target - move.base
    out: dict[str, Any] = {
        "rms_tip_error": float(np.sqrt(np.mean(e * e))) if e.size else None,
        "max_abs_tip_error": float(np.max(np.abs(e))) if e.size else None,
        "settling_time": None,
        "overshoot": None,
    }
    if span == 0.0:
        return out
    win = (t >= move.t_start - 1e-9) & (t < move.window_end - 1e-9)
    past = (tip[win] - move.target) * math.copysign(1.0, span)
    out["overshoot"] = max(0.0, float(np.max(past)) / abs(span)) if past.size else None
    after = win & (t >= move.t_end - 1e-9)
    ts, dev = t[after], np.abs(tip[after] - move.target)
    outside = np.flatnonzero(dev > SETTLE_BAND * abs(span))
    if ts.size and (outside.size == 0 or outside[-1] < ts.size - 1):
        out["settling_time"] = 0.0 if outside.size == 0 else float(ts[outside[-1] + 1] - move.t_end)
    return out


def move_dicts(
    cols: dict[str, np.ndarray], trajectory: TrajectoryParams, *, sample_time: float
) -> list[dict[str, Any]]:
    """Per-move figures from the measured tip, with the true tip's under ``simulation_only`` where known."""
    t = cols["t"]
    if not t.size:
        return []
    t_last = float(t[-1])
    true_tip = cols["theta_t_true"] if np.isfinite(cols["theta_t_true"]).all() else None
    out = []
    for mv in moves_of(trajectory, t_last=t_last):
        d: dict[str, Any] = {
            "move": mv.index, "t_start": mv.t_start, "t_end": mv.t_end, "window_end": mv.window_end,
            "amplitude": mv.target - mv.base, "complete": t_last + sample_time >= mv.window_end - 1e-9,
            **tip_figures(t, cols["theta_t"], cols["theta_t_ref"], mv),
        }  # fmt: skip
        if true_tip is not None:
            true = tip_figures(t, true_tip, cols["theta_t_ref"], mv)
            d["simulation_only"] = {"true_" + k: v for k, v in true.items()}
        out.append(d)
    return out


def _identification_dict(
    ident: Identification, cols: dict[str, np.ndarray], moves: list[Move], *, t_end: float, truth: bool
) -> dict[str, Any]:
    t = cols["t"]
    d = ident.as_dict()
    d["move"] = d["after_update"] = None
    if ident.t_update is not None:
        mv = next((m for m in moves if m.t_start - 1e-9 <= ident.t_update < m.window_end - 1e-9), None)
        if mv is not None:
            d["move"] = mv.index
            fig = tip_figures(t, cols["theta_t"], cols["theta_t_ref"], mv, t_from=ident.t_update)
            d["after_update"] = {"t_from": ident.t_update, "t_to": mv.window_end, **fig}
    if truth:
        w = cols["omega0_true"]
        at = min(int(np.searchsorted(t, ident.t_start - 1e-9)), w.size - 1)
        stop = ident.t_update if ident.t_update is not None else t_end
        up = min(int(np.searchsorted(t, stop - 1e-9)), w.size - 1)
        d["simulation_only"] = {
            "omega0_true": _finite(float(w[at])),  # at the identification's start
            "omega0_true_at_update": _finite(float(w[up])) if ident.t_update is not None else None,
            "t_within_1pct": time_within(t, cols["omega0_estimate"], w, t_start=ident.t_start, t_end=stop),
        }
    return d


def summarize(cols: dict[str, np.ndarray], controller: AdaptiveController, *, voltage_limit: float) -> dict[str, Any]:
    """Summary of a finished (or stopped) run.

    ``simulation_only.known_omega0`` is None here: the ratios to a known-omega0 shadow run need a second
    simulation, which its caller runs (:func:`flexarm_core.run.known_shadow.result_with_shadow`).

    ``omega0_estimate`` and ``t_update`` describe the first identification (the
    paper's experiment); ``identifications`` lists all of them; ``omega0_final``
    is the omega0 the controller used at the end (``simulation_only.omega0_true_final``
    the plant's then).
    """
    t = cols["t"]
    cfg = controller.config
    t_end = float(t[-1]) if t.size else 0.0
    truth = bool(t.size) and bool(np.isfinite(cols["theta_t_true"]).all())
    moves = moves_of(cfg.trajectory, t_last=t_end) if t.size else []
    idents = [_identification_dict(i, cols, moves, t_end=t_end, truth=truth) for i in controller.identifications]
    first = idents[0]
    u = cols["u"]
    updated = [e for e in controller.events if e.type == "omega0_update"]
    move_list = move_dicts(cols, cfg.trajectory, sample_time=cfg.run.sample_time)
    sim = _simulation_only(cols, first) if truth else None
    if sim is not None:
        sim["known_omega0"] = None  # filled in by the caller that runs the shadow (known_shadow.add_known_ratios)
    return {
        "omega0_initial": cfg.controller.omega0_initial,
        "omega0_estimate": first["omega0_estimate"],
        "t_update": first["t_update"],
        "omega0_final": controller.omega0,
        "identifications": idents,
        "moves": move_list,
        "controller_initial": controller.controller_initial,
        "controller_updated": controller.transfer_functions() if updated else None,
        "feedforward": controller.feedforward(),
        "closed_loop_poles": controller.closed_loop_poles(),  # achieved, of the design in use (discrete.py)
        "rms_tip_error": _rms(cols["theta_t"] - cols["theta_t_ref"]),
        "max_abs_voltage": float(np.max(np.abs(u))) if u.size else 0.0,
        "saturated_fraction": float(np.mean(np.abs(u) >= voltage_limit)) if u.size else 0.0,
        "samples": int(t.size),
        "duration": t_end,
        "events": [e.to_dict() for e in controller.events],  # the record's form (flexarm_core.events)
        "simulation_only": sim,
    }


def _simulation_only(cols: dict[str, np.ndarray], first: dict[str, Any]) -> dict[str, Any]:
    """The truth-based figures: true omega0 at the start and end, the first identification's time to 1 %."""
    t, err = cols["t"], cols["theta_t_true"] - cols["theta_t_ref"]
    t_update = first["t_update"]
    after = t >= t_update if t_update is not None and first["accepted"] else np.zeros(t.shape, bool)
    return {
        "omega0_true_initial": _finite(float(cols["omega0_true"][0])),
        "omega0_true_final": _finite(float(cols["omega0_true"][-1])),  # the plant's at the last sample
        "t_within_1pct": first["simulation_only"]["t_within_1pct"],
        "rms_tip_error": _rms(err),
        # from the first update to the end of the run: depends on the run's length (kept for the batch
        # engine's rows of the same name without "_update_to_end"); the per-move figures do not
        "rms_tip_error_update_to_end": _rms(err[after]) if after.any() else None,
        "max_abs_tip_error_update_to_end": float(np.max(np.abs(err[after]))) if after.any() else None,
    }


def _rms(x: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(x * x))) if x.size else None
