"""The voltage the sensors' noise drives through the two GPI loops.

The tip is computed from the sensors, ``theta_t = theta_m - (n/c) Gamma`` (30), so the strain
gauge's noise enters the outer loop as ``(n/c) v_g`` (31 rad per N m at Table I) and is amplified
by its proportional gain, ``g1 = 3 a^2/omega0^2 - 1`` in the continuous design (39): poles at
``-a`` need a motor motion that grows as ``(a/omega0)^2`` to move a soft link. Through the inner
loop (``d`` = 795 V/rad at p = 95 rad/s) that becomes the voltage's noise: at the default
1e-5 N m and a = 10 rad/s, 0.86 V RMS at omega0 = 9 rad/s, 2.3 V at 6 rad/s, 14 V at 2.53 rad/s
(the softest arm the tip-mass range allows), where the simulated amplifier clips at +-10 V in half
of the samples, at rest, for the whole run, while the tip is held to 0.4 mrad.

:func:`noise_voltage_rms` predicts that RMS for the loop tuned at ``omega0`` with outer poles at
``-a`` around the arm at ``omega0``: the 7-state discrete loop of
:func:`flexarm_core.control.discrete.full_loop_matrix` driven by the gauge's white noise (std
``sensors.torque_noise_std``) and the encoder's rounding (uniform over a step: variance ``q^2/12``,
white while the motor moves more than a step between samples), by the discrete Lyapunov equation

    s+ = F s + G v,  u = U s + D v,  P = F P F' + G S G',  var u = U P U' + D S D'

with ``v = (v_q, v_g)``, ``S = diag(q^2/12, sigma^2)``. Linear: it holds while the amplifier does
not clip: within 4 % of the simulated arm at 4.5-80 rad/s (bench/bench_noise_voltage.py; the test,
tests/core/test_noise_voltage.py, bounds it at 6 % at 6-30 rad/s).
"""

from __future__ import annotations

import math

import numpy as np

from flexarm_core.config.params import Config
from flexarm_core.control.discrete import arm_zoh, full_loop_matrix, inner_discrete, loop_rows, outer_discrete

#: the doubling iteration of the Lyapunov sum stops when F^(2^k) is this small (relative to 1): the
#: neglected tail of the sum is then below it, far below the model's own accuracy
_DOUBLING_TOLERANCE = 1e-12
#: F^(2^k) this large: the loop is unstable (stops before the squares overflow)
_DIVERGED = 1e30
#: at most this many doublings (2^60 periods): a loop this slow is not stable in any useful sense
_DOUBLING_LIMIT = 60


def noise_voltage_rms(config: Config, omega0: float, outer_pole: float) -> float:
    """Predicted RMS [V] of the voltage the sensors' noise drives through the loop tuned at ``omega0``
    [rad/s] with outer poles at ``-outer_pole`` [rad/s], around the arm at ``omega0``; inf if that loop
    is not stable (module docstring)."""
    plant, ctrl, s = config.plant, config.controller, config.sensors
    return _rms(
        omega0, outer_pole, ctrl.inner_pole, ctrl.discretisation, config.run.sample_time,
        (plant.A, plant.B, plant.stiffness, plant.gear_ratio, plant.motor_inertia, plant.torque_constant),
        (s.torque_noise_std, s.encoder_resolution),
    )  # fmt: skip


def _rms(omega0: float, a: float, p: float, method: str, h: float, arm: tuple[float, ...],
         noise: tuple[float, float]) -> float:
    A, B, stiffness, gear, inertia, torque_constant = arm
    gauge_std, q = noise
    outer, inner = outer_discrete(omega0, a, h, method), inner_discrete(p, A, B, h, method)
    kc = stiffness / (gear * gear * inertia)
    zoh = arm_zoh(omega0=omega0, A=A, B=B, kc=kc, h=h)
    F = full_loop_matrix(outer, inner, omega0=omega0, A=A, B=B, kc=kc, h=h, zoh=zoh)
    U = loop_rows(outer, inner, kc=kc, A=A)[2]
    # The noise inputs v = (v_q [rad], v_g [N m]): the measured tip is theta_t + v_q - (n/c) v_g.
    e_o = np.array([-1.0, gear / stiffness])  # in e_o = -(measured tip)
    e_i = outer.d * e_o + np.array([-1.0, 0.0])  # in e_i = theta_m_ref - (measured theta_m)
    D = inner.d * e_i + np.array([0.0, 1.0 / torque_constant])  # the compensation (18) adds Gamma_measured/k
    G = np.zeros((7, 2))
    G[:4] = np.outer(zoh[1], D)
    G[4] = outer.bd * e_o
    G[5] = inner.h * e_i
    G[6] = inner.bd * e_i
    S = np.diag([q * q / 12.0, gauge_std * gauge_std])
    P = lyapunov_sum(F, G @ S @ G.T)
    if not np.isfinite(P).all():  # an unstable loop: no stationary voltage (and inf * 0 would hide it)
        return math.inf
    return math.sqrt(max(0.0, float(U @ P @ U + D @ S @ D)))


def lyapunov_sum(F: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """``P = sum_k F^k Q F'^k`` (n, n), the solution of ``P = F P F' + Q``, by doubling; inf if it diverges.

    ``P_(j+1) = P_j + F_j P_j F_j'``, ``F_(j+1) = F_j^2``: after j steps the sum's first 2^j terms. It is
    2x faster here than scipy's ``solve_discrete_lyapunov`` (7 x 7: 260 against 540-640 us) and, unlike its
    direct method, has no ill-conditioned solve for these badly scaled states (the test compares the two).
    """
    P, Fk = Q.copy(), F.copy()
    for _ in range(_DOUBLING_LIMIT):
        P = P + Fk @ P @ Fk.T
        Fk = Fk @ Fk
        size = float(np.abs(Fk).max())
        if size < _DOUBLING_TOLERANCE:
            return P
        if not size < _DIVERGED:  # an unstable loop: F^(2^k) grows without bound (NaN once it overflows)
            break
    return np.full_like(P, math.inf)
