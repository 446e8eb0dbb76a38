"""The named alternative for speed: the same arm integrated by scipy's solve_ivp.

:class:`IvpArm` is a drop-in :class:`flexarm_core.Backend`: the same sensors
and the same equations (eqs 1-3, 19-21) but each sample integrated by
``solve_ivp`` (RK45, rtol 1e-9), with Coulomb friction handled by an event at
the motor's velocity reversal and a Karnopp stick/slip decision there. Run
under :class:`flexarm_core.RunSession` it gives the same closed loop as the
core's exact-exponential plant, the way a textbook implementation would.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from flexarm_core import Config, Measurement
from flexarm_core.arm.sensors import Sensors


class IvpArm:
    name = "simulated-solve_ivp"

    def __init__(self, config: Config, rng: np.random.Generator) -> None:
        p = config.plant
        self.h = config.run.sample_time
        self.A = p.A
        self.B = p.B
        self.kc = p.stiffness / (p.gear_ratio**2 * p.motor_inertia)
        self.fc = p.coulomb_torque / (p.gear_ratio * p.motor_inertia)
        self.c_over_n = p.stiffness / p.gear_ratio
        self.limit = p.voltage_limit
        self.w2 = p.omega0**2
        self.sensors = Sensors(config.sensors, rng)
        self.x = np.zeros(4)
        self.stuck = True
        self.k = 0

    def read(self) -> Measurement:
        x = self.x
        return Measurement(
            self.k * self.h,
            self.sensors.encoder(float(x[0])),
            self.sensors.strain_gauge(self.c_over_n * float(x[0] - x[2])),
        )

    def write(self, voltage: float) -> None:
        drive = self.A * min(max(voltage, -self.limit), self.limit)
        t, end = 0.0, self.h
        while end - t > 1e-12:
            t = self._segment(drive, t, end)
        self.k += 1

    def _segment(self, drive: float, t0: float, t1: float) -> float:
        x = self.x
        net = drive - self.kc * (x[0] - x[2])
        if self.fc and (self.stuck or x[1] == 0.0) and abs(net) <= self.fc:
            self.stuck = True

            def rhs_stuck(_t: float, y: np.ndarray) -> list[float]:
                return [0.0, 0.0, y[3], self.w2 * (y[0] - y[2])]

            def breakaway(_t: float, y: np.ndarray) -> float:
                return self.fc - abs(drive - self.kc * (y[0] - y[2]))

            breakaway.terminal = True  # type: ignore[attr-defined]
            sol = solve_ivp(rhs_stuck, (t0, t1), x, rtol=1e-9, atol=1e-12, events=breakaway)
            self.x = sol.y[:, -1]
            if sol.status == 1:
                self.stuck = False
            return float(sol.t[-1]) if sol.status == 1 else t1
        self.stuck = False
        sign = np.sign(x[1]) if x[1] != 0.0 else np.sign(net)
        fc = self.fc

        def rhs(_t: float, y: np.ndarray) -> list[float]:
            return [y[1], drive - self.B * y[1] - self.kc * (y[0] - y[2]) - fc * sign, y[3], self.w2 * (y[0] - y[2])]

        def reversal(_t: float, y: np.ndarray) -> float:
            return float(y[1]) if t0 < _t else float(sign)  # ignore the start point

        reversal.terminal = True  # type: ignore[attr-defined]
        reversal.direction = -sign  # type: ignore[attr-defined]
        sol = solve_ivp(rhs, (t0, t1), x, rtol=1e-9, atol=1e-12, events=reversal if fc else None)
        self.x = sol.y[:, -1]
        if sol.status == 1:
            self.x[1] = 0.0
            return float(sol.t[-1])
        return t1

    def close(self) -> None:
        pass

    def truth(self) -> tuple[float, float]:
        return float(self.x[2]), float(np.sqrt(self.w2))

    def set_tip_mass(self, tip_mass: float) -> None:
        raise NotImplementedError("the solve_ivp reference arm has a fixed tip mass")
