"""The figures a run is judged by (the ``flexarm simulate --json`` summary)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flexarm_core.controller import AdaptiveController, Identification

WITHIN = 0.01  # "within 1% of the truth"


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


def _identification_dict(ident: Identification, cols: dict[str, np.ndarray], t_end: float) -> dict[str, Any]:
    t, truth = cols["t"], cols["omega0_true"]
    d = ident.as_dict()
    at = int(np.searchsorted(t, ident.t_start))
    d["omega0_true"] = _finite(float(truth[min(at, truth.size - 1)])) if truth.size else None
    stop = ident.t_update if ident.t_update is not None else t_end
    d["t_within_1pct"] = (
        time_within(t, cols["omega0_estimate"], truth, t_start=ident.t_start, t_end=stop)
        if d["omega0_true"] is not None
        else None
    )
    return d


def summarize(cols: dict[str, np.ndarray], controller: AdaptiveController, *, voltage_limit: float) -> dict[str, Any]:
    """Summary of a finished (or stopped) run.

    ``omega0_estimate``, ``t_update`` and ``t_within_1pct`` describe the first
    identification (the paper's experiment); ``identifications`` lists all of
    them. Tip errors use the true tip where known (simulation), else the tip
    computed from the sensors (eq 30).
    """
    t = cols["t"]
    t_end = float(t[-1]) if t.size else 0.0
    idents = [_identification_dict(i, cols, t_end) for i in controller.identifications]
    first = idents[0]
    tip = cols["theta_t_true"] if t.size and np.isfinite(cols["theta_t_true"]).all() else cols["theta_t"]
    err = tip - cols["theta_t_ref"]
    t_update = first["t_update"]
    after = t >= t_update if t_update is not None and first["accepted"] else np.zeros(t.shape, bool)
    u = cols["u"]
    updated = [e for e in controller.events if e["type"] == "omega0_update"]
    return {
        "omega0_true": _finite(float(cols["omega0_true"][0])) if t.size else None,
        "omega0_initial": controller.config.controller.omega0_initial,
        "omega0_estimate": first["omega0_estimate"],
        "omega0_final": controller.omega0,
        "t_update": t_update,
        "t_within_1pct": first["t_within_1pct"],
        "identifications": idents,
        "controller_initial": controller.controller_initial,
        "controller_updated": controller.transfer_functions() if updated else None,
        "feedforward": controller.feedforward(),
        "closed_loop_poles": controller.closed_loop_poles(),  # achieved, of the design in use (discrete.py)
        "rms_tip_error": _rms(err),
        "rms_tip_error_after_update": _rms(err[after]) if after.any() else None,
        "max_abs_tip_error_after_update": float(np.max(np.abs(err[after]))) if after.any() else None,
        "max_abs_voltage": float(np.max(np.abs(u))) if u.size else 0.0,
        "saturated_fraction": float(np.mean(np.abs(u) >= voltage_limit)) if u.size else 0.0,
        "samples": int(t.size),
        "duration": t_end,
        "events": controller.events,
    }


def _rms(x: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(x * x))) if x.size else None
