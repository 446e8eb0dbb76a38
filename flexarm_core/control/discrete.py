"""Discrete GPI: ZOH emulation of the continuous design, or direct discrete pole placement.

``emulation`` (the paper's choice, and ours until issue 9) discretises the
continuous controllers (28) and (35) by zero-order hold of their input. At
p Ts = 0.19 that moves the inner loop's four poles at -95 rad/s to about
-28 +/- 28j and -120 +/- 185j.

``pole-placement`` keeps the controllers' structure (the outer loop first
order, the inner loop an integrator and one more pole) and solves the
Diophantine equation of the *discrete* loop instead: the inner loop's four
poles at ``z = exp(-p Ts)`` for the ZOH model of the motor (21)
``A/(s (s + B))``, the outer loop's three at ``z = exp(-a Ts)`` for the ZOH
model of the link (17) ``omega0^2/(s^2 + omega0^2)`` driven by theta_m.

:func:`closed_loop_poles` rebuilds the loops from the realised coefficients
and the plant matrices (not from the design's targets) and reports the poles
achieved, as continuous equivalents ``ln(z)/Ts`` in rad/s.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from flexarm_core.control.gpi import InnerDiscrete, InnerGains, OuterDiscrete, OuterGains, inner_gains, outer_gains

DISCRETISATIONS = ("emulation", "pole-placement")


def motor_zoh(A: float, B: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH of theta'' = A u - B theta' over ``h`` [s]: ``Phi`` (2, 2), ``Gamma`` (2,); state (theta, omega)."""
    aug = np.zeros((3, 3))
    aug[0, 1], aug[1, 1], aug[1, 2] = 1.0, -B, A
    E = expm(aug * h)  # exact for every B >= 0 (B = 0: the double integrator)
    return E[:2, :2], E[:2, 2]


def link_zoh(omega0: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH of theta_t'' = omega0^2 (theta_m - theta_t), input theta_m held; state (theta_t, omega_t)."""
    c, s = math.cos(omega0 * h), math.sin(omega0 * h)
    return np.array([[c, s / omega0], [-omega0 * s, c]]), np.array([1.0 - c, omega0 * s])


def _tf(phi: np.ndarray, gam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) in z, highest power first, of y = theta from a 2-state (Phi, Gamma)."""
    den = np.array([1.0, -(phi[0, 0] + phi[1, 1]), phi[0, 0] * phi[1, 1] - phi[0, 1] * phi[1, 0]])
    # C adj(zI - Phi) Gamma with C = (1, 0): gam0 z + (phi01 gam1 - phi11 gam0)
    num = np.array([gam[0], phi[0, 1] * gam[1] - phi[1, 1] * gam[0]])
    return num, den


def _diophantine(num: np.ndarray, den: np.ndarray, target: np.ndarray, n_q: int) -> tuple[float, np.ndarray]:
    """Solve ``den(z) (z - lam) + num(z) Q(z) = target(z)`` for ``lam`` and Q (``n_q`` coefficients).

    ``den`` monic of degree m, ``target`` monic of degree m + 1. Linear in the
    unknowns: ``-lam den + num Q = target - z den``.
    """
    m = den.size - 1
    rhs = target - np.append(den, 0.0)  # degree m+1 coefficient cancels (both monic)
    cols = [-np.concatenate(([0.0], den))]
    for j in range(n_q):
        shifted = np.convolve(num, np.eye(n_q)[j])  # num * z^(n_q - 1 - j)
        cols.append(np.concatenate((np.zeros(m + 2 - shifted.size), shifted)))
    M = np.array(cols).T[1:]
    sol = np.linalg.solve(M, rhs[1:])
    return float(sol[0]), sol[1:]


def outer_discrete(omega0: float, pole: float, h: float, method: str) -> OuterDiscrete:
    """The outer loop's discrete coefficients for ``omega0`` [rad/s], poles at ``-pole`` [rad/s]."""
    if method == "emulation":
        return OuterDiscrete.emulate(outer_gains(omega0, pole), h)
    phi, gam = link_zoh(omega0, h)
    num, den = _tf(phi, gam)
    lam, (q1, q0) = _diophantine(num, den, np.poly([math.exp(-pole * h)] * 3), 2)
    # (q1 z + q0)/(z - lam) = q1 + (q0 + q1 lam)/(z - lam); the state x+ = lam x + h e
    return OuterDiscrete(d=float(q1), c=float(q0 + q1 * lam) / h, ad=lam, bd=h)


def inner_discrete(pole: float, A: float, B: float, h: float, method: str) -> InnerDiscrete:
    """The inner loop's discrete coefficients, poles at ``-pole`` [rad/s], motor constants A, B (eq 21)."""
    if method == "emulation":
        return InnerDiscrete.emulate(inner_gains(pole, A, B), h)
    phi, gam = motor_zoh(A, B, h)
    num, den = _tf(phi, gam)  # den = (z - 1)(z - e^(-B h))
    # the controller's integrator (z - 1) joins the plant's denominator; its other pole lam is solved for
    lam, q = _diophantine(num, np.polymul(den, [1.0, -1.0]), np.poly([math.exp(-pole * h)] * 4), 3)
    # Q(z)/((z - 1)(z - lam)) = q2 + R1/(z - 1) + R2/(z - lam); w1+ = w1 + h e, w2+ = lam w2 + h e
    r1 = float(np.polyval(q, 1.0)) / (1.0 - lam)
    r2 = float(np.polyval(q, lam)) / (lam - 1.0)
    return InnerDiscrete(d=float(q[0]), r1=r1 / h, r2=r2 / h, ad=lam, bd=h, h=h)


def _poles(z: np.ndarray, h: float) -> list[list[float]]:
    s = np.log(z.astype(complex)) / h
    order = np.lexsort((s.imag, -s.real))  # slowest first, then by imaginary part
    return [[float(v.real), float(v.imag)] for v in s[order]]


def inner_loop_matrix(ctl: InnerDiscrete, A: float, B: float, h: float) -> np.ndarray:
    """Closed inner loop (4, 4), state (theta_m, omega_m, w1, w2), reference 0: e = -theta_m."""
    phi, gam = motor_zoh(A, B, h)
    M = np.zeros((4, 4))
    # u = d e + r1 w1 + r2 w2 with e = -theta_m
    u_row = np.array([-ctl.d, 0.0, ctl.r1, ctl.r2])
    M[:2, :2] = phi
    M[:2] += np.outer(gam, u_row)
    M[2] = [-ctl.h, 0.0, 1.0, 0.0]
    M[3] = [-ctl.bd, 0.0, 0.0, ctl.ad]
    return M


def outer_loop_matrix(ctl: OuterDiscrete, omega0: float, h: float) -> np.ndarray:
    """Closed outer loop (3, 3) with theta_m = theta_m_ref held, state (theta_t, omega_t, x), e = -theta_t."""
    phi, gam = link_zoh(omega0, h)
    M = np.zeros((3, 3))
    y_row = np.array([-ctl.d, 0.0, ctl.c])
    M[:2, :2] = phi
    M[:2] += np.outer(gam, y_row)
    M[2] = [-ctl.bd, 0.0, ctl.ad]
    return M


def arm_zoh(*, omega0: float, A: float, B: float, kc: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH model (phi (4, 4), gamma (4,)) of the 4-state arm (eqs 1-3, no friction), state
    (theta_m, omega_m, theta_t, omega_t), input u [V]; ``kc = c/(n^2 J)``."""
    w2 = omega0 * omega0
    M = np.array([[0, 1, 0, 0, 0], [-kc, -B, kc, 0, A], [0, 0, 0, 1, 0], [w2, 0, -w2, 0, 0], [0, 0, 0, 0, 0.0]])
    E = expm(M * h)
    return E[:4, :4], E[:4, 4]


def loop_rows(outer: OuterDiscrete, inner: InnerDiscrete, *, kc: float, A: float) -> tuple[np.ndarray, ...]:
    """The rows (7,) of the outer error, the inner error and the voltage on :func:`full_loop_matrix`'s state.

    ``e_o = -theta_t``; ``theta_m_ref = d_o e_o + c_o x``; ``e_i = theta_m_ref - theta_m``; ``u = u_c + Gamma/k``
    with ``A Gamma/k = kc (theta_m - theta_t)`` (the drive cancels the coupling, eq 18).
    """
    e_o = np.array([0, 0, -1.0, 0, 0, 0, 0])
    e_i = outer.d * e_o + np.array([-1.0, 0, 0, 0, outer.c, 0, 0])
    u = inner.d * e_i + np.array([0, 0, 0, 0, 0, inner.r1, inner.r2]) + (kc / A) * np.array([1.0, 0, -1.0, 0, 0, 0, 0])
    return e_o, e_i, u


def full_loop_matrix(
    outer: OuterDiscrete, inner: InnerDiscrete, *, omega0: float, A: float, B: float, kc: float, h: float,
    zoh: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Both loops around the 4-state arm (eqs 1-3, 19-21, no friction) with the compensation (18), (7, 7).

    State (theta_m, omega_m, theta_t, omega_t, x, w1, w2). With (18) the
    coupling torque is cancelled at the sample instants; ``kc = c/(n^2 J)``. ``zoh``: the arm's
    :func:`arm_zoh` at ``omega0`` where the caller has it (a scan over tunings reuses one per arm).
    """
    phi, gam = zoh if zoh is not None else arm_zoh(omega0=omega0, A=A, B=B, kc=kc, h=h)
    e_o, e_i, u = loop_rows(outer, inner, kc=kc, A=A)
    F = np.zeros((7, 7))
    F[:4, :4] = phi
    F[:4] += np.outer(gam, u)
    F[4] = outer.ad * np.eye(7)[4] + outer.bd * e_o
    F[5] = np.eye(7)[5] + inner.h * e_i
    F[6] = inner.ad * np.eye(7)[6] + inner.bd * e_i
    return F


def closed_loop_poles(
    outer: OuterDiscrete,
    inner: InnerDiscrete,
    *,
    omega0: float,
    A: float,
    B: float,
    kc: float,
    h: float,
) -> dict[str, list[list[float]]]:
    """Achieved poles [[re, im], ...] in rad/s (``ln(z)/h``) of the inner loop, the outer loop and both together."""
    return {
        "inner": _poles(np.linalg.eigvals(inner_loop_matrix(inner, A, B, h)), h),
        "outer": _poles(np.linalg.eigvals(outer_loop_matrix(outer, omega0, h)), h),
        "full": _poles(np.linalg.eigvals(full_loop_matrix(outer, inner, omega0=omega0, A=A, B=B, kc=kc, h=h)), h),
    }


__all__ = [
    "DISCRETISATIONS",
    "InnerGains",
    "OuterGains",
    "closed_loop_poles",
    "inner_discrete",
    "outer_discrete",
]
