"""Re-planning and provisional retunes over a batch: :mod:`flexarm_core.control.replan` for B members.

The step per sample is the single run's, :meth:`flexarm_core.control.replan.ReplanDriver.step` on (B,) arrays
(the members' :class:`~flexarm_core.control.replan.ReplanWindow`, their provisional retunes, a join from
:func:`~flexarm_core.control.replan.plan_join` for each member whose omega0 moved, one member's floats at an update
only); what this adds is how B members' joins are kept (:class:`JoinBank`: evaluated by
:func:`flexarm_core.control.join_kernel.evaluate_batch`, the single run's Horner compiled, zero where a member has
none) and how a member is retuned (the batch loop's).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from flexarm_core.batch.identify import BatchIdentification
from flexarm_core.config.params import Config
from flexarm_core.control.control_law import ControlLaw
from flexarm_core.control.plan import RunPlan
from flexarm_core.control.replan import Join, ReplanDriver
from flexarm_core.events import Event


class JoinBank:
    """The joins in progress of B members: each member's :class:`~flexarm_core.control.replan.Join` coefficients as
    lanes."""

    def __init__(self, size: int) -> None:
        self.active = np.zeros(size, dtype=bool)
        self.t0 = np.zeros(size)  # [s]
        self.length = np.ones(size)  # [s]
        self.table = np.zeros((5, 10, size))  # Join.table per member
        from flexarm_core.control import join_kernel  # (numba: loaded with the first batch, as the single run's)

        self._evaluate, self._out = join_kernel.evaluate_batch, np.zeros((5, size))
        self.joins: dict[int, Join] = {}

    def put(self, b: int, join: Join) -> None:
        self.active[b] = True
        self.t0[b], self.length[b] = join.t0, join.length
        self.table[:, :, b] = join.table
        self.joins[b] = join

    def offsets(self, t: float) -> list[np.ndarray]:
        """delta and its derivatives 1..4 at ``t`` [s]: (B,) each, 0 past a join's end (Join.evaluate)."""
        s = (t - self.t0) / self.length
        ended = s >= 1.0
        self._evaluate(self.table, s, self._out)
        return [np.where(ended, 0.0, self._out[k]) for k in range(5)]

    def expire(self, t: float) -> None:
        """The joins over at ``t`` [s] end (after this sample's evaluation, as the single run's)."""
        self.active &= (t >= self.t0 + self.length) ^ True

    def add(self, nominal: tuple[Any, ...], t: float) -> tuple[Any, ...]:
        """``nominal`` (floats or (B,)) plus each active member's join offsets at ``t`` [s]; the joins over end."""
        active = self.active.copy()
        d = self.offsets(t)
        self.expire(t)
        return tuple(np.where(active, n + dk, n) for n, dk in zip(nominal, d, strict=True))


class BatchReplan(ReplanDriver):
    """The re-plan of B members sharing ``configs[0]``'s controller keys (VARYING_KEYS: replan keys are common).

    ``law``: the members' law, whose retune in progress a join applies at once; ``retune(b, t)``: member b
    retuned at ``t`` [s] to its omega0 in use (a provisional retune); ``reference`` the shared nominal.
    """

    def __init__(self, configs: Sequence[Config], plans: Sequence[RunPlan], *, reference: Any,
                 law: ControlLaw, retune: Callable[[int, float], None],
                 events: list[list[Event]]) -> None:  # fmt: skip
        B = len(configs)
        band = (np.array([p.band[0] for p in plans]), np.array([p.band[1] for p in plans]))
        super().__init__(configs, band, JoinBank(B), size=B)
        self.plans = plans
        self.reference = reference
        self.law, self._retune, self.events = law, retune, events
        self._first = True

    def retune(self, b: int, t: float, w: float) -> None:
        self._retune(b, t)  # (omega0[b] is w already: the driver's put)

    def reference_at(self, t: float, theta_m: np.ndarray, gamma: np.ndarray, nominal: tuple[Any, ...], *,
                     ident: BatchIdentification, omega0: np.ndarray) -> tuple[Any, ...]:  # fmt: skip
        """The members' tip references at ``t`` [s] (floats while no join is in progress, else (B,) arrays).

        ``nominal``: the members' nominal references and derivatives (floats or (B,)); ``omega0`` (B,) the omega0
        in use, retuned in place.
        """
        new = ident.started | self._first  # a member's window starts at this sample (at t)
        self._first = False
        if not new.any():  # the window's mask-free path (select(no member, a, b) is b: the same floats)
            new = False
        return self.step(t, theta_m, gamma, nominal, new, t, ident.estimator, omega0, ident.adapt, self.law,
                         self.events, self.reference)  # fmt: skip
