"""The arm's sample step in plain Python floats: ``flexarm_core.arm.plant.ArmPlant`` as it was before the
step was compiled (flexarm_core/arm/plant_kernel.py), kept as the named alternative of bench/bench_plant_kernel.py
and as an independent reference of the compiled step's bits (tests/core/test_plant_kernel.py).

The same operations in the same order as the kernel: a float per state component, tuples of table
entries, bisection over the sub-steps of a sample (see flexarm_core.arm.plant for the method).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import expm

from flexarm_core.arm.plant import SUBSTEPS, system_matrix
from flexarm_core.config.params import PlantParams


@dataclass(frozen=True)
class _Step:
    """Flattened ZOH matrices for one step length (pure-Python floats: faster than numpy at 4x4)."""

    phi: tuple[float, ...]  # 16, row-major
    gamma: tuple[float, ...]  # 4
    link_phi: tuple[float, float, float, float]  # (theta_t - theta_m, omega_t) while the motor sticks

    @staticmethod
    def from_matrix(E: np.ndarray, omega0: float, h: float) -> _Step:
        """From the augmented exponential ``E = e^([[M, e2], [0, 0]] h)`` (5, 5)."""
        c, s = math.cos(omega0 * h), math.sin(omega0 * h)
        return _Step(
            phi=tuple(E[:4, :4].ravel().tolist()),
            gamma=tuple(E[:4, 4].tolist()),
            link_phi=(c, s / omega0, -omega0 * s, c),
        )


def step_tables(plant: PlantParams, omega0: float, h: float, count: int) -> list[_Step]:
    """Exact steps over 0, h, 2h, ..., count*h: powers of one exponential (e^(M m h) = (e^(M h))^m)."""
    M = system_matrix(plant, omega0)
    aug = np.zeros((5, 5))
    aug[:4, :4] = M
    aug[1, 4] = 1.0
    E1 = expm(aug * h)
    E = np.eye(5)
    out = []
    for m in range(count + 1):
        out.append(_Step.from_matrix(E, omega0, m * h))
        E = E @ E1
    return out


class PythonArmPlant:
    """The physical arm, advanced one sample at a time, in CPython floats.

    Parameters
    ----------
    plant : PlantParams
        Physical constants (Table I defaults).
    sample_time : float
        Hold time of the voltage in s.

    State ``x`` (4,): theta_m [rad], omega_m [rad/s], theta_t [rad], omega_t [rad/s], link side.
    """

    def __init__(self, plant: PlantParams, *, sample_time: float) -> None:
        self.sample_time = sample_time
        self.x = [0.0, 0.0, 0.0, 0.0]
        self.stuck = True  # the motor starts at rest, held by static friction
        self._configure(plant)

    def _configure(self, plant: PlantParams) -> None:
        self.params = plant
        self.omega0 = plant.omega0
        self._A = plant.A
        self._c_over_n = plant.stiffness / plant.gear_ratio
        self._kc = plant.stiffness / (plant.gear_ratio**2 * plant.motor_inertia)
        self._fc = plant.coulomb_torque / (plant.gear_ratio * plant.motor_inertia)
        h = self.sample_time / SUBSTEPS
        # _seg[m]: exact step over m sub-steps; _seg[SUBSTEPS] is the whole sample.
        if self._fc:
            self._seg = step_tables(plant, self.omega0, h, SUBSTEPS)
            self._full = self._seg[SUBSTEPS]
        else:  # no friction: only whole samples, from one exponential
            self._seg = []
            self._full = step_tables(plant, self.omega0, self.sample_time, 1)[1]
        self._sub_h = h
        M = system_matrix(plant, self.omega0)
        self._m16 = tuple(M.ravel().tolist())
        stuck = M.copy()
        stuck[0:2, :] = 0.0  # the motor held: theta_m' = 0, omega_m' = 0
        self._m16_stuck = tuple(stuck.ravel().tolist())

    def set_params(self, plant: PlantParams) -> None:
        """Change physical constants (a payload change, say); the state carries over."""
        self._configure(plant)

    @property
    def coupling_torque(self) -> float:
        """True coupling torque (c/n)(theta_m - theta_t) in N m, motor side (eq 3)."""
        x = self.x
        return self._c_over_n * (x[0] - x[2])

    def step(self, voltage: float) -> None:
        """Advance one sample with ``voltage`` [V] held at the motor terminals."""
        drive = self._A * voltage
        if self._fc == 0.0:
            self.x = _advance(self._full, self.x, drive)
            self.stuck = False
            return
        w = self.x[1]
        if w != 0.0 and not self.stuck:  # the common case: slipping one way for the whole sample
            sign = 1.0 if w > 0.0 else -1.0
            trial = _advance(self._full, self.x, drive - self._fc * sign)
            if trial[1] * sign > 0.0:
                self.x = trial
                return
            left = SUBSTEPS - self._segment(drive, SUBSTEPS, trial)  # the trial is its first try
        else:
            left = SUBSTEPS
        while left:
            left -= self._segment(drive, left)

    def _segment(self, drive: float, left: int, tried: list[float] | None = None) -> int:
        """Advance as far as the current friction mode holds, at most ``left`` sub-steps; return how far.

        ``tried``: the state after all ``left`` sub-steps slipping as the velocity's sign says, where the
        caller has it (PythonArmPlant.step's trial).

        The mode (stuck, or slipping with a fixed sign) is tried over all that
        is left; if it breaks, bisection finds the sub-step where it first
        breaks (one event per sample assumed: the link's period is ~0.4 s),
        the state advances exactly to the start of that sub-step, and the
        sub-step itself resolves the event.
        """
        x, fc, kc = self.x, self._fc, self._kc
        if self.stuck or x[1] == 0.0:
            if abs(drive - kc * (x[0] - x[2])) <= fc:
                self.stuck = True
                m = self._stuck_until(drive, left)
                if m == left:
                    return left
                self.x = _advance_stuck(self._seg[m], x) if m else x
                self.x = _advance_stuck(self._seg[1], self.x)  # breakaway during this sub-step
                self.stuck = False
                return m + 1
            self.stuck = False
            sign = 1.0 if drive - kc * (x[0] - x[2]) > 0.0 else -1.0
        else:
            sign = 1.0 if x[1] > 0.0 else -1.0
        d = drive - fc * sign
        m = self._slips_until(d, sign, left, tried)
        if m == left:
            return left
        y = _advance(self._seg[m], x, d) if m else x
        self.x = self._through_reversal(y, drive, d)
        return m + 1

    def _through_reversal(self, y: list[float], drive: float, d: float) -> list[float]:
        """Integrate the one sub-step from ``y`` in which the velocity reaches zero.

        The crossing time comes from the velocity's Taylor expansion to second
        order (:func:`reversal_time`); at the crossing the friction mode is
        decided afresh (stick, or slip the other way) and the rest of the
        sub-step is integrated in it.
        """
        h, m = self._sub_h, self._m16
        tau = reversal_time(m, y, d, h, sqrt=math.sqrt, where=_where)
        a0, _, a2, a3 = taylor_step(m, y, d, tau)
        at = (a0, 0.0, a2, a3)
        net = drive - self._kc * (a0 - a2)
        self.stuck = abs(net) <= self._fc
        if self.stuck:
            return list(taylor_step(self._m16_stuck, at, 0.0, h - tau))
        return list(taylor_step(m, at, drive - self._fc * (1.0 if net > 0.0 else -1.0), h - tau))

    # The two bisections below find the largest m <= ``left`` such that the mode still holds after m
    # sub-steps (0 if not after 1): all that is left is tried first, and there the state is kept. The
    # bisection itself computes only what the mode's test reads, by _advance's and _advance_stuck's
    # expressions (the same floats), not the whole state.

    def _stuck_until(self, drive: float, left: int) -> int:
        """Sub-steps the motor stays stuck under ``drive``: while the net drive is within the friction."""
        x, kc, fc = self.x, self._kc, self._fc
        end = _advance_stuck(self._seg[left], x)
        if abs(drive - kc * (end[0] - end[2])) <= fc:
            self.x = end
            return left
        x0, rel, wt = x[0], x[2] - x[0], x[3]
        seg, lo, hi = self._seg, 0, left  # holds at lo, fails at hi
        while hi - lo > 1:
            mid = (lo + hi) // 2
            c, s_over_w, _, _ = seg[mid].link_phi
            if abs(drive - kc * (x0 - (x0 + c * rel + s_over_w * wt))) <= fc:
                lo = mid
            else:
                hi = mid
        return lo

    def _slips_until(self, d: float, sign: float, left: int, tried: list[float] | None) -> int:
        """Sub-steps the velocity keeps ``sign`` under the drive ``d`` (friction included); ``tried``: the state
        after ``left`` of them, where known."""
        x = self.x
        end = tried if tried is not None else _advance(self._seg[left], x, d)
        if end[1] * sign > 0.0:
            self.x = end
            return left
        x0, x1, x2, x3 = x
        seg, lo, hi = self._seg, 0, left
        while hi - lo > 1:
            mid = (lo + hi) // 2
            step = seg[mid]
            p, g = step.phi, step.gamma
            if (p[4] * x0 + p[5] * x1 + p[6] * x2 + p[7] * x3 + g[1] * d) * sign > 0.0:
                lo = mid
            else:
                hi = mid
        return lo


def _where(cond: bool, a: Any, b: Any) -> Any:
    return a if cond else b


def reversal_time(m: Sequence[Any], x: Any, drive: Any, h: float, *, sqrt: Any, where: Any) -> Any:
    """Time [s] within ``(0, h]`` at which the motor velocity ``x[1]`` reaches zero.

    Root nearest zero of ``w + a t + j t^2 / 2`` (the velocity's Taylor series);
    the next term moves it by ``|w(3) t^3 / 6 a|``, about 1e-13 s over a 62.5 us
    sub-step. Floats (``math.sqrt``, a conditional) or arrays (``numpy.sqrt``,
    ``numpy.where``) give the same bits.
    """
    x0, x1, x2, x3 = x
    acc = m[4] * x0 + m[5] * x1 + m[6] * x2 + m[7] * x3 + drive
    d0, d2, d3 = x1, x3, m[12] * x0 + m[13] * x1 + m[14] * x2 + m[15] * x3
    jerk = m[4] * d0 + m[5] * acc + m[6] * d2 + m[7] * d3
    disc = acc * acc - 2.0 * jerk * x1
    root = sqrt(where(disc > 0.0, disc, 0.0))
    den = acc + where(acc > 0.0, root, -root)
    tau = where(den != 0.0, -2.0 * x1 / where(den != 0.0, den, 1.0), h)
    return where(tau > h, h, where(tau < 0.0, 0.0, tau))


def taylor_step(m: Sequence[Any], x: Any, drive: Any, tau: Any) -> tuple[Any, Any, Any, Any]:
    """State after ``tau`` [s] from ``x`` under ``x' = M x + e2 drive``: Taylor series to tau^5.

    ``m`` is M row-major (16), ``x`` the four state components. Only + and * are used, so the arguments may be
    floats or numpy arrays over a batch with bit-identical results. For
    ``tau`` up to one sub-step ``|M tau| < 0.06`` (omega0 <= 30 rad/s) and the
    truncation is below 1e-8 relative: 1e-9 rad, far below the encoder step.
    """
    x0, x1, x2, x3 = x
    d0 = m[0] * x0 + m[1] * x1 + m[2] * x2 + m[3] * x3
    d1 = m[4] * x0 + m[5] * x1 + m[6] * x2 + m[7] * x3 + drive
    d2 = m[8] * x0 + m[9] * x1 + m[10] * x2 + m[11] * x3
    d3 = m[12] * x0 + m[13] * x1 + m[14] * x2 + m[15] * x3
    t0, t1, t2, t3 = tau * d0, tau * d1, tau * d2, tau * d3
    o0, o1, o2, o3 = x0 + t0, x1 + t1, x2 + t2, x3 + t3
    for k in (2.0, 3.0, 4.0, 5.0):
        f = tau / k
        t0, t1, t2, t3 = (
            f * (m[0] * t0 + m[1] * t1 + m[2] * t2 + m[3] * t3),
            f * (m[4] * t0 + m[5] * t1 + m[6] * t2 + m[7] * t3),
            f * (m[8] * t0 + m[9] * t1 + m[10] * t2 + m[11] * t3),
            f * (m[12] * t0 + m[13] * t1 + m[14] * t2 + m[15] * t3),
        )
        o0, o1, o2, o3 = o0 + t0, o1 + t1, o2 + t2, o3 + t3
    return o0, o1, o2, o3


def _advance(step: _Step, x: list[float], drive: float) -> list[float]:
    p, g = step.phi, step.gamma
    x0, x1, x2, x3 = x
    return [
        p[0] * x0 + p[1] * x1 + p[2] * x2 + p[3] * x3 + g[0] * drive,
        p[4] * x0 + p[5] * x1 + p[6] * x2 + p[7] * x3 + g[1] * drive,
        p[8] * x0 + p[9] * x1 + p[10] * x2 + p[11] * x3 + g[2] * drive,
        p[12] * x0 + p[13] * x1 + p[14] * x2 + p[15] * x3 + g[3] * drive,
    ]


def _advance_stuck(step: _Step, x: list[float]) -> list[float]:
    c, s_over_w, m_w_s, c2 = step.link_phi
    rel, wt = x[2] - x[0], x[3]
    return [x[0], 0.0, x[0] + c * rel + s_over_w * wt, m_w_s * rel + c2 * wt]
