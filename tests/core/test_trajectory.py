"""The rest-to-rest reference: 4 continuous derivatives, closed forms against numpy.polyder and differences."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from flexarm_core import Config
from flexarm_core.control.trajectory import RestToRest

P9 = np.array([70.0, -315.0, 540.0, -420.0, 126.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # METHOD-NOTES, highest power first
# max over [0, 1] of |P^(k)|, k = 0..7, from numpy on a fine grid
PEAK = [float(np.max(np.abs(np.polyval(np.polyder(P9, k), np.linspace(0.0, 1.0, 100001))))) for k in range(8)]
EPS = float(np.finfo(float).eps)
START, DWELL = 0.3, 0.2  # s


def _ref(amplitude: float, move_time: float, moves: int = 2) -> RestToRest:
    p = dataclasses.replace(
        Config().trajectory, amplitude=amplitude, move_time=move_time, moves=moves, start_time=START, dwell_time=DWELL
    )
    return RestToRest(p)


amplitudes = st.floats(-3.2, 3.2).filter(lambda a: abs(a) > 1e-3)
move_times = st.floats(0.05, 5.0)


@settings(max_examples=100, deadline=None)
@given(amplitude=amplitudes, move_time=move_times)
def test_derivatives_vanish_at_both_ends(amplitude: float, move_time: float) -> None:
    ref = _ref(amplitude, move_time)
    for i, start in enumerate([START, START + move_time + DWELL]):
        for t in (start, start + move_time):
            values = ref.evaluate(t)
            # At an end P^(k) vanishes like c tau^(5-k) (c <= 15120 = P^(5)(0)); the code's tau at an
            # end is only as exact as the time arithmetic, a few eps * (t / T): that is the bound.
            d_tau = 8 * EPS * (t / move_time + 1.0)
            for k in range(1, 5):
                assert abs(values[k]) <= 15120.0 * d_tau ** (5 - k) * abs(amplitude) / move_time**k, (t, k, values)
        assert ref.evaluate(start)[0] == (0.0 if i == 0 else amplitude)
        # tau = 1: P(1) = 126 - 420 + 540 - 315 + 70 = 1, up to Horner rounding 2 * 9 eps * sum |c_i| (x2).
        end_value = ref.evaluate(start + move_time)[0]
        assert abs(end_value - (amplitude if i == 0 else 0.0)) <= 36 * EPS * float(np.sum(np.abs(P9))) * abs(amplitude)
    # Continuity: just inside the ends the derivatives are as small as the polynomial says.
    eps = 1e-6
    for t in (START + eps * move_time, START + (1 - eps) * move_time):
        d = ref.evaluate(t)
        for k in range(1, 5):
            # P^(k)(tau) ~ c_k tau^(5-k) near either end with c_k <= 15120; factor 2 margin.
            bound = 2 * 15120 * eps ** (5 - k) * abs(amplitude) / move_time**k
            assert abs(d[k]) <= bound, (k, d[k], bound)


@settings(max_examples=100, deadline=None)
@given(amplitude=amplitudes, move_time=move_times, tau=st.floats(0.0, 1.0))
def test_closed_forms_match_polyder(amplitude: float, move_time: float, tau: float) -> None:
    ref = _ref(amplitude, move_time, moves=1)
    t = START + tau * move_time
    got = ref.evaluate(t)
    t_tau = (t - START) / move_time  # the tau the code sees, after the same rounding
    for k in range(5):
        coeffs = np.polyder(P9, k)
        want = amplitude * np.polyval(coeffs, t_tau) / move_time**k
        # Horner on the expanded coefficients rounds to about 2 * 9 eps * sum |c_i| tau^i (it cancels
        # badly near tau = 1; the closed form does not). Factor 2 margin.
        scale = np.polyval(np.abs(coeffs), abs(t_tau)) * abs(amplitude) / move_time**k
        assert abs(got[k] - want) <= 36 * EPS * scale, (k, got[k], want)


@settings(max_examples=30, deadline=None)
@given(amplitude=amplitudes, move_time=st.floats(0.2, 5.0), tau=st.floats(0.05, 0.95))
def test_derivatives_match_finite_differences(amplitude: float, move_time: float, tau: float) -> None:
    ref = _ref(amplitude, move_time, moves=1)
    t = START + tau * move_time
    h = 1e-4 * move_time
    for k in range(4):
        central = (ref.evaluate(t + h)[k] - ref.evaluate(t - h)[k]) / (2 * h)
        exact = ref.evaluate(t)[k + 1]
        # Central difference: error h^2/6 |f'''|, f''' = P^(k+3) / T^(k+3), plus rounding of the two
        # values ~ eps |f| / h. Factor 2 margin on both.
        f3_peak = PEAK[k + 3] * abs(amplitude) / move_time ** (k + 3)
        f_peak = PEAK[k] * abs(amplitude) / move_time**k
        bound = 2 * (h * h / 6 * f3_peak + 4 * EPS * f_peak / h)
        assert abs(central - exact) <= bound, (k, central, exact, bound)


@settings(max_examples=60, deadline=None)
@given(amplitudes, move_times, st.integers(1, 4), st.floats(-1.0, 25.0), st.sampled_from([0.001, 0.008, 0.37]))
def test_sample_is_evaluate_bit_for_bit(amplitude: float, move_time: float, moves: int, start: float,
                                        step: float) -> None:  # fmt: skip
    """sample (the re-plan's check grid, vectorised) gives evaluate's floats exactly: no tolerance, the joins of
    one run and of a batch are compared bit for bit (tests/core/test_replan.py), and signed zeros count too."""
    ref = _ref(amplitude, move_time, moves)
    times = start + step * np.arange(63)
    expected = np.array([ref.evaluate(float(t)) for t in times]).T
    assert ref.sample(times).tobytes() == expected.tobytes()
