"""Identification over a batch: the one sequencing (:mod:`flexarm_core.identify.identification`) on B members.

The estimator is the single run's with ``size=B`` (:mod:`flexarm_core.batch.estimators`), the residual
monitor too; what this adds is the batch's figures of each member's first identification (its status,
estimate, update time and settle time: the rows' top level, as the run summary's).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from flexarm_core.batch.estimators import batch_estimator
from flexarm_core.config.params import Config
from flexarm_core.identify.identification import IdentificationSequence
from flexarm_core.identify.monitor import ResidualMonitor


class BatchIdentification(IdentificationSequence):
    """The identifications of B members (one estimator method); ``omega0`` (B,) the omega0 in use [rad/s],
    updated in place by :meth:`take`."""

    def __init__(self, configs: Sequence[Config], *, omega0: np.ndarray) -> None:
        cfg = configs[0]
        B = len(configs)
        est = batch_estimator(cfg, B)
        super().__init__(est, ResidualMonitor(cfg.estimator, size=B, sample_time=cfg.run.sample_time, fit=est.recent),
                         size=B)  # fmt: skip
        self.adapt = np.array([c.controller.adapt for c in configs])
        # AdaptiveController.auto_reidentify (adapt is fixed for a batch run: no mid-run commands)
        self.auto = self.adapt & np.array([c.estimator.auto_reidentify for c in configs])
        self.omega0 = omega0
        est.omega0_in_use = omega0.copy()  # the controller's restart(0.0, omega0_in_use=...)
        self.first_open = np.ones(B, dtype=bool)
        self.first_status = np.zeros(B, dtype=np.int8)
        self.first_value = np.full(B, np.nan)
        self.first_t = np.full(B, np.nan)
        self.first_settled_at = np.full(B, np.nan)

    def take(self, t: float, theta_m: np.ndarray, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Take sample ``t`` [s]; return (members that were identifying, members whose estimate was accepted now)."""
        running, accepted, _ = self.step(t, theta_m, gamma, self.omega0, self.adapt, self.auto)
        return running, accepted

    def end(self, t: float) -> None:
        """The run's end at ``t`` [s] (AdaptiveController.finish)."""
        self.close(t, self.omega0, self.adapt)

    def _finish(self, ended: Any, t: float, omega0: Any, adapt: Any) -> tuple[Any, Any]:
        est = self.estimator
        first = ended & self.first_open
        self.first_status[first] = est.status[first]
        self.first_value[first] = np.where(est.accepted[first], est.frozen_value[first], np.nan)
        self.first_t[first] = t
        self.first_settled_at[first] = est.settled_at[first]
        self.first_open &= ~ended
        return super()._finish(ended, t, omega0, adapt)
