"""The controllers a configuration tunes at an omega0: the outer pole the noise allows, the designs.

Every design goes through :func:`design` (the first controller, each retune, a pole change, the
batch engine's members, the reports), so the outer pole in use is one fact:
:func:`solve_outer_pole` keeps ``controller.outer_pole`` unless the voltage the sensors' noise drives
through the loop (:func:`flexarm_core.control.noise_voltage.noise_voltage_rms`) would exceed
``controller.max_noise_voltage``; then it takes the fastest slower pole that keeps it at most
that (the noise voltage grows with the pole on every arm soft enough to need it). Where no pole
down to :data:`MIN_POLE_FRACTION` of the set one meets the bound (high noise: as the pole goes to
0 the outer gain ``g1`` tends to -1 and the gauge's noise passes to the motor once), the pole is
the fastest within :data:`NEAR_FLOOR` of the lowest voltage reachable, or the set one where a
slower pole does not lower it (a stiff arm, ``g1`` about -1 already); the report then says the
bound is not met. 0 turns the limit off (the paper's presets).

That search takes up to ~13 evaluations of the noise model (up to 9 ms on a loaded core), too slow
for the control period a retune happens in, so :func:`tuned_outer_pole` interpolates a table of it
over the plausible band (:class:`PoleTable`, :func:`pole_table`). The table is a value the caller
holds and passes in (the run's :class:`flexarm_core.control.plan.RunPlan` carries it; on the server the API
process builds the plan and ships it to the loop process); a design given no table builds one, at
its full cost. :func:`outer_choice` is the choice with its predicted voltages, for reports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexarm_core.config.params import Config
from flexarm_core.control.discrete import closed_loop_poles, inner_discrete, outer_discrete
from flexarm_core.control.gpi import (
    InnerDiscrete,
    OuterDiscrete,
    OuterGains,
    inner_gains,
    outer_gains,
    transfer_functions,
)
from flexarm_core.control.noise_voltage import noise_voltage_rms
from flexarm_core.identify.acceptance import omega0_band

#: the slowest outer pole the limit may choose, as a fraction of controller.outer_pole (0.5 rad/s of
#: the default 10): the tracking of the moves is then left to the feedforward (23) almost alone
MIN_POLE_FRACTION = 0.05
#: where no pole meets the bound, the pole chosen keeps the voltage within this factor of the lowest
#: any pole down to MIN_POLE_FRACTION reaches (at 10x the default noise about 2.6 V on every arm: the
#: outer gain tends to -1 as the pole goes to 0, the gauge's noise then passes to the motor once)
NEAR_FLOOR = 1.1
#: the table's omega0 grid step (a factor): ~40 points over the default plausible band
TABLE_STEP = 1.1
#: the interpolated pole's noise voltage may exceed the bound by this much and still count as meeting it
#: (the interpolation's error: never above it over 300 omega0 at 1x-10x the default noise, bench/RESULTS.md)
TABLE_TOLERANCE = 0.01
#: the search on the pole stops when its bracket is this narrow, relative: the noise voltage varies
#: about as a^2, so 0.1 % in the pole is 0.2 % in the voltage, below the model's accuracy (0.5 %)
POLE_RESOLUTION = 1e-3


@dataclass(frozen=True)
class OuterChoice:
    """The outer pole [rad/s] a design at ``omega0`` uses, and why.

    ``noise_voltage``: the predicted RMS [V] at that pole, ``noise_voltage_set`` at
    ``controller.outer_pole``; ``limited``: the pole is below the set one because of the bound;
    ``bound_met``: the prediction is within the bound (always True with the bound off).
    """

    pole: float
    noise_voltage: float
    noise_voltage_set: float
    limited: bool
    bound_met: bool


def solve_outer_pole(config: Config, omega0: float) -> OuterChoice:
    """The outer pole for the loop of ``config`` tuned at ``omega0`` [rad/s], solved for (module docstring):
    1 to ~13 evaluations of the noise model, 0.6-8.9 ms on a loaded core (bench/bench_tuning.py)."""
    ctrl = config.controller
    a, bound = float(ctrl.outer_pole), float(ctrl.max_noise_voltage)
    rms = noise_voltage_rms(config, omega0, a)
    if bound <= 0.0 or rms <= bound:
        return OuterChoice(pole=a, noise_voltage=rms, noise_voltage_set=rms, limited=False, bound_met=True)
    return _search(config, float(omega0), a, bound, rms)


def _search(config: Config, omega0: float, a: float, bound: float, rms_high: float) -> OuterChoice:
    low = MIN_POLE_FRACTION * a
    rms_low = noise_voltage_rms(config, omega0, low)
    if not rms_low < rms_high:  # a slower pole does not bring it down (g1 about -1): keep the set one, say so
        return OuterChoice(pole=a, noise_voltage=rms_high, noise_voltage_set=rms_high, limited=False, bound_met=False)
    # the bound, or where it is out of reach the lowest voltage a slower pole reaches, within NEAR_FLOOR
    target = max(bound, NEAR_FLOOR * rms_low)
    # Regula falsi (Illinois) on log(rms / target) against log(pole), keeping the bracket
    # [low (within the target), high (above it)]; the answer is the bracket's low end.
    x_lo, x_hi = math.log(low), math.log(a)
    f_lo, f_hi = math.log(max(rms_low, 1e-300) / target), math.log(rms_high / target)
    side = 0
    while x_hi - x_lo > POLE_RESOLUTION:
        x = (x_lo * f_hi - x_hi * f_lo) / (f_hi - f_lo)
        x = min(max(x, x_lo + 0.1 * POLE_RESOLUTION), x_hi - 0.1 * POLE_RESOLUTION)
        rms = noise_voltage_rms(config, omega0, math.exp(x))
        f = math.log(max(rms, 1e-300) / target)
        if f <= 0.0:
            x_lo, f_lo, rms_low = x, f, rms
            f_hi = f_hi / 2.0 if side == -1 else f_hi
            side = -1
        else:
            x_hi, f_hi = x, f
            f_lo = f_lo / 2.0 if side == 1 else f_lo
            side = 1
    return OuterChoice(pole=math.exp(x_lo), noise_voltage=rms_low, noise_voltage_set=rms_high, limited=True,
                       bound_met=rms_low <= bound)


def tuning_inputs(config: Config) -> tuple[float, ...]:
    """What a design depends on besides omega0 and the plant: a change of any of them mid-run retunes."""
    ctrl, sensors = config.controller, config.sensors
    return (ctrl.outer_pole, ctrl.inner_pole, ctrl.max_noise_voltage, sensors.torque_noise_std,
            sensors.encoder_resolution)  # fmt: skip


@dataclass(frozen=True, eq=False)
class PoleTable:
    """The outer pole over the plausible band (:func:`pole_table`): ``log_omega0`` and ``log_pole`` (n,),
    natural logs of rad/s, and ``key``, the :func:`pole_table_key` of the configs it serves. Built once per
    run (or per change of what it depends on) and read by every design of that run."""

    key: tuple[object, ...]
    log_omega0: np.ndarray
    log_pole: np.ndarray

    def serves(self, config: Config) -> bool:
        """Whether this table is the one of ``config`` (its :func:`pole_table_key`)."""
        return self.key == pole_table_key(config)


def table_for(config: Config, table: PoleTable | None) -> PoleTable | None:
    """``table`` if it serves ``config``, built here if None (60-140 ms); None with the limit off.

    Raises ValueError for a table of another configuration: a design must not read the wrong one."""
    if config.controller.max_noise_voltage <= 0.0:
        return None
    if table is None:
        return pole_table(config)
    if not table.serves(config):
        raise ValueError("the outer-pole table was built for another configuration (tuning.pole_table_key);"
                         " build the plan of this one (flexarm_core.control.plan.prepare_run)")
    return table


def tuned_outer_pole(config: Config, omega0: float, table: PoleTable | None = None) -> float:
    """The outer pole [rad/s] the loop of ``config`` uses at ``omega0`` [rad/s], from ``table``
    (:func:`table_for`) inside the plausible band (tens of microseconds: retunes happen inside a
    control period), else solved (milliseconds: only an omega0 outside the band the estimates keep to)."""
    ctrl = config.controller
    table = table_for(config, table)
    if table is None:
        return float(ctrl.outer_pole)
    log_w, log_a = table.log_omega0, table.log_pole
    x = math.log(omega0)
    if not log_w[0] <= x <= log_w[-1]:
        return solve_outer_pole(config, float(omega0)).pole
    pole = math.exp(float(np.interp(x, log_w, log_a)))
    # exp(log(a)) may come back an ulp off: where the table keeps the set pole, it is that float exactly
    # (the same coefficients, bit for bit, as a run with the limit off)
    return float(ctrl.outer_pole) if pole >= ctrl.outer_pole * (1.0 - 1e-12) else pole


def pole_table(config: Config) -> PoleTable | None:
    """The :class:`PoleTable` of ``config`` over the plausible band, :data:`TABLE_STEP` apart, solved at
    each point; None with the limit off.

    The limited pole is nearly proportional to omega0 (4.39/2.53, 5.20/3.00, 6.92/4.00, 8.63/5.00 rad/s
    at the default noise), so it interpolates in log-log: within 0.1 % of the search at the default
    noise, 1 % at 2x, where the limit starts to act (tests/core/test_noise_voltage.py).
    ~40 points, 60-140 ms on a loaded core, paid where a run's plan is prepared (off the real-time loop),
    not by a retune. One table serves every payload (the tip mass is not in its key)."""
    if config.controller.max_noise_voltage <= 0.0:
        return None
    lo, hi = omega0_band(stiffness=config.plant.stiffness, length=config.plant.length,
                         sample_time=config.run.sample_time)  # fmt: skip
    count = max(2, math.ceil(math.log(hi / lo) / math.log(TABLE_STEP)) + 1)
    log_w = np.linspace(math.log(lo), math.log(hi), count)
    log_a = np.array([math.log(solve_outer_pole(config, math.exp(float(x))).pole) for x in log_w])
    log_w.flags.writeable = log_a.flags.writeable = False  # a value: every design of the run reads it
    return PoleTable(key=pole_table_key(config), log_omega0=log_w, log_pole=log_a)


def pole_table_key(config: Config) -> tuple[object, ...]:
    """Everything :func:`pole_table` depends on (not the tip mass: one table serves every payload). A
    change that alters it needs another table (:func:`flexarm_core.control.plan.plan_change`; the server prepares it
    and ships it with such a change)."""
    p, c, s = config.plant, config.controller, config.sensors
    return (p.motor_inertia, p.viscous_friction, p.torque_constant, p.gear_ratio, p.stiffness, p.length,
            c.outer_pole, c.inner_pole, c.discretisation, c.max_noise_voltage, s.torque_noise_std,
            s.encoder_resolution, config.run.sample_time)  # fmt: skip


def outer_choice(config: Config, omega0: float, table: PoleTable | None = None) -> OuterChoice:
    """The outer pole :func:`tuned_outer_pole` gives the loop of ``config`` at ``omega0`` [rad/s], with the
    noise voltage predicted there and at the set pole (for reports: up to two model evaluations)."""
    ctrl = config.controller
    pole, bound = tuned_outer_pole(config, omega0, table), float(ctrl.max_noise_voltage)
    rms = noise_voltage_rms(config, omega0, pole)
    # at the set pole (no limit, or none needed) the two are one evaluation: a run's result asks for both
    rms_set = rms if pole == ctrl.outer_pole else noise_voltage_rms(config, omega0, ctrl.outer_pole)
    met = bound <= 0.0 or rms <= bound * (1.0 + TABLE_TOLERANCE)
    return OuterChoice(pole=pole, noise_voltage=rms, noise_voltage_set=rms_set, limited=pole < ctrl.outer_pole,
                       bound_met=met)  # fmt: skip


def outer_design(config: Config, omega0: float, table: PoleTable | None = None) -> OuterDiscrete:
    """The outer discrete controller for ``config`` tuned with ``omega0`` [rad/s] (:func:`outer_tuning`)."""
    return outer_tuning(config, omega0, table)[1]


def outer_tuning(config: Config, omega0: float, table: PoleTable | None = None) -> tuple[OuterGains, OuterDiscrete]:
    """The outer loop tuned with ``omega0`` [rad/s]: its continuous design (the paper's form, reported)
    and the discrete coefficients that run, from one :func:`tuned_outer_pole` (a retune's only lookup)."""
    pole = tuned_outer_pole(config, omega0, table)
    ctrl = config.controller
    return outer_gains(omega0, pole), outer_discrete(omega0, pole, config.run.sample_time, ctrl.discretisation)


def design(config: Config, omega0: float, table: PoleTable | None = None) -> tuple[OuterDiscrete, InnerDiscrete]:
    """Both discrete controllers for ``config`` tuned with ``omega0`` [rad/s] (:func:`outer_design`)."""
    ctrl, plant, h = config.controller, config.plant, config.run.sample_time
    inner = inner_discrete(ctrl.inner_pole, plant.A, plant.B, h, ctrl.discretisation)
    return outer_design(config, omega0, table), inner


def transfer_functions_at(config: Config, omega0: float,
                          table: PoleTable | None = None) -> dict[str, dict[str, list[float]]]:
    """The continuous design in the paper's form (eqs 39, 41, 43) of the loop of ``config`` tuned at
    ``omega0`` [rad/s], with the outer pole it uses there (what the run records and the dashboard show)."""
    plant, ctrl = config.plant, config.controller
    return transfer_functions(outer_gains(omega0, tuned_outer_pole(config, omega0, table)),
                              inner_gains(ctrl.inner_pole, plant.A, plant.B))  # fmt: skip


def poles_report(config: Config, omega0: float, outer: OuterDiscrete, inner: InnerDiscrete,
                 table: PoleTable | None = None) -> dict[str, Any]:
    """The ``closed_loop_poles`` summary entry: the poles achieved by the design in use at ``omega0``, the
    poles it was designed for, and the outer pole's choice (the noise voltage, :func:`outer_choice`)."""
    plant, ctrl = config.plant, config.controller
    kc = plant.stiffness / (plant.gear_ratio**2 * plant.motor_inertia)
    choice = outer_choice(config, float(omega0), table)
    return {
        "discretisation": ctrl.discretisation,
        "omega0": omega0,
        "designed": {"outer": -choice.pole, "inner": -ctrl.inner_pole},
        "outer_pole_set": ctrl.outer_pole,
        "noise_voltage_rms": choice.noise_voltage,
        "noise_voltage_rms_at_set_pole": choice.noise_voltage_set,
        "max_noise_voltage": ctrl.max_noise_voltage,
        "noise_limited": choice.limited,
        "noise_bound_met": choice.bound_met,
        **closed_loop_poles(outer, inner, omega0=omega0, A=plant.A, B=plant.B, kc=kc, h=config.run.sample_time),
    }
