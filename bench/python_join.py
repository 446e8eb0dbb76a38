"""The re-plan's join and its search in plain Python and numpy, as they were before they were compiled
(flexarm_core/control/join_kernel.py): the independent reference of the compiled search's bits
(tests/core/test_join_kernel.py). Not the product's: it runs the compiled one.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flexarm_core.control.replan import JOIN_TIMES


def horner(coefs: Any, s: Any) -> Any:
    """The polynomial with ``coefs`` (ascending powers; floats, or (B,) arrays one per member) at ``s``: the
    product's before join_kernel.evaluate compiled it."""
    acc = 0.0 * s
    for c in reversed(coefs):
        acc = acc * s + c
    return acc


def _hermite_inverse() -> np.ndarray:
    """(10, 10): coefficients (ascending powers of s) of the polynomial on [0, 1] from its derivatives 0..4 at
    s = 0 then at s = 1."""
    m = np.zeros((10, 10))
    for k in range(5):
        for j in range(k, 10):
            m[5 + k, j] = math.factorial(j) / math.factorial(j - k)
        m[k, k] = math.factorial(k)
    return np.linalg.inv(m)


_HINV = _hermite_inverse()
#: (5, 10): FALLING[k, j] = (j + k)! / j!, the factor of s^j in the k-th derivative of s^(j + k)
FALLING = np.array([[math.factorial(j + k) / math.factorial(j) for j in range(10)] for k in range(5)])


class PythonJoin:
    """The offset ``delta`` [rad] and its derivatives 1..4 from ``t0`` [s] over ``length`` [s] (replan.Join)."""

    def __init__(self, t0: float, length: float, offsets: tuple[float, ...]) -> None:
        self.t0, self.length, self.offsets = t0, length, offsets
        scaled = np.array([offsets[k] * length**k for k in range(5)] + [0.0] * 5)
        coefs = _HINV @ scaled  # ascending powers of s = (t - t0) / length
        self.coefs = [
            [float(c) for c in coefs[k:] * FALLING[k, : 10 - k] / length**k] for k in range(5)
        ]  # fmt: skip

    def on(self, times: np.ndarray) -> np.ndarray:
        """(5, n): delta and its derivatives 1..4 at ``times`` (n,) [s] within the join."""
        s = (times - self.t0) / self.length
        return np.array([horner(self.coefs[k], s) for k in range(5)])


def feedforward_voltage(r: Any, *, iw2: float, A: float, B: float) -> Any:
    """u_c* [V] of (36) with (23) for the tip reference ``r`` ((5, n)) and 1/omega0^2 ``iw2`` [s^2]."""
    return (iw2 * r[4] + r[2]) / A + B / A * (iw2 * r[3] + r[1])


def peak_voltage(offsets: tuple[float, ...], nominal_on: np.ndarray, grid: np.ndarray, t: float, length: float, *,
                 iw2: float, A: float, B: float) -> float:  # fmt: skip
    """The largest |u_c*| [V] along the nominal plus the join of ``length`` [s] on the grid's samples within it."""
    join = PythonJoin(t, length, offsets)
    inside = grid <= t + length + 1e-12
    r = nominal_on[:, inside] + join.on(grid[inside])
    return float(np.max(np.abs(feedforward_voltage(r, iw2=iw2, A=A, B=B))))


def shortest(offsets: tuple[float, ...], nominal_on: np.ndarray, grid: np.ndarray, t: float, *, iw2: float,
             A: float, B: float, limit: float) -> int:  # fmt: skip
    """The index into JOIN_TIMES of the shortest join that fits (bisection, as plan_join searched), -1: none."""

    def fits(i: int) -> bool:
        return peak_voltage(offsets, nominal_on, grid, t, JOIN_TIMES[i], iw2=iw2, A=A, B=B) <= limit

    lo, hi = 0, len(JOIN_TIMES) - 1
    if not fits(hi):
        return -1
    while lo < hi:
        mid = (lo + hi) // 2
        if fits(mid):
            hi = mid
        else:
            lo = mid + 1
    return hi
