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
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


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

    def without_feedback(self) -> OuterDiscrete:
        """The loss-of-control fallback's law (23) alone: no output, the state's filter kept."""
        return OuterDiscrete(d=0.0, c=0.0, ad=self.ad, bd=self.bd)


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
    """The discrete outer loop (28) with its state ``x``, for one run (floats) or B members ((B,) arrays).

    Input ``e = theta_t* - theta_t`` [rad]; output ``theta_m - theta_m*`` [rad].
    ``gains`` is the continuous design (the paper's printed form), ``coefs``
    what runs (one run's; a batch's members' are :meth:`member`). Retuning keeps ``x``; making the output
    continuous across a retune is the caller's (:mod:`flexarm_core.control.retune`).
    """

    _g1: Any  # the coefficients that run: floats, or (B,) arrays (lanes)
    _c: Any
    _ad: Any
    _bd: Any

    def __init__(self, gains: OuterGains, coefs: OuterDiscrete) -> None:
        self.x: Any = 0.0
        self.set_gains(gains, coefs)

    @classmethod
    def lanes(cls, gains: OuterGains, coefs: Sequence[OuterDiscrete]) -> OuterGPI:
        """The outer loops of B members, member b's coefficients ``coefs[b]`` (``gains``: the design reported)."""
        o = cls(gains, coefs[0])
        o.x = np.zeros(len(coefs))
        o._g1, o._c, o._ad, o._bd = (np.array([getattr(c, f) for c in coefs]) for f in ("d", "c", "ad", "bd"))
        return o

    def set_gains(self, gains: OuterGains, coefs: OuterDiscrete) -> None:
        self.gains, self.coefs = gains, coefs
        self._g1, self._c, self._ad, self._bd = coefs.d, coefs.c, coefs.ad, coefs.bd

    def member(self, b: int) -> OuterDiscrete:
        """Member ``b``'s coefficients (of :meth:`lanes`; one run: ``coefs``)."""
        if self.x.__class__ is not np.ndarray:
            return self.coefs
        return OuterDiscrete(d=float(self._g1[b]), c=float(self._c[b]), ad=float(self._ad[b]), bd=float(self._bd[b]))

    def set_member(self, b: int, coefs: OuterDiscrete) -> None:
        """Member ``b``'s coefficients from now on (of :meth:`lanes`; one run: :meth:`set_gains`, the design kept)."""
        if self.x.__class__ is not np.ndarray:
            self.set_gains(self.gains, coefs)
            return
        self._g1[b], self._c[b], self._ad[b], self._bd[b] = coefs.d, coefs.c, coefs.ad, coefs.bd

    def output(self, e: float) -> float:
        """Output for the error ``e`` of this sample, without advancing the state."""
        return self._g1 * e + self._c * self.x


class InnerGPI:
    """The discrete inner loop (35): ``u = d e + r1 w1 + r2 w2`` (:class:`InnerDiscrete`).

    ``w1`` is the integral action, ``w2`` the error filtered by the second
    pole (floats, or (B,) arrays for B members with one design). Input ``e = theta_m_r - theta_m`` [rad],
    output ``u_c - u_c*`` [V]. With ``anti_windup`` the integral is held while the amplifier saturates
    in the direction the error pushes.
    """

    def __init__(self, gains: InnerGains, coefs: InnerDiscrete, *, anti_windup: bool, size: int | None = None) -> None:
        self.anti_windup = anti_windup
        self.w1: Any = 0.0 if size is None else np.zeros(size)
        self.w2: Any = 0.0 if size is None else np.zeros(size)
        self.set_gains(gains, coefs)

    def set_gains(self, gains: InnerGains, coefs: InnerDiscrete) -> None:
        self.gains, self.coefs = gains, coefs
        self._d, self._r1, self._r2 = coefs.d, coefs.r1, coefs.r2
        self._ad, self._bd, self.sample_time = coefs.ad, coefs.bd, coefs.h

    def output(self, e: float) -> float:
        return self._d * e + self._r1 * self.w1 + self._r2 * self.w2
