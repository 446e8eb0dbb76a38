"""Held moves over a batch (``trajectory.hold_probe`` > 0): each member's own reference and gate.

:meth:`flexarm_core.run.controller.AdaptiveController._gate_move` for B members: the same
:func:`flexarm_core.supervise.move_gate.due_move` per member due,
and the same records. A member's reference is shared with the
others until its first hold; from then on it is evaluated on its own (a few microseconds per held
member and sample), so a batch where nobody is held costs what it did.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flexarm_core.batch.identify import BatchIdentification
from flexarm_core.config.params import TrajectoryParams
from flexarm_core.control.trajectory import Hold, RestToRest
from flexarm_core.supervise import move_gate


class BatchHolds:
    """The gate and the references of B members sharing ``trajectory``; ``adapt`` (B,) per member."""

    def __init__(self, trajectory: TrajectoryParams, adapt: np.ndarray) -> None:
        self.params = trajectory
        self.shared = RestToRest(trajectory)
        self.refs = [RestToRest(trajectory) for _ in range(adapt.size)]
        self.adapt = adapt
        self.next_start = np.full(adapt.size, self.shared.move_start(0))
        self.probes = np.zeros(adapt.size, dtype=np.int64)  # probe holds since the last accepted identification
        self.t_retuned = np.full(adapt.size, -math.inf)  # [s] of each member's last omega0 update
        # members with a hold, by their holds: members whose holds are equal have the same reference (the
        # probe amplitude is fixed in a batch), so each distinct set is evaluated once for all its members
        self._holds_of: dict[int, tuple[Hold, ...]] = {}
        self._groups: list[tuple[RestToRest, np.ndarray]] | None = []

    def gate(self, t: float, ident: BatchIdentification) -> None:
        """The members whose move is due at ``t`` [s] start it, or hold it (move_gate.restarts: the identification)."""
        for b in np.flatnonzero(t >= self.next_start - 1e-9).tolist():
            ref = self.refs[b]
            last = ident.identifications[b][-1]
            probes, event, reason = move_gate.due_move(
                ref, t, adapt=bool(self.adapt[b]), running=bool(ident.estimator.running[b]),
                restart_pending=bool(ident.restart[b]), opened=last.t_start, last_accepted=last.accepted,
                last_verdict=last.verdict, t_retuned=float(self.t_retuned[b]), probes=int(self.probes[b]),
                params=self.params,
            )  # fmt: skip
            self.probes[b] = probes
            if event is not None:
                ident.events[b].append(event)
            if reason is not None:
                ident.restart[b] = True
                ident.restart_reason[b] = reason
            if ref.holds and self._holds_of.get(b) != (held := tuple(ref.holds)):
                self._holds_of[b] = held
                self._groups = None
            self._advance(b)

    def retuned(self, t: float, members: np.ndarray, *, accepted: bool) -> None:
        """``members`` (bool (B,)) were retuned at ``t`` [s]; ``accepted``: by an accepted identification."""
        self.t_retuned[members] = t
        if accepted:
            self.probes[members] = 0

    def evaluate(self, t: float) -> tuple[Any, Any, Any, Any, Any]:
        """theta_t* and its derivatives at ``t`` [s]: floats while nobody is held, else (B,) arrays."""
        shared = self.shared.evaluate(t)
        if not self._holds_of:
            return shared
        if self._groups is None:
            self._groups = self._group()
        r = np.repeat(np.array(shared)[:, None], self.adapt.size, axis=1)
        for ref, members in self._groups:
            r[:, members] = np.array(ref.evaluate(t))[:, None]
        return r[0], r[1], r[2], r[3], r[4]

    def _group(self) -> list[tuple[RestToRest, np.ndarray]]:
        by_holds: dict[tuple[Hold, ...], list[int]] = {}
        for b, held in self._holds_of.items():
            by_holds.setdefault(held, []).append(b)
        return [(self.refs[members[0]], np.array(members)) for members in by_holds.values()]

    def _advance(self, b: int) -> None:
        ref = self.refs[b]
        self.next_start[b] = ref.move_start(ref.next_move) if ref.next_move < self.params.moves else math.inf
