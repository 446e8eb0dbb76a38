"""The compiled join (flexarm_core.control.join_kernel): the Python and numpy it replaced, bitwise.

The reference is the join and its search as they were before they were compiled, kept in bench/python_join.py.
Compiled without fastmath, with numpy's BLAS dgemv for the 10x10 solve and CPython's powers of the length, the
kernel runs the same IEEE operations in the same order: a join's coefficients must be equal to the last bit
(``==``), and so must the peak voltage of every candidate, which the search compares with the limit: the kernel
must accept a candidate at a limit equal to the reference's peak and refuse it one ulp below.
"""

from __future__ import annotations

import math

import numpy as np

from bench.python_join import PythonJoin, horner, peak_voltage
from bench.python_join import shortest as python_shortest
from flexarm_core import Config
from flexarm_core.batch.replan import JoinBank
from flexarm_core.control import join_kernel as jk
from flexarm_core.control.replan import _LENGTHS, _LENGTHS_K, JOIN_TIMES, Join, check_grid
from flexarm_core.control.trajectory import RestToRest

CFG = Config()
H = CFG.run.sample_time
A, B = CFG.plant.A, CFG.plant.B


def _offsets(rng: np.random.Generator) -> tuple[float, ...]:
    """delta's derivatives 0..4 at a re-plan: rad, rad/s, ..., rad/s^4, each over a few decades around what a
    guess off by a factor 2 leaves (mrad, cm/s, ...)."""
    scale = (1e-3, 1e-2, 1.0, 30.0, 1e3)
    return tuple(float(s * rng.standard_normal() * 10.0 ** rng.uniform(-2.0, 1.5)) for s in scale)


def _case(rng: np.random.Generator) -> tuple[tuple[float, ...], np.ndarray, np.ndarray, float, float]:
    """offsets, the nominal on the check grid, the grid, t [s] and 1/omega0^2 [s^2] of a random re-plan."""
    reference = RestToRest(CFG.trajectory)
    t = float(rng.integers(0, round(2.0 / H))) * H  # a sample of the default run's first moves and rests
    grid = check_grid(t, H)
    w = float(rng.uniform(5.0, 40.0))
    return _offsets(rng), np.ascontiguousarray(reference.sample(grid)), grid, t, 1.0 / (w * w)


def test_join_coefficients_are_the_python_joins_bits() -> None:
    rng = np.random.default_rng(3)
    for _ in range(300):
        offsets, t0 = _offsets(rng), float(rng.uniform(0.0, 5.0))
        for length in (*JOIN_TIMES, float(rng.uniform(0.01, 1.0))):
            assert Join(t0, length, offsets).coefs == PythonJoin(t0, length, offsets).coefs, (offsets, length)


def test_peak_voltage_of_every_candidate_is_the_python_searchs_bits() -> None:
    rng = np.random.default_rng(4)
    coefs = np.zeros((5, 10))
    for _ in range(200):
        offsets, nominal_on, grid, t, iw2 = _case(rng)
        o = np.array(offsets)
        for i, length in enumerate(JOIN_TIMES):
            peak = peak_voltage(offsets, nominal_on, grid, t, length, iw2=iw2, A=A, B=B)
            for limit, fits in ((peak, True), (math.nextafter(peak, 0.0), False)):
                got = jk._fits(o, nominal_on, grid, t, length, _LENGTHS_K[i], iw2, A, B, limit, jk.HINV, jk.FALLING,
                               coefs)  # fmt: skip
                assert got is fits, (offsets, t, length, peak, limit)


def test_shortest_is_the_python_search() -> None:
    rng = np.random.default_rng(5)
    found = set()
    for _ in range(400):
        offsets, nominal_on, grid, t, iw2 = _case(rng)
        limit = float(rng.uniform(0.5, 12.0))  # V: a quarter to beyond the drive's 10 V
        want = python_shortest(offsets, nominal_on, grid, t, iw2=iw2, A=A, B=B, limit=limit)
        got = jk.shortest(np.array(offsets), nominal_on, grid, t, iw2, A, B, limit, _LENGTHS, _LENGTHS_K, jk.HINV,
                          jk.FALLING)  # fmt: skip
        assert got == want, (offsets, t, limit)
        found.add(want)
    assert -1 in found and 0 in found and len(found) >= 8, "the cases span no join, the shortest, and most lengths"


def test_a_diverged_arm_has_no_join() -> None:
    # NaN in the arm's state (a diverged member): numpy's max is NaN, which fits no limit; the kernel likewise
    rng = np.random.default_rng(6)
    offsets, nominal_on, grid, t, iw2 = _case(rng)
    bad = (math.nan, *offsets[1:])
    assert python_shortest(bad, nominal_on, grid, t, iw2=iw2, A=A, B=B, limit=1e9) == -1
    assert jk.shortest(np.array(bad), nominal_on, grid, t, iw2, A, B, 1e9, _LENGTHS, _LENGTHS_K, jk.HINV,
                       jk.FALLING) == -1  # fmt: skip


def test_join_values_are_the_python_horners_bits_for_a_run_and_a_batch() -> None:
    """Join.evaluate (compiled) and JoinBank.offsets (compiled over members) against Horner in Python on the
    reference join's coefficients, at s from 0 to past the end: the same bits (``==``)."""
    rng = np.random.default_rng(11)
    joins = [Join(0.1 * b, JOIN_TIMES[b % len(JOIN_TIMES)], _offsets(rng)) for b in range(6)]
    bank = JoinBank(len(joins))
    for b, join in enumerate(joins):
        bank.put(b, join)
    for t in np.linspace(0.0, 1.2, 241):
        lanes = bank.offsets(float(t))
        for b, join in enumerate(joins):
            ref = PythonJoin(join.t0, join.length, join.offsets)
            s = (float(t) - join.t0) / join.length
            want = tuple(horner(c, s) for c in ref.coefs) if s < 1.0 else (0.0,) * 5
            assert join.evaluate(float(t)) == want, (t, b)
            assert tuple(float(x[b]) for x in lanes) == want, (t, b)
