"""The controller shown as the paper prints it (eqs 39-44) and the status line."""

from __future__ import annotations

import pytest

from web.panel import (
    controller_html,
    format_coefficient,
    format_polynomial,
    format_transfer_function,
    status_html,
)
from web.source import Snapshot

# Table I, link side: A = k/(n J), B = v/J (METHOD-NOTES).
A = 0.21 / (50 * 6.87e-5)
B = 1.041e-3 / 6.87e-5


def outer_tf(omega0: float, a: float) -> tuple[list[float], list[float]]:
    """Eqs (31)-(32) solved for the gains, independently of flexarm_core."""
    w2 = omega0**2
    return [3 * a**2 / w2 - 1, a**3 / w2 - 3 * a], [1.0, 3 * a]


def inner_tf(p: float) -> tuple[list[float], list[float]]:
    """Eqs (37)-(38) solved for the gains."""
    a3 = 4 * p - B
    return [(6 * p**2 - a3 * B) / A, 4 * p**3 / A, p**4 / A], [1.0, a3, 0.0]


@pytest.mark.parametrize(
    ("omega0", "printed"),
    [
        (9.0, "(2.70 s − 17.65)/(s + 30)"),  # eq (41): paper rounds to 2.7 s - 17.7
        (15.2, "(0.30 s − 25.67)/(s + 30)"),  # eq (43): paper rounds to 0.3 s - 25.7
    ],
)
def test_outer_loop_in_paper_form(omega0: float, printed: str) -> None:
    assert format_transfer_function(*outer_tf(omega0, 10.0)) == printed


def test_inner_loop_in_paper_form() -> None:
    # Eq (39) prints 798 s^2 + 5.6e4 s + 1.3e6 over s(s + 365); 795.3 is exact (METHOD-NOTES).
    assert format_transfer_function(*inner_tf(95.0)) == "(795.3 s² + 5.61·10⁴ s + 1.33·10⁶)/(s (s + 364.8))"


@pytest.mark.parametrize(
    ("value", "printed"),
    [(1 / 81, "12.3·10⁻³"), (1 / 15.2**2, "4.33·10⁻³"), (30.0, "30"), (0.2479, "0.25"), (1.33e6, "1.33·10⁶"),
     (99999.0, "1.00·10⁵"), (-17.654, "17.65")],
)
def test_coefficients(value: float, printed: str) -> None:
    # eq (42) prints 12.3e-3, eq (44) 4.3e-3, eq (40) 0.25
    assert format_coefficient(value) == printed


def test_polynomial_edge_cases() -> None:
    assert format_polynomial([-2.0, 0.0, 1.5]) == "−2 s² + 1.50"
    assert format_polynomial([1.0, 0.0]) == "s"
    assert format_polynomial([0.0]) == "0"


def snapshot(**overrides: object) -> Snapshot:
    num, den = outer_tf(15.2, 10.0)
    inum, iden = inner_tf(95.0)
    snap: Snapshot = {
        "phase": "running", "mode": "realtime", "run_id": "r1", "t": 0.7, "theta_m": 0.9, "theta_t": 0.95,
        "theta_t_ref": 0.92, "u": 0.2, "omega0_estimate": 15.2, "omega0_used": 15.2, "omega0_true": 15.2,
        "omega0_initial": 9.0, "estimator_status": "frozen",
        "identifications": [{"t_start": 0.0, "t_update": 0.5, "omega0_estimate": 15.2}],
        "controller": {"outer": {"num": num, "den": den}, "inner": {"num": inum, "den": iden},
                       "feedforward": {"inv_A": 1 / A, "B_over_A": B / A, "inv_omega0_sq": 1 / 15.2**2}},
        "timing": {"p50_us": 12.0, "p99_us": 80.0, "max_us": 300.0, "missed": 0},
        "backend": "simulated", "fault_reason": None, "params": {}, "scenario": "paper-exp1",
        "run": {"run_id": "r1", "scenario": "paper-exp1", "mode": "realtime", "method": "algebraic",
                "adapt": True, "omega0_initial": 9.0},
    }
    snap.update(overrides)  # type: ignore[typeddict-item]
    return snap


def test_controller_html_shows_current_coefficients() -> None:
    text = controller_html(snapshot())
    for part in ("0.30 s − 25.67", "s + 30", "795.3 s²", "s (s + 364.8)", "4.33·10⁻³ θ̈t* + θt*", "0.25 θ̇m*"):
        assert part in text


def test_status_line_names_phase_estimator_timing_backend_fault() -> None:
    text = status_html(snapshot(phase="fault", fault_reason="emergency stop"))
    for part in ("FAULT", "frozen", "p99 80 µs", "simulated", "emergency stop"):
        assert part in text


def test_controller_panel_shows_the_achieved_poles() -> None:
    """Issue 9, finding 8: the panel reports the closed-loop poles computed from the discrete loop."""
    from web.panel import format_poles, poles_lines

    assert format_poles([[-28.01, -28.42], [-28.01, 28.42], [-95.0, 0.0], [-95.0, 0.0]]) == "−28.0 ± 28.4j, −95.0 (×2)"
    placed = poles_lines(snapshot(params={"controller": {"discretisation": "pole-placement"}}))
    assert "inner −95.0 (×4) · outer −10.0 (×3)" in placed
    emulated = " ".join(poles_lines(snapshot(params={"controller": {"discretisation": "emulation"}})))
    assert "−28.0 ± 28.4j" in emulated and "−119.8 ± 184.5j" in emulated  # the figures
    assert 'data-testid="poles"' in controller_html(snapshot())


def test_controller_panel_says_what_the_sensor_noise_drives_into_the_amplifier() -> None:
    """The outer pole the noise allows (flexarm_core/control/tuning.py) is shown with the voltage it bounds."""
    from web.panel import poles_lines

    soft = " ".join(poles_lines(snapshot(omega0_used=2.53)))
    assert "lowered from 10 to 4.39 rad/s" in soft and "2.50 V RMS" in soft and "limit 2.5 V" in soft
    nominal = " ".join(poles_lines(snapshot(omega0_used=9.0)))
    assert "sensor noise: 0.86 V RMS predicted (limit 2.5 V)" in nominal  # the set pole: 10 rad/s
    loud = " ".join(poles_lines(snapshot(omega0_used=80.0, params={"sensors": {"torque_noise_std": 1e-4}})))
    assert "above the limit 2.5 V" in loud and "the amplifier will clip on noise" in loud


def test_status_line_names_the_shown_runs_labels_not_the_next_runs() -> None:
    """Issue 11, finding 3: a fast REST run of payload-change shows as such, even after the
    dropdown chose another scenario for the next run."""
    run = {"run_id": "r1", "scenario": "payload-change", "mode": "fast", "method": "svf-ls",
           "adapt": False, "omega0_initial": 20.0}
    text = status_html(snapshot(phase="stopped", mode="realtime", scenario="paper-exp2", run=run))
    for part in ("fast", "payload-change", "svf-ls", "fixed ω0 = 20 rad/s", "ω0 in use 15.20"):
        assert part in text, part
    assert "paper-exp2" not in text and "realtime" not in text
    assert "next: paper-exp2" in status_html(snapshot(phase="idle", scenario="paper-exp2", run=None))
