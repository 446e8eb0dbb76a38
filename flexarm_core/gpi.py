"""Two-stage GPI controller: pole-placement design and its discrete implementation.

Outer loop (28), poles at -a by (31)-(32)::

    theta_m - theta_m* = (g1 s + g0)/(s + g2) (theta_t* - theta_t)
    g2 = 3a,  g1 = 3a^2/omega0^2 - 1,  g0 = a^3/omega0^2 - 3a

Inner loop (35), poles at -p by (37)-(38)::

    u_c - u_c* = (a2 s^2 + a1 s + a0)/(s (s + a3)) (theta_m_r - theta_m)
    a3 = 4p - B,  a2 = (6p^2 - a3 B)/A,  a1 = 4p^3/A,  a0 = p^4/A

Feedforward (23), (36): ``theta_m* = theta_t*''/omega0^2 + theta_t*`` and
``u_c* = theta_m*''/A + (B/A) theta_m*'``.

Both controllers are discretised by zero-order hold of their input (the
error is sampled and held), which is what scipy's ``cont2discrete(..., 'zoh')``
computes for the same transfer functions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class OuterGains:
    """Outer-loop coefficients (32): g2 [1/s], g1 [-], g0 [1/s]."""

    g2: float
    g1: float
    g0: float

    def transfer_function(self) -> tuple[list[float], list[float]]:
        """(num, den) of (28), highest power first, as printed in eqs (41), (43)."""
        return [self.g1, self.g0], [1.0, self.g2]


def outer_gains(omega0: float, pole: float) -> OuterGains:
    """Outer-loop gains for all three closed-loop poles at ``-pole`` [rad/s], eqs (31)-(32)."""
    w2 = omega0 * omega0
    return OuterGains(g2=3.0 * pole, g1=3.0 * pole**2 / w2 - 1.0, g0=pole**3 / w2 - 3.0 * pole)


@dataclass(frozen=True)
class InnerGains:
    """Inner-loop coefficients (38): a3 [1/s], a2 [V/rad], a1 [V/(rad s)], a0 [V/(rad s^2)]."""

    a3: float
    a2: float
    a1: float
    a0: float

    def transfer_function(self) -> tuple[list[float], list[float]]:
        """(num, den) of (35), highest power first, as printed in eq (39)."""
        return [self.a2, self.a1, self.a0], [1.0, self.a3, 0.0]


def inner_gains(pole: float, A: float, B: float) -> InnerGains:
    """Inner-loop gains for all four closed-loop poles at ``-pole`` [rad/s], eqs (37)-(38)."""
    a3 = 4.0 * pole - B
    return InnerGains(a3=a3, a2=(6.0 * pole**2 - a3 * B) / A, a1=4.0 * pole**3 / A, a0=pole**4 / A)


def transfer_functions(outer: OuterGains, inner: InnerGains) -> dict[str, dict[str, list[float]]]:
    """The JSON form ``{"outer": {"num", "den"}, "inner": {...}}`` used in run summaries."""
    on, od = outer.transfer_function()
    inn, ind = inner.transfer_function()
    return {"outer": {"num": on, "den": od}, "inner": {"num": inn, "den": ind}}


class OuterGPI:
    """Discrete outer loop: ``y = g1 e + (g0 - g1 g2) x``, ``x' = -g2 x + e``.

    Written this way the state ``x`` is the error filtered by ``1/(s + g2)``
    and does not depend on omega0 (g2 = 3a), so swapping the gains when a new
    omega0 arrives is bumpless but for the gain itself (METHOD-NOTES).
    Input ``e = theta_t* - theta_t`` [rad]; output ``theta_m - theta_m*`` [rad].
    """

    def __init__(self, gains: OuterGains, *, sample_time: float) -> None:
        self.sample_time = sample_time
        self.x = 0.0
        self.set_gains(gains)

    def set_gains(self, gains: OuterGains) -> None:
        """Retune; if g2 changes (a new pole), ``x`` is rescaled so the output does not jump."""
        old = getattr(self, "gains", None)
        if old is not None and old.g2 != gains.g2:
            self.x *= (old.g0 - old.g1 * old.g2) / (gains.g0 - gains.g1 * gains.g2)
        self.gains = gains
        self._g1 = gains.g1
        self._c = gains.g0 - gains.g1 * gains.g2
        self._ad = math.exp(-gains.g2 * self.sample_time)
        self._bd = (1.0 - self._ad) / gains.g2

    def step(self, e: float) -> float:
        """Output for the error ``e`` of this sample, then advance the state with ``e`` held."""
        x = self.x
        self.x = self._ad * x + self._bd * e
        return self._g1 * e + self._c * x


class InnerGPI:
    """Discrete inner loop (35) in partial fractions: ``u = a2 e + r1 w1 + r2 w2``.

    ``w1' = e`` (the integral action), ``w2' = -a3 w2 + e``; ``r1 = a0/a3``,
    ``r2 = a1 - a2 a3 - a0/a3``. Input ``e = theta_m_r - theta_m`` [rad],
    output ``u_c - u_c*`` [V]. With ``anti_windup`` the integral is held while
    the amplifier saturates in the direction the error pushes.
    """

    def __init__(self, gains: InnerGains, *, sample_time: float, anti_windup: bool) -> None:
        self.sample_time = sample_time
        self.anti_windup = anti_windup
        self.w1 = 0.0
        self.w2 = 0.0
        self.set_gains(gains)

    def set_gains(self, gains: InnerGains) -> None:
        self.gains = gains
        self._r1 = gains.a0 / gains.a3
        self._r2 = gains.a1 - gains.a2 * gains.a3 - self._r1
        self._ad = math.exp(-gains.a3 * self.sample_time)
        self._bd = (1.0 - self._ad) / gains.a3

    def output(self, e: float) -> float:
        return self.gains.a2 * e + self._r1 * self.w1 + self._r2 * self.w2

    def update(self, e: float, *, saturation: float = 0.0) -> None:
        """Advance one sample; ``saturation`` is +1/-1 when the amplifier clipped high/low."""
        if not (self.anti_windup and saturation * e > 0.0):
            self.w1 += self.sample_time * e
        self.w2 = self._ad * self.w2 + self._bd * e
