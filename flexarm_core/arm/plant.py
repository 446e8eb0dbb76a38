"""The arm: DC motor with gear, viscous and Coulomb friction, flexible link with tip mass.

Link-side coordinates (METHOD-NOTES), state ``x = (theta_m, omega_m, theta_t, omega_t)``
in rad and rad/s::

    theta_m'' = A u - B theta_m' - k_c (theta_m - theta_t) - f_c sgn(theta_m')   (2), (19)-(21)
    theta_t'' = omega0^2 (theta_m - theta_t)                                     (1)

with ``A = k/(n J)``, ``B = v/J``, ``k_c = c/(n^2 J)`` (the coupling torque (3)
reflected through the gear) and ``f_c = Gamma_c/(n J)``. The voltage ``u`` is
held over a sample (zero-order hold).

Between samples the linear part is integrated exactly (matrix exponential).
Coulomb friction is piecewise constant: while the motor's velocity keeps its
sign over a whole sample the step is exact. When the velocity reaches zero,
bisection over exact segment steps finds the sub-step (of ``SUBSTEPS``) where
it does, the crossing inside it is located by regula falsi, and the rest of
the sample continues in the mode decided there (Karnopp: stick while the net
drive is within the friction torque, else slip the other way). A breakaway
from sticking is resolved to its sub-step. Against a solve_ivp reference with
events the angles agree to 1e-12 rad (tests/core/test_plant_integration.py).

The step itself is scalar code compiled with numba (:mod:`flexarm_core.arm.plant_kernel`, imported
when the first arm is built): :class:`ArmPlant` calls it for one arm, :class:`ArmBatch` for B arms
in one compiled loop, so the single run, the loop process and the batch engine step the same code.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.linalg import expm

from flexarm_core.config.params import PlantParams

SUBSTEPS = 32  # resolution of a velocity reversal or breakaway: Ts/32 (62.5 us at Ts = 2 ms)


def system_matrix(plant: PlantParams, omega0: float) -> np.ndarray:
    """Continuous-time ``M`` (4, 4) of ``x' = M x + e2 d``, d the motor drive acceleration."""
    kc = plant.stiffness / (plant.gear_ratio**2 * plant.motor_inertia)
    w2 = omega0 * omega0
    return np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-kc, -plant.B, kc, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [w2, 0.0, -w2, 0.0],
        ]
    )


def discretize(M: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation: ``Phi = e^(M h)`` (n, n) and ``gamma = int_0^h e^(M s) ds e2`` (n,)."""
    n = M.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n] = M
    aug[1, n] = 1.0  # input enters the motor acceleration
    E = expm(aug * h)
    return E[:n, :n], E[:n, n]


def arm_table(plant: PlantParams, sample_time: float) -> np.ndarray:
    """One arm's table for :mod:`flexarm_core.arm.plant_kernel` (SUBSTEPS + 3, 24): see there for the layout.

    With friction, the step over m sub-steps of ``h = Ts/SUBSTEPS`` is the m-th power of one
    exponential (e^(M m h) = (e^(M h))^m); without, only the whole sample is stepped, from its own
    exponential.
    """
    omega0 = plant.omega0
    M = system_matrix(plant, omega0)
    aug = np.zeros((5, 5))
    aug[:4, :4] = M
    aug[1, 4] = 1.0  # input enters the motor acceleration
    fc = plant.coulomb_torque / (plant.gear_ratio * plant.motor_inertia)
    h = sample_time / SUBSTEPS
    tab = np.zeros((SUBSTEPS + 3, 24))
    if fc:
        E1 = expm(aug * h)
        E = np.eye(5)
        for m in range(SUBSTEPS + 1):
            _fill_row(tab[m], E, omega0, m * h)
            E = E @ E1
    else:
        _fill_row(tab[SUBSTEPS], expm(aug * sample_time), omega0, sample_time)
    kc = plant.stiffness / (plant.gear_ratio**2 * plant.motor_inertia)
    tab[SUBSTEPS + 1, :16] = M.ravel()
    tab[SUBSTEPS + 1, 16:20] = (plant.A, kc, fc, h)
    held = M.copy()
    held[0:2, :] = 0.0  # the motor held: theta_m' = 0, omega_m' = 0
    tab[SUBSTEPS + 2, :16] = held.ravel()
    return tab


def _fill_row(row: np.ndarray, E: np.ndarray, omega0: float, h: float) -> None:
    """Row of the step over ``h`` [s] from the augmented exponential ``E = e^([[M, e2], [0, 0]] h)`` (5, 5)."""
    c, s = math.cos(omega0 * h), math.sin(omega0 * h)
    row[:16] = E[:4, :4].ravel()
    row[16:20] = E[:4, 4]
    row[20:24] = (c, s / omega0, -omega0 * s, c)


def _kernel() -> Any:
    """:mod:`flexarm_core.arm.plant_kernel`, imported on first use: numba stays out of ``flexarm --help``."""
    from flexarm_core.arm import plant_kernel

    return plant_kernel


class ArmPlant:
    """The physical arm, advanced one sample at a time.

    Parameters
    ----------
    plant : PlantParams
        Physical constants (Table I defaults).
    sample_time : float
        Hold time of the voltage in s.

    State ``x`` (4,): theta_m [rad], omega_m [rad/s], theta_t [rad], omega_t [rad/s], link side;
    ``stuck``: the motor is held by static friction.
    """

    def __init__(self, plant: PlantParams, *, sample_time: float) -> None:
        self.sample_time = sample_time
        self.x: Sequence[float] = (0.0, 0.0, 0.0, 0.0)
        self.stuck = True  # the motor starts at rest, held by static friction
        self._step: Callable[..., tuple[tuple[float, float, float, float], bool]] = _kernel().step_compiled
        self._configure(plant)

    def _configure(self, plant: PlantParams) -> None:
        self.params = plant
        self.omega0 = plant.omega0
        self._c_over_n = plant.stiffness / plant.gear_ratio
        self._tab = arm_table(plant, self.sample_time)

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
        x = self.x
        self.x, self.stuck = self._step(self._tab, x[0], x[1], x[2], x[3], self.stuck, voltage)


class ArmBatch:
    """``B`` arms, one :class:`PlantParams` each (members may share them), stepped by one compiled loop.

    Each member takes the very steps of an :class:`ArmPlant` with its constants (the same kernel), so its
    trajectory is bit-identical to a single run's.

    Parameters
    ----------
    plants : sequence of PlantParams, length B
    sample_time : float
        Ts [s].

    State ``x`` (4, B): theta_m [rad], omega_m [rad/s], theta_t [rad], omega_t [rad/s]; ``stuck`` (B,).
    """

    def __init__(self, plants: Sequence[PlantParams], *, sample_time: float) -> None:
        self.sample_time = sample_time
        self.size = len(plants)
        self.x = np.zeros((4, self.size))
        self.stuck = np.ones(self.size, dtype=bool)  # at rest, held by static friction (as ArmPlant)
        self._step_batch: Callable[..., None] = _kernel().step_batch
        self._configure(plants)

    def set_plants(self, plants: Sequence[PlantParams]) -> None:
        """Change the members' constants (a payload change: ``ArmPlant.set_params``); the state carries over."""
        if len(plants) != self.size:
            raise ValueError(f"{len(plants)} plants for a batch of {self.size}; the batch keeps its size")
        self._configure(plants)

    def _configure(self, plants: Sequence[PlantParams]) -> None:
        unique: dict[PlantParams, int] = {}
        self.uid = np.array([unique.setdefault(p, len(unique)) for p in plants], dtype=np.intp)
        self._tabs = np.ascontiguousarray([arm_table(p, self.sample_time) for p in unique])
        self.omega0 = np.array([p.omega0 for p in plants])
        self._c_over_n = np.array([p.stiffness / p.gear_ratio for p in plants])

    def coupling_torque(self) -> np.ndarray:
        """True (c/n)(theta_m - theta_t) [N m] (B,), as ``ArmPlant.coupling_torque``."""
        return self._c_over_n * (self.x[0] - self.x[2])

    def step(self, voltage: np.ndarray) -> None:
        """Advance all members one sample with ``voltage`` [V] (B,) held."""
        u = np.ascontiguousarray(voltage, dtype=float)
        if u.shape != (self.size,):
            raise ValueError(f"voltage of shape {u.shape} for a batch of {self.size}: one per member")
        # new arrays, stepped in place: what a caller kept of the state before the step (a view of x[2], say)
        # keeps its values
        x, stuck = self.x.copy(), self.stuck.copy()
        self._step_batch(self._tabs, self.uid, x, stuck, u)
        self.x, self.stuck = x, stuck
