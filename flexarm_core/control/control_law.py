"""The two-stage GPI law and its retunes, one definition for one run (floats) and B members ((B,) arrays).

One :meth:`ControlLaw.step` is steps 4-6 of the control period (:mod:`flexarm_core.run.controller`): outer GPI
(28) with the feedforward (23) ``theta_m_ref = theta_m* + C_o (theta_t* - theta_t)``, inner GPI (35) with
(36) ``u_c = u_c* + C_i (theta_m_ref - theta_m)``, the compensation (18) ``u = u_c + Gamma_coup/k``, the
saturation and the anti-windup. A retune asked for (:meth:`ControlLaw.retune`) is applied inside the next
steps by :mod:`flexarm_core.control.retune`'s rules, member by member on its floats (a member retunes a few times a
run); the law's arithmetic is the lanes' (:mod:`flexarm_core.lanes`), so a batch member takes the same
float operations as its single run.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flexarm_core.config.params import Config
from flexarm_core.control import retune as rt
from flexarm_core.control.gpi import InnerDiscrete, InnerGPI, OuterDiscrete, OuterGPI
from flexarm_core.lanes import at, put, saturate

_ARRAY = np.ndarray  # (one lookup fewer in the period's type test)


class ControlLaw:
    """The law of one run or of B members: ``outer`` and ``inner`` loops, ``iw2`` 1/omega0^2 [s^2] in use.

    ``retunes``: the retunes in progress, member (0 for one run) -> :class:`flexarm_core.control.retune.PendingRetune`.
    Constants of the motor (21) and the drive: ``inv_A`` 1/A, ``B_over_A`` B/A, ``inv_k`` 1/k [V/(N m)],
    ``limit`` [V].
    """

    def __init__(self, config: Config, outer: OuterGPI, inner: InnerGPI, iw2: Any) -> None:
        plant = config.plant
        self.outer, self.inner, self.iw2 = outer, inner, iw2
        self.inv_k, self.inv_A, self.B_over_A = 1.0 / plant.torque_constant, 1.0 / plant.A, plant.B / plant.A
        self.limit = plant.voltage_limit
        self.retunes: dict[int, rt.PendingRetune] = {}
        self.configure(config)

    def configure(self, config: Config) -> None:
        """The retune rule (``controller.retune``, ``ramp_periods``) of ``config`` from now on."""
        self.mode, self.periods = config.controller.retune, config.controller.ramp_periods

    def step(self, theta_t: Any, theta_m: Any, gamma: Any, r0: Any, r1: Any, r2: Any, r3: Any,
             r4: Any) -> tuple[Any, Any, Any]:  # fmt: skip
        """One period: the tip ``theta_t`` and motor ``theta_m`` [rad], the coupling torque ``gamma`` [N m], the tip
        reference ``r0`` [rad] and its derivatives ``r1..r4`` in; (u [V], saturation +1/-1/0, theta_m_ref [rad])
        out. Positional arguments (every period calls it)."""
        e_outer = r0 - theta_t
        retunes = self.retunes
        if retunes:
            self._retune_outer(e_outer, r2)
        o, iw2 = self.outer, self.iw2
        x = o.x
        o.x = o._ad * x + o._bd * e_outer
        theta_m_ref = (iw2 * r2 + r0) + (o._g1 * e_outer + o._c * x)  # (23), (28)
        u_ff = self.inv_A * (iw2 * r4 + r2) + self.B_over_A * (iw2 * r3 + r1)  # (36)
        e = theta_m_ref - theta_m
        if retunes:
            self._retune_inner(e)
        i, limit = self.inner, self.limit
        w1 = i.w1
        u = u_ff + (i._d * e + i._r1 * w1 + i._r2 * i.w2) + gamma * self.inv_k  # (18)
        # the clip, and the integral held while the clip pushes the error's way (anti-windup); one run's floats
        # take plain Python (no call: every period of a real-time loop takes it), a batch's arrays numpy's
        if u.__class__ is not _ARRAY:
            sat = 0.0
            if u > limit:
                u, sat = limit, 1.0
            elif u < -limit:
                u, sat = -limit, -1.0
            if not (i.anti_windup and sat * e > 0.0):
                i.w1 = w1 + i.sample_time * e
        else:
            u, sat = saturate(u, limit)
            i.w1 = np.where((sat * e > 0.0) & i.anti_windup, w1, w1 + i.sample_time * e)
        i.w2 = i._ad * i.w2 + i._bd * e
        return u, sat, theta_m_ref

    def retune(self, b: int, outer: OuterDiscrete, inner: InnerDiscrete | None, iw2: float) -> None:
        """Member ``b`` (0 for one run) to the ``outer`` coefficients (``inner``: None, unchanged) and 1/omega0^2
        ``iw2`` [s^2], bumpless per the retune rule from the next step on (``none``: at once)."""
        o, i = self.outer, self.inner
        pending = rt.request(self.mode, self.retunes.get(b), outer=outer, inner=inner, iw2=iw2,
                             old_outer=o.member(b), old_inner=i.coefs, old_iw2=at(self.iw2, b))  # fmt: skip
        if pending is not None:
            self.retunes[b] = pending
            return
        o.set_member(b, outer)  # the paper's raw swap, states untouched
        self.iw2 = put(self.iw2, b, iw2)
        if inner is not None:
            i.set_gains(i.gains, inner)

    def pending_iw2(self, b: int) -> float:
        """The 1/omega0^2 [s^2] member ``b`` runs with once its retune in progress is done."""
        pending = self.retunes.get(b)
        return pending.iw2 if pending is not None else at(self.iw2, b)

    def feedback_off(self, b: int) -> None:
        """Member ``b``'s outer feedback off (the loss-of-control fallback, (23) alone); a retune pending is dropped."""
        self.retunes.pop(b, None)
        self.outer.set_member(b, self.outer.member(b).without_feedback())

    def join_now(self, b: int) -> None:
        """Member ``b``'s retune in progress done at once and its outer state zeroed (a re-plan's join: the
        outer error is zero at the switch, :mod:`flexarm_core.control.replan`)."""
        pending = self.retunes.pop(b, None)
        o = self.outer
        if pending is not None:
            o.set_member(b, pending.outer)
            self.iw2 = put(self.iw2, b, pending.iw2)
        o.x = put(o.x, b, 0.0)

    def _retune_outer(self, e: Any, r2: Any) -> None:
        o = self.outer
        for b, pending in self.retunes.items():
            coefs, iw2, x = rt.outer_step(pending, self.mode, self.periods, o.member(b), at(self.iw2, b), at(o.x, b),
                                          at(e, b), at(r2, b))  # fmt: skip
            o.set_member(b, coefs)
            self.iw2, o.x = put(self.iw2, b, iw2), put(o.x, b, x)

    def _retune_inner(self, e: Any) -> None:
        done = [b for b, p in self.retunes.items() if rt.inner_step(p, self.mode, self.periods, self.inner, at(e, b))]
        for b in done:
            del self.retunes[b]
