"""Loss of control over a batch: the one detector (:mod:`flexarm_core.supervise.divergence`) on (B,) arrays.

The ring, the triggers, the tenure of the omega0 in use and the choice of a response are the
block's own (the compiled step :func:`flexarm_core.supervise.loss_kernel.step_batch` over the members,
:func:`~flexarm_core.supervise.divergence.respond`); this adapter applies the response to the batch's arrays
as ``RunSession._lose_control`` applies it to its controller, on a simulated arm (``auto`` = ``last_good``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flexarm_core.config.params import DivergenceParams
from flexarm_core.events import ControlRecovered, Event, Omega0Update
from flexarm_core.run.controller import Identification
from flexarm_core.supervise import divergence as dv


class BatchDivergence:
    """Per member (B,): ``lost``, ``stopped`` (0 V from the next write on), ``good_omega0`` [rad/s]."""

    def __init__(self, params: DivergenceParams, *, size: int, sample_time: float, omega0: np.ndarray) -> None:
        assert omega0.shape == (size,)
        self.plan = dv.DivergencePlan.of(params, sample_time=sample_time)
        self.states = self.plan.states(omega0)  # (B, L): each member's state (flexarm_core.supervise.loss_kernel)
        self.stopped = np.zeros(size, dtype=bool)
        self.episodes: list[list[dict[str, Any]]] = [[] for _ in range(size)]
        self._codes = np.zeros(size, dtype=np.int64)
        self._k = dv.kernel()

    @property
    def lost(self) -> np.ndarray:
        return self.states[:, self._k.LOST] != 0.0

    def summary(self, b: int) -> dict[str, Any] | None:
        """``RunSession._loss_summary`` of member ``b``."""
        return dv.loss_summary(self.episodes[b], lost_at_end=bool(self.states[b, self._k.LOST]))

    def watch(
        self, t: float, tip_error: np.ndarray, saturated: np.ndarray, omega0: np.ndarray,
        events: list[list[Event]], identifications: list[list[Identification]],
    ) -> tuple[list[int], list[int]]:  # fmt: skip
        """``RunSession._watch`` at sample ``t`` [s] for the members not stopped.

        Sets ``omega0[b]`` for a ``last_good`` retune and ``stopped`` for a stop, appends the events;
        returns (members to retune to their new ``omega0``, members whose outer feedback goes off).
        """
        plan, k, codes = self.plan, self._k, self._codes
        retune: list[int] = []
        off: list[int] = []
        if not k.step_batch(plan.values, self.states, t, tip_error, saturated, omega0, self.stopped, codes):
            return retune, off
        for b in np.flatnonzero(codes == k.REGAINED).tolist():
            self.episodes[b][-1]["recovered_t"] = t
            events[b].append(ControlRecovered(t))
        for b in np.flatnonzero(codes == k.LOST_NOW).tolist():
            good, now = float(self.states[b, k.GOOD]), float(omega0[b])
            code, text = dv.respond(plan.params, hardware=False, good=good, now=now,
                                    identified=dv.omega0_identified(identifications[b], now))  # fmt: skip
            if code is dv.Response.STOP:
                self.stopped[b] = True
            elif code is dv.Response.RETUNE:
                omega0[b] = good  # AdaptiveController.set_omega0
                events[b].append(Omega0Update(t, omega0=good, reason="loss_of_control"))
                retune.append(b)
            elif code is dv.Response.FEEDBACK_OFF:
                off.append(b)
            episode, event = dv.loss_records(t, plan.verdict(self.states[b]), plan.params, text)
            self.episodes[b].append(episode)
            events[b].append(event)
        return retune, off
