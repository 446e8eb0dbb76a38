"""Identification over a batch: :meth:`flexarm_core.controller.AdaptiveController._identify` for B members.

Per sample, in the single run's order: a restart asked for at the previous
sample (the residual monitor fired) or at this one (a move that starts
unidentified, :mod:`flexarm_core.move_gate`) starts a new identification; the
estimator takes the sample (its link filter on every sample); an
identification that ended is finished (the monitor rearmed; accepted: the
omega0 retuned; failed: the reason recorded); then the residual monitor takes
the sample, judging the members whose identification is over. The records
(``identifications``, ``events`` per member) are the single run's dicts; they
are built only when something happens, so the per-sample cost stays numpy's.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from flexarm_core.batch.estimators import FROZEN, batch_estimator
from flexarm_core.controller import Identification
from flexarm_core.monitor import ResidualMonitor, mismatch_event
from flexarm_core.params import Config
from flexarm_core.supervisor import Verdict


class BatchIdentification:
    """Estimator, judging, residual monitor and the records of B members (one estimator method).

    ``omega0`` (B,) is the omega0 in use [rad/s]; :meth:`step` returns the members retuned at this
    sample (``set_omega0`` in the single run), whose new omega0 is already in ``omega0``.
    """

    def __init__(self, configs: Sequence[Config], *, omega0: np.ndarray) -> None:
        cfg = configs[0]
        B = len(configs)
        #: the single run's estimator for B members: its method's candidate and the judging
        self.estimator = est = batch_estimator(cfg, B)
        self.monitor = ResidualMonitor(cfg.estimator, size=B, sample_time=cfg.run.sample_time, fit=est.recent)
        self.adapt = np.array([c.controller.adapt for c in configs])
        # AdaptiveController.auto_reidentify (adapt is fixed for a batch run: no mid-run commands)
        self.auto = self.adapt & np.array([c.estimator.auto_reidentify for c in configs])
        self.omega0 = omega0
        est.omega0_in_use = omega0.copy()  # the controller's restart(0.0, omega0_in_use=...)
        self.identifications: list[list[Identification]] = [[Identification(0.0, "start")] for _ in range(B)]
        self.events: list[list[dict[str, Any]]] = [[] for _ in range(B)]
        self.restart = np.zeros(B, dtype=bool)  # the next sample starts an identification (reason "residual")
        # members whose restart is the move gate's (move_gate.restarts: "move"); others' are "residual"
        self.restart_reason: dict[int, str] = {}
        self.started = np.zeros(B, dtype=bool)  # the members whose identification started at this sample
        self.failed = np.zeros(B, dtype=bool)  # the members whose identification ended failed at this sample
        # The first identification (the rows' status, estimate, update time, as the summary's top level).
        self.first_open = np.ones(B, dtype=bool)
        self.first_status = np.zeros(B, dtype=np.int8)
        self.first_value = np.full(B, np.nan)
        self.first_t = np.full(B, np.nan)
        self.first_settled_at = np.full(B, np.nan)

    def step(self, t: float, theta_m: np.ndarray, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Take sample ``t`` [s]; return (members that were identifying, members retuned now)."""
        est = self.estimator
        self.started = self.restart.copy()
        if self.started.any():
            self._start(t, self.started)
            self.restart[:] = False
        running = est.running
        ended = est.update(t, theta_m, gamma)
        retuned = self._finish(ended, t) if ended.any() else np.zeros_like(running)
        self.failed = ended & (est.status != FROZEN)
        m = self.monitor
        fired = m.update(self.omega0, judge=self.auto & ~est.running & ~ended)
        for b in np.flatnonzero(fired).tolist():
            self.events[b].append(mismatch_event(t, float(m.mismatch[b]), float(m.significance[b])))
        self.restart |= fired
        return running, retuned

    def close(self, t: float) -> None:
        """AdaptiveController.finish at ``t`` [s]: an identification still open ends failed (run ended)."""
        open_ = self.estimator.close(t, Verdict.RUN_ENDED)
        if open_.any():
            self._finish(open_, t)

    def _start(self, t: float, mask: np.ndarray) -> None:
        est = self.estimator
        was = est.close(t, Verdict.RESTARTED, mask)  # a restart while identifying: the open one ends
        if was.any():
            self._finish(was, t)
        est.restart(t, omega0_in_use=self.omega0, members=mask)
        for b in np.flatnonzero(mask).tolist():
            reason = self.restart_reason.get(b, "residual")
            self.identifications[b].append(Identification(t_start=t, reason=reason))
            self.events[b].append({"t": t, "type": "identification_start", "reason": reason})
        self.restart_reason.clear()

    def _finish(self, ended: np.ndarray, t: float) -> np.ndarray:
        """AdaptiveController._finish_identification for the members in ``ended``; returns those retuned."""
        judge = self.estimator
        self.monitor.rearm(ended)
        frozen = ended & (judge.status == FROZEN)
        first = ended & self.first_open
        self.first_status[first] = judge.status[first]
        self.first_value[first] = np.where(frozen[first], judge.frozen_value[first], np.nan)
        self.first_t[first] = t
        self.first_settled_at[first] = judge.settled_at[first]
        self.first_open &= ~ended
        for b in np.flatnonzero(ended).tolist():
            ident = self.identifications[b][-1]
            ident.t_update = t
            ident.verdict = Verdict(int(judge.verdict[b])).name.lower()
            if frozen[b]:
                w = float(judge.frozen_value[b])
                ident.omega0_estimate = w
                ident.accepted = bool(self.adapt[b])
                if ident.accepted:
                    self.omega0[b] = w
                    self.events[b].append({"t": t, "type": "omega0_update", "omega0": w, "reason": ident.reason})
            else:
                ident.failure = judge.reason(b)
                self.events[b].append({"t": t, "type": "identification_failed", "reason": ident.failure})
        return frozen & self.adapt
