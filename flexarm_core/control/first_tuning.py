"""The omega0 the controller is tuned with before its first identification.

With ``controller.first_tuning = "guess"`` (the paper's) it is the guess
``controller.omega0_initial``. A guess far below the truth makes the first loop unstable:
with the default poles the loop tuned at 9 rad/s diverges on any link stiffer than about
40 rad/s, a fifth of the tip-mass range (bench/RESULTS.md, "loss of control").

``"safe"`` tunes the first controller at :func:`safe_tuning` when the guess lies below it:
the lowest omega0 whose discrete loop (both GPI stages around the 4-state arm,
:func:`flexarm_core.control.discrete.full_loop_matrix`) is stable for every omega0 the
``plant.tip_mass`` range allows. A guess above it is kept: the loops tuned higher are stable on
the whole range too, if barely damped on its softest arms (tuned at 80 rad/s, a 2.5 rad/s arm's
slowest pole decays at 0.005/s), and the operator chose it. A run that does not adapt keeps its
guess either way: it asked for that controller.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from flexarm_core.config.params import Config
from flexarm_core.control.discrete import arm_zoh, full_loop_matrix
from flexarm_core.control.tuning import PoleTable, design, table_for
from flexarm_core.identify.supervisor import omega0_band, omega0_range

#: omega0 of the arm checked, log-spaced over the tip-mass range's omega0 (ends included): the
#: loop's spectral radius varies smoothly with it (tests/core/test_first_tuning.py checks 8x finer)
PLANT_GRID = 48
#: stable = every closed-loop pole decays at least this fast [1/s]: |z| < exp(-MIN_DECAY Ts). A loop
#: tuned far above a soft link is stable but barely damped (tuned at 80 rad/s on a 2.5 rad/s link its
#: slowest pole decays at 0.005/s), so the safe tuning is the lowest one, not merely any stable one
MIN_DECAY = 0.05
#: the scan up from the range's bottom steps by this factor, then bisects the last step
SCAN_STEP = 1.05
#: the bisection stops when the bracket is this narrow, relative (far below any identification's error)
RELATIVE_RESOLUTION = 1e-3


def spectral_radii(config: Config, tuning: float, omega0s: np.ndarray, *, table: PoleTable | None = None,
                   arms: Sequence[tuple[np.ndarray, np.ndarray]] | None = None) -> np.ndarray:
    """Largest |z| of the closed loop tuned at ``tuning`` [rad/s] around arms of ``omega0s`` [rad/s],
    stopping at the first that is not stable (the rest are then NaN); inf where no design exists.

    ``table``: the outer-pole table of ``config`` (:func:`flexarm_core.control.tuning.table_for`); ``arms``: the
    arms' :func:`flexarm_core.control.discrete.arm_zoh`, one per ``omega0s``, where a scan over tunings has them."""
    plant, h = config.plant, config.run.sample_time
    kc = plant.stiffness / (plant.gear_ratio**2 * plant.motor_inertia)
    limit = math.exp(-MIN_DECAY * h)
    out = np.full(len(omega0s), np.nan)
    table = table_for(config, table)  # outside the try: a table of another config is an error, not "unstable"
    try:
        outer, inner = design(config, tuning, table)
    except (ArithmeticError, ValueError, np.linalg.LinAlgError):  # no such design: no stability to claim
        out[:] = math.inf
        return out
    for k, w in enumerate(omega0s):
        zoh = arms[k] if arms is not None else None
        matrix = full_loop_matrix(outer, inner, omega0=float(w), A=plant.A, B=plant.B, kc=kc, h=h, zoh=zoh)
        radius = float(np.abs(np.linalg.eigvals(matrix)).max())
        out[k] = radius if math.isfinite(radius) else math.inf
        if not out[k] < limit:
            break
    return out


def arm_range(config: Config) -> tuple[float, float]:
    """The omega0 [rad/s] of the arms a run can meet: the tip-mass range's (eq 5), below the
    plausible band's Nyquist cap (check_feasible refuses an arm beyond it)."""
    lo, hi = omega0_range(stiffness=config.plant.stiffness, length=config.plant.length)
    cap = omega0_band(stiffness=config.plant.stiffness, length=config.plant.length,
                      sample_time=config.run.sample_time)[1]
    return lo, min(hi, cap)


class _Grid:
    """:func:`arm_range`'s omega0 grid (stiffest first: a low tuning fails there) and its arms' ZOH models,
    computed once for a scan over tunings (each arm's as the scan first reaches it)."""

    def __init__(self, config: Config, points: int) -> None:
        lo, hi = arm_range(config)
        self.omega0s = np.geomspace(hi, lo, points)
        self._plant, self._h = config.plant, config.run.sample_time
        self._arms: list[tuple[np.ndarray, np.ndarray]] = []

    def arms(self) -> list[tuple[np.ndarray, np.ndarray]]:
        p = self._plant
        kc = p.stiffness / (p.gear_ratio**2 * p.motor_inertia)
        if not self._arms:
            self._arms = [arm_zoh(omega0=float(w), A=p.A, B=p.B, kc=kc, h=self._h) for w in self.omega0s]
        return self._arms


def stable_over_range(config: Config, tuning: float, *, points: int = PLANT_GRID, table: PoleTable | None = None,
                      grid: _Grid | None = None) -> bool:
    """Whether the loop tuned at ``tuning`` has every pole decaying at :data:`MIN_DECAY` or faster on
    every arm of :func:`arm_range`'s omega0 grid (checked stiffest first: a low tuning fails there)."""
    grid = grid if grid is not None else _Grid(config, points)
    radii = spectral_radii(config, tuning, grid.omega0s, table=table_for(config, table), arms=grid.arms())
    return bool((radii < math.exp(-MIN_DECAY * config.run.sample_time)).all())


def safe_tuning(config: Config, table: PoleTable | None = None) -> float | None:
    """The lowest tuning [rad/s] in :func:`arm_range` that is stable on all of it, or None.

    Scans up from the range's bottom by :data:`SCAN_STEP` to the first tuning stable on the whole
    grid, then bisects the last step (the loop tuned lower diverged on the stiff arms). None if no
    tuning in the range is. ``table``: the outer-pole table of ``config``, built here if None (the
    designs tried take their outer pole from it). Tens to hundreds of milliseconds: a run's plan
    (:func:`flexarm_core.control.plan.prepare_run`) holds the result.
    """
    table = table_for(config, table)
    grid = _Grid(config, PLANT_GRID)
    lo, hi = arm_range(config)
    below, tuning = None, lo
    while not stable_over_range(config, tuning, table=table, grid=grid):
        if tuning >= hi:
            return None
        below, tuning = tuning, min(tuning * SCAN_STEP, hi)
    if below is None:
        return tuning
    while tuning - below > RELATIVE_RESOLUTION * tuning:
        mid = float(np.sqrt(below * tuning))
        below, tuning = (below, mid) if stable_over_range(config, mid, table=table, grid=grid) else (mid, tuning)
    return tuning


def first_tuning(config: Config, *, safe: float | None = None, table: PoleTable | None = None) -> float:
    """The omega0 [rad/s] the first controller of a run of ``config`` is tuned with (module docstring).

    ``safe``: :func:`safe_tuning` of ``config`` where the caller has it (else it is searched for, with
    ``table``)."""
    ctrl = config.controller
    if ctrl.first_tuning == "guess" or not ctrl.adapt:
        return float(ctrl.omega0_initial)
    if safe is None:
        safe = safe_tuning(config, table)
    if safe is None:  # check_feasible refuses this configuration before any run
        raise ValueError("controller.first_tuning=safe: no tuning keeps the loop stable over the tip-mass range")
    return max(float(ctrl.omega0_initial), safe)
