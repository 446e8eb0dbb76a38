"""GPI pole placement (31)-(32), (37)-(38): the paper's printed numbers and the closed-loop roots.

Printed values are compared at the digits the paper (or METHOD-NOTES, where the
paper's print is a rounding slip) prints them: ``round(x, d) == printed``.
Closed-loop roots are checked on the transfer functions with python-control,
independently of the gain formulas.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexarm_core import Config, scenario_config, simulate
from flexarm_core.control.gpi import inner_gains, outer_gains

# Table I, re-derived here instead of read from PlantParams.
J, V, K_TORQUE, N_GEAR = 6.87e-5, 1.041e-3, 0.21, 50.0
A_TABLE = K_TORQUE / (N_GEAR * J)
B_TABLE = V / J


def test_table_one_constants() -> None:
    plant = Config().plant
    # Table I prints A = 61.14 and B = 15.15 (two decimals).
    assert round(plant.A, 2) == 61.14 and round(plant.B, 2) == 15.15
    assert abs(plant.A / A_TABLE - 1) <= 1e-15 and abs(plant.B / B_TABLE - 1) <= 1e-15  # same formula, rounding


def test_inner_coefficients_eq39() -> None:
    g = inner_gains(95.0, A_TABLE, B_TABLE)
    # Exact values to the digits METHOD-NOTES gives: a3 = 364.8, a2 = 795.3, a1 = 5.61e4, a0 = 1.33e6.
    assert round(g.a3, 1) == 364.8
    assert round(g.a2, 1) == 795.3
    assert round(g.a1, -2) == 5.61e4
    assert round(g.a0, -4) == 1.33e6
    # The paper's print (39): 365, 5.6e4, 1.3e6 are roundings of these; its 798 is not (795.3 rounds to 795).
    assert (round(g.a3), round(g.a1, -3), round(g.a0, -5)) == (365, 5.6e4, 1.3e6)
    assert round(g.a2) == 795


@pytest.mark.parametrize(
    ("omega0", "g1_printed", "g0_printed", "paper_print"),
    # (41) and (43): two decimals as in METHOD-NOTES, and the paper's one-decimal print.
    [(9.0, 2.70, -17.65, (2.7, -17.7)), (15.2, 0.30, -25.67, (0.3, -25.7))],
)
def test_outer_coefficients_eq41_eq43(
    omega0: float, g1_printed: float, g0_printed: float, paper_print: tuple[float, float]
) -> None:
    g = outer_gains(omega0, 10.0)
    assert g.g2 == 30.0
    assert round(g.g1, 2) == g1_printed
    assert round(g.g0, 2) == g0_printed
    assert (round(g.g1, 1), round(g.g0, 1)) == paper_print


def test_feedforward_eq40_eq42_eq44() -> None:
    plant = Config().plant
    assert round(1.0 / plant.A, 4) == 0.0164  # (40) 1/A, printed 0.02
    assert round(plant.B / plant.A, 3) == 0.248  # (40) B/A, printed 0.25
    assert round(1.0 / 9.0**2, 4) == 0.0123  # (42) 12.3e-3
    assert round(1.0 / 15.2**2, 4) == 0.0043  # (44) 4.3e-3


def test_summary_reports_the_printed_controllers() -> None:
    """What ``flexarm simulate --json`` prints for paper-exp1 carries the same coefficients."""
    s = simulate(scenario_config("paper-exp1"), seed=0).summary
    inner = s["controller_initial"]["inner"]
    printed = [round(inner["num"][0], 1), round(inner["num"][1], -2), round(inner["num"][2], -4)]
    assert printed == [795.3, 5.61e4, 1.33e6]
    assert inner["den"][0] == 1.0 and round(inner["den"][1], 1) == 364.8 and inner["den"][2] == 0.0
    outer0 = s["controller_initial"]["outer"]
    assert [round(c, 2) for c in outer0["num"]] == [2.70, -17.65] and outer0["den"] == [1.0, 30.0]
    outer1 = s["controller_updated"]["outer"]
    # Updated with the identified omega0 (within 1% of 15.2, see test_paper_numbers): one decimal as printed in (43).
    assert [round(c, 1) for c in outer1["num"]] == [0.3, -25.7] and outer1["den"] == [1.0, 30.0]
    ff = s["feedforward"]
    assert round(ff["inv_A"], 4) == 0.0164 and round(ff["B_over_A"], 3) == 0.248
    assert round(ff["inv_omega0_sq"], 4) == 0.0043  # (44), after the update


def _closed_loop_poles(controller: control.TransferFunction, plant: control.TransferFunction) -> np.ndarray:
    return np.asarray(control.poles(control.feedback(controller * plant, 1)))


def _assert_repeated_root(roots: np.ndarray, at: float, multiplicity: int) -> None:
    assert roots.size == multiplicity
    # A root of multiplicity m moves by about |at| * eps^(1/m) under rounding of the coefficients
    # (eps = 2.2e-16: 6e-6 for m = 3, 1.2e-4 for m = 4); the design error the test must catch is O(1).
    tol = abs(at) * 50.0 * np.finfo(float).eps ** (1.0 / multiplicity)
    assert np.max(np.abs(roots - at)) <= tol, (roots, at)


@settings(max_examples=60, deadline=None)
@given(omega0=st.floats(8.0, 30.0), a=st.floats(1.0, 60.0))
def test_outer_loop_poles_at_minus_a(omega0: float, a: float) -> None:
    g = outer_gains(omega0, a)
    C = control.tf([g.g1, g.g0], [1.0, g.g2])
    G = control.tf([omega0**2], [1.0, 0.0, omega0**2])  # (17)
    # Closed loop theta_t / theta_t* around (28): characteristic polynomial (s^2 + w^2)(s + g2) + w^2 (g1 s + g0).
    char = np.polyadd(np.polymul([1.0, 0.0, omega0**2], [1.0, g.g2]), omega0**2 * np.array([g.g1, g.g0]))
    np.testing.assert_allclose(char, np.poly([-a] * 3), rtol=1e-12, atol=1e-12 * a**3)  # (31), rounding only
    _assert_repeated_root(_closed_loop_poles(C, G), -a, 3)


@settings(max_examples=60, deadline=None)
@given(p=st.floats(20.0, 400.0))
def test_inner_loop_poles_at_minus_p(p: float) -> None:
    g = inner_gains(p, A_TABLE, B_TABLE)
    C = control.tf([g.a2, g.a1, g.a0], [1.0, g.a3, 0.0])
    G = control.tf([A_TABLE], [1.0, B_TABLE, 0.0])  # (21)
    char = np.polyadd(np.polymul([1.0, B_TABLE, 0.0], [1.0, g.a3, 0.0]), A_TABLE * np.array([g.a2, g.a1, g.a0]))
    np.testing.assert_allclose(char, np.poly([-p] * 4), rtol=1e-12, atol=1e-12 * p**4)  # (37), rounding only
    _assert_repeated_root(_closed_loop_poles(C, G), -p, 4)
