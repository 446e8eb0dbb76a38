"""Re-planning and provisional retunes over a batch: :mod:`flexarm_core.control.replan` for B members.

Per sample, as :meth:`flexarm_core.control.replan.Replanner.reference` does for one run: the members'
:class:`~flexarm_core.control.replan.ReplanWindow` (the same lanes-generic definition) takes the sample; the members
whose provisional retune is due and passes :func:`~flexarm_core.control.replan.provisional_ok` are retuned; those whose
omega0 moved get a join from :func:`~flexarm_core.control.replan.plan_join` (one member's floats, a Python loop at an
update only), which applies their pending retune at once (:meth:`flexarm_core.control.control_law.ControlLaw.join_now`);
the joins in progress are evaluated by :func:`~flexarm_core.control.replan.horner` over (B,) coefficient arrays, zero
where a member has none.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from flexarm_core.batch.identify import BatchIdentification
from flexarm_core.config.params import Config
from flexarm_core.control.control_law import ControlLaw
from flexarm_core.control.plan import RunPlan
from flexarm_core.control.replan import Join, ReplanWindow, check_grid, horner, plan_join, provisional_ok


class JoinBank:
    """The joins in progress of B members: each member's :class:`~flexarm_core.control.replan.Join` coefficients as
    lanes."""

    def __init__(self, size: int) -> None:
        self.active = np.zeros(size, dtype=bool)
        self.t0 = np.zeros(size)  # [s]
        self.length = np.ones(size)  # [s]
        self.coefs = [[np.zeros(size) for _ in range(10 - k)] for k in range(5)]
        self.joins: dict[int, Join] = {}

    def put(self, b: int, join: Join) -> None:
        self.active[b] = True
        self.t0[b], self.length[b] = join.t0, join.length
        for k, row in enumerate(join.coefs):
            for j, c in enumerate(row):
                self.coefs[k][j][b] = c
        self.joins[b] = join

    def offsets(self, t: float) -> list[np.ndarray]:
        """delta and its derivatives 1..4 at ``t`` [s]: (B,) each, 0 past a join's end (Join.evaluate)."""
        s = (t - self.t0) / self.length
        ended = s >= 1.0
        return [np.where(ended, 0.0, horner(self.coefs[k], s)) for k in range(5)]

    def expire(self, t: float) -> None:
        """The joins over at ``t`` [s] end (after this sample's evaluation, as the single run's)."""
        self.active &= (t >= self.t0 + self.length) ^ True


class BatchReplan:
    """The re-plan of B members sharing ``configs[0]``'s controller keys (VARYING_KEYS: replan keys are common).

    ``law``: the members' law, whose retune in progress a join applies at once; ``retune(b, t)``: member b
    retuned at ``t`` [s] to its omega0 in use (a provisional retune); ``reference`` the shared nominal.
    """

    def __init__(self, configs: Sequence[Config], plans: Sequence[RunPlan], *, reference: Any,
                 law: ControlLaw, retune: Callable[[int, float], None],
                 events: list[list[dict[str, Any]]]) -> None:  # fmt: skip
        B = len(configs)
        self.configs, self.plans = configs, plans
        self.enabled = configs[0].controller.replan
        self.window = ReplanWindow(configs[0], size=B)
        self.band = (np.array([p.band[0] for p in plans]), np.array([p.band[1] for p in plans]))
        self.bank = JoinBank(B)
        self.reference = reference
        self.law, self.retune, self.events = law, retune, events
        self.joins: list[list[dict[str, float]]] = [[] for _ in range(B)]  # every re-plan, as Replanner.joins
        self._first = True

    def reference_at(self, t: float, theta_m: np.ndarray, gamma: np.ndarray, nominal: tuple[Any, ...], *,
                     ident: BatchIdentification, omega0: np.ndarray) -> tuple[Any, ...]:  # fmt: skip
        """The members' tip references at ``t`` [s] (floats while no join is in progress, else (B,) arrays).

        ``nominal``: the members' nominal references and derivatives (floats or (B,)); ``omega0`` (B,) the omega0
        in use, retuned in place.
        """
        win, bank, est = self.window, self.bank, ident.estimator
        _, r1, r2, r3, r4 = nominal
        at_rest = (r1 == 0.0) & (r2 == 0.0) & (r3 == 0.0) & (r4 == 0.0) & (bank.active ^ True)
        new = ident.started | self._first
        self._first = False
        win.take(t, theta_m, gamma, new=new, t_start=t, at_rest=at_rest)
        if win.provisional_start > 0.0:
            due = win.provisional_due(t, open_=est.running & ident.adapt, at_rest=at_rest, opened=win.t_start)
            if due.any():
                for b in np.flatnonzero(due & provisional_ok(est, omega0, self.band)).tolist():
                    self._provisional(b, t, float(est.estimate[b]), omega0)
        changed = win.changed(omega0)
        if self.enabled and changed.any():
            shared: list[np.ndarray] = []  # the nominal on the check grid, sampled once for the members at t
            for b in np.flatnonzero(changed & ident.adapt & win.covered()).tolist():
                self._replan(b, t, float(gamma[b]), nominal, omega0, shared)
        if not bank.active.any():
            return nominal
        active = bank.active.copy()
        d = bank.offsets(t)
        bank.expire(t)
        return tuple(np.where(active, n + dk, n) for n, dk in zip(nominal, d, strict=True))

    def _provisional(self, b: int, t: float, w: float, omega0: np.ndarray) -> None:
        """AdaptiveController.set_omega0 with the running estimate ``w`` [rad/s] (event omega0_provisional)."""
        omega0[b] = w
        self.retune(b, t)
        self.events[b].append({"t": t, "type": "omega0_provisional", "omega0": w, "reason": "provisional"})
        self.window.provisional_in_window[b] += 1

    def _replan(self, b: int, t: float, gamma: float, nominal: tuple[Any, ...], omega0: np.ndarray,
                shared: list[np.ndarray]) -> None:  # fmt: skip
        bank = self.bank
        mine = tuple(float(x[b]) if isinstance(x, np.ndarray) else x for x in nominal)
        d4 = bank.joins[b].evaluate(t)[4] if bank.active[b] else 0.0
        w = float(omega0[b])
        if not shared:
            shared.append(np.ascontiguousarray(self.reference.sample(check_grid(t, self.window.h))))
        join = plan_join(self.window, b, reference=self.reference, t=t, omega0=w, gamma=gamma, nominal=mine, d4=d4,
                         config=self.configs[b], nominal_on=shared[0])  # fmt: skip
        if join is None:
            return
        bank.put(b, join)
        self.joins[b].append({"t": t, "T": join.length, "omega0": w, "offset": join.offsets[0]})
        self.law.join_now(b)
