"""The compiled link filter, running fit and noise model (flexarm_core.identify.fit_kernel): the Python they
replaced, bitwise.

The reference is the float | ndarray Python of these blocks before they were compiled, kept in
bench/python_fit.py. Compiled without fastmath, the kernels run the same IEEE operations in the same
order, so every signal, sum and statistic must be equal to the last bit (``==``, no tolerance), for one
run (floats) and for a batch (each member its run), through the blocks alone and through the
estimator's one call per sample (fit_kernel.observe).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.python_fit import PythonFitNoise, PythonLinkFilter, PythonRunningFit, fit_variance
from flexarm_core.identify import fit_kernel as fk
from flexarm_core.identify.precision import FitNoise
from flexarm_core.identify.precision import fit_variance as compiled_fit_variance
from flexarm_core.identify.residual import LinkFilter
from flexarm_core.identify.running_fit import RunningFit
from flexarm_core.lanes import larger

TS = 2e-3  # s, the default sample time
N_OVER_C = 50.0 / 1.6  # the default arm's n / c [rad/(N m)]
WINDOW = 0.05  # s, estimator.residual_window's default
OMEGA0 = 9.0  # rad/s, judged against


def _signals(seed: int, n: int, size: int) -> tuple[np.ndarray, np.ndarray]:
    """(theta_m [rad], gamma [N m]) of ``size`` members, (n, size): swings with noise, and rests at exactly
    constant values (where the filters' rates decay towards zero)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None] * TS
    w = rng.uniform(5.0, 30.0, size)
    theta = 0.3 * np.sin(w * t) + rng.normal(0.0, 1e-4, (n, size))
    gamma = 2e-3 * np.sin(w * t + 0.3) + rng.normal(0.0, 1e-5, (n, size))
    rest = (t[:, 0] > 0.4) & (t[:, 0] < 0.7)
    theta[rest], gamma[rest] = 0.25, 1e-3
    return theta, gamma


def _same(a: object, b: object) -> bool:
    """Equal (a float against each member's where one is a batch's), NaN where the other is NaN."""
    x, y = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    return bool(np.array_equal(x, y, equal_nan=True))


@pytest.mark.parametrize("size", [None, 5], ids=["one-run", "batch"])
def test_the_blocks_alone_give_the_python_bits(size: int | None) -> None:
    theta, gamma = _signals(3, 1200, size or 1)
    link = LinkFilter(n_over_c=N_OVER_C, sample_time=TS, size=size)
    ref_link = PythonLinkFilter(n_over_c=N_OVER_C, sample_time=TS)
    fit = RunningFit(window=WINDOW, sample_time=TS, n_over_c=N_OVER_C)
    ref_fit = PythonRunningFit(window=WINDOW, sample_time=TS, n_over_c=N_OVER_C)
    window, ref_window = FitNoise(sample_time=TS), PythonFitNoise(sample_time=TS)
    if size is not None:
        fit.members(size)
        ref_fit.members(size)
        window.members(size)
    sqrt, maximum = (math.sqrt, larger) if size is None else (np.sqrt, np.maximum)
    for k in range(theta.shape[0]):
        th, g = (float(theta[k, 0]), float(gamma[k, 0])) if size is None else (theta[k], gamma[k])
        link.step(th, g)
        ref_link.step(th, g)
        assert _same(link.accel, ref_link.accel) and _same(link.phi, ref_link.phi), k
        fit.accumulate(link.accel, link.phi, g)
        ref_fit.accumulate(ref_link.accel, ref_link.phi, g)
        for name in ("samples", "s_aa", "s_ap", "s_pp"):
            assert _same(getattr(fit, name), getattr(ref_fit, name)), (k, name)
        if k > 5:  # the sums hold motion: the statistics are defined
            with np.errstate(divide="ignore", invalid="ignore"):
                ref = ref_fit.statistics(OMEGA0, sqrt, maximum)
            assert all(_same(x, y) for x, y in zip(fit.statistics(OMEGA0), ref, strict=True)), k
        if k % 300 == 0:  # a new window
            window.reset()
            ref_window.reset()
        if k % 300 < 250:
            window.take(link.phi, g)
            ref_window.take(ref_link.phi, g)
        else:
            window.skip(g)
            ref_window.skip(g)
        for name in ("s_dd", "s_d0", "s_00", "s_g2"):
            assert _same(getattr(window, name), getattr(ref_window, name)), (k, name)
        assert _same(window.energy(OMEGA0**2), ref_window.energy(OMEGA0**2)), k
        assert _same(compiled_fit_variance(window, 50, 81.0, 0.2, N_OVER_C), fit_variance(ref_window, 50, 81.0, 0.2,
                                                                                          N_OVER_C))  # fmt: skip


def test_the_estimators_one_call_gives_the_python_bits_one_run_and_batch() -> None:
    """fit_kernel.observe (one run) and observe_batch (members) on the estimator's buffer, modes as the estimator
    sets them (identifying or not, the acceptance on), against the Python blocks member by member."""
    size = 4
    theta, gamma = _signals(5, 1500, size)
    state = np.zeros((size, fk.ESTIMATOR_FIELDS))
    link = LinkFilter(n_over_c=N_OVER_C, sample_time=TS, state=(state, 0, True))
    window = FitNoise(sample_time=TS, state=(state, fk.WINDOW, True))
    recent = RunningFit(window=WINDOW, sample_time=TS, n_over_c=N_OVER_C, noise_like=window,
                        state=(state, fk.RECENT, True))  # fmt: skip
    one = np.zeros((1, fk.ESTIMATOR_FIELDS))
    one_recent = RunningFit(window=WINDOW, sample_time=TS, n_over_c=N_OVER_C, state=(one, fk.RECENT, False))
    LinkFilter(n_over_c=N_OVER_C, sample_time=TS, state=(one, 0, False))
    one_window = FitNoise(sample_time=TS, state=(one, fk.WINDOW, False))
    refs = [(PythonLinkFilter(n_over_c=N_OVER_C, sample_time=TS),
             PythonRunningFit(window=WINDOW, sample_time=TS, n_over_c=N_OVER_C), PythonFitNoise(sample_time=TS))
            for _ in range(size)]  # fmt: skip
    for k in range(theta.shape[0]):
        identifying = (k // 200) % 2 == 1
        mode = fk.TAKE_RECENT | (fk.TAKE_WINDOW if identifying else fk.SKIP_WINDOW)
        fk.observe_batch(state, recent._c, theta[k].copy(), gamma[k].copy(), mode)
        fk.observe_compiled(one, one_recent._c, float(theta[k, 0]), float(gamma[k, 0]), mode)
        for b, (ref_link, ref_fit, ref_window) in enumerate(refs):
            th, g = float(theta[k, b]), float(gamma[k, b])
            ref_link.step(th, g)
            ref_fit.accumulate(ref_link.accel, ref_link.phi, g)
            if identifying:
                ref_window.take(ref_link.phi, g)
            else:
                ref_window.skip(g)
            assert (link.accel[b], link.phi[b]) == (ref_link.accel, ref_link.phi), (k, b)
            assert (recent.s_aa[b], recent.s_ap[b], recent.s_pp[b], recent.samples[b]) == (
                ref_fit.s_aa, ref_fit.s_ap, ref_fit.s_pp, ref_fit.samples), (k, b)  # fmt: skip
            assert (window.s_dd[b], window.s_d0[b], window.s_00[b], window.s_g2[b]) == (
                ref_window.s_dd, ref_window.s_d0, ref_window.s_00, ref_window.s_g2), (k, b)  # fmt: skip
            assert recent.member(b).statistics(OMEGA0) == ref_fit.statistics(OMEGA0, math.sqrt, larger), (k, b)
        assert (one_recent.s_ap, one_window.s_g2) == (recent.s_ap[0], window.s_g2[0]), k
        if k % 200 == 199:  # a restart of every member's window (the estimator's restart)
            window.reset_members(np.ones(size, dtype=bool))
            one_window.reset()
            for _, _, ref_window in refs:
                ref_window.reset()


def test_the_blocks_read_the_fields_the_kernel_writes() -> None:
    """The blocks' properties name fit_kernel's field numbers (written as numbers there: read every sample)."""
    state = np.arange(fk.ESTIMATOR_FIELDS, dtype=float)[None, :]
    link = LinkFilter(n_over_c=N_OVER_C, sample_time=TS, state=(state.copy(), 0, False))
    link._s[:] = state  # (its constructor set the first-sample flag)
    assert (link.accel, link.phi) == (fk.ACCEL, fk.PHI)
    s = state.copy()
    fit = RunningFit(window=WINDOW, sample_time=TS, n_over_c=N_OVER_C, state=(s, fk.RECENT, False))
    s[:] = state
    assert (fit.samples, fit.s_aa, fit.s_ap, fit.s_pp) == tuple(fk.RECENT + f for f in (fk.SAMPLES, fk.S_AA,
                                                                                      fk.S_AP, fk.S_PP))  # fmt: skip
    noise = fk.RECENT + fk.NOISE
    assert (fit.noise.s_dd, fit.noise.s_d0, fit.noise.s_00, fit.noise.s_g2) == tuple(
        noise + f for f in (fk.S_DD, fk.S_D0, fk.S_00, fk.S_G2)
    )


def test_a_division_by_zero_gives_numpys_values() -> None:
    """A batch member without motion (S_pp 0) divides by zero: inf or NaN as numpy's, not an exception."""
    values = [0.0, -0.0, 1.5, -1.5, math.inf, -math.inf, math.nan]
    for a in values:
        for b in values:
            with np.errstate(divide="ignore", invalid="ignore"):
                expected = float(np.divide(a, b))
            got = fk._div(a, b)
            assert got == expected or (math.isnan(got) and math.isnan(expected)), (a, b)
            assert math.copysign(1.0, got) == math.copysign(1.0, expected) or math.isnan(got), (a, b)
    fit, ref = (cls(window=WINDOW, sample_time=TS, n_over_c=N_OVER_C) for cls in (RunningFit, PythonRunningFit))
    for f in (fit, ref):
        f.members(3)
        f.accumulate(np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.0, 0.1]), np.zeros(3))  # S_pp 0 but the last's
    with np.errstate(divide="ignore", invalid="ignore"):
        expected = ref.statistics(np.array([OMEGA0, 0.0, 0.0]), np.sqrt, np.maximum)
    got = fit.statistics(np.array([OMEGA0, 0.0, 0.0]))  # omega0 0: w_fit^2 / 0
    assert all(_same(x, y) for x, y in zip(got, expected, strict=True)) and np.isinf(got[0][2])
