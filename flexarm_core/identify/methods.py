"""The identification methods selectable as ``estimator.method``."""

from __future__ import annotations

from flexarm_core.config.params import PARAM_SPECS, EstimatorParams
from flexarm_core.identify.estimator import AlgebraicEstimator, Omega0Estimator
from flexarm_core.identify.svf_ls import SVFLeastSquaresEstimator

ESTIMATORS: dict[str, type[Omega0Estimator]] = {
    "algebraic": AlgebraicEstimator,
    "svf-ls": SVFLeastSquaresEstimator,
}
assert set(ESTIMATORS) == set(PARAM_SPECS["estimator.method"].choices), "param_groups.py and ESTIMATORS disagree"


def make_estimator(
    params: EstimatorParams, *, stiffness: float, gear_ratio: float, sample_time: float, band: tuple[float, float]
) -> Omega0Estimator:
    """The estimator of ``params.method``; c [N m], n, Ts [s] and the plausible band [rad/s] as for the estimators."""
    try:
        cls = ESTIMATORS[params.method]
    except KeyError:
        raise ValueError(f"unknown estimator.method {params.method!r}; known: {', '.join(ESTIMATORS)}") from None
    return cls(params, stiffness=stiffness, gear_ratio=gear_ratio, sample_time=sample_time, band=band)
