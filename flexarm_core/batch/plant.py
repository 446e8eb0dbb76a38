"""B arms stepped at once: :class:`flexarm_core.plant.ArmPlant` with numpy over the batch.

The ZOH tables are the core's own (one :class:`~flexarm_core.plant.ArmPlant`
per distinct :class:`~flexarm_core.params.PlantParams`, cached), and the
stick/slip logic is ``ArmPlant.step``/``_segment``/``_bisect`` written over
arrays: every member takes the same branch it would take alone and the same
floating-point operations in the same order, so a member's trajectory is
bit-identical to a single run's. Members whose friction mode breaks inside a
sample (about one sample in ten) go through a vectorised bisection on the
subset that needs it.

State ``x`` (4, B): theta_m [rad], omega_m [rad/s], theta_t [rad], omega_t [rad/s].
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from flexarm_core.params import PlantParams
from flexarm_core.plant import SUBSTEPS, ArmPlant, reversal_time, taylor_step

_Vec = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class BatchPlant:
    """``B`` arms, one :class:`PlantParams` each (members may share them), held voltage per sample.

    Parameters
    ----------
    plants : sequence of PlantParams, length B
    sample_time : float
        Ts [s].
    """

    def __init__(self, plants: Sequence[PlantParams], *, sample_time: float) -> None:
        self.sample_time = sample_time
        self.size = len(plants)
        self._configure(plants)
        self.x = np.zeros((4, self.size))
        self.stuck = np.ones(self.size, dtype=bool)  # at rest, held by static friction (as ArmPlant)

    def set_plants(self, plants: Sequence[PlantParams]) -> None:
        """Change the members' constants (a payload change: ``ArmPlant.set_params``); the state carries over."""
        if len(plants) != self.size:
            raise ValueError(f"{len(plants)} plants for a batch of {self.size}")
        self._configure(plants)

    def _configure(self, plants: Sequence[PlantParams]) -> None:
        sample_time = self.sample_time
        unique: dict[PlantParams, int] = {}
        self.uid = np.array([unique.setdefault(p, len(unique)) for p in plants], dtype=np.intp)
        arms = [ArmPlant(p, sample_time=sample_time) for p in unique]
        self.omega0 = np.array([arms[i].omega0 for i in self.uid])
        self._A = np.array([arms[i]._A for i in self.uid])
        self._kc = np.array([arms[i]._kc for i in self.uid])
        self._fc = np.array([arms[i]._fc for i in self.uid])
        self._c_over_n = np.array([p.stiffness / p.gear_ratio for p in plants])
        self._sub_h = arms[0]._sub_h
        self.friction = bool(self._fc[0])
        if any(bool(a._fc) != self.friction for a in arms):
            raise ValueError("a batch must be all with or all without Coulomb friction")
        # Tables (U, SUBSTEPS + 1, .): ZOH phi (16, row-major), gamma (4), stuck-link phi (4) per step length.
        steps = [a._seg if self.friction else [a._full] * (SUBSTEPS + 1) for a in arms]
        self._phi = np.array([[s.phi for s in seg] for seg in steps])
        self._gam = np.array([[s.gamma for s in seg] for seg in steps])
        self._lnk = np.array([[s.link_phi for s in seg] for seg in steps])
        # Whole-sample tables per member as contiguous columns: the path nearly every member takes.
        full = SUBSTEPS
        self._full_phi = [np.ascontiguousarray(self._phi[self.uid, full, j]) for j in range(16)]
        self._full_gam = [np.ascontiguousarray(self._gam[self.uid, full, j]) for j in range(4)]
        lnk = self._lnk[self.uid, full]
        self._full_lnk = (lnk[:, 0].copy(), lnk[:, 1].copy(), lnk[:, 2].copy(), lnk[:, 3].copy())
        self._m16 = [np.array([arms[i]._m16[j] for i in self.uid]) for j in range(16)] if self.friction else []
        self._m16_stuck = (
            [np.array([arms[i]._m16_stuck[j] for i in self.uid]) for j in range(16)] if self.friction else []
        )

    def coupling_torque(self) -> np.ndarray:
        """True (c/n)(theta_m - theta_t) [N m] (B,), as ``ArmPlant.coupling_torque``."""
        return self._c_over_n * (self.x[0] - self.x[2])

    # ---- one sample ----
    def step(self, voltage: np.ndarray) -> None:
        """Advance all members one sample with ``voltage`` [V] (B,) held."""
        drive = self._A * voltage
        if not self.friction:
            self.x = np.array(_advance_full(self._full_phi, self._full_gam, self.x, drive))
            self.stuck[:] = False
            return
        x = self.x
        # ArmPlant.step's fast path and _segment's first try over the whole sample, for everyone.
        kc, fc = self._kc, self._fc
        f = drive - kc * (x[0] - x[2])
        check = self.stuck | (x[1] == 0.0)
        stick = check & (np.abs(f) <= fc)
        sign = np.where(check, np.where(f > 0.0, 1.0, -1.0), np.where(x[1] > 0.0, 1.0, -1.0))
        d = drive - fc * sign
        slip_end = _advance_full(self._full_phi, self._full_gam, x, d)
        ends = np.array(slip_end)
        if stick.any():
            stuck_end = _advance_stuck(self._full_lnk, x)
            ends = np.where(stick, np.array(stuck_end), ends)
        holds = np.where(stick, np.abs(drive - kc * (ends[0] - ends[2])) <= fc, ends[1] * sign > 0.0)
        broke = np.flatnonzero(~holds)
        new_x = ends
        if broke.size:
            new_x[:, broke] = x[:, broke]
        self.stuck = stick & holds
        self.x = new_x
        if broke.size:
            self._resolve(broke, drive[broke], stick[broke], sign[broke], d[broke])

    def _resolve(self, ids: np.ndarray, drive: np.ndarray, stick: np.ndarray, sign: np.ndarray, d: np.ndarray) -> None:
        """Members ``ids`` whose mode broke inside the sample: bisect, resolve the event, go on with the rest."""
        left = np.full(ids.size, SUBSTEPS, dtype=np.intp)
        first = True
        while ids.size:
            if not first:  # a later segment of the sample: decide the mode again, as _segment does
                x = self.x[:, ids]
                kc, fc = self._kc[ids], self._fc[ids]
                f = drive - kc * (x[0] - x[2])
                check = self.stuck[ids] | (x[1] == 0.0)
                stick = check & (np.abs(f) <= fc)
                sign = np.where(check, np.where(f > 0.0, 1.0, -1.0), np.where(x[1] > 0.0, 1.0, -1.0))
                d = drive - fc * sign
                end = self._after(ids, left, stick, d, x)
                holds = self._holds(ids, end, stick, sign, drive)
                done = holds
                if done.any():
                    sel = ids[done]
                    self.x[:, sel] = end[:, done]
                    self.stuck[sel] = stick[done]
                keep = ~done
                ids, left, drive, stick, sign, d = ids[keep], left[keep], drive[keep], stick[keep], sign[keep], d[keep]
                if not ids.size:
                    return
            first = False
            x = self.x[:, ids]
            lo = np.zeros(ids.size, dtype=np.intp)
            hi = left.copy()
            while True:
                need = np.flatnonzero(hi - lo > 1)
                if not need.size:
                    break
                mid = (lo[need] + hi[need]) // 2
                sub = ids[need]
                y = self._after(sub, mid, stick[need], d[need], x[:, need])
                ok = self._holds(sub, y, stick[need], sign[need], drive[need])
                lo[need] = np.where(ok, mid, lo[need])
                hi[need] = np.where(ok, hi[need], mid)
            m = lo
            # Advance to the start of the breaking sub-step (m = 0: stay), then resolve it.
            y = np.where(m > 0, self._after(ids, m, stick, d, x), x)
            u = self.uid[ids]
            lnk = self._lnk[u, 1]
            stuck_next = np.array(_advance_stuck((lnk[:, 0], lnk[:, 1], lnk[:, 2], lnk[:, 3]), y))
            slip_next, slip_stuck = self._through_reversal(ids, y, drive, d)
            self.x[:, ids] = np.where(stick, stuck_next, slip_next)
            self.stuck[ids] = ~stick & slip_stuck
            left = left - (m + 1)
            keep = left > 0
            ids, left, drive = ids[keep], left[keep], drive[keep]
            stick, sign, d = stick[keep], sign[keep], d[keep]

    def _through_reversal(
        self, ids: np.ndarray, y: np.ndarray, drive: np.ndarray, d: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``ArmPlant._through_reversal`` over members ``ids``, with the same arithmetic."""
        m = [c[ids] for c in self._m16]
        ms = [c[ids] for c in self._m16_stuck]
        kc, fc, h = self._kc[ids], self._fc[ids], self._sub_h
        tau = reversal_time(m, y, d, h, sqrt=np.sqrt, where=np.where)
        a0, _, a2, a3 = taylor_step(m, y, d, tau)
        at = (a0, np.zeros(ids.size), a2, a3)
        net = drive - kc * (a0 - a2)
        stuck = np.abs(net) <= fc
        held = taylor_step(ms, at, 0.0, h - tau)
        slip = taylor_step(m, at, drive - fc * np.where(net > 0.0, 1.0, -1.0), h - tau)
        return np.where(stuck, np.array(held), np.array(slip)), stuck

    def _after(self, ids: np.ndarray, m: np.ndarray, stick: np.ndarray, d: np.ndarray, x: np.ndarray) -> np.ndarray:
        """State (4, k) of members ``ids`` after ``m`` sub-steps in their mode (stuck, or slipping with drive d)."""
        slip = np.array(self._advance_at(ids, m, x, d))
        if not stick.any():
            return slip
        lnk = self._lnk[self.uid[ids], m]
        stuck = np.array(_advance_stuck((lnk[:, 0], lnk[:, 1], lnk[:, 2], lnk[:, 3]), x))
        return np.where(stick, stuck, slip)

    def _holds(
        self, ids: np.ndarray, y: np.ndarray, stick: np.ndarray, sign: np.ndarray, drive: np.ndarray
    ) -> np.ndarray:
        kc, fc = self._kc[ids], self._fc[ids]
        return np.where(stick, np.abs(drive - kc * (y[0] - y[2])) <= fc, y[1] * sign > 0.0)

    def _advance_at(self, ids: np.ndarray, m: np.ndarray, x: np.ndarray, d: np.ndarray) -> _Vec:
        u = self.uid[ids]
        p, g = self._phi[u, m], self._gam[u, m]
        return _advance_rows(p, g, x, d)


def _advance_rows(p: np.ndarray, g: np.ndarray, x: np.ndarray, drive: np.ndarray) -> _Vec:
    """``plant._advance`` over members: p (k, 16), g (k, 4), x (4, k); same operation order."""
    x0, x1, x2, x3 = x[0], x[1], x[2], x[3]
    return (
        p[:, 0] * x0 + p[:, 1] * x1 + p[:, 2] * x2 + p[:, 3] * x3 + g[:, 0] * drive,
        p[:, 4] * x0 + p[:, 5] * x1 + p[:, 6] * x2 + p[:, 7] * x3 + g[:, 1] * drive,
        p[:, 8] * x0 + p[:, 9] * x1 + p[:, 10] * x2 + p[:, 11] * x3 + g[:, 2] * drive,
        p[:, 12] * x0 + p[:, 13] * x1 + p[:, 14] * x2 + p[:, 15] * x3 + g[:, 3] * drive,
    )


def _advance_full(p: list[np.ndarray], g: list[np.ndarray], x: np.ndarray, drive: np.ndarray) -> _Vec:
    x0, x1, x2, x3 = x[0], x[1], x[2], x[3]
    return (
        p[0] * x0 + p[1] * x1 + p[2] * x2 + p[3] * x3 + g[0] * drive,
        p[4] * x0 + p[5] * x1 + p[6] * x2 + p[7] * x3 + g[1] * drive,
        p[8] * x0 + p[9] * x1 + p[10] * x2 + p[11] * x3 + g[2] * drive,
        p[12] * x0 + p[13] * x1 + p[14] * x2 + p[15] * x3 + g[3] * drive,
    )


def _advance_stuck(link: _Vec, x: np.ndarray) -> _Vec:
    """``plant._advance_stuck`` over members: link (c, s/w, -w s, c) each (k,), x (4, k)."""
    c, s_over_w, m_w_s, c2 = link
    rel, wt = x[2] - x[0], x[3]
    return (x[0], np.zeros_like(wt), x[0] + c * rel + s_over_w * wt, m_w_s * rel + c2 * wt)
