"""The omega0 estimators over a batch: the single run's own, with ``size=B``.

:class:`flexarm_core.identify.estimator.Omega0Estimator` and each method's candidate
(:class:`flexarm_core.identify.estimator.AlgebraicCandidate`, :class:`flexarm_core.identify.svf_ls.SVFCandidate`)
are written once over floats (one run) or (B,) arrays (B members). Members restart apart
(``restart(t, omega0_in_use=..., members=mask)``: a re-identification), so every state is per
member, ``tau = t - t_start`` too; a member's ``status`` is an index into
:data:`flexarm_core.identify.estimator.STATUSES`.
"""

from __future__ import annotations

from flexarm_core.config.params import Config
from flexarm_core.identify.acceptance import omega0_band
from flexarm_core.identify.estimator import STATUSES, CandidateMethod, EstimatorStatus, Omega0Estimator
from flexarm_core.identify.methods import ESTIMATORS

NOT_READY, READY, FROZEN, FAILED = (STATUSES.index(s) for s in EstimatorStatus)  # a member's status codes
STATUS_NAMES = tuple(s.value for s in STATUSES)

#: each method's candidate, the single run's own
#: (:attr:`flexarm_core.identify.estimator.Omega0Estimator.candidate_method`)
BATCH_ESTIMATORS: dict[str, type[CandidateMethod]] = {m: e.candidate_method for m, e in ESTIMATORS.items()}


def batch_estimator(config: Config, size: int) -> Omega0Estimator:
    """The estimator of ``config`` (its method, plant and sample time) for ``size`` members."""
    plant, h = config.plant, config.run.sample_time
    band = omega0_band(stiffness=plant.stiffness, length=plant.length, sample_time=h)
    return ESTIMATORS[config.estimator.method](
        config.estimator, stiffness=plant.stiffness, gear_ratio=plant.gear_ratio, sample_time=h, band=band, size=size
    )
