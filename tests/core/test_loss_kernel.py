"""The compiled loss-of-control step (flexarm_core.supervise.loss_kernel): the bits of the Python step it replaced.

The detector's behaviour is checked against closed forms and in the closed loop (test_divergence.py);
here: the compiled step gives, sample for sample, the verdicts, window sums and tenure of the step in
Python floats and arrays it replaced (bench/python_divergence.py), for one run and for a batch whose
members skip samples (bad reads, a stopped member), and its exact re-sum is ``math.fsum``'s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench import python_divergence as old
from flexarm_core.config.params import DivergenceParams
from flexarm_core.supervise import loss_kernel as k
from flexarm_core.supervise.divergence import DivergencePlan

TS = 2e-3  # s, the default sample time


def _signals(seed: int, steps: int, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Tip errors [rad] whose envelope sweeps through the bound and back (losses, recoveries), with bad reads,
    and saturation flags."""
    rng = np.random.default_rng(seed)
    envelope = 0.45 * np.sin(np.linspace(0.0, 3.0 * np.pi, steps))[:, None] ** 2 * rng.uniform(0.5, 1.5, size)
    e = envelope * rng.normal(0.0, 1.0, (steps, size))
    e[rng.random((steps, size)) < 0.03] = np.nan  # bad reads
    sat = rng.random((steps, size)) < np.where(np.arange(steps)[:, None] % 400 < 150, 0.9, 0.1)
    return e, sat


def _params(response_window: float) -> DivergenceParams:
    return DivergenceParams(window=response_window, max_tip_error=0.3)


@pytest.mark.parametrize("window", [0.02, 0.2])  # 10 samples (a re-sum every 10) and the default 100
def test_one_run_is_the_python_step_bit_for_bit(window: float) -> None:
    params = _params(window)
    plan, ref_plan = DivergencePlan.of(params, sample_time=TS), old.DivergencePlan.of(params, sample_time=TS)
    e, sat = _signals(1, 3000, 1)
    w = np.where(np.arange(3000) < 1500, 9.0, 12.0)  # a retune: a new tenure
    state, ref = plan.states(9.0), old.LossState.new(ref_plan, 9.0)
    codes = []
    for i in range(3000):
        t = i * TS
        code = k.step_compiled(plan.values, state, t, float(e[i, 0]), bool(sat[i, 0]), float(w[i]))
        newly, regained = old.step(ref_plan, ref, t, float(e[i, 0]), bool(sat[i, 0]), float(w[i]))
        assert code == (k.LOST_NOW if newly else k.REGAINED if regained else k.NOTHING), i
        # the same IEEE operations in the same order: equal to the last bit
        assert (state[k.SUM_SQ], state[k.SUM_NEW], state[k.N_SAT]) == (ref.sum_sq, ref.sum_sq_new, ref.n_sat), i
        assert (state[k.LOST], state[k.EPISODES], state[k.GOOD]) == (ref.lost, ref.episodes, ref.good_omega0), i
        assert state[k.CALM_SINCE] == ref.calm_since, i
        if code == k.LOST_NOW:
            assert plan.verdict(state).tip_error_rms == ref.verdict(ref_plan)[1]
            assert plan.verdict(state).saturated_fraction == ref.verdict(ref_plan)[2]
        codes.append(code)
    assert codes.count(k.LOST_NOW) >= 2 and codes.count(k.REGAINED) >= 2  # both branches ran, more than once


def test_a_batch_is_the_python_batch_bit_for_bit() -> None:
    """Members skip samples (bad reads) and one stops: the Python batch's masked path, here per member; and
    each member is a single run of its own."""
    params = _params(0.02)
    plan, ref_plan = DivergencePlan.of(params, sample_time=TS), old.DivergencePlan.of(params, sample_time=TS)
    size, steps = 6, 1500
    e, sat = _signals(7, steps, size)
    stopped = np.zeros((steps, size), dtype=bool)
    stopped[900:, 4] = True  # member 4 stopped from sample 900 on
    w = np.linspace(5.0, 9.0, steps)[:, None] * np.ones(size)
    states, ref = plan.states(np.full(size, 9.0)), old.LossState.new(ref_plan, np.full(size, 9.0))
    singles = [plan.states(9.0) for _ in range(size)]  # each member as a run of its own
    codes = np.zeros(size, dtype=np.int64)
    seen = np.zeros(size, dtype=np.int64)
    for i in range(steps):
        t = i * TS
        happened = k.step_batch(plan.values, states, t, e[i], sat[i], w[i], stopped[i], codes)
        for b, one in enumerate(singles):
            if not stopped[i, b]:
                assert k.step_compiled(plan.values, one, t, float(e[i, b]), bool(sat[i, b]), float(w[i, b])) == codes[b]
        active = True if not stopped[i].any() else ~stopped[i]
        newly, regained = old.step(ref_plan, ref, t, e[i], sat[i], w[i], active)
        want = np.where(newly, k.LOST_NOW, np.where(regained, k.REGAINED, k.NOTHING))
        np.testing.assert_array_equal(codes, want, err_msg=f"sample {i}")
        assert happened == np.count_nonzero(want)
        seen += codes == k.LOST_NOW
    np.testing.assert_array_equal(states[:, k.SUM_SQ], ref.sum_sq)
    np.testing.assert_array_equal(states[:, k.SUM_NEW], ref.sum_sq_new)
    np.testing.assert_array_equal(states[:, k.N_SAT], ref.n_sat)
    np.testing.assert_array_equal(states[:, k.GOOD], ref.good_omega0)
    np.testing.assert_array_equal(states[:, k.LOST] != 0.0, ref.lost)
    assert all(one.tolist() == row.tolist() for one, row in zip(singles, states, strict=True))
    assert ref.cols is not None and (seen >= 1).all()  # the masked path ran; every member lost control


def test_the_exact_resum_is_math_fsum() -> None:
    """Squares, mixed signs over 600 decades, and cancelling pairs with half-ulp tails (fsum's rounding)."""
    rng = np.random.default_rng(0)
    for trial in range(3000):
        n = int(rng.integers(0, 120))
        kind = trial % 3
        if kind == 0:
            v = rng.normal(0.0, 1.0, n) ** 2
        elif kind == 1:
            v = rng.normal(0.0, 1.0, n) * 10.0 ** rng.integers(-300, 300, n)
        else:
            v = np.array([1.0, 1e100, 1.0, -1e100] * (n // 4 + 1) + [2.0**-53, 2.0**-54] * 3)
            rng.shuffle(v)
        want = math.fsum(v.tolist())
        got = k.fsum(np.ascontiguousarray(v))
        assert got == want and math.copysign(1.0, got) == math.copysign(1.0, want), (trial, got, want)
    assert k.fsum(np.array([1.0, math.inf])) == math.inf
