"""The figures counted from a move's request (flexarm_core/run/from_request.py) against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexarm_core.config.params import TrajectoryParams
from flexarm_core.control.trajectory import RestToRest
from flexarm_core.run.from_request import abs_error_integral, band_entry_time, requested_reference

DT = 0.002  # s, the loop's sample time
T = np.arange(0.0, 4.0, DT)  # 4 s of samples, as bench_first_move's runs
A = 1.0  # rad, the move
TAU = 0.1  # s, the synthetic first-order response's time constant


def first_order(delay: float = 0.0) -> np.ndarray:
    """A (1 - exp(-(t - delay) / TAU)) from ``delay`` on, 0 before: a first-order step response."""
    s = np.clip(T - delay, 0.0, None)
    return A * (1.0 - np.exp(-s / TAU))


def test_band_entry_of_a_first_order_response_is_tau_ln_100() -> None:
    # |A exp(-t/TAU)| <= 0.01 A from t = TAU ln 100 on; the figure is the first sample at or after it, so it lies
    # in [TAU ln 100, TAU ln 100 + DT) (one sample of quantisation, nothing else)
    exact = TAU * math.log(100.0)
    got = band_entry_time(T, first_order(), target=A, amplitude=A, t_request=0.0)
    assert got is not None and exact - 1e-12 <= got < exact + DT
    # a response delayed by 1.5 s (a held move) arrives 1.5 s later, counted from the same request
    late = band_entry_time(T, first_order(1.5), target=A, amplitude=A, t_request=0.0)
    assert late is not None and exact + 1.5 - 1e-9 <= late < exact + 1.5 + DT


def test_band_entry_counts_from_the_request_and_to_the_end() -> None:
    tip = first_order()
    exact = TAU * math.log(100.0)
    got = band_entry_time(T, tip, target=A, amplitude=A, t_request=0.2)  # the request at 0.2 s: 0.2 s less
    assert got is not None and exact - 0.2 - 1e-9 <= got < exact - 0.2 + DT
    assert band_entry_time(T, tip, target=A, amplitude=A, t_request=1.0) == 0.0  # inside from the request on
    # leaving the band at the end: not arrived
    tip2 = tip.copy()
    tip2[-1] = 1.2 * A
    assert band_entry_time(T, tip2, target=A, amplitude=A, t_request=0.0) is None
    # leaving it once late and coming back: the band counts from the return
    tip3 = tip.copy()
    tip3[T.size // 2] = 1.2 * A  # at 2.0 s
    got3 = band_entry_time(T, tip3, target=A, amplitude=A, t_request=0.0)
    assert got3 is not None and abs(got3 - (T[T.size // 2] + DT)) < 1e-9
    tip4 = tip.copy()
    tip4[-1] = np.nan
    assert band_entry_time(T, tip4, target=A, amplitude=A, t_request=0.0) is None
    # a move back to 0: the band is 1 % of the amplitude, not of the target
    back = band_entry_time(T, A - tip, target=0.0, amplitude=-A, t_request=0.0)
    assert back is not None and exact - 1e-12 <= back < exact + DT
    with pytest.raises(ValueError, match="amplitude must be nonzero"):
        band_entry_time(T, tip, target=A, amplitude=0.0, t_request=0.0)


def test_error_integral_of_a_first_order_response() -> None:
    # reference A from the request on: the error A exp(-t/TAU), integral A TAU (1 - exp(-T_end/TAU)); the
    # samples held over DT (a left Riemann sum) overestimate a decreasing function's integral by at most
    # (f(0) - f(T_end)) DT <= A DT
    ref = np.full(T.size, A)
    got = abs_error_integral(T, first_order(), ref, t_request=0.0, sample_time=DT)
    exact = A * TAU * (1.0 - math.exp(-(T[-1] + DT) / TAU))
    assert 0.0 <= got - exact <= A * DT
    # the span [0.5, 1.0) alone: A TAU (exp(-0.5/TAU) - exp(-1/TAU)), the same bound from f(0.5)
    part = abs_error_integral(T, first_order(), ref, t_request=0.5, t_end=1.0, sample_time=DT)
    exact_part = A * TAU * (math.exp(-0.5 / TAU) - math.exp(-1.0 / TAU))
    assert 0.0 <= part - exact_part <= A * math.exp(-0.5 / TAU) * DT
    bad = first_order()
    bad[10] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        abs_error_integral(T, bad, ref, t_request=0.0, sample_time=DT)


def test_a_move_made_late_costs_its_amplitude_times_the_delay() -> None:
    # the tip following the requested move exactly but d late: the area between a monotone curve from 0 to A
    # and its copy shifted by d is A d. The difference f of the two is >= 0 and rises then falls (variation
    # 2 max f <= 2 A), so the held samples are within 2 A DT of that area
    p = TrajectoryParams()
    requested = requested_reference(p, T)
    for d in (0.1, 0.5, 1.5):
        late = requested_reference(p, T - d)
        got = abs_error_integral(T, late, requested, t_request=0.0, sample_time=DT)
        assert abs(got - A * d) <= 2.0 * A * DT


def test_the_requested_reference_is_the_schedule() -> None:
    plain = TrajectoryParams(moves=2)
    np.testing.assert_array_equal(requested_reference(plain, T), RestToRest(plain).sample(T)[0])
    assert requested_reference(plain, np.array([0.5]))[0] == pytest.approx(0.5 * A)  # P(1/2) = 1/2 by symmetry
