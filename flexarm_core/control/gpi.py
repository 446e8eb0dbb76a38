"""Two-stage GPI controller: pole-placement design and its discrete implementation.

Outer loop (28), poles at -a by (31)-(32)::

    theta_m - theta_m* = (g1 s + g0)/(s + g2) (theta_t* - theta_t)
    g2 = 3a,  g1 = 3a^2/omega0^2 - 1,  g0 = a^3/omega0^2 - 3a

Inner loop (35), poles at -p by (37)-(38)::

    u_c - u_c* = (a2 s^2 + a1 s + a0)/(s (s + a3)) (theta_m_r - theta_m)
    a3 = 4p - B,  a2 = (6p^2 - a3 B)/A,  a1 = 4p^3/A,  a0 = p^4/A

Feedforward (23), (36): ``theta_m* = theta_t*''/omega0^2 + theta_t*`` and
``u_c* = theta_m*''/A + (B/A) theta_m*'``.

The continuous design above is the paper's; its discrete realisation
(:class:`OuterDiscrete`, :class:`InnerDiscrete`) is either the ZOH emulation
of these transfer functions (the error sampled and held: what scipy's
``cont2discrete(..., 'zoh')`` computes) or a direct discrete pole placement
of the same structure (:mod:`flexarm_core.control.discrete`).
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


@dataclass(frozen=True)
class OuterDiscrete:
    """Discrete outer loop: ``y = d e + c x``, ``x+ = ad x + bd e`` (d [-], c [1/s], ad [-], bd [s])."""

    d: float
    c: float
    ad: float
    bd: float

    @staticmethod
    def emulate(gains: OuterGains, h: float) -> OuterDiscrete:
        """ZOH of (28) over ``h`` [s]: x is the error filtered by ``1/(s + g2)``, which does not depend on omega0."""
        ad = math.exp(-gains.g2 * h)
        return OuterDiscrete(d=gains.g1, c=gains.g0 - gains.g1 * gains.g2, ad=ad, bd=(1.0 - ad) / gains.g2)


@dataclass(frozen=True)
class InnerDiscrete:
    """Discrete inner loop: ``u = d e + r1 w1 + r2 w2``, ``w1+ = w1 + h e``, ``w2+ = ad w2 + bd e``.

    Units: d, r2 [V/rad], r1 [V/(rad s)], h, bd [s], ad [-].
    """

    d: float
    r1: float
    r2: float
    ad: float
    bd: float
    h: float

    @staticmethod
    def emulate(gains: InnerGains, h: float) -> InnerDiscrete:
        """ZOH of (35) in partial fractions: ``a2 + r1/s + r2/(s + a3)``, r1 = a0/a3, r2 = a1 - a2 a3 - r1.

        Needs ``a3 > 0`` (:mod:`flexarm_core.run.feasibility` refuses the rest:
        ``exp(-a3 h)`` overflows and the controller's own pole is unstable).
        """
        r1 = gains.a0 / gains.a3
        ad = math.exp(-gains.a3 * h)
        return InnerDiscrete(
            d=gains.a2, r1=r1, r2=gains.a1 - gains.a2 * gains.a3 - r1, ad=ad, bd=(1.0 - ad) / gains.a3, h=h
        )


class OuterGPI:
    """The discrete outer loop (28) with its state ``x``.

    Input ``e = theta_t* - theta_t`` [rad]; output ``theta_m - theta_m*`` [rad].
    ``gains`` is the continuous design (the paper's printed form), ``coefs``
    what runs. Retuning keeps ``x``; making the output continuous across a
    retune is the caller's (:mod:`flexarm_core.control.retune`).
    """

    def __init__(self, gains: OuterGains, coefs: OuterDiscrete) -> None:
        self.x = 0.0
        self.set_gains(gains, coefs)

    def set_gains(self, gains: OuterGains, coefs: OuterDiscrete) -> None:
        self.gains, self.coefs = gains, coefs
        self._g1, self._c, self._ad, self._bd = coefs.d, coefs.c, coefs.ad, coefs.bd

    def output(self, e: float) -> float:
        """Output for the error ``e`` of this sample, without advancing the state."""
        return self._g1 * e + self._c * self.x

    def step(self, e: float) -> float:
        """Output for the error ``e`` of this sample, then advance the state with ``e`` held."""
        x = self.x
        self.x = self._ad * x + self._bd * e
        return self._g1 * e + self._c * x


class InnerGPI:
    """The discrete inner loop (35): ``u = d e + r1 w1 + r2 w2`` (:class:`InnerDiscrete`).

    ``w1`` is the integral action, ``w2`` the error filtered by the second
    pole. Input ``e = theta_m_r - theta_m`` [rad], output ``u_c - u_c*`` [V].
    With ``anti_windup`` the integral is held while the amplifier saturates
    in the direction the error pushes.
    """

    def __init__(self, gains: InnerGains, coefs: InnerDiscrete, *, anti_windup: bool) -> None:
        self.anti_windup = anti_windup
        self.w1 = 0.0
        self.w2 = 0.0
        self.set_gains(gains, coefs)

    def set_gains(self, gains: InnerGains, coefs: InnerDiscrete) -> None:
        self.gains, self.coefs = gains, coefs
        self._d, self._r1, self._r2 = coefs.d, coefs.r1, coefs.r2
        self._ad, self._bd, self.sample_time = coefs.ad, coefs.bd, coefs.h

    def output(self, e: float) -> float:
        return self._d * e + self._r1 * self.w1 + self._r2 * self.w2

    def update(self, e: float, saturation: float = 0.0) -> None:
        """Advance one sample; ``saturation`` is +1/-1 when the amplifier clipped high/low (positional: every
        period calls it)."""
        if not (self.anti_windup and saturation * e > 0.0):
            self.w1 += self.sample_time * e
        self.w2 = self._ad * self.w2 + self._bd * e
