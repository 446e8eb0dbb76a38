"""One validation of a whole configuration: can this controller and this simulated arm run? (issue 9, finding 4)

Every key has its own range (:data:`flexarm_core.config.params.PARAM_SPECS`), but
some combinations inside the ranges cannot run: ``B = v/J = 1e6 1/s`` makes
the inner controller's own pole ``a3 = 4p - B`` negative and ``exp(-a3 Ts)``
overflows. :func:`check_feasible` is called by ``configure.apply_overrides``,
so every path that builds a config (``apply_overrides``,
``config_from_nested``: the CLI, the REST API, the dashboard, experiments,
sweeps, mid-run changes) refuses such a combination up front with a
:class:`~flexarm_core.config.params.ParamError` naming the parameters, the derived
quantity and its allowed range. Checked, cheapest first:

1. ``p Ts <= 1`` (the inner pole against the sample time);
2. ``a3 = 4p - B > 0`` (the inner controller's own pole stable, eq 38);
3. the omegas the controller is tuned with or the arm has (``omega0_initial``,
   and the configured tip mass's omega0; accepted estimates are capped by the
   plausible band, supervisor.omega0_band) below the Nyquist frequency
   pi/Ts (above it the sampled loop cannot see the link mode, and the
   pole-placement design of the link model is singular at omega0 Ts = 2 pi);
4. the simulated arm's friction sub-step: ``rho(M) Ts/SUBSTEPS <= SUBSTEP_LIMIT``
   (the sub-step holding a velocity reversal is a Taylor step, plant.py);
5. the discrete design (``controller.discretisation``) exists and is finite, its
   controllers' own poles lie inside the unit circle, and the closed loops
   built from it (inner, outer with omega0_initial, both around the arm
   model) have spectral radius below 1;
6. the encoder's step is 0 (exact) or at least :data:`MIN_ENCODER_STEP`: a float
   range's subnormal steps (5e-324 rad) overflowed the rounding theta_m / step.

What is not checked here: how well a wrong omega0 guess does against the
true arm (that is the loss-of-control detection's), and physical sense
beyond "runs and is stable as designed".
"""

from __future__ import annotations

import math

import numpy as np

from flexarm_core.arm.plant import SUBSTEPS
from flexarm_core.config.params import PARAM_SPECS, Config, ParamError

# Largest |lambda| h of the Taylor step to tau^5 (plant_kernel._taylor_step) over one friction sub-step h = Ts/32: its
# truncation (|lambda| h)^6/720 is 9e-8 relative at 0.2, and the crossing time from the 2nd-order series
# (plant_kernel._reversal_time) is off by ~(|lambda| h)^2/6 = 0.7 % of a sub-step. Defaults: 1e-3.
SUBSTEP_LIMIT = 0.2
RADIUS_MARGIN = 1e-9  # spectral radius must be below 1 - this (a pole on the unit circle is not stable)
#: [rad] the smallest non-zero encoder step: theta_m / step then stays below 1e12 rad / 1e-12 rad = 1e24, far
#: from float overflow (1.8e308), and a step that small is an exact encoder for any arm (0 says so directly)
MIN_ENCODER_STEP = 1e-12

_MOTOR = "plant.motor_inertia, plant.viscous_friction"
_DESIGN = "controller.inner_pole, controller.outer_pole, controller.omega0_initial, run.sample_time"


def check_feasible(config: Config, *, checked: Config | None = None) -> None:
    """Raise :class:`ParamError` if ``config`` cannot run (see the module docstring); return None if it can.

    ``checked``: a config already found feasible (the one ``apply_overrides`` changed): the two costly
    checks whose inputs are all as they were there are not repeated (the discrete design, 1-30 ms; the
    safe tuning's search, up to a second), so a change of the payload or of a detector setting, or a
    sweep's point, is checked in microseconds without a cache."""
    for check in _CHECKS:
        check(config)
    design = _design_inputs(config)
    problem = _design_problem(*design) if checked is None or _design_inputs(checked) != design else None
    if problem is not None:
        raise ParamError(*problem)


def _encoder_step(config: Config) -> None:
    """The encoder's step is 0 (exact) or at least :data:`MIN_ENCODER_STEP`."""
    q = config.sensors.encoder_resolution
    if 0.0 < q < MIN_ENCODER_STEP:
        raise ParamError(
            "sensors.encoder_resolution",
            f"{q:g} rad is neither 0 (an exact encoder) nor at least {MIN_ENCODER_STEP:g} rad; allowed: 0, or"
            f" {MIN_ENCODER_STEP:g} to {PARAM_SPECS['sensors.encoder_resolution'].high:g} rad",
        )


def _inner_pole_per_sample(config: Config) -> None:
    """``p Ts <= 1``: the inner pole against the sample time."""
    h, p = config.run.sample_time, config.controller.inner_pole
    if h * p > 1.0:
        raise ParamError(
            "controller.inner_pole",
            f"p * Ts must stay below 1 for the discrete loop; allowed up to {1.0 / h:g} rad/s at Ts = {h:g} s",
        )


def _inner_own_pole(config: Config) -> None:
    """``a3 = 4p - B > 0``: the inner controller's own pole stable (eq 38)."""
    plant, h, p = config.plant, config.run.sample_time, config.controller.inner_pole
    B = plant.B
    if 4.0 * p - B > 0.0:
        return
    p_max = min(PARAM_SPECS["controller.inner_pole"].high or math.inf, 1.0 / h)  # its range and p Ts <= 1
    hint = (
        f"allowed: controller.inner_pole above B/4 = {B / 4:g} rad/s"
        if p_max > B / 4
        else f"no inner pole can (B/4 = {B / 4:g} rad/s is beyond the fastest allowed inner pole, {p_max:g}"
        f" rad/s, from its range and p Ts <= 1); allowed: plant.viscous_friction below"
        f" {4 * p_max * plant.motor_inertia:.4g} N m s at this plant.motor_inertia, or plant.motor_inertia above"
        f" {plant.viscous_friction / (4 * p_max):.4g} kg m^2 at this plant.viscous_friction"
    )
    raise ParamError(
        "controller.inner_pole",
        f"a3 = 4p - B = {4 * p - B:g} 1/s must be positive (the inner controller's own pole, eq 38), with"
        f" B = v/J = {B:g} 1/s from {_MOTOR}; {hint}",
    )


def _below_nyquist(config: Config) -> None:
    """The guess and the configured arm's own omega0 below pi/Ts (the plausible band follows the tip-mass
    range, acceptance.omega0_band)."""
    plant, h = config.plant, config.run.sample_time
    for key, w in (("controller.omega0_initial", config.controller.omega0_initial), ("plant.tip_mass", plant.omega0)):
        if w * h >= math.pi:
            raise ParamError(
                key,
                f"omega0 = {w:g} rad/s is at or above the Nyquist frequency pi/Ts = {math.pi / h:.4g} rad/s of"
                f" run.sample_time = {h:g} s; allowed below {math.pi / h:.4g} rad/s (or a shorter sample time)",
            )


def _friction_substeps(config: Config) -> None:
    """With Coulomb friction, :func:`_check_substep` for the tip mass and the payload's new one."""
    plant, h = config.plant, config.run.sample_time
    if plant.coulomb_torque <= 0.0:
        return
    masses = [plant.tip_mass]
    if config.payload.change_time is not None:
        masses.append(config.payload.new_tip_mass)
    for m in masses:
        _check_substep(plant.motor_inertia, plant.viscous_friction, plant.stiffness, plant.gear_ratio,
                       plant.length, m, h)  # fmt: skip


#: the cheap checks of :func:`check_feasible`, in the order they run (the discrete design follows them)
_CHECKS = (_encoder_step, _inner_pole_per_sample, _inner_own_pole, _below_nyquist, _friction_substeps)


def _design_inputs(config: Config) -> tuple[float, float, float, float, float, float, float, str]:
    """What :func:`_design_problem` depends on: A, B, kc, p, a, omega0_initial, Ts, the discretisation."""
    plant, ctrl = config.plant, config.controller
    kc = plant.stiffness / (plant.gear_ratio**2 * plant.motor_inertia)
    return (plant.A, plant.B, kc, ctrl.inner_pole, ctrl.outer_pole, ctrl.omega0_initial, config.run.sample_time,
            ctrl.discretisation)  # fmt: skip


def _check_substep(J: float, v: float, c: float, n: float, L: float, m: float, h: float) -> None:
    kc, B, w2 = c / (n * n * J), v / J, c / (m * L * L)
    M = np.array([[0.0, 1.0, 0.0, 0.0], [-kc, -B, kc, 0.0], [0.0, 0.0, 0.0, 1.0], [w2, 0.0, -w2, 0.0]])
    rho = float(np.max(np.abs(np.linalg.eigvals(M))))
    if rho * h / SUBSTEPS > SUBSTEP_LIMIT:
        raise ParamError(
            "run.sample_time",
            f"the simulated arm's fastest mode |lambda| = {rho:.4g} rad/s (from plant.motor_inertia,"
            " viscous_friction, stiffness, gear_ratio, length, tip_mass or payload.new_tip_mass) times its"
            f" friction sub-step Ts/{SUBSTEPS} = {h / SUBSTEPS:.3g} s is {rho * h / SUBSTEPS:.3g}; allowed up to"
            f" {SUBSTEP_LIMIT:g} (sample time up to {SUBSTEP_LIMIT * SUBSTEPS / rho:.3g} s), else the friction"
            " events are integrated wrongly",
        )


def _design_problem(
    A: float, B: float, kc: float, p: float, a: float, omega0: float, h: float, method: str
) -> tuple[str, str] | None:
    """(key, message) of the first problem of the discrete design, or None."""
    from flexarm_core.control.discrete import (
        full_loop_matrix,
        inner_discrete,
        inner_loop_matrix,
        outer_discrete,
        outer_loop_matrix,
    )

    try:
        with np.errstate(all="raise"):
            outer = outer_discrete(omega0, a, h, method)
            inner = inner_discrete(p, A, B, h, method)
    except (np.linalg.LinAlgError, FloatingPointError, OverflowError, ZeroDivisionError) as exc:
        return "controller.discretisation", f"{method} has no discrete design here ({exc}); parameters {_DESIGN}"
    coefs = (*vars(outer).values(), *vars(inner).values())
    if not all(math.isfinite(x) for x in coefs):
        return "controller.discretisation", f"{method} gives non-finite controller coefficients for {_DESIGN}"
    if not abs(inner.ad) < 1.0:
        return (
            "controller.inner_pole",
            f"the {method} inner controller's own pole z = {inner.ad:.6g} is not inside the unit circle"
            f" (p = {p:g}, B = {B:g} 1/s from {_MOTOR}, Ts = {h:g} s); allowed |z| < 1",
        )
    if not abs(outer.ad) < 1.0:
        return (
            "controller.outer_pole",
            f"the {method} outer controller's own pole z = {outer.ad:.6g} is not inside the unit circle"
            f" (a = {a:g}, omega0 = {omega0:g} rad/s, Ts = {h:g} s); allowed |z| < 1",
        )
    loops = (
        ("inner", "controller.inner_pole", lambda: inner_loop_matrix(inner, A, B, h)),
        ("outer", "controller.outer_pole", lambda: outer_loop_matrix(outer, omega0, h)),
        ("two-loop", "controller.outer_pole",
         lambda: full_loop_matrix(outer, inner, omega0=omega0, A=A, B=B, kc=kc, h=h)),
    )  # fmt: skip
    for name, key, build in loops:
        with np.errstate(all="ignore"):
            M = build()
            rho = float(np.max(np.abs(np.linalg.eigvals(M)))) if np.isfinite(M).all() else math.inf
        if not rho < 1.0 - RADIUS_MARGIN:
            return (
                key,
                f"the discrete {name} loop as designed ({method}, poles at -{p:g} and -{a:g} rad/s, omega0 ="
                f" {omega0:g} rad/s, Ts = {h:g} s) is unstable: spectral radius {rho:.6g}, allowed below 1;"
                f" change {_DESIGN} or controller.discretisation",
            )
    return None
