"""The held-voltage rule (server.rt.watchdog) against the plant's physics in closed form."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from flexarm_core.arm.plant import discretize, system_matrix
from flexarm_core.config.params import Config, PlantParams
from server.io.protocol import RIG_WATCHDOG_TIMEOUT_S
from server.rt.watchdog import (
    LATE_HOLD_PERIODS,
    LONGEST_HOLD_S,
    SAFE_MOTOR_DEVIATION_RAD,
    HoldLimit,
    Watchdog,
    safe_hold_s,
    unit_drive_response,
)
from tests.server.lateness import host_could_trip

TS = 2e-3  # s
PLANT = Config().plant


def free_motor_hold_s(plant: PlantParams, deviation_rad: float, held_voltage: float) -> float:
    """The closed form without the link: d/B (t - (1 - e^(-B t))/B) = deviation, d = A (|u| + U) + 2 f_c."""
    coulomb = plant.coulomb_torque / (plant.gear_ratio * plant.motor_inertia)
    d, B = plant.A * (abs(held_voltage) + plant.voltage_limit) + 2.0 * coulomb, plant.B
    return float(brentq(lambda t: d / B * (t - (1.0 - math.exp(-B * t)) / B) - deviation_rad, 0.0, 10.0,
                        xtol=1e-12))


@pytest.mark.parametrize("voltage_limit", [10.0, 5.0, 1.0, 0.1])
@pytest.mark.parametrize("deviation_rad", [0.01, SAFE_MOTOR_DEVIATION_RAD, 0.2])
@pytest.mark.parametrize("held_fraction", [0.0, 0.5, 1.0])
def test_the_safe_hold_is_the_free_motors_closed_form_up_to_the_coupling(voltage_limit: float, deviation_rad: float,
                                                                        held_fraction: float) -> None:
    plant = dataclasses.replace(PLANT, voltage_limit=voltage_limit)
    held = held_fraction * voltage_limit
    got = safe_hold_s(plant, held_voltage=held, deviation_rad=deviation_rad)
    closed = free_motor_hold_s(plant, deviation_rad, held)
    # The link's spring pulls the motor back by k_c (theta_m - theta_t) <= k_c * deviation: to first
    # order it changes the deviation by a fraction k_c t^2 / 12 (the double integral of k_c times a
    # deviation growing as t^2), so the time by at most that fraction (t ~ sqrt(deviation)). It can
    # only slow the motor: the exact time is never below the free motor's.
    kc = plant.stiffness / (plant.gear_ratio**2 * plant.motor_inertia)
    assert closed <= got <= closed * (1.0 + kc * closed**2 / 12.0) + 1e-9  # 1e-9 s: brentq's xtol


@pytest.mark.parametrize("t", [1e-4, 2e-3, 9.2e-3, 50e-3, 0.3])
def test_the_response_by_eigenvalues_is_the_matrix_exponentials(t: float) -> None:
    exact = float(discretize(system_matrix(PLANT, PLANT.omega0), t)[1][0])
    # rounding only: both are exact; the eigenvector basis of M costs a few digits (cond(V) ~ 1e3)
    assert unit_drive_response(PLANT)(t) == pytest.approx(exact, rel=1e-10)


def test_the_table_is_conservative_between_its_points() -> None:
    limit = HoldLimit.for_plant(PLANT)
    table = limit.arm_s_table
    assert all(a > b for a, b in itertools.pairwise(table))  # more voltage held, less time
    for held in np.linspace(-PLANT.voltage_limit, PLANT.voltage_limit, 41):
        assert limit.arm_s_for(held) <= safe_hold_s(PLANT, held_voltage=held) + 1e-9
    assert limit.arm_s_for(0.0) == table[0] and limit.arm_s_for(25.0) == table[-1]  # past U: saturated


def test_the_default_arm_may_hold_9_ms_and_the_rig_bounds_a_slow_arm() -> None:
    limit = HoldLimit.for_plant(PLANT)
    # 10 V at A = 61.1 rad/(V s^2): ~1226 rad/s^2 of worst-case drive error; 0.05 rad in sqrt(2 * 0.05 / 1226)
    # = 9.03 ms without viscous friction, a little longer with it
    assert math.sqrt(2 * SAFE_MOTOR_DEVIATION_RAD / (2 * PLANT.A * PLANT.voltage_limit)) < limit.arm_s < 0.0095
    assert limit.limit_s == limit.arm_s and limit.rig_s == RIG_WATCHDOG_TIMEOUT_S
    slow = HoldLimit.for_plant(dataclasses.replace(PLANT, voltage_limit=0.1))
    assert slow.arm_s > RIG_WATCHDOG_TIMEOUT_S and slow.limit_s == RIG_WATCHDOG_TIMEOUT_S
    assert "rig's watchdog" in slow.reason(0.06, 0.1) and "+10.00 V held" in limit.reason(0.02, 10.0)
    # with 0 V held the worst drive error is half: sqrt(2) longer, about
    assert limit.limit_for(0.0) == pytest.approx(limit.arm_s * math.sqrt(2), rel=0.02)


@pytest.mark.parametrize("held_voltage", [10.0, -10.0, 0.0, 3.0])
@pytest.mark.parametrize("hold_ms", [2.0, 3.5, 9.0, 9.3, 12.0, 13.5, 20.0, 100.0])
def test_the_watchdog_faults_exactly_on_a_hold_past_the_limit_and_counts_every_late_one(hold_ms: float,
                                                                                       held_voltage: float) -> None:
    limit = HoldLimit.for_plant(PLANT)
    dog = Watchdog(5, limit)
    for _ in range(10):  # on time
        assert dog.check(sample_ok=True, hold_s=TS, sample_time_s=TS, backend_reason=None) is None
    reason = dog.check(sample_ok=True, hold_s=hold_ms * 1e-3, sample_time_s=TS, backend_reason=None,
                       held_voltage=held_voltage)
    assert (reason is not None) == (hold_ms * 1e-3 > limit.limit_for(held_voltage))
    assert dog.late_periods == (hold_ms * 1e-3 > LATE_HOLD_PERIODS * TS)
    assert math.isclose(dog.figures()["worst_hold_ms"] or 0.0, max(hold_ms, 2.0))
    if reason is not None:
        assert f"held {hold_ms:.1f} ms" in reason and f"{limit.limit_for(held_voltage) * 1e3:.1f} ms" in reason


def test_a_storm_of_late_periods_under_the_limit_is_counted_not_faulted() -> None:
    # the old rule (5 consecutive periods a whole period late) faulted on the 2nd of these
    dog = Watchdog(5, HoldLimit.for_plant(PLANT))
    for _ in range(200):
        assert dog.check(sample_ok=True, hold_s=6e-3, sample_time_s=TS, backend_reason=None) is None
    assert dog.late_periods == 200 and dog.bad == 0


def test_off_the_wall_clock_no_hold_counts() -> None:
    dog = Watchdog(5, HoldLimit.for_plant(PLANT))
    assert dog.check(sample_ok=True, hold_s=None, sample_time_s=TS, backend_reason=None) is None
    assert dog.late_periods == 0


def test_backend_faults_keep_their_count() -> None:
    dog = Watchdog(3, HoldLimit.for_plant(PLANT))
    for _ in range(2):
        assert dog.check(sample_ok=False, hold_s=TS, sample_time_s=TS, backend_reason="x") is None
    assert dog.check(sample_ok=True, hold_s=TS, sample_time_s=TS, backend_reason=None) is None  # one good clears
    for _ in range(2):
        assert dog.check(sample_ok=False, hold_s=TS, sample_time_s=TS, backend_reason="x") is None
    reason = dog.check(sample_ok=False, hold_s=TS, sample_time_s=TS, backend_reason="rig gone")
    assert reason is not None and "rig gone" in reason and "for 3 periods" in reason


def test_the_tests_stall_bound_covers_a_stall_inside_a_step() -> None:
    limit = HoldLimit.for_plant(PLANT).limit_s
    # a stall S inside a step: the next wake-up is S - TS late, the hold TS + S
    stall = limit  # just at the limit
    assert host_could_trip(np.array([0.0, (stall - TS) * 1e6, 0.0]), sample_time_s=TS, hold_limit_s=limit)
    assert not host_could_trip(np.array([0.0, 3e3, 0.0]), sample_time_s=TS, hold_limit_s=limit)


def test_an_arm_without_viscous_friction_gets_its_safe_hold_not_a_dead_loop() -> None:
    # No viscous friction puts the motor's pole on the rigid mode's 0: a repeated eigenvalue whose
    # eigenvectors are degenerate, and the eigen form's response was NaN, so the root find raised in
    # the loop's start and killed the loop process (found by the random in-range configurations test).
    # The matrix exponential's response is continuous in the friction: 1e-9 (eigen form) and 0 (expm)
    # agree to the root find's xtol of 1e-9 s plus the eigen form's rounding at that conditioning.
    base = Config().plant
    frictionless = dataclasses.replace(base, viscous_friction=0.0)
    nearly = dataclasses.replace(base, viscous_friction=1e-9)
    for a, b in zip(HoldLimit.for_plant(frictionless).arm_s_table, HoldLimit.for_plant(nearly).arm_s_table,
                    strict=True):
        assert math.isclose(a, b, rel_tol=1e-6), (a, b)
    # an arm the held voltage cannot move 0.05 rad within the search: safe for the whole search
    # (LONGEST_HOLD_S), so the rig's watchdog is its limit
    heavy = dataclasses.replace(base, motor_inertia=0.1, viscous_friction=0.0, stiffness=100.0, voltage_limit=0.1)
    limit = HoldLimit.for_plant(heavy)
    assert limit.arm_s == LONGEST_HOLD_S and limit.limit_s == RIG_WATCHDOG_TIMEOUT_S
