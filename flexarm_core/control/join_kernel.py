"""The re-plan's join, compiled with numba: its coefficients and the search for the shortest that fits.

One definition for :class:`flexarm_core.control.replan.Join` (its coefficients, :func:`coefficients`) and
:func:`flexarm_core.control.replan.plan_join` (the bisection over the join times, :func:`shortest`), the single
run's and the batch engine's alike. Compiled without fastmath, every operation is an IEEE double operation
in the order the Python it replaced wrote it (``bench/python_join.py``, ``tests/core/test_join_kernel.py``):
``np.dot`` calls the same BLAS ``dgemv`` as numpy's ``@``, the powers of a length come from CPython
(:func:`flexarm_core.control.replan.powers`), so a join's coefficients and the voltage checked along it are
the same to the bit.

The Python search spent ~1 ms a join (a 10x10 solve, Horner over the check grid and the voltage for each
of ~4.6 candidates, each a dozen numpy calls); compiled it is the call's cost (bench/RESULTS.md).

Compiled at import with explicit signatures, as the other kernels a single run calls, and imported when a
run's :class:`flexarm_core.control.replan.ReplanDriver` is built: a real-time loop's first join must not load
(or compile) it inside a period. The fork server preloads it (``server/rt/forkserver_preload.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


def _hermite_inverse() -> np.ndarray:
    """(10, 10): coefficients (ascending powers of s) of the polynomial on [0, 1] from its derivatives 0..4 at
    s = 0 then at s = 1."""
    m = np.zeros((10, 10))
    for k in range(5):
        for j in range(k, 10):
            m[5 + k, j] = math.factorial(j) / math.factorial(j - k)
        m[k, k] = math.factorial(k)
    return np.linalg.inv(m)


#: (10, 10): the Hermite inverse (:func:`_hermite_inverse`)
HINV = _hermite_inverse()
#: (5, 10): FALLING[k, j] = (j + k)! / j!, the factor of s^j in the k-th derivative of s^(j + k)
FALLING = np.array([[math.factorial(j + k) / math.factorial(j) for j in range(10)] for k in range(5)])


#: (offsets (5,), the length's powers (5,), HINV, FALLING, out (5, 10))
COEFFICIENTS_SIGNATURE = "void(float64[::1], float64[::1], float64[:, ::1], float64[:, ::1], float64[:, ::1])"
#: (offsets, nominal_on (5, n), grid (n,), t, iw2, A, B, limit, lengths (m,), lengths_k (m, 5), HINV, FALLING)
SHORTEST_SIGNATURE = ("int64(float64[::1], float64[:, ::1], float64[::1], float64, float64, float64, float64,"
                      " float64, float64[::1], float64[:, ::1], float64[:, ::1], float64[:, ::1])")


@njit(COEFFICIENTS_SIGNATURE, cache=True)
def coefficients(offsets: np.ndarray, lengths_k: np.ndarray, hinv: np.ndarray, falling: np.ndarray,
                 out: np.ndarray) -> None:  # fmt: skip
    """The join's polynomials into ``out`` (5, 10): row k the k-th derivative in t, ascending powers of
    s = (t - t0) / length (10 - k of them, the rest left as they are).

    ``offsets`` (5,): delta's derivatives 0..4 at t0; ``lengths_k`` (5,): the powers of its length
    (:func:`flexarm_core.control.replan.powers`).
    """
    scaled = np.zeros(10)
    for k in range(5):
        scaled[k] = offsets[k] * lengths_k[k]
    c = np.dot(hinv, scaled)  # ascending powers of s
    for k in range(5):
        for j in range(10 - k):
            out[k, j] = c[j + k] * falling[k, j] / lengths_k[k]


#: (table (5, 10), s) -> the 5 values, and (table (5, 10, B), s (B,), out (5, B))
EVALUATE_SIGNATURE = "UniTuple(float64, 5)(float64[:, ::1], float64)"
EVALUATE_BATCH_SIGNATURE = "void(float64[:, :, ::1], float64[::1], float64[:, ::1])"


@njit(EVALUATE_SIGNATURE, cache=True)
def evaluate(table: np.ndarray, s: float) -> tuple[float, float, float, float, float]:
    """The join's offset and its derivatives 1..4 at ``s`` = (t - t0) / length: Horner's rule on row k of ``table``
    (:func:`coefficients`), highest power first, as the Python it replaced (``bench/python_join.py``)."""
    out = [0.0 * s] * 5
    for k in range(5):
        acc = 0.0 * s
        for j in range(9 - k, -1, -1):
            acc = acc * s + table[k, j]
        out[k] = acc
    return out[0], out[1], out[2], out[3], out[4]


@njit(EVALUATE_BATCH_SIGNATURE, cache=True)
def evaluate_batch(table: np.ndarray, s: np.ndarray, out: np.ndarray) -> None:
    """:func:`evaluate` of B members: ``table`` (5, 10, B), ``s`` (B,), ``out`` (5, B)."""
    for b in range(s.shape[0]):
        for k in range(5):
            acc = 0.0 * s[b]
            for j in range(9 - k, -1, -1):
                acc = acc * s[b] + table[k, j, b]
            out[k, b] = acc


#: the compiled entry point of :func:`evaluate` (numba's dispatcher costs ~2x the call from CPython)
evaluate_compiled = evaluate.overloads[evaluate.signatures[0]].entry_point if hasattr(evaluate, "overloads") else evaluate  # type: ignore[attr-defined]  # noqa: E501


@njit(cache=True)
def _fits(offsets: np.ndarray, nominal_on: np.ndarray, grid: np.ndarray, t: float, length: float,
          lengths_k: np.ndarray, iw2: float, A: float, B: float, limit: float, hinv: np.ndarray,
          falling: np.ndarray, coefs: np.ndarray) -> bool:  # fmt: skip
    """Whether the feedforward voltage (36) along the nominal plus the join of ``length`` [s] stays within
    ``limit`` [V] on the grid's samples within the join (the NaN of a diverged arm: it does not)."""
    coefficients(offsets, lengths_k, hinv, falling, coefs)
    end = t + length + 1e-12
    peak = 0.0
    b_over_a = B / A
    r = np.empty(5)
    for i in range(grid.shape[0]):
        if not grid[i] <= end:
            continue
        s = (grid[i] - t) / length
        for k in range(5):
            acc = 0.0 * s
            for j in range(9 - k, -1, -1):
                acc = acc * s + coefs[k, j]
            r[k] = nominal_on[k, i] + acc
        v = abs((iw2 * r[4] + r[2]) / A + b_over_a * (iw2 * r[3] + r[1]))
        if v != v:
            return False
        if v > peak:
            peak = v
    return peak <= limit


@njit(SHORTEST_SIGNATURE, cache=True)
def shortest(offsets: np.ndarray, nominal_on: np.ndarray, grid: np.ndarray, t: float, iw2: float, A: float,
             B: float, limit: float, lengths: np.ndarray, lengths_k: np.ndarray, hinv: np.ndarray,
             falling: np.ndarray) -> int:  # fmt: skip
    """The index of the shortest of ``lengths`` [s] (ascending; ``lengths_k`` (m, 5) their powers,
    :func:`flexarm_core.control.replan.powers`)
    whose join fits (:func:`_fits`), by bisection (the voltage falls as the join lengthens); -1 where even the
    longest does not.

    ``offsets`` (5,): delta's derivatives 0..4 at ``t`` [s]; ``nominal_on`` (5, n): the nominal reference and
    its derivatives on ``grid`` (n,) [s]; ``iw2`` 1/omega0^2 [s^2]; ``A``, ``B`` the motor's (21).
    """
    coefs = np.zeros((5, 10))
    lo, hi = 0, lengths.shape[0] - 1
    if not _fits(offsets, nominal_on, grid, t, lengths[hi], lengths_k[hi], iw2, A, B, limit, hinv, falling, coefs):
        return -1
    while lo < hi:
        mid = (lo + hi) // 2
        if _fits(offsets, nominal_on, grid, t, lengths[mid], lengths_k[mid], iw2, A, B, limit, hinv, falling,
                 coefs):  # fmt: skip
            hi = mid
        else:
            lo = mid + 1
    return hi
