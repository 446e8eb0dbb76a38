"""The invariant low-pass filter F(s) = wn^2/(s^2 + 2 zeta wn s + wn^2) of eqs (13)-(15), sampled.

Discretised exactly for an input held over each sample (zero-order hold), so
two signals in a fixed ratio stay in that ratio after filtering: the property
the estimator's quotient relies on.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm


def zoh_coefficients(wn: float, zeta: float, h: float) -> tuple[float, float, float, float, float, float]:
    """(p00, p01, p10, p11, g0, g1) of ``[y, y'] <- P [y, y'] + g u`` over ``h`` seconds.

    One ``expm`` of a 3 x 3 (about 0.1 ms): a run computes it for its few filters when it builds them.
    """
    M = np.array([[0.0, 1.0, 0.0], [-(wn**2), -2.0 * zeta * wn, wn**2], [0.0, 0.0, 0.0]])
    E = expm(M * h)
    return float(E[0, 0]), float(E[0, 1]), float(E[1, 0]), float(E[1, 1]), float(E[0, 2]), float(E[1, 2])


class LowPass2:
    """State ``y`` (the filtered signal) and ``dy`` (its rate) of F(s) for one signal."""

    __slots__ = ("_c", "dy", "y")

    def __init__(self, coefficients: tuple[float, float, float, float, float, float], *, y: float = 0.0) -> None:
        self._c = coefficients
        self.y = y
        self.dy = 0.0

    def advance(self, u: float) -> None:
        """Hold ``u`` for one sample."""
        p00, p01, p10, p11, g0, g1 = self._c
        y, dy = self.y, self.dy
        self.y = p00 * y + p01 * dy + g0 * u
        self.dy = p10 * y + p11 * dy + g1 * u
